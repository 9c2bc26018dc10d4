// ced_sys.cpp: what FreeFEM 4.9 scripts lack, for the CED solver.
//   wallTime()     seconds of a monotonic wall clock (clock() sums the CPU time of all
//                  BLAS threads, so it overstates elapsed time on several cores)
//   peakMemoryMB() the process's peak resident set size, in MiB (getrusage)
//   fctLimit(corr, I, J, F, c, m, fixed)  Zalesak's flux limiter of flux-corrected transport
//                  (a loop over the matrix entries, too slow in the script language)
//   powInPlace(a, k)  a[i] = a[i]^k for an array (the script has no elementwise power)
//   openblasLoaded()  1 when the BLAS mapped into the process is OpenBLAS (the direct solvers
//                  are 1.5-3x slower on Debian's reference BLAS), from /proc/self/maps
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

static void Load_Init() {
  Global.Add("wallTime", "(", new OneOperator0<double>(wallTime));
  Global.Add("peakMemoryMB", "(", new OneOperator0<double>(peakMemoryMB));
  Global.Add("openblasLoaded", "(", new OneOperator0<long>(openblasLoaded));
  Global.Add("powInPlace", "(", new OneOperator2_<double, KN<double> *, double>(powInPlace));
  Global.Add("fctLimit", "(",
             new OneOperator7_<double, KN<double> *, KN<long> *, KN<long> *, KN<double> *,
                               KN<double> *, KN<double> *, KN<double> *>(fctLimit));
}
LOADFUNC(Load_Init)
