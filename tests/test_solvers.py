"""The iterative linear solver (FGMRES with the two-level Schwarz preconditioner,
freefem/solvers/krylov.idp and freefem/solvers/schwarz.idp) and MPI runs (tools/ff-mpirun.sh), on the coarse
hemisphere: the direct solver's answer, inexact Newton that still converges, a coarse space
that cuts the Krylov count, and two ranks that reproduce one."""
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from postprocess.results import krylov_counts
from studies.schwarz import report
from tests.compare_norms import compare
from tests.resume import checkpoint_step
from tools.ffrun import ROOT, freefem_env, read_norms, run_scene

HEMISPHERE = "scenarios/hemisphere-3d.edp"
# a step from rest and one of 10 minutes (the undrained response and the first consolidation)
ARGS = ("-geometry", "hemisphere-coarse", "-tEnd", 600, "-snapshots", 600, "-dtControl", "fixed",
        "-dt0", 600, "-dtMax", 600, "-vtk", 0)
# 16 subdomains cut inside 2 top-level parts: the partition of a 2-rank run
SCHWARZ = ("-linearSolver", "gmres", "-subdomains", 16, "-overlap", 1, "-schwarzParts", 2)


def summary_line(run, key):
    return next(l for l in run.file("summary.txt").splitlines() if l.startswith(key))


@pytest.fixture(scope="module")
def direct():
    return run_scene(HEMISPHERE, *ARGS)


@pytest.fixture(scope="module")
def two_level():
    return run_scene(HEMISPHERE, *ARGS, *SCHWARZ)


@pytest.fixture(scope="module")
def drug_coarse():
    """-coarseDrug 1: the drug block whole in the coarse space (the 2-rank run's reference too)."""
    return run_scene(HEMISPHERE, *ARGS, *SCHWARZ, "-coarseDrug", 1)


def test_gmres_reaches_the_direct_solution(direct, two_level):
    assert "gmres" in summary_line(two_level, "linear solver")
    assert "16 subdomains" in summary_line(two_level, "linear solver")
    assert "single-precision local factors" in summary_line(two_level, "linear solver")
    # the iterative run folds the constant linear terms into each assembly, the direct one holds them
    assert "folded" in summary_line(two_level, "residual form")
    assert "folded" not in summary_line(direct, "residual form")
    assert "(direct)" in summary_line(direct, "linear solver")
    for run in (direct, two_level):
        assert run.file("summary.txt").count("\nlinear solver ") == 1
    failures = compare(os.path.join(two_level.out, "norms.tsv"), os.path.join(direct.out, "norms.tsv"))
    assert not failures, failures
    its = krylov_counts(two_level.out)
    assert its.size > 0 and its.max() < 400


# the coupled u-pI-c system in 3-D at a few thousand dofs (the steady manufactured solution):
# what the checks of one 3-D assembly need, at a tenth of a hemisphere run
MMS_3D = ("scenarios/verify/mms.edp", ("-n", 4, "-newtonLog", 0), {"dimension": 3})


def test_big_3d_direct_runs_integrate_the_residual_instead_of_holding_its_matrices(direct):
    """The matrix form of the residual costs about 24 kB per dof in 3-D: -residualForm optimized
    keeps it up to -residualMatrixMax dofs (default 150,000) and integrates the varf above,
    with the same answer. (The varf of the hemisphere's own terms against its matrix form:
    test_gmres_reaches_the_direct_solution, whose iterative run integrates the varf.)"""
    assert summary_line(direct, "residual form").split()[2].rstrip(",") == "matrix"
    scene, args, defines = MMS_3D
    held = run_scene(scene, *args, defines=defines)
    big = run_scene(scene, *args, "-residualMatrixMax", 1000, defines=defines)
    assert summary_line(held, "residual form").split()[2].rstrip(",") == "matrix"
    assert summary_line(big, "residual form").split()[2].rstrip(",") == "varf"
    assert "(direct)" in summary_line(big, "linear solver")
    failures = compare(os.path.join(big.out, "norms.tsv"), os.path.join(held.out, "norms.tsv"))
    assert not failures, failures


@pytest.mark.parametrize("scene, args, defines, high_order", [
    (*MMS_3D, "qfV=qfV5"),
    ("scenarios/bench/consolidation-2d.edp", ("-n", 12), {}, "qft=qf5pT"),
])
def test_hooke_on_its_low_order_quadrature_is_exact(scene, args, defines, high_order):
    """The Hooke term is integrated by qfHooke (4 points in 3-D, 3 in 2-D), which is exact for
    it on affine P2 elements: the run equals one with the volume terms' 14- or 7-point rule."""
    low = run_scene(scene, *args, defines=defines)
    high = run_scene(scene, *args, defines=dict(defines, qfHooke=high_order))
    failures = compare(os.path.join(high.out, "norms.tsv"), os.path.join(low.out, "norms.tsv"), rtol=1e-10)
    assert not failures, failures


def test_inexact_newton_with_a_loose_forcing_term_still_converges(direct, two_level):
    """GMRES stopped at 1e-2 of the initial residual: Newton converges linearly instead of
    quadratically (more iterations, fewer Krylov iterations each) to the same state."""
    loose = run_scene(HEMISPHERE, *ARGS, *SCHWARZ, "-krylovTol", 1e-2)
    failures = compare(os.path.join(loose.out, "norms.tsv"), os.path.join(direct.out, "norms.tsv"),
                       ignore=("newtonIts",))
    assert not failures, failures
    steps = [l.split("\t") for l in loose.file("steps.tsv").splitlines()[1:]]
    assert all(s[3] == "accepted" for s in steps), steps
    newton = lambda run: int(summary_line(run, "newton iterations").split()[2])
    assert newton(loose) > newton(two_level)
    assert krylov_counts(loose.out).mean() < 0.7*krylov_counts(two_level.out).mean()


def test_the_coarse_space_cuts_the_krylov_iterations(two_level):
    one_level = run_scene(HEMISPHERE, *ARGS, *SCHWARZ, "-coarseSpace", 0)
    assert "one-level" in summary_line(one_level, "linear solver")
    assert "two-level" in summary_line(two_level, "linear solver")
    assert krylov_counts(two_level.out).sum() < 0.85*krylov_counts(one_level.out).sum()


def test_the_geneo_coarse_space_needs_fewer_krylov_iterations_than_the_rigid_motions(direct, two_level):
    """GenEO (-coarseSpace 2): per subdomain, the lowest eigenvectors of the Hooke stiffness
    on the subdomain with natural conditions on its cut, against the same on its owned
    dofs. Its span holds the rigid motions of every floating subdomain (exactly 6 zero
    eigenvalues each in 3-D; none for one on the clamped cortex, 3 for one on the midline's
    roller alone; the count this partition gives is a multiple of 6) and the softest deformations
    besides; the answer must stay the direct solver's."""
    geneo = run_scene(HEMISPHERE, *ARGS, *SCHWARZ, "-coarseSpace", 2, "-geneoModes", 20)
    assert "two-level (GenEO: 320 coarse vectors)" in summary_line(geneo, "linear solver")
    failures = compare(os.path.join(geneo.out, "norms.tsv"), os.path.join(direct.out, "norms.tsv"))
    assert not failures, failures
    line = summary_line(geneo, "coarse space")
    zero = int(line.split("kept ")[1].split(", ")[1].split()[0])
    assert zero % 6 == 0 and 6 <= zero < 6*16, line
    assert float(line.split("kept ")[1].split(",")[0]) < 1, line
    assert krylov_counts(geneo.out).sum() < 0.9*krylov_counts(two_level.out).sum()


def test_the_drug_block_in_the_coarse_space(direct, two_level, drug_coarse):
    """-coarseDrug 1 adds a unit vector per free drug dof to the rigid motions (6 per
    subdomain), so that the coarse matrix holds the drug block whole: the answer stays the
    direct solver's (2 ranks, which sum that coarse matrix from their owned rows as
    triplets: test_two_mpi_ranks_reproduce_the_serial_run)."""
    serial = drug_coarse
    line = summary_line(serial, "linear solver")
    assert "two-level (rigid motions + drug block: " in line, line
    vectors = int(line.split("drug block: ")[1].split()[0])
    rigid = int(summary_line(two_level, "linear solver").split("rigid motions: ")[1].split()[0])
    drug_dofs = int(summary_line(serial, "unknowns").split("c (P1, ")[1].split()[0])
    # every drug dof but those fixed on the catheter
    assert rigid == 6*16 and 0.9*drug_dofs < vectors - rigid < drug_dofs, line
    failures = compare(os.path.join(serial.out, "norms.tsv"), os.path.join(direct.out, "norms.tsv"))
    assert not failures, failures
    assert krylov_counts(serial.out).sum() < krylov_counts(two_level.out).sum()


def test_geneo_in_2d_on_two_ranks_reproduces_the_serial_run():
    """2-D consolidation: GenEO (3 rigid motions per floating subdomain) against the rigid
    motions alone, serially and on 2 ranks, where each rank solves its own subdomains'
    eigenproblems and the ranks then share the whole basis."""
    scene = "scenarios/bench/consolidation-2d.edp"
    args = ("-n", 16, "-linearSolver", "gmres", "-subdomains", 4, "-schwarzParts", 2)
    direct = run_scene(scene, "-n", 16)
    rigid = run_scene(scene, *args)
    serial = run_scene(scene, *args, "-coarseSpace", 2)
    parallel = run_scene(scene, *args[:-2], "-coarseSpace", 2, np=2)
    for run in (serial, parallel):
        assert "two-level (GenEO: 80 coarse vectors)" in summary_line(run, "linear solver")
        failures = compare(os.path.join(run.out, "norms.tsv"), os.path.join(direct.out, "norms.tsv"))
        assert not failures, failures
    failures = compare(os.path.join(parallel.out, "norms.tsv"), os.path.join(serial.out, "norms.tsv"), rtol=1e-9)
    assert not failures, failures
    assert krylov_counts(parallel.out).sum() == krylov_counts(serial.out).sum()
    assert krylov_counts(serial.out).sum() < 0.5*krylov_counts(rigid.out).sum()


def test_geneo_on_subdomains_too_small_for_arpack_takes_their_unit_vectors():
    """40 subdomains of a 1,419-dof mesh own about 30 free displacement dofs each, fewer than
    the Lanczos basis of 20 modes needs (60; ARPACK failed there before). Each then gives its
    unit vectors: all free displacement dofs (1,152) end up in the coarse space."""
    scene = "scenarios/bench/consolidation-2d.edp"
    direct = run_scene(scene, "-n", 12)
    tiny = run_scene(scene, "-n", 12, "-linearSolver", "gmres", "-subdomains", 40, "-coarseSpace", 2)
    assert "two-level (GenEO: 1152 coarse vectors)" in summary_line(tiny, "linear solver")
    failures = compare(os.path.join(tiny.out, "norms.tsv"), os.path.join(direct.out, "norms.tsv"))
    assert not failures, failures


def test_more_subdomains_than_elements_are_refused():
    run = run_scene("scenarios/bench/consolidation-2d.edp", "-n", 12, "-linearSolver", "gmres",
                    "-subdomains", 400, check=False)
    assert run.returncode != 0
    assert "-subdomains 400: more Schwarz subdomains than the mesh's 288 elements" in run.stdout + run.stderr
    assert not os.path.exists(run.out)


def test_two_mpi_ranks_reproduce_the_serial_run(drug_coarse):
    """Each rank assembles its part of the mesh (grown by two element layers) and solves the
    subdomains inside it; the ranks' owned rows add up to the serial residual, Jacobian
    products and preconditioner (its coarse matrix summed as triplets, here with the drug
    block in it besides the rigid motions), so the iterates agree to round-off. Rank 0
    writes the outputs."""
    parallel = run_scene(HEMISPHERE, *ARGS, *SCHWARZ[:-2], "-coarseDrug", 1, "-vtk", 1, np=2)
    failures = compare(os.path.join(parallel.out, "norms.tsv"), os.path.join(drug_coarse.out, "norms.tsv"),
                       rtol=1e-9)
    assert not failures, failures
    assert list(krylov_counts(parallel.out)) == list(krylov_counts(drug_coarse.out))
    files = os.listdir(parallel.out)
    assert {"fields.pvd", "fields-0000.vtu", "fields-0001.vtu", "summary.txt"} <= set(files)
    rank1 = os.path.join(parallel.out, "ranks", "1")
    assert os.path.exists(os.path.join(rank1, "summary.txt"))
    assert not [f for f in os.listdir(rank1) if f.endswith(".vtu")]
    # the other rank computed the same state
    np.testing.assert_allclose(read_norms(os.path.join(rank1, "norms.tsv"))["pIMax"], parallel.norms["pIMax"],
                               rtol=1e-12)
    # each rank integrated only its part, grown by two element layers (a large share on
    # this coarse mesh); together more than the whole
    share = lambda text: float(next(l for l in text.splitlines() if l.startswith("assembly region")).split(":")[1].split("%")[0])
    shares = [share(parallel.file("summary.txt")), share(open(os.path.join(rank1, "summary.txt")).read())]
    assert all(40 < s < 90 for s in shares) and sum(shares) > 100, shares


def test_a_failing_rank_stops_the_whole_mpi_run(tmp_path):
    """Rank 1 alone finds no checkpoint to resume from and exits, while rank 0 resumes and
    steps on to t = 4 s; the job must end with an error at once instead of leaving rank 0
    waiting in a collective (it did before the launcher's shim skipped MPI_Finalize after
    a failure)."""
    scene = "scenarios/bench/consolidation-2d.edp"
    args = ["-n", 12, "-linearSolver", "gmres", "-subdomains", 4]
    out = str(tmp_path / "run")
    run_scene(scene, *args, "-tEnd", 2, out=out, np=2)
    os.remove(os.path.join(out, "ranks", "1", "checkpoint.txt"))
    started = time.time()
    failed = run_scene(scene, *args, "-tEnd", 4, "-restart", 1, out=out, np=2, check=False, timeout=300)
    assert "no checkpoint" in failed.stdout + failed.stderr
    assert failed.returncode != 0
    assert time.time() - started < 120


def test_a_direct_solver_on_several_ranks_is_refused():
    """Each rank holds only its rows of the Jacobian: a direct solve there would be wrong."""
    run = run_scene(HEMISPHERE, *ARGS, "-linearSolver", "mumps", np=2, check=False)
    assert run.returncode != 0
    assert "must be gmres (or auto)" in run.stdout + run.stderr
    assert not os.path.exists(run.out)


@pytest.mark.parametrize("option, value, message", [
    ("-linearSolver", "cg", "-linearSolver must be auto, umfpack, mumps or gmres"),
    ("-krylovTol", 0, "-krylovTol must lie in (0, 1)"),
    ("-subdomains", -2, "-subdomains must be >= 0"),
    ("-overlap", 0, "-overlap must be >= 1"),
    ("-coarseSpace", 3, "-coarseSpace must be 0, 1 or 2"),
    ("-geneoModes", 0, "-geneoModes must be >= 1"),
    ("-coarseDrug", 2, "-coarseDrug must be 0 or 1"),
    ("-schwarzParts", -1, "-schwarzParts must be >= 0"),
    ("-residualForm", "fast", "-residualForm must be optimized, matrix, varf or readable"),
    ("-localFactors", "half", "-localFactors must be single or double"),
    ("-linearOperator", "kept", "-linearOperator must be auto, held or folded"),
])
def test_bad_solver_options_are_refused(option, value, message):
    run = run_scene(HEMISPHERE, *ARGS, option, value, check=False)
    assert run.returncode != 0
    assert message in run.stdout + run.stderr
    assert not os.path.exists(run.out)


def mumps_cases(*args, check=True):
    """Run tests/ff/mumps-options.edp; returns the run and {options: (error, factor MB, MB after)}."""
    run = run_scene("tests/ff/mumps-options.edp", "-n", 10, *args, check=check)
    cases = {}
    for line in run.stdout.splitlines():
        w = line.split()
        if w and w[0] == "case":
            cases[w[1]] = (float(w[3]), float(w[5]), float(w[7]))
    return run, cases


@pytest.mark.parametrize("held", [0, 1])
def test_the_mumps_plugin_solves_in_double_and_single_precision(held):
    """freefem/solvers/ced_mumps.cpp against UMFPACK on a 3-D P2 Poisson problem: double is
    exact to round-off, single to float accuracy with half the factor memory; held
    factorizations survive their matrix and are released by cedFree."""
    _, cases = mumps_cases("-options", "precision=double;precision=single;ordering=metis", "-held", held)
    double, single, metis = cases["precision=double"], cases["precision=single"], cases["ordering=metis"]
    assert double[0] < 1e-12 and metis[0] < 1e-12
    assert 1e-9 < single[0] < 1e-4          # really single precision, still accurate
    assert 0.4 < single[1]/double[1] < 0.6
    if held:
        assert all(after == 0 for _, _, after in cases.values())


def test_the_mumps_plugin_factorizes_a_submatrix_from_the_rows_of_the_whole():
    """cedFactorizeRows(A, I) (what the Schwarz subdomains use) against UMFPACK on A(I, I):
    two thirds of the dofs, listed backwards, so the local numbering is not the global order.
    The whole matrix is stored out of row order; the plugin sorts it into rows in place
    (compressRows), after which it must still be the same matrix."""
    run, cases = mumps_cases("-options", "precision=double;precision=single", "-held", 1, "-rows", 1)
    assert cases["precision=double"][0] < 1e-12
    assert 1e-9 < cases["precision=single"][0] < 1e-4
    assert all(after == 0 for _, _, after in cases.values())
    changes = [float(l.split()[-1]) for l in run.stdout.splitlines() if l.startswith("product change")]
    assert len(changes) == 2 and max(changes) < 1e-13, changes


def test_the_mumps_plugin_hands_a_kept_pivot_order_back_under_its_name():
    """reuse=<name> (each Schwarz subdomain's name): the second analysis under a name is given
    the first one's pivot order and still factorizes exactly; another name computes its own."""
    run, cases = mumps_cases("-options", "precision=single,reuse=a;precision=double,reuse=a", "-held", 1, "-rows", 1)
    assert cases["precision=double,reuse=a"][0] < 1e-12 and cases["precision=single,reuse=a"][0] < 1e-4
    assert "orderings reused 1" in run.stdout
    run, _ = mumps_cases("-options", "precision=double,reuse=a;precision=double,reuse=b", "-held", 1, "-rows", 1)
    assert "orderings reused 0" in run.stdout


@pytest.mark.parametrize("args, message", [
    (("-options", "precision=half"), "CEDMUMPS: unknown option 'precision=half'"),
    (("-options", "reuse="), "CEDMUMPS: unknown option 'reuse='"),
    (("-options", "precision=single", "-held", 1, "-badHandle", 1), "cedSolve: no factorization with this handle"),
    (("-options", "precision=double", "-held", 1, "-rows", 2), "cedFactorizeRows: index 9261 (entry 3087) is outside the matrix's rows 0..9260"),
])
def test_the_mumps_plugin_refuses_bad_options_and_handles(args, message):
    run, _ = mumps_cases(*args, check=False)
    assert run.returncode != 0
    assert message in run.stdout + run.stderr


def test_a_matrix_refilled_and_added_to_in_place_equals_one_built_afresh():
    """What newton.idp's kept Jacobian relies on (tests/ff/matrix-in-place.edp): a factorized
    matrix assembled again keeps its pattern with its values reset, += inserts the entries it
    lacks, and the direct solver factorizes them (they change the solution)."""
    run = run_scene("tests/ff/matrix-in-place.edp")
    checks = {w[1]: float(w[2]) for w in (l.split() for l in run.stdout.splitlines()) if w and w[0] == "check"}
    assert checks["entries"] == 0 and checks["inserted"] == 3
    assert checks["difference"] == 0
    assert checks["inserted-solution"] == 0 and checks["inserted-effect"] > 1e-3


def test_gmres_and_both_direct_solvers_agree_in_2d():
    """The consolidation benchmark (plane strain; the coarse space has 2 translations and a
    rotation per subdomain): GMRES, MUMPS (the default, also in 2-D) and UMFPACK give the
    same norms."""
    scene, args = "scenarios/bench/consolidation-2d.edp", ("-n", 16, "-tEnd", 2)
    direct = run_scene(scene, *args)
    assert "mumps (direct)" in summary_line(direct, "linear solver")
    umfpack = run_scene(scene, *args, "-linearSolver", "umfpack")
    assert "umfpack (direct)" in summary_line(umfpack, "linear solver")
    iterative = run_scene(scene, *args, "-linearSolver", "gmres", "-subdomains", 6)
    assert "6 subdomains, overlap 1, two-level" in summary_line(iterative, "linear solver")
    for other in (umfpack, iterative):
        failures = compare(os.path.join(other.out, "norms.tsv"), os.path.join(direct.out, "norms.tsv"))
        assert not failures, failures


def test_the_schwarz_study_report_pairs_the_coarse_spaces_rows_and_the_speed_up():
    row = lambda k, c, mean, solve: dict(geometry="g", subdomains=k, coarse=c, dofs=100, local_dofs="1.5",
                                         krylov_mean=mean, krylov_max=int(2*mean), solve=solve)
    rows = [row(8, 1, 9.0, 2.0), row(4, 0, 10.0, 1.0), row(8, 0, 12.0, 3.0), row(4, 1, 8.0, 1.5),
            row(8, 2, 7.0, 2.5), row(8, 3, 6.0, 2.2)]
    speed = [dict(np=2, wall=50.0, assembly=10.0, solve=30.0, peak_mb=900.0, measured="2026-12-15 01:16"),
             dict(np=1, wall=80.0, assembly=10.0, solve=60.0, peak_mb=1500.0)]
    text = report(rows, speed)
    assert "measured: 1 rank(s) undated (an older cache), 2 rank(s) 2026-12-15 01:16" in text
    lines = [l for l in text.splitlines() if l.startswith("| g |")]
    # (no GenEO runs for 4 subdomains: dashes)
    assert lines == ["| g | 100 | 4 | 1.5 | 10.0 / 20 | 8.0 / 16 | - | - | 1.0 / 1.5 / - / - |",
                     "| g | 100 | 8 | 1.5 | 12.0 / 24 | 9.0 / 18 | 7.0 / 14 | 6.0 / 12 | 3.0 / 2.0 / 2.5 / 2.2 |"]
    assert "| GenEO + drug block mean / max | linear solves one-level / rigid motions / GenEO / GenEO + drug block [s] |" in text
    assert "speed-up on 2 ranks: 1.60 (whole run), 2.00 (linear solves)" in text
    assert "# The step length" not in text        # no GenEO rows of the coarse mesh: no such table


def test_the_schwarz_study_report_compares_the_step_lengths():
    row = lambda k, dt, mean: dict(geometry="hemisphere-coarse", subdomains=k, coarse=2, dofs=100,
                                   local_dofs="1.5", krylov_mean=mean, krylov_max=int(2*mean), solve=1.0,
                                   **({} if dt == 600 else dict(dt=dt)))
    rows = [row(32, 6000, 14.0), row(4, 600, 6.0), row(32, 600, 9.0), row(4, 6000, 7.0), row(4, 60, 5.0),
            row(32, 60, 7.5), dict(row(4, 600, 6.0), coarse=1), row(64, 600, 10.0)]
    text = report(rows, [])
    # the main table holds the 10-minute steps only
    assert [l for l in text.splitlines() if l.startswith("| hemisphere-coarse |")] == [
        "| hemisphere-coarse | 100 | 4 | 1.5 | - | 6.0 / 12 | 6.0 / 12 | - | - / 1.0 / 1.0 / - |",
        "| hemisphere-coarse | 100 | 32 | 1.5 | - | - | 9.0 / 18 | - | - / - / 1.0 / - |",
        "| hemisphere-coarse | 100 | 64 | 1.5 | - | - | 10.0 / 20 | - | - / - / 1.0 / - |"]
    # (64 subdomains ran at 10-minute steps only: the step table keeps to the counts swept)
    table = text.split("# The step length: GenEO on hemisphere-coarse, 4 against 32 subdomains")[1]
    assert [l for l in table.splitlines() if l.startswith("| ") and l[2].isdigit()] == [
        "| 60 | 5.0 / 10 | 7.5 / 15 | 1.50 |", "| 600 | 6.0 / 12 | 9.0 / 18 | 1.50 |",
        "| 6000 | 7.0 / 14 | 14.0 / 28 | 2.00 |"]


def descendants(pid):
    """The processes below pid: Open MPI starts each rank in a process group of its own, so that
    killing mpirun's group leaves the ranks running (they would finish the run)."""
    children = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def gone(pid):
    """pid has ended (a zombie has: it holds no files, so no lock)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def kill_job(proc):
    """SIGKILL to mpirun and every rank, as a scheduler kills a job; returns once all are gone."""
    ranks = descendants(proc.pid)
    for pid in ranks:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    deadline = time.time() + 60
    while not all(gone(pid) for pid in ranks):
        assert time.time() < deadline, f"ranks {ranks} outlived SIGKILL by a minute"
        time.sleep(0.05)


def test_a_killed_mpi_run_resumes_on_both_ranks(tmp_path):
    """Each rank checkpoints into its own folder (rank 0 into -out, rank 1 into -out/ranks/1);
    a run killed mid-way resumes on both and ends with the uninterrupted run's norms."""
    scene = "scenarios/bench/consolidation-2d.edp"
    args = ["-n", 16, "-linearSolver", "gmres", "-subdomains", 4, "-checkpointInterval", 0, "-jacobianReuse", 0]
    whole = run_scene(scene, *args, np=2)
    killed = str(tmp_path / "killed")
    proc = subprocess.Popen(["tools/ff-mpirun.sh", "2", scene, *map(str, args), "-out", killed], cwd=ROOT,
                            env=freefem_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    rank_folders = [killed, os.path.join(killed, "ranks", "1")]
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None and min(map(checkpoint_step, rank_folders)) < 8:
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be killed at step 8"
    kill_job(proc)
    steps = [checkpoint_step(folder) for folder in rank_folders]
    with open(os.path.join(whole.out, "steps.tsv")) as f:
        total = sum("\taccepted" in line for line in f)
    assert max(steps) < total, f"the killed run went on to its end ({total} steps): checkpoints at {steps}"
    resumed = run_scene(scene, *args, "-restart", 1, out=killed, np=2)
    assert "resumed from" in resumed.stdout
    failures = compare(os.path.join(killed, "norms.tsv"), os.path.join(whole.out, "norms.tsv"), rtol=1e-12)
    assert not failures, failures
