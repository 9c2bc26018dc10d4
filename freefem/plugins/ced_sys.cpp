// ced_sys.cpp: two system readings FreeFEM 4.9 scripts lack.
//   wallTime()     seconds of a monotonic wall clock (clock() sums the CPU time of all
//                  BLAS threads, so it overstates elapsed time on several cores)
//   peakMemoryMB() the process's peak resident set size, in MiB (getrusage)
// Built by the Makefile with g++ against Debian's libfreefem++-dev headers.
#include "ff++.hpp"
#include <chrono>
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

static void Load_Init() {
  Global.Add("wallTime", "(", new OneOperator0<double>(wallTime));
  Global.Add("peakMemoryMB", "(", new OneOperator0<double>(peakMemoryMB));
}
LOADFUNC(Load_Init)
