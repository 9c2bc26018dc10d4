"""-linearSolver petsc (freefem/solvers/ced_petsc.cpp, ced_petsc_engine.cpp): PETSc's KSP/PC
on the rows each rank owns. A run that does not use PETSc does not load it; one that does
finalizes it at its end (on 1 and 2 ranks). On the coarse hemisphere its distributed LU (MUMPS)
gives the project's direct answer, two ranks give the serial one, the default Schur field split
converges to the same state with its Krylov counts in newton.tsv; a failure inside PETSc on one
rank stops the whole job; a run resumes; bad options are refused by name."""
import os
import subprocess
import time

import numpy as np
import pytest

from postprocess.results import krylov_counts, read_table
from tests.compare_norms import compare, read
from tools.ffrun import ROOT, freefem_env, run_scene

HEMISPHERE = "scenarios/hemisphere-3d.edp"
CONSOLIDATION = "scenarios/bench/consolidation-2d.edp"
ARGS = ("-geometry", "hemisphere-coarse", "-tEnd", 600, "-snapshots", 600, "-dtControl", "fixed",
        "-dt0", 600, "-dtMax", 600, "-vtk", 0)
MUMPS_LU = ("-linearSolver", "petsc", "-petscOptions", "-ksp_type preonly -pc_type lu -pc_factor_mat_solver_type mumps")


def summary_line(run, key):
    return next(l for l in run.file("summary.txt").splitlines() if l.startswith(key))


STATE_NORMS = ("uL2", "uMax", "pIL2", "pIMax", "cL2", "cMax", "cMass", "Vd10", "Vd50")


def largest_relative_difference(run_a, run_b):
    """max |a - b| / max |b| over the state's norms in norms.tsv (each column by its own
    largest value; the fluxes' round-off-level columns are left to compare())."""
    ha, a = read(os.path.join(run_a.out, "norms.tsv"))
    hb, b = read(os.path.join(run_b.out, "norms.tsv"))
    assert ha == hb and a.shape == b.shape
    cols = [hb.index(n) for n in STATE_NORMS]
    scale = np.abs(b[:, cols]).max(axis=0)
    return float((np.abs(a[:, cols] - b[:, cols]) / scale).max())


@pytest.fixture(scope="module")
def direct():
    return run_scene(HEMISPHERE, *ARGS, "-linearSolver", "mumps")


@pytest.fixture(scope="module")
def petsc_lu():
    return run_scene(HEMISPHERE, *ARGS, *MUMPS_LU)


def ldd(library):
    return subprocess.run(["ldd", os.path.join(ROOT, "build", "plugins", library)], capture_output=True,
                          text=True, check=True).stdout


def test_the_engine_links_petsc_and_the_plugin_every_run_loads_does_not():
    assert "libpetsc" in ldd("ced_petsc_engine.so")
    assert "libpetsc" not in ldd("ced_petsc.so")


PETSC_MAPPED = """load "ced_petsc"
func int petscMapped()
{
  ifstream maps("/proc/self/maps");
  string line;
  int found = 0;
  while (1) {
    getline(maps, line);
    if (!maps.good()) break;
    if (line.find("libpetsc") >= 0) found = 1;
  }
  return found;
}
cout << "loaded: " << petscMapped() << endl;
int reason = cedPetscReason();
cout << "after a call: " << petscMapped() << endl;
"""


def test_petsc_is_loaded_at_the_first_call_of_the_plugin_only(tmp_path):
    """newton.idp loads ced_petsc in every run: PETSc's libraries come in at its first call."""
    script = tmp_path / "mapped.edp"
    script.write_text(PETSC_MAPPED)
    run = subprocess.run(["FreeFem++", "-nw", "-ns", "-v", "0", str(script)], cwd=ROOT, env=freefem_env(),
                         capture_output=True, text=True, timeout=120, check=True)
    assert "loaded: 0" in run.stdout and "after a call: 1" in run.stdout


@pytest.mark.parametrize("np_", [1, 2])
def test_petsc_is_finalized_at_a_normal_end(monkeypatch, np_):
    """PetscFinalize prints the profile that PETSC_OPTIONS=-log_view asks for."""
    monkeypatch.setenv("PETSC_OPTIONS", "-log_view")
    run = run_scene(CONSOLIDATION, "-n", 12, "-tEnd", 1, "-linearSolver", "petsc", np=np_, timeout=300)
    assert "PETSc Performance Summary" in run.stdout
    assert f"with {np_} processor" in run.stdout


def test_petsc_lu_reproduces_the_direct_solver(direct, petsc_lu):
    assert "petsc: " in summary_line(petsc_lu, "linear solver")
    assert "preonly + lu (mumps)" in summary_line(petsc_lu, "linear solver")
    failures = compare(os.path.join(petsc_lu.out, "norms.tsv"), os.path.join(direct.out, "norms.tsv"), rtol=1e-9)
    assert not failures, failures
    # a direct solve is one application of the preconditioner per Newton correction
    counts = krylov_counts(petsc_lu.out)
    assert counts.size > 0 and set(counts) == {1}


def test_the_default_schur_split_reaches_the_direct_solution_with_its_krylov_counts_logged(direct):
    split = run_scene(HEMISPHERE, *ARGS, "-linearSolver", "petsc")
    line = summary_line(split, "linear solver")
    assert "fgmres + fieldsplit (u: gamg, p: lu)" in line, line
    failures = compare(os.path.join(split.out, "norms.tsv"), os.path.join(direct.out, "norms.tsv"))
    assert not failures, failures
    counts = krylov_counts(split.out)
    assert counts.size > 0 and counts.max() > 1 and counts.max() < 400, counts
    assert int(line.split("petsc: ")[1].split()[0]) == counts.sum()
    # PETSc's converged reason beside each count: converged (> 0) on every correction
    table = read_table(os.path.join(split.out, "newton.tsv"))
    reasons = table["krylovReason"][table["krylovIts"] > 0]
    assert reasons.size == counts.size and (reasons > 0).all(), reasons
    # one matrix (one pattern) for the whole run: later Jacobians refresh its values in place,
    # on which PETSc keeps the preconditioner's symbolic set-up
    patterns = int(line.split("matrix patterns ")[1].split(",")[0])
    refreshes = int(line.split("value refreshes ")[1].split()[0])
    assert patterns == 1 and refreshes >= 1, line


def test_two_ranks_reproduce_the_serial_petsc_run(petsc_lu):
    """Each rank hands PETSc its owned rows (MPIAIJ); MUMPS factorizes the distributed matrix."""
    parallel = run_scene(HEMISPHERE, *ARGS, *MUMPS_LU, np=2)
    difference = largest_relative_difference(parallel, petsc_lu)
    print(f"2 ranks against 1: largest relative difference of the state's norms {difference:.2e}")
    assert difference < 1e-9
    failures = compare(os.path.join(parallel.out, "norms.tsv"), os.path.join(petsc_lu.out, "norms.tsv"), rtol=1e-9)
    assert not failures, failures


def test_a_failure_inside_petsc_on_one_rank_stops_the_whole_job(tmp_path):
    """Rank 0 alone opens the viewer's file, which cannot be created: it fails inside PETSc
    while rank 1 goes on to the solve's collectives; the job must end at once, non-zero."""
    started = time.time()
    run = run_scene(CONSOLIDATION, "-n", 12, "-tEnd", 1, "-linearSolver", "petsc", "-petscOptions",
                    f"-ksp_view_pre ascii:{tmp_path}/no/such/folder/ksp.txt", np=2, check=False, timeout=300)
    assert run.returncode != 0
    text = run.stdout + run.stderr
    assert "Cannot open PetscViewer file" in text and "ced_petsc: KSPSetFromOptions" in text
    assert time.time() - started < 120


def test_a_petsc_run_resumes_to_the_uninterrupted_end(tmp_path):
    args = ("-n", 12, "-linearSolver", "petsc", "-checkpointInterval", 0, "-snapshots", 2)
    whole = run_scene(CONSOLIDATION, *args, "-tEnd", 4)
    out = str(tmp_path / "resumed")
    run_scene(CONSOLIDATION, *args, "-tEnd", 2, out=out)
    resumed = run_scene(CONSOLIDATION, *args, "-tEnd", 4, "-restart", 1, out=out)
    assert "resumed from" in resumed.stdout
    failures = compare(os.path.join(out, "norms.tsv"), os.path.join(whole.out, "norms.tsv"), rtol=1e-8)
    assert not failures, failures


@pytest.mark.parametrize("options, message", [
    ("-pc_type nosuch", "Unable to find requested PC type nosuch"),
    ("-ksp_typo gmres", "options that PETSc did not use (misspelled, or not for this solver): -ksp_typo"),
    ("ksp_type cg", "must start with an option name such as -ksp_type, got 'ksp_type'"),
    ("-fields u,q", "-fields u,q: 'q' is not a field name"),
    ("-fields u,pI+pB", "this scene has no field pB"),
    ("-fields u", "leaves out the field pI"),
])
def test_bad_petsc_options_are_refused_by_name(options, message):
    run = run_scene(CONSOLIDATION, "-n", 12, "-tEnd", 1, "-linearSolver", "petsc", "-petscOptions", " " + options,
                    check=False)
    assert run.returncode != 0
    assert message in run.stdout + run.stderr


def study_row(solver, np_, wall, solve, krylov=12.5, geometry="hemisphere-coarse", cpu=None, peak=500, status="done"):
    return dict(geometry=geometry, solver=solver, np=np_, status=status, dofs=22393, newton=15, solves=15,
                krylov_mean=krylov, krylov_max=20, wall=wall, solve=solve, assembly=1.0, peak_mb=peak, measured="m",
                cpu=cpu, load_start=1.0, load_end=2.5)


def test_the_solver_study_report_lists_every_run_and_the_two_rank_speed_ups():
    from studies.solvers import SOLVERS, plan, report
    cases = plan(["hemisphere-coarse"], [1, 2])
    # the project's direct solver is the serial reference only; every other solver runs on both
    assert len(cases) == 2*len(SOLVERS) - 1
    assert len(plan(["hemisphere-coarse"], [1, 2], repeats=3)) == 3*len(cases)
    rows = [study_row("GenEO Schwarz (project)", 1, 90.0, 40.0, cpu=88.0), study_row("GenEO Schwarz (project)", 2, 60.0, 16.0, cpu=110.0),
            dict(geometry="hemisphere-coarse", solver="PETSc MUMPS LU", np=2, status="stopped: TimeoutExpired",
                 measured="m"),
            dict(study_row("direct (project's MUMPS)", 1, 60.0, 20.0), solves=0, krylov_mean=0.0, krylov_max=0)]
    text = report(rows, "# the Schwarz study\n")
    assert "| hemisphere-coarse | 22393 | 1 | GenEO Schwarz (project) | 12.5 / 20 | 15 | 40.0 | 90.0 | 88.0 | 1.0 -> 2.5 | 500 | 1 | done |" in text
    assert "| hemisphere-coarse | - | 2 | PETSc MUMPS LU | - | - | - | - | - | - | - | 0 | stopped: TimeoutExpired |" in text
    # wall 90/60, linear solves 40/16, CPU time 88/(110/2)
    assert "| hemisphere-coarse | GenEO Schwarz (project) | 1.50 | 2.50 | 1.60 |" in text
    # the project's direct solver logs no Krylov counts
    assert "| hemisphere-coarse | 22393 | 1 | direct (project's MUMPS) | direct | 15 | 20.0 | 60.0 | - | 1.0 -> 2.5 | 500 | 1 | done |" in text
    # the planned cases without a run are named (a stopped run is a row, not a missing one)
    missing = next(l for l in text.splitlines() if l.startswith("Not measured"))
    assert "hemisphere-coarse, 2 ranks, PETSc Schur split, hypre" in missing and "2 ranks, PETSc MUMPS LU" not in missing
    assert text.rstrip().endswith("# the Schwarz study")


def test_the_solver_study_reports_medians_of_repeated_runs():
    from studies.solvers import report
    rows = [study_row("PETSc MUMPS LU", 1, w, 10.0) for w in (30.0, 50.0, 31.0)]
    assert "| 12.5 / 20 | 15 | 10.0 | 31.0 | - | 1.0 -> 2.5 | 500 | 3 | done |" in report(rows)
    # runs at an earlier commit give way to those of the latest run's commit
    rows = [dict(r, commit="old") for r in rows] + [dict(study_row("PETSc MUMPS LU", 1, 40.0, 10.0), commit="new", measured="n")]
    assert "| 12.5 / 20 | 15 | 10.0 | 40.0 | - | 1.0 -> 2.5 | 500 | 1 | done |" in report(rows)


def test_the_solver_study_states_the_targets_pass_or_fail_from_its_rows():
    from studies.solvers import report
    rows = [study_row("GenEO Schwarz (project)", 1, 100.0, 50.0, krylov=10.0, geometry=g, peak=400, cpu=100.0) for g in ("hemisphere-coarse", "hemisphere")]
    rows += [study_row("GenEO Schwarz (project)", 2, 55.0, 30.0, krylov=10.0, geometry="hemisphere", peak=400, cpu=160.0),
             study_row("PETSc Schur split, GAMG (default)", 1, 80.0, 40.0, krylov=14.0, geometry="hemisphere-coarse"),
             study_row("PETSc Schur split, GAMG (default)", 1, 90.0, 45.0, krylov=22.0, geometry="hemisphere"),
             study_row("PETSc Schur split, GAMG (default)", 2, 70.0, 30.0, krylov=22.0, geometry="hemisphere")]
    text = report(rows)
    row = lambda *cells: "| " + " | ".join(cells) + " |" in text
    assert row("Krylov iterations against GenEO Schwarz", "hemisphere-coarse", "1", "PETSc Schur split, GAMG (default)", "14.0 / 10.0 = 1.40", "<= 1.5", "PASS")
    assert row("Krylov iterations against GenEO Schwarz", "hemisphere", "1", "PETSc Schur split, GAMG (default)", "22.0 / 10.0 = 2.20", "<= 1.5", "FAIL")
    assert row("Krylov iterations, coarse -> this mesh", "hemisphere", "1", "PETSc Schur split, GAMG (default)", "22.0 / 14.0 = 1.57", "<= 1.5", "FAIL")
    assert row("2-rank speed-up, whole run (wall)", "hemisphere", "2", "GenEO Schwarz (project)", "1.82", ">= 1.6", "PASS")
    assert row("2-rank speed-up, whole run (wall)", "hemisphere", "2", "PETSc Schur split, GAMG (default)", "1.29", ">= 1.6", "FAIL")
    # CPU time 100 s on 1 rank against 2 x 80 s on 2: 1.25
    assert row("2-rank speed-up, whole run (CPU time)", "hemisphere", "2", "GenEO Schwarz (project)", "1.25", ">= 1.6", "FAIL")
    assert "2-rank speed-up, whole run (CPU time) | hemisphere | 2 | PETSc" not in text
    # GenEO faster on 2 ranks, smaller everywhere: kept
    assert "- GenEO Schwarz (project): **keep: it wins measured rows**." in text
    assert "  - wins on hemisphere, 2 ranks: wall 55 s against 70 s (PETSc Schur split, GAMG (default)); peak 400 MB against 500 MB" in text
    assert "  - wins on hemisphere-coarse, 1 rank: peak 400 MB against 500 MB" in text
    # slower and larger on every row: PETSc is as good
    rows = [dict(r, peak_mb=900, wall=r["wall"] + 30) if r["solver"].startswith("GenEO") else r for r in rows]
    assert "- GenEO Schwarz (project): **a PETSc solver is as good on every measured row" in report(rows)


def test_a_rigid_scene_defaults_to_mumps_lu_and_gives_the_direct_answer():
    """No displacement to split off: the defaults are MUMPS's LU, which reproduces the
    project's direct solver (pressure and drug, the line source of the verification)."""
    args = ("scenarios/verify/line-source-2d.edp", "-tEnd", 3600, "-snapshots", 3600)
    # (at an hour the front is not yet sharp enough for the scene's own accuracy check,
    # which then exits non-zero: both runs the same way)
    own = run_scene(*args, check=False)
    petsc = run_scene(*args, "-linearSolver", "petsc", check=False)
    assert own.returncode == petsc.returncode
    assert "preonly + lu (mumps)" in summary_line(petsc, "linear solver")
    failures = compare(os.path.join(petsc.out, "norms.tsv"), os.path.join(own.out, "norms.tsv"), rtol=1e-9)
    assert not failures, failures


def test_the_solver_study_reports_its_cache_without_running(tmp_path):
    import json
    from studies.solvers import main
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "one.json").write_text(json.dumps(study_row("PETSc MUMPS LU", 1, 30.0, 10.0)))
    assert main(["--out", str(tmp_path), "--report-only", "--schwarz", str(tmp_path / "none")]) == 0
    assert "| hemisphere-coarse | 22393 | 1 | PETSc MUMPS LU |" in (tmp_path / "report.md").read_text()
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == ["one.json"]
