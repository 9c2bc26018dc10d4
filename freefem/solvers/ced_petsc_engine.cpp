// ced_petsc_engine.cpp: the Newton correction J x = b solved by PETSc (KSP/PC), serially or on the
//   MPI ranks of a distributed run, for -linearSolver petsc (freefem/newton.idp).
//   The FreeFEM plugin ced_petsc (ced_petsc.cpp) links no PETSc and opens this library at
//   the first call of a cedPetsc function: a run that never uses PETSc neither loads nor
//   initializes it. PETSc is initialized at that first call and finalized at the process's
//   normal end (exit status 0, MPI still running): its objects are destroyed and
//   PETSC_OPTIONS="-log_view" prints PETSc's profile. A failing run leaves without
//   finalizing (the collectives of PetscFinalize would wait for ranks that went on).
//   Each rank holds the whole FreeFEM matrix, complete on the rows it owns (mesh.idp): those
//   rows become the rank's rows of a PETSc MATMPIAIJ (MATAIJ on one rank), renumbered so
//   that each rank's rows are contiguous, as PETSc needs them. The matrix handed over is the
//   scaled one, Dr J Dc (rows by 1/(J_ii s_i), columns by the field scales s_i), as in
//   krylov.idp: its residual is the dimensionless one Newton judges, whatever the units.
//   Options come from the script's string (-petscOptions) under the prefix "ced_", so that
//   they do not clash with any other PETSc user in the process: "-ksp_type cg" there is
//   "-ced_ksp_type cg" in PETSc's database. Field index sets name the unknowns for
//   PCFIELDSPLIT: u, pI, pB, c (those present), or the groups the option -ced_fields lists
//   (e.g. "u,pI+pB+c": two splits named u and pIpBc, as a Schur complement needs). The split
//   holding u alone gets the rigid-body near-null space (built from the dof coordinates),
//   which GAMG's aggregation needs to coarsen elasticity well.
//   Entry points (extern "C", found by ced_petsc.cpp with dlsym; the script's names there):
//     cedPetscLayout(owner, field, component, X, Y, Z, defaults, options): the dof numbering
//       (owner rank, field 0 u, 1 pI, 2 pB, 3 c; displacement component; node coordinates),
//       the default options and the script's, which come after them; once per run
//     cedPetscOperator(A, rowScale, colScale): A's owned rows, scaled, into the PETSc matrix;
//       returns 1 when the pattern is new (matrix and preconditioner rebuilt), 0 when only
//       the values changed (same nonzero pattern: PETSc keeps the symbolic setup)
//     cedPetscSolve(x, b, rtol, atol, maxIts, restart): x = J^-1 b on every rank; returns the
//       iterations; cedPetscReason() is KSP's converged reason (< 0: diverged),
//       cedPetscReasonName(reason) its name, cedPetscResidual() the final residual relative to
//       the initial one, cedPetscDescription(withSplits) the KSP and PC types and how often
//       a matrix was built and how often only its values were refreshed
//   PETSc errors become FreeFEM errors (ExecError) that name the PETSc message; on several
//   ranks the failing rank's non-zero exit stops the job (tools/ff-mpirun.sh).
// Built by the Makefile with mpicxx and `pkg-config --cflags --libs PETSc` (Debian's
// libpetsc-real3.18-dev).
#include "ff++.hpp"
#include "AFunction_ext.hpp"
#include <petscksp.h>
#include <cmath>
#include <cstdlib>
#include <sstream>
#include <string>
#include <vector>
#include <algorithm>

static const char *const prefix = "ced_";
static const char *const fieldNames[4] = {"u", "pI", "pB", "c"};

struct PetscState {
  bool initialized = false;
  int rank = 0, size = 1;
  long n = 0;                       // global dofs
  std::vector<PetscInt> global;     // FreeFEM dof -> PETSc row
  std::vector<long> owned;          // this rank's FreeFEM dofs, in PETSc order
  PetscInt first = 0;               // this rank's first PETSc row
  std::vector<int> field, component;
  std::vector<double> X, Y, Z;
  int dimension = 0;
  // the pattern of the matrix now in PETSc (owned rows, FreeFEM columns)
  std::vector<long> rowStart;
  std::vector<int> columns;
  std::vector<double> rowScale, colScale;
  Mat A = 0;
  Vec x = 0, b = 0;
  KSP ksp = 0;
  std::vector<IS> splits;
  std::vector<std::string> splitNames;
  MatNullSpace rigid = 0;
  bool optionsChecked = false;
  std::vector<std::string> given;   // the option names of -petscOptions (not the defaults)
  PetscInt iterations = 0;
  KSPConvergedReason reason = KSP_CONVERGED_ITERATING;
  double residual = 0;
  long patterns = 0, refreshes = 0;   // matrices built, and value refreshes on a kept pattern
};
static PetscState S;

// a PETSc call's error as a FreeFEM error (PETSc has printed its traceback to stderr)
static void check(PetscErrorCode ierr, const char *what) {
  if (!ierr) return;
  const char *text = 0;
  PetscErrorMessage(ierr, &text, 0);
  std::ostringstream m;
  m << "ced_petsc: " << what << " failed: PETSc error " << (int)ierr << (text ? std::string(" (") + text + ")" : std::string(""))
    << " (see PETSc's message above; -petscOptions passes PETSc options)";
  ExecError(m.str().c_str());
}

static void kspRelease();

// at exit: PETSc's objects destroyed, then PETSc finalized (which finalizes MPI when PETSc
// began it, in a serial FreeFem++), after a normal end only, and only while MPI runs (a
// FreeFem++-mpi that finalized MPI itself leaves PETSc as it is: the process ends anyway)
static void petscFinalizeAtExit(int status, void *) {
  if (status != 0 || !S.initialized) return;
  int finalized = 0;
  MPI_Finalized(&finalized);
  if (finalized) return;
  kspRelease();
  if (S.rigid) MatNullSpaceDestroy(&S.rigid);
  PetscFinalize();
  S.initialized = false;
}

static void petscStart() {
  if (S.initialized) return;
  int mpiStarted = 0;
  MPI_Initialized(&mpiStarted);
  check(PetscInitializeNoArguments(), "PetscInitialize");
  // errors come back as codes (turned into FreeFEM errors above); PETSc still prints them
  PetscPushErrorHandler(PetscTraceBackErrorHandler, 0);
  // no signal handler of PETSc's: a crash must end the process the usual way
  PetscPopSignalHandler();
  MPI_Comm_rank(PETSC_COMM_WORLD, &S.rank);
  MPI_Comm_size(PETSC_COMM_WORLD, &S.size);
  S.initialized = true;
  // (registered after MPI's own finalization, tools/ff-mpirun.sh's shim: runs before it)
  on_exit(petscFinalizeAtExit, 0);
}

static void requireSize(KN<double> *v, long n, const char *name) {
  if (v->N() != n) {
    std::ostringstream m;
    m << "cedPetscLayout: " << name << " has " << v->N() << " entries, the dof numbering " << n;
    ExecError(m.str().c_str());
  }
}

static bool isOptionName(const std::string &w) { return w.size() > 1 && w[0] == '-' && !isdigit((unsigned char)w[1]) && w[1] != '.'; }

// an options string, each option under the prefix; it must start with an option name
static void optionsInsert(const std::string &text, bool given) {
  std::istringstream in(text);
  std::string first, word;
  if (!(in >> first)) return;
  if (given) {
    std::istringstream words(text);
    while (words >> word) if (isOptionName(word)) S.given.push_back(word.substr(1));
  }
  if (!isOptionName(first))
    ExecError(("-petscOptions: '" + text + "' must start with an option name such as -ksp_type, got '" + first + "'").c_str());
  check(PetscOptionsPrefixPush(0, prefix), "PetscOptionsPrefixPush");
  PetscErrorCode ierr = PetscOptionsInsertString(0, text.c_str());
  PetscOptionsPrefixPop(0);
  check(ierr, ("reading -petscOptions '" + text + "'").c_str());
}

extern "C" long cedPetscLayout(KN<double> *const &owner, KN<double> *const &field, KN<double> *const &component,
                           KN<double> *const &X, KN<double> *const &Y, KN<double> *const &Z, string *const &defaults,
                           string *const &options) {
  petscStart();
  const long n = owner->N();
  requireSize(field, n, "field"); requireSize(component, n, "component");
  requireSize(X, n, "X"); requireSize(Y, n, "Y"); requireSize(Z, n, "Z");
  S.n = n;
  std::vector<long> count(S.size, 0);
  std::vector<int> rankOf(n);
  for (long d = 0; d < n; ++d) {
    long r = lrint((*owner)[d]);
    if (r < 0 || r >= S.size) {
      std::ostringstream m;
      m << "cedPetscLayout: dof " << d << " is owned by rank " << r << ", outside 0.." << S.size - 1;
      ExecError(m.str().c_str());
    }
    rankOf[d] = r; count[r]++;
  }
  std::vector<PetscInt> next(S.size, 0);
  for (int r = 1; r < S.size; ++r) next[r] = next[r - 1] + count[r - 1];
  S.first = next[S.rank];
  S.global.assign(n, 0); S.owned.clear();
  for (long d = 0; d < n; ++d) {
    S.global[d] = next[rankOf[d]]++;
    if (rankOf[d] == S.rank) S.owned.push_back(d);
  }
  S.field.resize(n); S.component.resize(n);
  S.X.assign(&(*X)[0], &(*X)[0] + n); S.Y.assign(&(*Y)[0], &(*Y)[0] + n); S.Z.assign(&(*Z)[0], &(*Z)[0] + n);
  S.dimension = 0;
  for (long d = 0; d < n; ++d) {
    S.field[d] = lrint((*field)[d]); S.component[d] = lrint((*component)[d]);
    if (S.field[d] < 0 || S.field[d] > 3) ExecError("cedPetscLayout: field codes are 0 (u), 1 (pI), 2 (pB) and 3 (c)");
    if (S.field[d] == 0) S.dimension = std::max(S.dimension, S.component[d] + 1);
  }
  optionsInsert(*defaults, false);
  optionsInsert(*options, true);
  return 0;
}

// the splits: -ced_fields "u,p=*" (groups [name=]fields, fields joined by +, * for those no
// other group lists; the name defaults to the fields' names joined), or one per field present.
// Groups of the defaults that hold no field of the scene are left out; the script's must fit.
static void splitsBuild(PC pc) {
  char text[256] = "";
  PetscBool given = PETSC_FALSE;
  check(PetscOptionsGetString(0, prefix, "-fields", text, sizeof(text), &given), "reading -fields");
  const bool strict = std::find(S.given.begin(), S.given.end(), std::string("fields")) != S.given.end();
  std::vector<std::vector<int> > groups;
  std::vector<std::string> names;
  int anywhere[4], here[4] = {0, 0, 0, 0};
  for (long d : S.owned) here[S.field[d]] = 1;
  MPI_Allreduce(here, anywhere, 4, MPI_INT, MPI_MAX, PETSC_COMM_WORLD);
  const std::string spec = text;
  auto refuse = [&](const std::string &why) {
    ExecError(("-petscOptions: -fields " + spec + ": " + why + " (groups [name=]fields, fields u, pI, pB, c joined by +, or * for the rest)").c_str());
  };
  if (given) {
    std::string list = spec;
    std::replace(list.begin(), list.end(), ',', ' ');
    std::istringstream in(list);
    std::string group;
    std::vector<bool> used(4, false);
    int rest = -1;
    while (in >> group) {
      std::string name;
      size_t eq = group.find('=');
      if (eq != std::string::npos) { name = group.substr(0, eq); group = group.substr(eq + 1); }
      std::vector<int> members;
      if (group == "*") rest = groups.size();
      else
        for (size_t start = 0; start <= group.size();) {
          size_t plus = group.find('+', start);
          std::string field = group.substr(start, plus == std::string::npos ? std::string::npos : plus - start);
          int f = std::find(fieldNames, fieldNames + 4, field) - fieldNames;
          if (f == 4 || used[f]) refuse("'" + field + "' is not a field name or is listed twice");
          if (!anywhere[f] && strict) refuse("this scene has no field " + field);
          used[f] = true;
          if (anywhere[f]) members.push_back(f);
          if (plus == std::string::npos) break;
          start = plus + 1;
        }
      groups.push_back(members); names.push_back(name);
    }
    for (int f = 0; f < 4; ++f)
      if (anywhere[f] && !used[f]) {
        if (rest < 0) refuse(std::string("leaves out the field ") + fieldNames[f]);
        groups[rest].push_back(f);
      }
    for (size_t g = groups.size(); g-- > 0;)
      if (groups[g].empty()) {
        if (strict) refuse("a group holds no field of this scene");
        groups.erase(groups.begin() + g); names.erase(names.begin() + g);
      }
  }
  else
    for (int f = 0; f < 4; ++f) if (anywhere[f]) { groups.push_back(std::vector<int>(1, f)); names.push_back(""); }
  for (size_t g = 0; g < groups.size(); ++g) {
    const std::vector<int> &members = groups[g];
    std::string name = names[g];
    std::vector<PetscInt> rows;
    for (size_t k = 0; k < S.owned.size(); ++k)
      if (std::find(members.begin(), members.end(), S.field[S.owned[k]]) != members.end()) rows.push_back(S.first + k);
    if (name.empty()) for (int f : members) name += fieldNames[f];
    IS is;
    check(ISCreateGeneral(PETSC_COMM_WORLD, rows.size(), rows.data(), PETSC_COPY_VALUES, &is), "ISCreateGeneral");
    if (members.size() == 1 && members[0] == 0 && S.rigid) {
      // u in nodal blocks (x, y[, z] of one node in a row): the block size lets GAMG aggregate by node
      bool blocked = rows.size() % S.dimension == 0;
      for (size_t k = 0; blocked && k < rows.size(); ++k) blocked = S.component[S.owned[rows[k] - S.first]] == (int)(k % S.dimension);
      int blockedHere = blocked, blockedEverywhere = 0;
      MPI_Allreduce(&blockedHere, &blockedEverywhere, 1, MPI_INT, MPI_MIN, PETSC_COMM_WORLD);
      if (blockedEverywhere) check(ISSetBlockSize(is, S.dimension), "ISSetBlockSize");
      check(PetscObjectCompose((PetscObject)is, "nearnullspace", (PetscObject)S.rigid), "PetscObjectCompose");
    }
    check(PCFieldSplitSetIS(pc, name.c_str(), is), "PCFieldSplitSetIS");
    S.splits.push_back(is); S.splitNames.push_back(name);
  }
}

// the rigid motions of the displacement (3 translations and 3 rotations in 3-D, 2 + 1 in
// 2-D), restricted to the u split's rows and orthonormalized
static void rigidMotionsBuild() {
  if (S.rigid || S.dimension == 0) return;
  std::vector<PetscInt> rows;
  for (size_t k = 0; k < S.owned.size(); ++k) if (S.field[S.owned[k]] == 0) rows.push_back(k);
  const int modes = S.dimension == 3 ? 6 : 3;
  std::vector<Vec> v(modes);
  for (int m = 0; m < modes; ++m) {
    check(VecCreateMPI(PETSC_COMM_WORLD, rows.size(), PETSC_DETERMINE, &v[m]), "VecCreateMPI");
    PetscScalar *a;
    check(VecGetArray(v[m], &a), "VecGetArray");
    for (size_t k = 0; k < rows.size(); ++k) {
      long d = S.owned[rows[k]];
      int c = S.component[d];
      double x = S.X[d], y = S.Y[d], z = S.Z[d], value = 0;
      if (m < S.dimension) value = c == m;
      else if (S.dimension == 2) value = c == 0 ? -y : x;                   // about z
      else if (m == 3) value = c == 0 ? -y : (c == 1 ? x : 0);              // about z
      else if (m == 4) value = c == 1 ? -z : (c == 2 ? y : 0);              // about x
      else value = c == 2 ? -x : (c == 0 ? z : 0);                          // about y
      a[k] = value;
    }
    check(VecRestoreArray(v[m], &a), "VecRestoreArray");
  }
  // Gram-Schmidt (twice: the coordinates' offsets make the rotations nearly parallel to the translations)
  for (int pass = 0; pass < 2; ++pass)
    for (int m = 0; m < modes; ++m) {
      for (int l = 0; l < m; ++l) {
        PetscScalar dot;
        check(VecDot(v[m], v[l], &dot), "VecDot");
        check(VecAXPY(v[m], -dot, v[l]), "VecAXPY");
      }
      check(VecNormalize(v[m], 0), "VecNormalize");
    }
  check(MatNullSpaceCreate(PETSC_COMM_WORLD, PETSC_FALSE, modes, v.data(), &S.rigid), "MatNullSpaceCreate");
  for (Vec &w : v) VecDestroy(&w);
}

static void kspRelease() {
  for (IS &is : S.splits) ISDestroy(&is);
  S.splits.clear(); S.splitNames.clear();
  if (S.ksp) KSPDestroy(&S.ksp);
  if (S.A) MatDestroy(&S.A);
  if (S.x) VecDestroy(&S.x);
  if (S.b) VecDestroy(&S.b);
  S.optionsChecked = false;
}

static void kspBuild() {
  check(KSPCreate(PETSC_COMM_WORLD, &S.ksp), "KSPCreate");
  check(KSPSetOptionsPrefix(S.ksp, prefix), "KSPSetOptionsPrefix");
  check(KSPSetOperators(S.ksp, S.A, S.A), "KSPSetOperators");
  // the defaults, which the options may change: flexible GMRES (right preconditioning: the
  // residual it measures is the true one, that of krylov.idp) with the fields split
  check(KSPSetType(S.ksp, KSPFGMRES), "KSPSetType");
  PC pc;
  check(KSPGetPC(S.ksp, &pc), "KSPGetPC");
  check(PCSetType(pc, PCFIELDSPLIT), "PCSetType");
  rigidMotionsBuild();
  check(KSPSetFromOptions(S.ksp), "KSPSetFromOptions (a PETSc option in -petscOptions)");
  PetscBool split = PETSC_FALSE;
  check(PetscObjectTypeCompare((PetscObject)pc, PCFIELDSPLIT, &split), "PetscObjectTypeCompare");
  if (split) splitsBuild(pc);
  // AMG on the whole system (or a sub-solver reached by the options): the near-null space,
  // where the displacement is the whole operator's only vector unknown
  // (the u split's matrix gets it from its index set, above)
}

// the owned rows of A in compressed form; true when their pattern is that of the matrix in PETSc
static bool patternSame(HashMatrix<int, double> &A, std::vector<long> &start, std::vector<int> &cols) {
  A.CSR();
  start.assign(1, 0); cols.clear();
  for (long d : S.owned) {
    for (long k = A.p[d]; k < A.p[d + 1]; ++k) cols.push_back(A.j[k]);
    start.push_back(cols.size());
  }
  return S.A && start == S.rowStart && cols == S.columns;
}

extern "C" long cedPetscOperator(Matrice_Creuse<double> *const &Aff, KN<double> *const &rowScale, KN<double> *const &colScale) {
  if (!S.initialized || S.n == 0) ExecError("cedPetscOperator: call cedPetscLayout first");
  HashMatrix<int, double> *h = Aff ? Aff->pHM() : 0;
  if (!h || h->n != S.n || h->m != S.n) ExecError("cedPetscOperator: the matrix is empty or does not have the dof numbering's size");
  if (h->half) ExecError("cedPetscOperator: a symmetric (half) matrix is not supported");
  if (rowScale->N() != S.n || colScale->N() != S.n) ExecError("cedPetscOperator: the scales do not have the dof numbering's size");
  S.rowScale.assign(&(*rowScale)[0], &(*rowScale)[0] + S.n);
  S.colScale.assign(&(*colScale)[0], &(*colScale)[0] + S.n);
  std::vector<long> start;
  std::vector<int> cols;
  const bool same = patternSame(*h, start, cols);
  int sameHere = same, sameEverywhere = 0;
  MPI_Allreduce(&sameHere, &sameEverywhere, 1, MPI_INT, MPI_MIN, PETSC_COMM_WORLD);
  const PetscInt local = S.owned.size();
  if (!sameEverywhere) {
    kspRelease();
    std::vector<PetscInt> diagonal(local, 0), offDiagonal(local, 0);
    for (PetscInt r = 0; r < local; ++r)
      for (long k = start[r]; k < start[r + 1]; ++k) {
        PetscInt g = S.global[cols[k]];
        (g >= S.first && g < S.first + local ? diagonal : offDiagonal)[r]++;
      }
    check(MatCreate(PETSC_COMM_WORLD, &S.A), "MatCreate");
    check(MatSetSizes(S.A, local, local, S.n, S.n), "MatSetSizes");
    // MATAIJ: MPIAIJ on several ranks, SeqAIJ on one (the same format and solvers)
    check(MatSetType(S.A, MATAIJ), "MatSetType");
    check(MatSetOptionsPrefix(S.A, prefix), "MatSetOptionsPrefix");
    check(MatMPIAIJSetPreallocation(S.A, 0, diagonal.data(), 0, offDiagonal.data()), "MatMPIAIJSetPreallocation");
    check(MatSeqAIJSetPreallocation(S.A, 0, diagonal.data()), "MatSeqAIJSetPreallocation");
    check(MatCreateVecs(S.A, &S.x, &S.b), "MatCreateVecs");
    S.rowStart.swap(start); S.columns.swap(cols);
  }
  std::vector<PetscInt> gcols;
  std::vector<PetscScalar> values;
  for (PetscInt r = 0; r < local; ++r) {
    long d = S.owned[r];
    PetscInt row = S.first + r;
    gcols.clear(); values.clear();
    for (long k = h->p[d]; k < h->p[d + 1]; ++k) {
      gcols.push_back(S.global[h->j[k]]);
      values.push_back(S.rowScale[d]*h->aij[k]*S.colScale[h->j[k]]);
    }
    check(MatSetValues(S.A, 1, &row, gcols.size(), gcols.data(), values.data(), INSERT_VALUES), "MatSetValues");
  }
  check(MatAssemblyBegin(S.A, MAT_FINAL_ASSEMBLY), "MatAssemblyBegin");
  check(MatAssemblyEnd(S.A, MAT_FINAL_ASSEMBLY), "MatAssemblyEnd");
  if (!S.ksp) kspBuild();
  (sameEverywhere ? S.refreshes : S.patterns)++;
  // (same pattern: the operator's state changed, so the next solve sets the preconditioner
  // up again on the new values, reusing its symbolic part: MUMPS's analysis, GAMG's
  // interpolation with -pc_gamg_reuse_interpolation)
  return !sameEverywhere;
}

// options of -petscOptions never read: a misspelled name would otherwise be ignored silently
// (the defaults name the splits of every field, which a scene may not have)
static void unusedOptionsRefuse() {
  PetscInt count = 0;
  char **names = 0, **values = 0;
  check(PetscOptionsLeftGet(0, &count, &names, &values), "PetscOptionsLeftGet");
  std::string unused;
  const size_t p = strlen(prefix);
  for (PetscInt k = 0; k < count; ++k)
    if (!strncmp(names[k], prefix, p) && strcmp(names[k] + p, "fields")
        && std::find(S.given.begin(), S.given.end(), std::string(names[k] + p)) != S.given.end())
      unused += std::string(" -") + (names[k] + p);
  PetscOptionsLeftRestore(0, &count, &names, &values);
  if (!unused.empty()) ExecError(("-petscOptions: options that PETSc did not use (misspelled, or not for this solver):" + unused).c_str());
}

extern "C" long cedPetscSolve(KN<double> *const &x, KN<double> *const &b, double const &rtol, double const &atol,
                          long const &maxIts, long const &restart) {
  if (!S.ksp) ExecError("cedPetscSolve: call cedPetscOperator first");
  if (b->N() != S.n) ExecError("cedPetscSolve: the right-hand side does not have the dof numbering's size");
  const PetscInt local = S.owned.size();
  PetscScalar *a;
  check(VecGetArray(S.b, &a), "VecGetArray");
  for (PetscInt r = 0; r < local; ++r) a[r] = (*b)[S.owned[r]]*S.rowScale[S.owned[r]];
  check(VecRestoreArray(S.b, &a), "VecRestoreArray");
  PetscReal bNorm = 0;
  check(VecNorm(S.b, NORM_2, &bNorm), "VecNorm");
  x->resize(S.n);
  *x = 0.;
  S.iterations = 0; S.residual = 0; S.reason = KSP_CONVERGED_ATOL;
  if (bNorm > 0) {
    // the script's tolerances, unless the options set them
    if (!S.optionsChecked) {
      check(KSPSetTolerances(S.ksp, rtol, atol, PETSC_DEFAULT, maxIts), "KSPSetTolerances");
      check(KSPGMRESSetRestart(S.ksp, restart), "KSPGMRESSetRestart");
      check(KSPSetFromOptions(S.ksp), "KSPSetFromOptions (a PETSc option in -petscOptions)");
    }
    check(KSPSolve(S.ksp, S.b, S.x), "KSPSolve");
    if (!S.optionsChecked) { unusedOptionsRefuse(); S.optionsChecked = true; }
    check(KSPGetIterationNumber(S.ksp, &S.iterations), "KSPGetIterationNumber");
    check(KSPGetConvergedReason(S.ksp, &S.reason), "KSPGetConvergedReason");
    // the true residual (left-preconditioned methods measure another one)
    Vec r;
    check(VecDuplicate(S.b, &r), "VecDuplicate");
    check(MatMult(S.A, S.x, r), "MatMult");
    check(VecAYPX(r, -1., S.b), "VecAYPX");
    PetscReal rNorm = 0;
    check(VecNorm(r, NORM_2, &rNorm), "VecNorm");
    VecDestroy(&r);
    S.residual = rNorm/bNorm;
    const PetscScalar *y;
    check(VecGetArrayRead(S.x, &y), "VecGetArrayRead");
    for (PetscInt k = 0; k < local; ++k) (*x)[S.owned[k]] = y[k]*S.colScale[S.owned[k]];
    check(VecRestoreArrayRead(S.x, &y), "VecRestoreArrayRead");
  }
  if (S.size > 1) {
    std::vector<double> all(S.n);
    MPI_Allreduce(&(*x)[0], all.data(), S.n, MPI_DOUBLE, MPI_SUM, PETSC_COMM_WORLD);
    for (long d = 0; d < S.n; ++d) (*x)[d] = all[d];
  }
  return S.iterations;
}

extern "C" long cedPetscReason() { return S.reason; }
extern "C" double cedPetscResidual() { return S.residual; }
extern "C" void cedPetscReasonName(long reason, std::string &name) {
  const char *text = reason > -20 && reason < 20 ? KSPConvergedReasons[reason] : 0;
  name = text ? text : "unknown";
}
// "fgmres + fieldsplit (u: gamg, pIpBc: ...)" for the summary
extern "C" void cedPetscDescription(long withSplits, std::string &text) {
  std::ostringstream d;
  if (S.ksp) {
    KSPType kt; PC pc; PCType pt;
    KSPGetType(S.ksp, &kt); KSPGetPC(S.ksp, &pc); PCGetType(pc, &pt);
    d << kt << " + " << pt;
    MatSolverType solver = 0;
    if (pt && (!strcmp(pt, PCLU) || !strcmp(pt, PCCHOLESKY)) && !PCFactorGetMatSolverType(pc, &solver) && solver) d << " (" << solver << ")";
    PetscBool split = PETSC_FALSE;
    PetscObjectTypeCompare((PetscObject)pc, PCFIELDSPLIT, &split);
    if (split && withSplits) {
      PetscInt k = 0;
      KSP *sub = 0;
      if (!PCFieldSplitGetSubKSP(pc, &k, &sub)) {
        d << " (";
        for (PetscInt i = 0; i < k; ++i) {
          PC spc; PCType spt;
          KSPGetPC(sub[i], &spc); PCGetType(spc, &spt);
          d << (i ? ", " : "") << (i < (PetscInt)S.splitNames.size() ? S.splitNames[i] : "?") << ": " << (spt ? spt : "?");
        }
        d << ")";
        PetscFree(sub);
      }
    }
  }
  d << "; matrix patterns " << S.patterns << ", value refreshes " << S.refreshes;
  text = d.str();
}

extern "C" long cedPetscFree() {
  kspRelease();
  if (S.rigid) MatNullSpaceDestroy(&S.rigid);
  return 0;
}
