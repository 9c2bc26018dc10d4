// ced_mumps.cpp: the project's sparse direct solver, MUMPS (sequential) with the controls
//   that Debian's MUMPS_seq plugin does not expose, for the subdomain factorizations that fill
//   the memory of big 3-D runs. Loading it makes it FreeFEM's `sparsesolver`; it is also
//   reachable as solver = "CEDMUMPS". Options in sparams (comma- or space-separated):
//     precision=double|single  single: smumps on a float copy; half the factor memory and
//                              bandwidth (meant for preconditioners, whose solves need not be
//                              exact: the Krylov method corrects them)
//     ordering=auto|metis|scotch|amd
//     reuse=<name>             keep the pivot order of the analysis under this name and hand
//                              it back to MUMPS (ICNTL(7) = 1) at the next analysis of a
//                              matrix of the same size under the same name: the ordering,
//                              which is most of an analysis, is then skipped (the Schwarz
//                              subdomains keep their rows and pattern from one Jacobian to
//                              the next). cedMumpsOrderingsReused() counts the reuses.
//   (Block low-rank factors, ICNTL(35), would save more, but Debian's MUMPS 5.5 corrupts the
//   heap in Scotch 7's k-way partitioning while it clusters the blocks; tried and left out.)
//   The triplet copy MUMPS reads is built for each analysis or factorization and freed
//   right after it (the solve phase needs only the factors), so a factorized matrix is not
//   held twice. cedMumpsFactorMB() gives the memory of the factors alive in the process.
//   cedMumpsOrderGet(name, perm) and cedMumpsOrderSet(name, perm) read and set the order kept
//   under a name (the Newton Jacobian's goes into each checkpoint).
//   Held factorizations: h = cedFactorize(A, options) factorizes A, after which the script
//   may drop A; cedSolve(h, x, b) solves, cedFree(h) releases the factors.
//   cedFactorizeRows(A, I, options) factorizes the submatrix A(I, I) straight from A's rows I
//   (FreeFEM's A(I, I) passes over every entry of A once per subdomain, which dominates the
//   setup of many subdomains of a large Jacobian).
// Built by the Makefile with g++ against Debian's libfreefem++-dev and libmumps-seq-dev.
#include "ff++.hpp"
#include "AFunction_ext.hpp"
#include <dmumps_c.h>
#include <smumps_c.h>
#include <sstream>
#include <string>
#include <vector>
#include <algorithm>
#include <map>
#include <cstdlib>
#include <xmmintrin.h>
#include <pmmintrin.h>

static double liveFactorBytes = 0;   // all instances' factors

static double cedMumpsFactorMB() { return liveFactorBytes/(1024.*1024.); }
// pivot orders kept by name (reuse=<name>) and how often one was handed back
static std::map<std::string, std::vector<int> > keptOrderings;
static long orderingsReused = 0;
static long cedMumpsOrderingsReused() { return orderingsReused; }

template<class S> struct MumpsOf;
template<> struct MumpsOf<double> {
  typedef DMUMPS_STRUC_C Struct;
  static void call(Struct *id) { dmumps_c(id); }
};
template<> struct MumpsOf<float> {
  typedef SMUMPS_STRUC_C Struct;
  static void call(Struct *id) { smumps_c(id); }
};

struct Options {
  bool single = false;
  int ordering = 7;    // ICNTL(7): 7 automatic
  std::string reuse;   // name of the kept pivot order ("": none)
};

static Options parseOptions(const std::string &text) {
  Options o;
  std::string s = text;
  std::replace(s.begin(), s.end(), ',', ' ');
  std::istringstream in(s);
  std::string item;
  while (in >> item) {
    size_t eq = item.find('=');
    std::string key = item.substr(0, eq), value = eq == std::string::npos ? "" : item.substr(eq + 1);
    if (key == "precision" && (value == "single" || value == "double")) o.single = value == "single";
    else if (key == "ordering" && value == "auto") o.ordering = 7;
    else if (key == "ordering" && value == "metis") o.ordering = 5;
    else if (key == "ordering" && value == "scotch") o.ordering = 3;
    else if (key == "ordering" && value == "amd") o.ordering = 0;
    else if (key == "reuse" && !value.empty()) o.reuse = value;
    else ExecError(("CEDMUMPS: unknown option '" + item + "' in sparams (precision=double|single, ordering=auto|metis|scotch|amd, reuse=<name>)").c_str());
  }
  return o;
}

// A in compressed rows (A.p, column-sorted rows), in place. FreeFEM's CSR() heap-sorts all
// the entries of a freshly assembled matrix, with cache misses all over it. A counting sort
// by row, then a sort of each short row, gives the same order (the entries are distinct) with
// far fewer of them. Every Jacobian passes here once: before its factorization
// (direct) or its first Schwarz subdomain
static void compressRows(HashMatrix<int, double> &A) {
  if (A.type_state == HashMatrix<int, double>::type_CSR || A.state == HashMatrix<int, double>::sorted_ij
      || A.lock || A.fortran) { A.CSR(); return; }
  const size_t nnz = A.nnz;
  const int n = A.n;
  std::vector<size_t> start(n + 1, 0);
  for (size_t k = 0; k < nnz; ++k) start[A.i[k] + 1]++;
  for (int r = 0; r < n; ++r) start[r + 1] += start[r];
  std::vector<std::pair<int, double> > sorted(nnz);
  {
    std::vector<size_t> next(start.begin(), start.end() - 1);
    for (size_t k = 0; k < nnz; ++k) sorted[next[A.i[k]]++] = std::make_pair(A.j[k], A.aij[k]);
  }
  for (int r = 0; r < n; ++r) {
    std::sort(sorted.begin() + start[r], sorted.begin() + start[r + 1],
              [](const std::pair<int, double> &a, const std::pair<int, double> &b) { return a.first < b.first; });
    for (size_t k = start[r]; k < start[r + 1]; ++k) { A.i[k] = r; A.j[k] = sorted[k].first; A.aij[k] = sorted[k].second; }
  }
  A.ReHash();
  A.state = HashMatrix<int, double>::sorted_ij;
  A.nbsort++;
  A.CSR();   // (sorted already: builds the row pointers)
}

// one MUMPS instance in precision S for the FreeFEM matrix A (values double)
class Factorization {
public:
  virtual ~Factorization() {}
  virtual void analyse(HashMatrix<int, double> &A) = 0;
  virtual void factorize(HashMatrix<int, double> &A) = 0;
  virtual void analyseAndFactorize(HashMatrix<int, double> &A, const std::vector<int> &rows) = 0;
  virtual void solve(double *x, const double *b, int nrhs, bool transposed) = 0;
  virtual long size() const = 0;   // rows of the factorized matrix
};

template<class S>
class MumpsFactorization : public Factorization {
  typedef typename MumpsOf<S>::Struct Struct;
  Struct id;
  std::vector<int> irn, jcn;
  std::vector<S> values;
  double factorBytes = 0;
  int ordering;            // ICNTL(7) of a fresh analysis
  std::string reuse;       // name of the kept pivot order ("": none)
  int &icntl(int i) { return id.icntl[i - 1]; }

  void check(const char *phase) {
    if (id.info[0] < 0) {
      std::ostringstream m;
      m << "CEDMUMPS: " << phase << " failed, MUMPS INFO(1) = " << id.info[0] << ", INFO(2) = " << id.info[1]
        << (id.info[0] == -9 || id.info[0] == -8 ? " (workspace too small)" : "")
        << (id.info[0] == -13 ? " (out of memory)" : "") << (id.info[0] == -10 ? " (singular matrix)" : "");
      ExecError(m.str().c_str());
    }
  }
  // MUMPS's triplets of A, or of A(I, I) when rows is not empty: the rows listed are read
  // from A's compressed rows and their columns mapped through a global-to-local index, so
  // a subdomain costs the entries of its rows, not a pass over all of A
  void tripletsBuild(HashMatrix<int, double> &A, const std::vector<int> &rows) {
    compressRows(A);
    if (rows.empty()) {
      const long nnz = A.nnz;
      irn.resize(nnz); jcn.resize(nnz); values.resize(nnz);
      for (int i = 0; i < A.n; ++i)
        for (long k = A.p[i]; k < A.p[i + 1]; ++k) { irn[k] = i + 1; jcn[k] = A.j[k] + 1; values[k] = (S)A.aij[k]; }
      id.n = A.n;
    }
    else {
      std::vector<int> local(A.n, -1);
      for (size_t r = 0; r < rows.size(); ++r) local[rows[r]] = r;
      long entries = 0;
      for (size_t r = 0; r < rows.size(); ++r) entries += A.p[rows[r] + 1] - A.p[rows[r]];
      irn.clear(); jcn.clear(); values.clear();
      irn.reserve(entries); jcn.reserve(entries); values.reserve(entries);
      for (size_t r = 0; r < rows.size(); ++r)
        for (long k = A.p[rows[r]]; k < A.p[rows[r] + 1]; ++k) {
          int c = local[A.j[k]];
          if (c < 0) continue;
          // (a symmetric matrix keeps its lower triangle in the local numbering too)
          int i = r, j = c;
          if (A.half && j > i) std::swap(i, j);
          irn.push_back(i + 1); jcn.push_back(j + 1); values.push_back((S)A.aij[k]);
        }
      id.n = rows.size();
    }
    id.nnz = irn.size();
    id.irn = irn.data(); id.jcn = jcn.data(); id.a = values.data();
  }
  void tripletsFree() {
    std::vector<int>().swap(irn); std::vector<int>().swap(jcn); std::vector<S>().swap(values);
    id.irn = 0; id.jcn = 0; id.a = 0;
  }
  // single precision: tiny products (tgv rows, fields of very different units) turn into
  // denormal floats, which the FPU processes ~100x slower; flush them to zero while MUMPS runs
  void run(int job) {
    unsigned int saved = _mm_getcsr();
    if (sizeof(S) == sizeof(float)) { _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON); _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON); }
    id.job = job;
    MumpsOf<S>::call(&id);
    _mm_setcsr(saved);
  }

public:
  MumpsFactorization(bool symmetric, const Options &o, long verb) {
    id.job = -1; id.par = 1; id.sym = symmetric ? 2 : 0; id.comm_fortran = -987654;
    MumpsOf<S>::call(&id);
    check("initialization");
    // messages only when FreeFEM's verbosity asks for them
    icntl(1) = verb > 1 ? 6 : -1; icntl(2) = verb > 2 ? 6 : -1; icntl(3) = verb > 2 ? 6 : -1;
    icntl(4) = verb > 2 ? 2 : 0;
    icntl(5) = 0;            // assembled matrix
    icntl(18) = 0;           // centralized matrix
    ordering = o.ordering; reuse = o.reuse;   // (ICNTL(7) is set by each analysis)
  }
  ~MumpsFactorization() {
    liveFactorBytes -= factorBytes;
    tripletsFree();
    id.job = -2; MumpsOf<S>::call(&id);
  }
  void analyse(HashMatrix<int, double> &A) {
    tripletsBuild(A, std::vector<int>());
    analyseTriplets();
    tripletsFree();
  }
  void factorize(HashMatrix<int, double> &A) {
    tripletsBuild(A, std::vector<int>());
    factorizeTriplets();
  }
  // analysis and factorization of A, or of A(rows, rows), from one set of triplets
  void analyseAndFactorize(HashMatrix<int, double> &A, const std::vector<int> &rows) {
    tripletsBuild(A, rows);
    analyseTriplets();
    factorizeTriplets();
  }
  // the analysis, with the pivot order kept under the name reuse when one is given: handed
  // back to MUMPS if it has this matrix's size, else computed and kept. (Any order is valid;
  // one that no longer fits the pattern would only cost fill.)
  void analyseTriplets() {
    std::vector<int> *kept = reuse.empty() ? 0 : &keptOrderings[reuse];
    bool given = kept && (long)kept->size() == (long)id.n;
    icntl(7) = given ? 1 : ordering;
    id.perm_in = given ? kept->data() : 0;
    run(1);
    id.perm_in = 0;
    check("analysis");
    if (given) orderingsReused++;
    else if (kept) kept->assign(id.sym_perm, id.sym_perm + id.n);
  }
  void factorizeTriplets() {
    run(2);
    // a workspace estimate that fell short (delayed pivots): retry with more
    for (int attempt = 0; attempt < 3 && (id.info[0] == -9 || id.info[0] == -8); ++attempt) {
      icntl(14) = 2*std::max(icntl(14), 20);
      run(2);
    }
    check("factorization");
    tripletsFree();
    liveFactorBytes -= factorBytes;
    // INFOG(29): entries in the factors; < 0: in millions
    long entries = id.infog[28];
    factorBytes = (entries < 0 ? -1e6*entries : (double)entries)*sizeof(S);
    liveFactorBytes += factorBytes;
  }
  long size() const { return id.n; }
  void solve(double *x, const double *b, int nrhs, bool transposed) {
    const int n = id.n;
    // (no scaling to a unit maximum: a Dirichlet row's residual tgv (U - g) would push all
    // the others below the float range; MUMPS scales the rows itself)
    std::vector<S> rhs((size_t)n*nrhs);
    for (size_t k = 0; k < rhs.size(); ++k) rhs[k] = (S)b[k];
    id.nrhs = nrhs; id.lrhs = n; id.rhs = rhs.data();
    icntl(9) = transposed ? 0 : 1;
    run(3);
    check("solve");
    for (size_t k = 0; k < rhs.size(); ++k) x[k] = rhs[k];
    id.rhs = 0;
  }
};

static Factorization *newFactorization(HashMatrix<int, double> &A, const std::string &options, long verb) {
  if (A.n != A.m) ExecError("CEDMUMPS: the matrix is not square");
  Options o = parseOptions(options);
  if (o.single) return new MumpsFactorization<float>(A.half, o, verb);
  return new MumpsFactorization<double>(A.half, o, verb);
}

// factorizations held by handle, so that a script can drop the matrix once it is factorized
// (the Schwarz subdomains: their matrices would otherwise stay in memory beside the factors)
static std::vector<Factorization *> held;

static HashMatrix<int, double> &hashMatrixOf(Matrice_Creuse<double> *const &A, const char *caller) {
  HashMatrix<int, double> *h = A ? A->pHM() : 0;
  if (!h) ExecError((std::string(caller) + ": the matrix is empty or not a sparse matrix").c_str());
  return *h;
}

// a handle for f: the first free slot
static long holdFactorization(Factorization *f) {
  long handle = std::find(held.begin(), held.end(), (Factorization *)0) - held.begin();
  if (handle == (long)held.size()) held.push_back(0);
  held[handle] = f;
  return handle;
}

// cedFactorize(A, options): analyse and factorize A; returns a handle for cedSolve
static long cedFactorize(Matrice_Creuse<double> *const &A, string *const &options) {
  HashMatrix<int, double> &h = hashMatrixOf(A, "cedFactorize");
  Factorization *f = newFactorization(h, *options, verbosity);
  f->analyseAndFactorize(h, std::vector<int>());
  return holdFactorization(f);
}

// cedFactorizeRows(A, I, options): the same for the submatrix A(I, I), read from A's rows I
// without building it (I: distinct indices of A's rows)
static long cedFactorizeRows(Matrice_Creuse<double> *const &A, KN<long> *const &I, string *const &options) {
  HashMatrix<int, double> &h = hashMatrixOf(A, "cedFactorizeRows");
  if (h.n != h.m) ExecError("cedFactorizeRows: the matrix is not square");
  if (I->N() == 0) ExecError("cedFactorizeRows: the index set is empty");
  std::vector<int> rows(I->N());
  std::vector<char> seen(h.n, 0);
  for (long r = 0; r < I->N(); ++r) {
    long g = (*I)[r];
    if (g < 0 || g >= h.n) {
      std::ostringstream m;
      m << "cedFactorizeRows: index " << g << " (entry " << r << ") is outside the matrix's rows 0.." << h.n - 1;
      ExecError(m.str().c_str());
    }
    if (seen[g]) { std::ostringstream m; m << "cedFactorizeRows: index " << g << " appears twice"; ExecError(m.str().c_str()); }
    seen[g] = 1; rows[r] = g;
  }
  Factorization *f = newFactorization(h, *options, verbosity);
  f->analyseAndFactorize(h, rows);
  return holdFactorization(f);
}

static Factorization *heldFactorization(long handle, const char *caller) {
  if (handle < 0 || handle >= (long)held.size() || !held[handle])
    ExecError((std::string(caller) + ": no factorization with this handle").c_str());
  return held[handle];
}

// cedSolve(handle, x, b): x = A^-1 b with the held factorization
static long cedSolve(long const &handle, KN<double> *const &x, KN<double> *const &b) {
  Factorization *f = heldFactorization(handle, "cedSolve");
  if (b->N() != f->size()) ExecError("cedSolve: the right-hand side does not have the matrix's size");
  x->resize(b->N());
  f->solve(*x, *b, 1, false);
  return 0;
}

// cedFree(handle): release the factors
static long cedFree(long const &handle) {
  delete heldFactorization(handle, "cedFree");
  held[handle] = 0;
  return 0;
}

// A kept pivot order by its name, for checkpoints (a resumed run then factorizes with the
// order the stopped one had): cedMumpsOrderGet(name, perm) resizes perm to the order (to 0
// when none is kept under the name), cedMumpsOrderSet(name, perm) keeps perm under it
static long cedMumpsOrderGet(string *const &name, KN<long> *const &perm) {
  std::map<std::string, std::vector<int> >::const_iterator it = keptOrderings.find(*name);
  long n = it == keptOrderings.end() ? 0 : (long)it->second.size();
  perm->resize(n);
  for (long i = 0; i < n; ++i) (*perm)[i] = it->second[i];
  return n;
}
static long cedMumpsOrderSet(string *const &name, KN<long> *const &perm) {
  std::vector<int> &kept = keptOrderings[*name];
  kept.resize(perm->N());
  for (long i = 0; i < perm->N(); ++i) kept[i] = (int)(*perm)[i];
  return perm->N();
}

class CedMumps : public VirtualSolver<int, double> {
  typedef HashMatrix<int, double> HMat;
  HMat &A;
  Factorization *f;
  long symbolicCount = 0, numericCount = 0;
public:
  static const int orTypeSol = 1 | 2 | 16;   // unsymmetric, symmetric, sequential
  CedMumps(HMat &AA, const Data_Sparse_Solver &ds, Stack) : A(AA), f(newFactorization(AA, ds.sparams, ds.verb)) {}
  ~CedMumps() { delete f; }
  void fac_init() {}
  void fac_symbolic() { f->analyse(A); }
  void fac_numeric() { f->factorize(A); }
  void UpdateState() {
    if (A.GetReDoNumerics()) numericCount++;
    if (A.GetReDoSymbolic()) symbolicCount++;
    ChangeCodeState(A.n, symbolicCount, numericCount);
  }
  void dosolver(double *x, double *b, int N, int trans) { f->solve(x, b, N, trans != 0); }
};

static void Load_Init() {
  // Scotch 7, which MUMPS's automatic ordering picks for most of the project's matrices,
  // orders with several threads, whose timing changes the pivot order and with it the run's
  // round-off; one thread makes a run repeat itself bit for bit (unless the user asks for more)
  setenv("SCOTCH_PTHREAD_NUMBER", "1", 0);
  addsolver<CedMumps>("CEDMUMPS", 60, 1);
  setptrstring(def_solver, "CEDMUMPS");
  Global.Add("cedMumpsFactorMB", "(", new OneOperator0<double>(cedMumpsFactorMB));
  Global.Add("cedMumpsOrderingsReused", "(", new OneOperator0<long>(cedMumpsOrderingsReused));
  Global.Add("cedFactorize", "(", new OneOperator2_<long, Matrice_Creuse<double> *, string *>(cedFactorize));
  Global.Add("cedFactorizeRows", "(", new OneOperator3_<long, Matrice_Creuse<double> *, KN<long> *, string *>(cedFactorizeRows));
  Global.Add("cedSolve", "(", new OneOperator3_<long, long, KN<double> *, KN<double> *>(cedSolve));
  Global.Add("cedFree", "(", new OneOperator1_<long, long>(cedFree));
  Global.Add("cedMumpsOrderGet", "(", new OneOperator2_<long, string *, KN<long> *>(cedMumpsOrderGet));
  Global.Add("cedMumpsOrderSet", "(", new OneOperator2_<long, string *, KN<long> *>(cedMumpsOrderSet));
}
LOADFUNC(Load_Init)
