// ced_sys.cpp: what FreeFEM 4.9 scripts lack, for the CED solver.
//   wallTime()     seconds of a monotonic wall clock (clock() sums the CPU time of all
//                  BLAS threads, so it overstates elapsed time on several cores)
//   peakMemoryMB() the process's peak resident set size, in MiB (getrusage)
//   fctLimit(corr, I, J, F, c, m, fixed)  Zalesak's flux limiter of flux-corrected transport
//                  (a loop over the matrix entries, too slow in the script language)
//   powInPlace(a, k)  a[i] = a[i]^k for an array (the script has no elementwise power)
//   openblasLoaded()  1 when the BLAS mapped into the process is OpenBLAS (the direct solvers
//                  are 1.5-3x slower on Debian's reference BLAS), from /proc/self/maps
// Checked output (a script's ofstream has no error state, and a full disk otherwise leaves
// truncated files renamed over good ones). Each returns "" on success, else the reason:
//   streamProblem(f, path) flushes the ofstream f (writing path): did every write so far
//                          reach the file?
//   fileCommit(tmp, final) fsync tmp, rename it over final, fsync the folder (tmp removed
//                          on failure, final untouched)
//   fileEndsWith(path, s)  does the file end with s? (a savevtk file: "</VTKFile>\n")
//   fileSeal(path)         append the trailer line "checksum fnv1a64 <hex> bytes <n>" of
//                          the bytes before it; fileSealProblem(path) checks it
//   firstLineOverwrite(path, text)  the file's first line replaced in place by text, padded
//                          with spaces (a summary's status when the disk is full)
//   folderLock(dir)        an exclusive lock on dir/run.lock (flock, released by the kernel
//                          when the process ends however it ends), the owner's pid written in
//                          it; refused while another process holds it. The file is removed at
//                          a normal exit; folderLockStalePid() is the pid found in a lock
//                          that nobody held any more (a killed run), 0 if none
//   filesRemove(dir, patterns)  removes the files of dir matching the space-separated glob
//                          patterns, returns how many (-1 if one could not be removed);
//                          filesRemovedNames() lists them
//   printError(s)          s and a newline on stderr; stdoutIsStderr() is 1 when stdout and
//                          stderr are the same file (a terminal, 2>&1), so a message is shown once
//   editDistance(a, b)     Levenshtein distance (suggestions for a misspelt parameter)
// Built by the Makefile with g++ against Debian's libfreefem++-dev headers.
#include "ff++.hpp"
#include "AFunction_ext.hpp"
#include <algorithm>
#include <cmath>
#include <chrono>
#include <vector>
#include <fstream>
#include <string>
#include <sys/resource.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fcntl.h>
#include <unistd.h>
#include <glob.h>
#include <sstream>

static double wallTime() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

static double peakMemoryMB() {
  struct rusage usage;
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss / 1024.;  // Linux reports kilobytes
}

static long openblasLoaded() {
  std::ifstream maps("/proc/self/maps");
  std::string line;
  while (std::getline(maps, line))
    if (line.find("openblas") != std::string::npos) return 1;
  return 0;
}

// Flux-corrected transport, the limiting step. The low-order (bounded) solution c and raw
// antidiffusive fluxes F (times dt; entry k of the sparsity pattern is the flux from node J[k]
// into node I[k], antisymmetric over the pattern) are combined so that c + corr stays within
// the local extrema of c over each node's neighbours: Zalesak's limiter with prelimiting
// (fluxes that would flatten a gradient are dropped). m: lumped masses; nodes with fixed != 0
// (Dirichlet) receive no correction. corr is resized and overwritten; returns the fraction of
// the antidiffusive flux kept.
static double fctLimit(KN<double> *const &corr, KN<long> *const &I, KN<long> *const &J,
                       KN<double> *const &F, KN<double> *const &c, KN<double> *const &m,
                       KN<double> *const &fixed) {
  const long n = c->N(), nnz = I->N();
  if (J->N() != nnz || F->N() != nnz || m->N() != n || fixed->N() != n)
    ExecError("fctLimit: inconsistent array sizes");
  std::vector<double> cmax(n), cmin(n), pPlus(n, 0.), pMinus(n, 0.), rPlus(n), rMinus(n), f(nnz);
  for (long i = 0; i < n; ++i) cmax[i] = cmin[i] = (*c)[i];
  for (long k = 0; k < nnz; ++k) {
    long i = (*I)[k], j = (*J)[k];
    cmax[i] = std::max(cmax[i], (*c)[j]);
    cmin[i] = std::min(cmin[i], (*c)[j]);
  }
  for (long k = 0; k < nnz; ++k) {
    long i = (*I)[k], j = (*J)[k];
    f[k] = (i == j || (*F)[k] * ((*c)[j] - (*c)[i]) > 0) ? 0. : (*F)[k];
    pPlus[i] += std::max(0., f[k]);
    pMinus[i] += std::min(0., f[k]);
  }
  for (long i = 0; i < n; ++i) {
    double qPlus = (*m)[i] * (cmax[i] - (*c)[i]), qMinus = (*m)[i] * (cmin[i] - (*c)[i]);
    rPlus[i] = pPlus[i] > 0 ? std::min(1., qPlus / pPlus[i]) : 1.;
    rMinus[i] = pMinus[i] < 0 ? std::min(1., qMinus / pMinus[i]) : 1.;
    if ((*fixed)[i] != 0) rPlus[i] = rMinus[i] = 0.;
  }
  corr->resize(n);
  *corr = 0.;
  double kept = 0., total = 0.;
  for (long k = 0; k < nnz; ++k) {
    long i = (*I)[k], j = (*J)[k];
    double alpha = f[k] > 0 ? std::min(rPlus[i], rMinus[j]) : std::min(rMinus[i], rPlus[j]);
    (*corr)[i] += alpha * f[k] / (*m)[i];
    kept += alpha * std::abs(f[k]);
    total += std::abs(f[k]);
  }
  return total > 0 ? kept / total : 1.;
}

static double powInPlace(KN<double> *const &a, const double &k) {
  for (long i = 0; i < a->N(); ++i) (*a)[i] = std::pow((*a)[i], k);
  return a->N();
}

// ---- checked output ------------------------------------------------------------------
static string *newString(Stack stack, const std::string &text) {
  return Add2StackOfPtr2Free(stack, new string(text));
}
static std::string errnoText(int code) { return code ? std::strerror(code) : "write failed"; }

static std::string folderOf(const std::string &path);
// why a write into path's folder failed when errno no longer tells (a stream fails at the
// write that fills its buffer, and later calls overwrite errno): a full file system
static std::string writeFailure(int code, const std::string &path) {
  if (code) return std::strerror(code);
  struct statvfs disk;
  if (statvfs(folderOf(path).c_str(), &disk) == 0 && (disk.f_bavail == 0 || disk.f_bfree == 0))
    return std::strerror(ENOSPC);
  return "write failed";
}

static string *streamProblem(Stack stack, ostream **const &f, string *const &path) {
  if (!f || !*f) return newString(stack, "the file could not be opened");
  bool goodBefore = (*f)->good();
  errno = 0;
  (*f)->flush();
  if ((*f)->good()) return newString(stack, "");
  return newString(stack, writeFailure(goodBefore ? errno : 0, *path));
}

static int syncPath(const char *path, int flags) {
  int fd = open(path, flags);
  if (fd < 0) return errno;
  int code = fsync(fd) ? errno : 0;
  // a folder on a file system that cannot sync folders (EINVAL) is no write failure
  if (code == EINVAL && (flags & O_DIRECTORY)) code = 0;
  if (close(fd) && !code) code = errno;
  return code;
}

static std::string folderOf(const std::string &path) {
  size_t slash = path.rfind('/');
  return slash == std::string::npos ? "." : (slash == 0 ? "/" : path.substr(0, slash));
}

static string *fileCommit(Stack stack, string *const &tmp, string *const &final) {
  int code = syncPath(tmp->c_str(), O_RDONLY);
  if (!code && std::rename(tmp->c_str(), final->c_str())) code = errno;
  if (code) {
    unlink(tmp->c_str());
    return newString(stack, errnoText(code));
  }
  code = syncPath(folderOf(*final).c_str(), O_RDONLY | O_DIRECTORY);
  return newString(stack, code ? errnoText(code) : "");
}

static bool readWhole(const std::string &path, std::string &data, int &code) {
  FILE *f = std::fopen(path.c_str(), "rb");
  if (!f) { code = errno; return false; }
  char buffer[1 << 16];
  size_t n;
  data.clear();
  while ((n = std::fread(buffer, 1, sizeof buffer, f)) > 0) data.append(buffer, n);
  code = std::ferror(f) ? errno : 0;
  std::fclose(f);
  return !code;
}

static long fileEndsWith(string *const &path, string *const &tail) {
  FILE *f = std::fopen(path->c_str(), "rb");
  if (!f) return 0;
  long n = tail->size(), ok = 0;
  if (std::fseek(f, -n, SEEK_END) == 0) {
    std::string end(n, '\0');
    ok = std::fread(&end[0], 1, n, f) == size_t(n) && end == *tail;
  }
  std::fclose(f);
  return ok;
}

static unsigned long long fnv1a64(const char *p, size_t n) {
  unsigned long long h = 14695981039346656037ULL;
  for (size_t i = 0; i < n; ++i) h = (h ^ (unsigned char)p[i]) * 1099511628211ULL;
  return h;
}
static const char *sealTag = "checksum fnv1a64 ";

static string *fileSeal(Stack stack, string *const &path) {
  std::string data;
  int code;
  if (!readWhole(*path, data, code)) return newString(stack, errnoText(code));
  char line[128];
  std::snprintf(line, sizeof line, "%s%016llx bytes %zu\n", sealTag, fnv1a64(data.data(), data.size()),
                data.size());
  FILE *f = std::fopen(path->c_str(), "ab");
  if (!f) return newString(stack, errnoText(errno));
  errno = 0;
  bool ok = std::fputs(line, f) >= 0 && std::fflush(f) == 0;
  code = ok ? 0 : errno;
  if (std::fclose(f) && ok) { ok = false; code = errno; }
  return newString(stack, ok ? "" : writeFailure(code, *path));
}

static string *fileSealProblem(Stack stack, string *const &path) {
  std::string data;
  int code;
  if (!readWhole(*path, data, code)) return newString(stack, "cannot be read: " + errnoText(code));
  if (data.empty() || data.back() != '\n') return newString(stack, "truncated (no checksum line at its end)");
  size_t start = data.rfind('\n', data.size() - 2);
  start = start == std::string::npos ? 0 : start + 1;
  std::string last = data.substr(start);
  unsigned long long hash = 0;
  size_t bytes = 0;
  if (last == "end\n") return newString(stack, "has no checksum line (written by a version of the solver without one?)");
  if (last.compare(0, std::strlen(sealTag), sealTag) != 0 ||
      std::sscanf(last.c_str() + std::strlen(sealTag), "%llx bytes %zu", &hash, &bytes) != 2)
    return newString(stack, "truncated (no checksum line at its end)");
  if (bytes != start)
    return newString(stack, "has " + std::to_string(start) + " bytes before its checksum line, which counts " +
                                std::to_string(bytes));
  if (hash != fnv1a64(data.data(), start)) return newString(stack, "its checksum does not match its content");
  return newString(stack, "");
}

// Overwrite the first line of a file in place with text padded to that line's length (no
// new block is needed: this works on a full disk); "" when done, else why not.
static string *firstLineOverwrite(Stack stack, string *const &path, string *const &text) {
  int fd = open(path->c_str(), O_RDWR);
  if (fd < 0) return newString(stack, errnoText(errno));
  char line[512];
  ssize_t n = pread(fd, line, sizeof line, 0);
  ssize_t length = 0;
  while (length < n && line[length] != '\n') ++length;
  std::string reason;
  if (length == n) reason = "no first line";
  else if ((ssize_t)text->size() > length) reason = "the text is longer than the first line";
  else {
    std::string padded = *text + std::string(length - text->size(), ' ');
    if (pwrite(fd, padded.data(), length, 0) != length || fsync(fd) != 0) reason = errnoText(errno);
  }
  close(fd);
  return newString(stack, reason);
}

// ---- the run folder's lock ------------------------------------------------------------
static int lockFd = -1;
static std::string lockPath;
static long lockStalePid = 0;

static void folderUnlock() {
  if (lockFd < 0) return;
  struct stat held, named;
  // remove the file only if it is still the one this process locked
  if (fstat(lockFd, &held) == 0 && stat(lockPath.c_str(), &named) == 0 && held.st_ino == named.st_ino &&
      held.st_dev == named.st_dev)
    unlink(lockPath.c_str());
  close(lockFd);
  lockFd = -1;
}

static long pidIn(int fd) {
  char text[64] = {0};
  ssize_t n = pread(fd, text, sizeof text - 1, 0);
  return n > 0 ? std::atol(text) : 0;
}

static string *folderLock(Stack stack, string *const &dir) {
  if (lockFd >= 0) return newString(stack, "");
  std::string path = *dir + "/run.lock";
  for (int attempt = 0; attempt < 10; ++attempt) {
    int fd = open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0) return newString(stack, "cannot create " + path + ": " + errnoText(errno));
    if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
      int code = errno;
      long owner = pidIn(fd);
      close(fd);
      if (code == EWOULDBLOCK)
        return newString(stack, "in use by another run (process " + std::to_string(owner) + ", lock file " + path +
                                    "): wait for it to end or choose another -out");
      return newString(stack, "cannot lock " + path + ": " + errnoText(code));
    }
    // the file may have been removed by its previous owner between our open and our lock
    struct stat held, named;
    if (fstat(fd, &held) != 0 || stat(path.c_str(), &named) != 0 || held.st_ino != named.st_ino ||
        held.st_dev != named.st_dev) {
      close(fd);
      continue;
    }
    lockStalePid = pidIn(fd);
    char text[64];
    int n = std::snprintf(text, sizeof text, "%ld\n", (long)getpid());
    if (ftruncate(fd, 0) != 0 || pwrite(fd, text, n, 0) != n) {
      int code = errno;
      close(fd);
      return newString(stack, "cannot write " + path + ": " + errnoText(code));
    }
    lockFd = fd;
    lockPath = path;
    std::atexit(folderUnlock);
    return newString(stack, "");
  }
  return newString(stack, "cannot lock " + path + ": it keeps being replaced");
}
static long folderLockStalePid() { return lockStalePid; }

// ---- clearing the outputs of an earlier run ---------------------------------------------
static std::string removedNames;
static long filesRemove(string *const &dir, string *const &patterns) {
  std::istringstream words(*patterns);
  std::string pattern;
  long removed = 0;
  removedNames.clear();
  while (words >> pattern) {
    glob_t found;
    if (glob((*dir + "/" + pattern).c_str(), 0, nullptr, &found) == 0) {
      for (size_t i = 0; i < found.gl_pathc; ++i) {
        struct stat info;
        if (lstat(found.gl_pathv[i], &info) != 0 || !S_ISREG(info.st_mode)) continue;   // files only
        if (unlink(found.gl_pathv[i]) != 0) { globfree(&found); return -1; }
        std::string name = found.gl_pathv[i];
        removedNames += (removed ? " " : "") + name.substr(dir->size() + 1);
        ++removed;
      }
    }
    globfree(&found);
  }
  return removed;
}
static string *filesRemovedNames(Stack stack, const long &most) {
  std::istringstream words(removedNames);
  std::string name, text;
  long n = 0;
  while (words >> name) {
    if (n < most) text += (n ? " " : "") + name;
    ++n;
  }
  if (n > most) text += " and " + std::to_string(n - most) + " more";
  return newString(stack, text);
}

// ---- messages -------------------------------------------------------------------------
static long printError(string *const &text) {
  std::fflush(stdout);
  std::cout.flush();
  std::fprintf(stderr, "%s\n", text->c_str());
  std::fflush(stderr);
  return 0;
}
static long stdoutIsStderr() {
  struct stat out, err;
  if (fstat(1, &out) != 0 || fstat(2, &err) != 0) return 0;
  return out.st_dev == err.st_dev && out.st_ino == err.st_ino;
}
static long editDistance(string *const &a, string *const &b) {
  const std::string &s = *a, &t = *b;
  std::vector<long> row(t.size() + 1);
  for (size_t j = 0; j <= t.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= s.size(); ++i) {
    long diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= t.size(); ++j) {
      long above = row[j];
      row[j] = std::min(std::min(row[j] + 1, row[j - 1] + 1),
                        diagonal + (std::tolower(s[i - 1]) != std::tolower(t[j - 1])));
      diagonal = above;
    }
  }
  return row[t.size()];
}

static void Load_Init() {
  Global.Add("wallTime", "(", new OneOperator0<double>(wallTime));
  Global.Add("peakMemoryMB", "(", new OneOperator0<double>(peakMemoryMB));
  Global.Add("openblasLoaded", "(", new OneOperator0<long>(openblasLoaded));
  Global.Add("powInPlace", "(", new OneOperator2_<double, KN<double> *, double>(powInPlace));
  Global.Add("fctLimit", "(",
             new OneOperator7_<double, KN<double> *, KN<long> *, KN<long> *, KN<double> *,
                               KN<double> *, KN<double> *, KN<double> *>(fctLimit));
  Global.Add("streamProblem", "(", new OneOperator2s_<string *, ostream **, string *>(streamProblem));
  Global.Add("fileCommit", "(", new OneOperator2s_<string *, string *, string *>(fileCommit));
  Global.Add("fileEndsWith", "(", new OneOperator2_<long, string *, string *>(fileEndsWith));
  Global.Add("fileSeal", "(", new OneOperator1s_<string *, string *>(fileSeal));
  Global.Add("fileSealProblem", "(", new OneOperator1s_<string *, string *>(fileSealProblem));
  Global.Add("firstLineOverwrite", "(", new OneOperator2s_<string *, string *, string *>(firstLineOverwrite));
  Global.Add("folderLock", "(", new OneOperator1s_<string *, string *>(folderLock));
  Global.Add("folderLockStalePid", "(", new OneOperator0<long>(folderLockStalePid));
  Global.Add("filesRemove", "(", new OneOperator2_<long, string *, string *>(filesRemove));
  Global.Add("filesRemovedNames", "(", new OneOperator1s_<string *, long>(filesRemovedNames));
  Global.Add("printError", "(", new OneOperator1_<long, string *>(printError));
  Global.Add("stdoutIsStderr", "(", new OneOperator0<long>(stdoutIsStderr));
  Global.Add("editDistance", "(", new OneOperator2_<long, string *, string *>(editDistance));
}
LOADFUNC(Load_Init)
