# CED simulator: convection-enhanced drug delivery in multiphasic brain tissue.
# FreeFEM solver (freefem/), Python preprocessing (preprocess/), scenes (scenarios/).
# Every target installs what it lacks (Debian packages, a project virtual environment).
# `make help` lists the targets.

SHELL      := /bin/bash
.DEFAULT_GOAL := help
.DELETE_ON_ERROR:

# --- tools and paths ---------------------------------------------------------
FREEFEM    ?= FreeFem++
FFFLAGS    ?= -nw -ns -v 0
VENV       := .venv
PYTHON     := $(VENV)/bin/python
# Debian's /etc/freefem++.pref names folders that do not exist: give the real ones
# (and the project's own plugin folder).
PLUGIN_DIR := build/plugins
export FF_LOADPATH    := $(CURDIR)/$(PLUGIN_DIR);/usr/lib/freefem++
export FF_INCLUDEPATH := /usr/include/freefem++/idp
# The direct solvers behind FreeFEM run 1.5-3x faster on OpenBLAS than on the reference BLAS.
OPENBLAS_DIR := /usr/lib/x86_64-linux-gnu/openblas-pthread
export LD_LIBRARY_PATH := $(OPENBLAS_DIR)$(if $(LD_LIBRARY_PATH),:$(LD_LIBRARY_PATH))
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export PYTHONDONTWRITEBYTECODE := 1
# one BLAS thread: on problems of this size a second thread spins more than it helps
export OPENBLAS_NUM_THREADS ?= 1

APT_PACKAGES := freefem++ libfreefem++ libfreefem++-dev libmumps-seq-dev gmsh libopenblas0 python3-venv openmpi-bin libpetsc-real3.18-dev
SETUP_STAMP  := $(VENV)/.setup-done

FF_SRC := $(wildcard freefem/*.idp freefem/*/*.idp)
PY_SRC := $(wildcard preprocess/*.py)
FF_RUN := $(FREEFEM) $(FFFLAGS)
# NP=N runs a scene on N MPI ranks (tools/ff-mpirun.sh): make hemisphere NP=4
NP     ?= 1
FF_RUN_NP = $(if $(filter-out 1,$(NP)),tools/ff-mpirun.sh $(NP),$(FF_RUN))

# --- set-up --------------------------------------------------------------------
## setup       : install missing Debian packages and the pinned Python environment
.PHONY: setup
setup: $(SETUP_STAMP)

# (the Makefile holds APT_PACKAGES: a package added there installs on the next run)
$(SETUP_STAMP): requirements.txt tools/setup-system.sh Makefile
	@bash tools/setup-system.sh $(APT_PACKAGES)
	@test -x $(PYTHON) || python3 -m venv $(VENV)
	@$(PYTHON) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	@touch $@

# FreeFEM plugins of the project: a wall clock, peak memory and the FCT limiter (ced_sys);
# MUMPS in double or single precision, factorizations held by handle (ced_mumps); PETSc's
# KSP/PC on the ranks' rows for -linearSolver petsc (ced_petsc, which every run loads, links no
# PETSc: it opens ced_petsc_engine, built with MPI's compiler, at its first use)
PLUGIN := $(PLUGIN_DIR)/ced_sys.so $(PLUGIN_DIR)/ced_mumps.so $(PLUGIN_DIR)/ced_petsc.so $(PLUGIN_DIR)/ced_petsc_engine.so
$(PLUGIN_DIR)/ced_sys.so: freefem/plugins/ced_sys.cpp | $(SETUP_STAMP)
	@mkdir -p $(PLUGIN_DIR)
	g++ -O2 -shared -fPIC -w -I/usr/include/freefem++ $< -o $@
$(PLUGIN_DIR)/ced_mumps.so: freefem/solvers/ced_mumps.cpp | $(SETUP_STAMP)
	@mkdir -p $(PLUGIN_DIR)
	g++ -O2 -shared -fPIC -w -I/usr/include/freefem++ $< -o $@ -ldmumps_seq -lsmumps_seq -lmumps_common_seq
$(PLUGIN_DIR)/ced_petsc.so: freefem/solvers/ced_petsc.cpp | $(SETUP_STAMP)
	@mkdir -p $(PLUGIN_DIR)
	g++ -O2 -shared -fPIC -w -I/usr/include/freefem++ $< -o $@ -ldl
$(PLUGIN_DIR)/ced_petsc_engine.so: freefem/solvers/ced_petsc_engine.cpp | $(SETUP_STAMP)
	@mkdir -p $(PLUGIN_DIR)
	mpicxx -O2 -shared -fPIC -w -I/usr/include/freefem++ $< -o $@ $$(pkg-config --cflags --libs PETSc)

# MPI runs: a preloaded shim that finalizes MPI only after a normal end, so that a failing
# rank stops the job (tools/ff-mpirun.sh)
MPI_SHIM := $(PLUGIN_DIR)/mpi_init_once.so
$(MPI_SHIM): freefem/plugins/mpi_init_once.c | $(SETUP_STAMP)
	@mkdir -p $(PLUGIN_DIR)
	gcc -O2 -shared -fPIC $< -o $@

include $(wildcard mk/*.mk)

# --- tests -------------------------------------------------------------------------
# manufactured-solution sources (sympy) for scenarios/verify/mms.edp
MMS_VARIANTS := 2d 2d-blood 2d-time 2d-linp 3d 3d-blood 3d-time 3d-linp
MMS_IDP      := $(MMS_VARIANTS:%=build/mms/mms-%.idp)
build/mms/mms-%.idp: scenarios/verify/mms_sources.py preprocess/atomic.py | $(SETUP_STAMP)
	@mkdir -p $(@D)
	$(PYTHON) -m scenarios.verify.mms_sources $@ --dim $(if $(findstring 3d,$*),3,2) \
	  $(if $(findstring blood,$*),--blood) $(if $(findstring time,$*),--time) $(if $(findstring linp,$*),--linear-pressure)

TEST_JOBS ?= 2
## test        : every test (Python and FreeFEM), in parallel on TEST_JOBS cores (default 2)
.PHONY: test
TEST_MESHES := $(foreach g,brain-slice-coarse hemisphere-coarse,build/mesh/$(g).mesh build/fields/$(g)-A.txt)
test: $(SETUP_STAMP) $(PLUGIN) $(MPI_SHIM) $(MMS_IDP) $(TEST_MESHES)
	$(PYTHON) -m pytest -q -n $(TEST_JOBS) --dist loadgroup -p tests.fixture_groups --durations=15 tests/

## ref         : rewrite the regression references tests/ref/*.tsv (review their diff before committing)
.PHONY: ref
ref: $(SETUP_STAMP) $(PLUGIN) $(TEST_MESHES)
	$(PYTHON) -m tests.regression --update

## verify      : the verification scenes at full resolution, their result lines -> results/verify/verify.txt, docs/results/verification.md
.PHONY: verify
VERIFY_OUT := results/verify
# the cavity's transient at the wall against its closed form, within 1 % (2-D and 3-D, both walls)
CAVITY_TRANSIENT := $(PYTHON) -m scenarios.verify.cavity_transient
verify: $(SETUP_STAMP) $(PLUGIN) $(MMS_IDP)
	@mkdir -p $(VERIFY_OUT)
	@set -o pipefail; { $(FF_RUN) scenarios/verify/terzaghi.edp -out $(VERIFY_OUT)/terzaghi-2d | grep '^terzaghi' && \
	   $(FF_RUN) scenarios/verify/terzaghi.edp -Ddimension=3 -nz 12 -dtTol 2e-3 -tolS 0.01 -out $(VERIFY_OUT)/terzaghi-3d | grep '^terzaghi' && \
	   $(FF_RUN) scenarios/verify/line-source-2d.edp -tEnd 43200 -tolFront 0.035 -out $(VERIFY_OUT)/line-source-2d | grep '^line-source' && \
	   for n in 8 16 32; do $(FF_RUN) scenarios/verify/mms.edp -n $$n -out $(VERIFY_OUT)/mms-2d-$$n | grep '^mms-result'; done && \
	   $(CAVITY_TRANSIENT) --dim 2 --out $(VERIFY_OUT)/cavity-2d-free | grep '^cavity-transient' && \
	   $(CAVITY_TRANSIENT) --dim 2 --fluid-wall --out $(VERIFY_OUT)/cavity-2d-fluid | grep '^cavity-transient' && \
	   $(CAVITY_TRANSIENT) --dim 3 --out $(VERIFY_OUT)/cavity-3d-free | grep '^cavity-transient' && \
	   $(CAVITY_TRANSIENT) --dim 3 --fluid-wall --out $(VERIFY_OUT)/cavity-3d-fluid | grep '^cavity-transient' && \
	   $(FF_RUN) scenarios/verify/jacobian-check.edp -out $(VERIFY_OUT)/jacobian-2d | grep -- '->\|agree'; \
	 } | tee $(VERIFY_OUT)/tmp-verify.txt
	@mv $(VERIFY_OUT)/tmp-verify.txt $(VERIFY_OUT)/verify.txt
	$(PYTHON) -m postprocess.report verify $(VERIFY_OUT) docs/results/verification.md --made-by "make verify"

## hard        : the hard cases of scenarios/hard/ at two resolutions -> results/hard-cases.tsv (printed as it goes)
.PHONY: hard
hard: $(SETUP_STAMP) $(PLUGIN)
	@mkdir -p results
	$(PYTHON) -m studies.hard_cases | tee results/tmp-hard-cases.tsv
	@mv results/tmp-hard-cases.tsv results/hard-cases.tsv

## accuracy    : accuracy against cost, every axis, 1 hour and 3 days -> results/accuracy/ (report.md, runs.csv, plots), docs/results/accuracy.md
## accuracy-quick: the same study on a coarse ring, one or two levels per axis (plumbing; make test runs it)
.PHONY: accuracy accuracy-quick
accuracy: $(SETUP_STAMP) $(PLUGIN) $(MMS_IDP)
	$(PYTHON) -m studies.accuracy --out results/accuracy --jobs $(TEST_JOBS)
	$(PYTHON) -m postprocess.report study results/accuracy docs/results/accuracy.md --made-by "make accuracy" \
	  --title "Accuracy against cost (the ring scene, 1 hour and 3 days)"
accuracy-quick: $(SETUP_STAMP) $(PLUGIN) $(MMS_IDP)
	$(PYTHON) -m studies.accuracy --quick --out results/accuracy-quick --jobs $(TEST_JOBS)

## accuracy-time: implicit Euler and BDF2 on the 3-day slice or hemisphere against a tight BDF2 reference (ACCURACY_GEOMETRY=brain-slice-coarse, brain-slice, hemisphere-coarse, ...; ACCURACY_ARGS="--ladder euler:0.01 bdf2:0.04,0.01 --reference 4e-4") -> results/accuracy-time/, docs/results/accuracy-time-<geometry>.md
ACCURACY_GEOMETRY ?= brain-slice-coarse
.PHONY: accuracy-time
accuracy-time: $(SETUP_STAMP) $(PLUGIN) build/mesh/$(ACCURACY_GEOMETRY).mesh build/fields/$(ACCURACY_GEOMETRY)-A.txt
	$(PYTHON) -m studies.time_accuracy --geometry $(ACCURACY_GEOMETRY) --out results/accuracy-time/$(ACCURACY_GEOMETRY) --jobs $(TEST_JOBS) $(ACCURACY_ARGS)
	$(PYTHON) -m postprocess.report study results/accuracy-time/$(ACCURACY_GEOMETRY) docs/results/accuracy-time-$(ACCURACY_GEOMETRY).md \
	  --made-by "make accuracy-time ACCURACY_GEOMETRY=$(ACCURACY_GEOMETRY) ACCURACY_ARGS=\"$(ACCURACY_ARGS)\"" --title "Time accuracy against cost ($(ACCURACY_GEOMETRY), 3 days)"

## accuracy-space: the 3-D hemisphere, 3 days, on a mesh family (2, 1.7 and 1.4 times the default size field) and a catheter-refinement axis, errors against the family's Richardson extrapolation (the default mesh's error predicted from the fit) -> results/accuracy-space/, docs/results/accuracy-space.md
ACCURACY_SPACE_MESHES := hemisphere-x2 hemisphere-x1.7 hemisphere-x1.4 hemisphere-x2-hc0.25mm hemisphere-x2-hc0.125mm hemisphere
.PHONY: accuracy-space
accuracy-space: $(SETUP_STAMP) $(PLUGIN) $(foreach g,$(ACCURACY_SPACE_MESHES),build/mesh/$(g).mesh build/fields/$(g)-A.txt)
	$(PYTHON) -m studies.space_accuracy --out results/accuracy-space
	$(PYTHON) -m postprocess.report study results/accuracy-space docs/results/accuracy-space.md --made-by "make accuracy-space" \
	  --title "Spatial accuracy against cost (the 3-D hemisphere, 3 days)"

## schwarz-study: the solver study: the project's GenEO Schwarz against PETSc's field split (GAMG, hypre), ASM + MUMPS and MUMPS LU on 1 and 2 ranks, the issue's targets PASS/FAIL and the keep-or-delete decision from its rows (studies/solvers.py; SOLVER_REPEATS=3 for medians of 3 runs), and the Schwarz solver's own sweep over meshes, subdomains, coarse spaces and step lengths (studies/schwarz.py) -> results/solvers/report.md, results/schwarz/report.md, docs/results/solvers.md
.PHONY: schwarz-study
SOLVER_REPEATS ?= 1
schwarz-study: $(SETUP_STAMP) $(PLUGIN) $(MPI_SHIM) $(foreach g,hemisphere-coarse hemisphere,build/mesh/$(g).mesh build/fields/$(g)-A.txt)
	$(PYTHON) -m studies.schwarz --out results/schwarz
	$(PYTHON) -m studies.solvers --out results/solvers --schwarz results/schwarz --repeats $(SOLVER_REPEATS)
	$(PYTHON) -m postprocess.report study results/solvers docs/results/solvers.md --made-by "make schwarz-study" \
	  --title "Linear solvers: the project's Schwarz-preconditioned GMRES and PETSc's"

## bench       : solver cost per iteration and per step (consolidation vs a bare FreeFEM script, FEniCSx refactorizing and FEniCSx with its factors reused; slice, hemisphere; the default slice for 3 days), each run's wall-time split and the performance targets -> results/bench/ (bench.csv, report.md), docs/results/bench.md; BENCH_ARGS=--long adds the default hemisphere for 3 days, BENCH_ARGS=--quick the smallest sizes only
.PHONY: bench
BENCH_MESHES := $(foreach g,brain-slice-coarse brain-slice brain-slice-fine hemisphere-coarse hemisphere hemisphere-fine,build/mesh/$(g).mesh build/fields/$(g)-A.txt)
BENCH_ARGS   ?=
bench: $(SETUP_STAMP) $(PLUGIN) $(BENCH_MESHES)
	@$(MAKE) --no-print-directory fenicsx-venv || echo "# no FEniCSx environment: its rows are skipped"
	$(PYTHON) -m studies.bench --out results/bench $(BENCH_ARGS)
	$(PYTHON) -m postprocess.report study results/bench docs/results/bench.md --made-by "make bench" \
	  --title "Solver cost per iteration and per step"

## fenicsx-venv: FEniCSx for the side-by-side rows of make bench -> .venv-fenicsx (the wheel needs Python >= 3.12)
.PHONY: fenicsx-venv
FENICSX_VENV := .venv-fenicsx
# (the first candidate that runs and is >= 3.12: a pyenv shim can exist and refuse to run)
PYTHON312    ?= $(shell for p in python3.12 python3.13 $$HOME/.pyenv/versions/3.1[2-9]*/bin/python; do \
                  $$p -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null && { command -v $$p; break; }; done)
fenicsx-venv: $(FENICSX_VENV)/.setup-done
$(FENICSX_VENV)/.setup-done: tools/bench/requirements-fenicsx.txt
	@test -n "$(PYTHON312)" || { echo "error: the FEniCSx wheel needs Python >= 3.12 and none was found (give PYTHON312=/path/to/python3.12)" >&2; exit 2; }
	@test -x $(FENICSX_VENV)/bin/python || $(PYTHON312) -m venv $(FENICSX_VENV)
	@$(FENICSX_VENV)/bin/python -m pip install --quiet --disable-pip-version-check -r $<
	@touch $@

## help        : list the targets
.PHONY: help
help:
	@sed -n 's/^## //p' $(MAKEFILE_LIST)
