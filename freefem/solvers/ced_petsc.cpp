// ced_petsc.cpp: the FreeFEM plugin of -linearSolver petsc (freefem/newton.idp). Every run
//   loads it, so it links no PETSc: the first call of one of its functions opens the engine,
//   ced_petsc_engine.so beside it (ced_petsc_engine.cpp: PETSc's KSP/PC on the rows each
//   rank owns, its interface described there), and PETSc starts then. A run that never calls
//   them loads neither PETSc nor the hundred libraries it depends on (MPI, hypre, MUMPS, ...).
//   Script interface (arguments and results as in ced_petsc_engine.cpp):
//     cedPetscLayout(owner, field, component, X, Y, Z, defaults, options)
//     cedPetscOperator(A, rowScale, colScale), cedPetscSolve(x, b, rtol, atol, maxIts, restart)
//     cedPetscReason(), cedPetscReasonName(reason), cedPetscResidual(),
//     cedPetscDescription(withSplits), cedPetscFree()
// Built by the Makefile with g++ and -ldl.
#include "ff++.hpp"
#include "AFunction_ext.hpp"
#include <dlfcn.h>
#include <string>

namespace {
// (the engine's signatures, those of FreeFEM's operators: arguments by const reference)
typedef KN<double> *const &Array;
typedef long (*Layout)(Array, Array, Array, Array, Array, Array, string *const &, string *const &);
typedef long (*Operator)(Matrice_Creuse<double> *const &, Array, Array);
typedef long (*Solve)(Array, Array, double const &, double const &, long const &, long const &);
typedef long (*Count)();
typedef double (*Real)();
typedef void (*Text)(long, std::string &);

struct Engine {
  Layout layout; Operator op; Solve solve; Count reason, release; Real residual; Text reasonName, description;
};

// the engine's path: ced_petsc_engine.so in this plugin's folder
std::string enginePath() {
  Dl_info self;
  if (!dladdr((void *)&enginePath, &self) || !self.dli_fname) return "ced_petsc_engine.so";
  std::string here = self.dli_fname;
  size_t slash = here.rfind('/');
  return (slash == std::string::npos ? std::string() : here.substr(0, slash + 1)) + "ced_petsc_engine.so";
}

void *symbol(void *library, const std::string &path, const char *name) {
  void *f = dlsym(library, name);
  if (!f) ExecError(("ced_petsc: " + path + " has no function " + name + " (rebuild it: make)").c_str());
  return f;
}

const Engine &engine() {
  static Engine e;
  static bool loaded = false;
  if (loaded) return e;
  const std::string path = enginePath();
  // (local: the engine's MUMPS is the parallel one, ced_mumps's the sequential one of the same names)
  void *library = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!library) ExecError(("ced_petsc: cannot load the PETSc engine " + path + ": " + dlerror() + " (make builds it)").c_str());
  e.layout = (Layout)symbol(library, path, "cedPetscLayout");
  e.op = (Operator)symbol(library, path, "cedPetscOperator");
  e.solve = (Solve)symbol(library, path, "cedPetscSolve");
  e.reason = (Count)symbol(library, path, "cedPetscReason");
  e.release = (Count)symbol(library, path, "cedPetscFree");
  e.residual = (Real)symbol(library, path, "cedPetscResidual");
  e.reasonName = (Text)symbol(library, path, "cedPetscReasonName");
  e.description = (Text)symbol(library, path, "cedPetscDescription");
  loaded = true;
  return e;
}

long layout(KN<double> *const &owner, KN<double> *const &field, KN<double> *const &component, KN<double> *const &X,
            KN<double> *const &Y, KN<double> *const &Z, string *const &defaults, string *const &options) {
  return engine().layout(owner, field, component, X, Y, Z, defaults, options);
}
long matrixSet(Matrice_Creuse<double> *const &A, KN<double> *const &rowScale, KN<double> *const &colScale) {
  return engine().op(A, rowScale, colScale);
}
long solve(KN<double> *const &x, KN<double> *const &b, double const &rtol, double const &atol, long const &maxIts,
           long const &restart) {
  return engine().solve(x, b, rtol, atol, maxIts, restart);
}
long reason() { return engine().reason(); }
double residual() { return engine().residual(); }
long release() { return engine().release(); }
string *reasonName(Stack s, long const &code) {
  std::string text;
  engine().reasonName(code, text);
  return Add2StackOfPtr2Free(s, new string(text));
}
string *description(Stack s, long const &withSplits) {
  std::string text;
  engine().description(withSplits, text);
  return Add2StackOfPtr2Free(s, new string(text));
}
}  // namespace

static void Load_Init() {
  Global.Add("cedPetscLayout", "(", new OneOperator8_<long, KN<double> *, KN<double> *, KN<double> *, KN<double> *,
                                                        KN<double> *, KN<double> *, string *, string *>(layout));
  Global.Add("cedPetscOperator", "(", new OneOperator3_<long, Matrice_Creuse<double> *, KN<double> *, KN<double> *>(matrixSet));
  Global.Add("cedPetscSolve", "(", new OneOperator6_<long, KN<double> *, KN<double> *, double, double, long, long>(solve));
  Global.Add("cedPetscReason", "(", new OneOperator0<long>(reason));
  Global.Add("cedPetscResidual", "(", new OneOperator0<double>(residual));
  Global.Add("cedPetscReasonName", "(", new OneOperator1s_<string *, long>(reasonName));
  Global.Add("cedPetscDescription", "(", new OneOperator1s_<string *, long>(description));
  Global.Add("cedPetscFree", "(", new OneOperator0<long>(release));
}
LOADFUNC(Load_Init)
