"""The second-order time scheme (-timeScheme bdf2, freefem/timescheme.idp) against implicit Euler.

Order 2 at fixed steps on Terzaghi's consolidation (Euler's order 1 as the control that the
measurement tells the schemes apart), the controller's error against its tolerance, the exact
Jacobian of a BDF2 step, a bounded and balanced drug, and a resume among BDF2 steps that ends
as the uninterrupted run.
"""
import os
import re
import subprocess

import numpy as np
import pytest

from postprocess.results import read_summary
from tests.meshes import square_mesh, write_medit_2d
from tests.resume import assert_same_logs, kill_after_checkpoint
from tools.ffrun import ROOT, freefem_env, observed_orders, read_norms, run_scene

TERZAGHI = "scenarios/verify/terzaghi.edp"
LINE_SOURCE = "scenarios/verify/line-source-2d.edp"
JACOBIAN = "scenarios/verify/jacobian-check.edp"
SQUARE = "tests/scenes/square.edp"
SLICE = "scenarios/brain-slice-2d.edp"
TERZAGHI_TIME = 1058.0   # H^2/cv of the default column [s] (the scene prints it)
STEPS = (40, 80, 160)


def _terzaghi_fixed(scheme, steps):
    """Terzaghi on a 20-element column with `steps` fixed steps over H^2/cv; outputs at
    Tv = 0.2, 0.5 and 1."""
    return run_scene(TERZAGHI, "-newtonLog", 0, "-dtControl", "fixed", "-dt0", TERZAGHI_TIME / steps,
                     "-dtMax", TERZAGHI_TIME, "-timeScheme", scheme, "-nz", 20, "-tolP", 1, "-tolS", 1,
                     "-snapshots", f"{0.2 * TERZAGHI_TIME},{0.5 * TERZAGHI_TIME}").norms


@pytest.fixture(scope="module")
def terzaghi_fixed_steps():
    """Both schemes at 40, 80, 160 steps, and a BDF2 reference at 1280 steps (its error is
    64x below the 160-step run's): self-convergence, so that the spatial error cancels."""
    runs = {(s, n): _terzaghi_fixed(s, n) for s in ("euler", "bdf2") for n in STEPS}
    runs["reference"] = _terzaghi_fixed("bdf2", 1280)
    return runs


@pytest.mark.parametrize("scheme, order", [("bdf2", 2.0), ("euler", 1.0)])
@pytest.mark.parametrize("column", ["uMax", "pIL2"])
def test_the_scheme_converges_with_its_order_at_fixed_steps(terzaghi_fixed_steps, scheme, order, column):
    ref = terzaghi_fixed_steps["reference"]
    for k in (1, 2, 3):   # Tv = 0.2, 0.5, 1
        errors = [abs(terzaghi_fixed_steps[(scheme, n)][column][k] - ref[column][k]) for n in STEPS]
        orders = observed_orders([1 / n for n in STEPS], errors)
        assert np.all(np.abs(orders - order) < 0.2), f"{column} at Tv {ref['Tv'][k]:.2f}: errors {errors}, orders {orders}"


def _terzaghi_adaptive(scheme, tol):
    return run_scene(TERZAGHI, "-newtonLog", 0, "-timeScheme", scheme, "-dtTol", tol, "-dtMax", TERZAGHI_TIME,
                     "-nz", 20, "-tolP", 1, "-tolS", 1).norms


def test_bdf2_error_follows_its_tolerance_and_beats_euler_at_the_same_tolerance():
    """Adaptive steps against a tight BDF2 run on the same column (self-convergence): a local
    error tol per step gives a global error ~ tol^(p/(p+1)) once past the first steps
    (implicit Euler's, measured by step doubling); for a 64x tighter tolerance BDF2's
    settlement error at Tv >= 0.2 must fall at least 5x (tol^0.39; 2/3 would be 16x), and at
    either tolerance BDF2 is at least 3x more accurate than Euler with fewer steps."""
    ref = _terzaghi_adaptive("bdf2", 1e-6)
    errors, steps = {}, {}
    for scheme in ("bdf2", "euler"):
        for tol in (8e-3, 1.25e-4):
            n = _terzaghi_adaptive(scheme, tol)
            late = ref["Tv"] >= 0.2 - 1e-6
            errors[scheme, tol] = np.abs(n["uMax"][late] - ref["uMax"][late]).max() / ref["uMax"][-1]
            steps[scheme, tol] = n["step"][-1]
    ratio = errors["bdf2", 8e-3] / errors["bdf2", 1.25e-4]
    assert ratio > 5, f"BDF2 settlement errors {errors}: ratio {ratio:.3g} for a 64x tighter tolerance"
    for tol in (8e-3, 1.25e-4):
        assert errors["bdf2", tol] < errors["euler", tol] / 3, errors
        assert steps["bdf2", tol] < steps["euler", tol], steps


def test_bdf2_is_second_order_in_time_on_the_manufactured_solution():
    """The coupled u-pI-c manufactured solution smooth in time with fields inside the FE spaces
    (scenarios/verify/mms.edp -DmmsTime=1): the error is the time scheme's; BDF2's falls as
    dt^2 in every field (implicit Euler's as dt: tests/test_verification.py)."""
    res = [run_scene("scenarios/verify/mms.edp", "-n", 4, "-newtonLog", 0, "-dt0", dt, "-timeScheme", "bdf2",
                     defines={"mmsTime": 1}).result("mms-result") for dt in (0.1, 0.05, 0.025)]
    for name in ("uL2", "pIL2", "cL2"):
        orders = observed_orders([r["dt"] for r in res], [r[name] for r in res])
        assert np.all(np.abs(orders - 2) < 0.2), f"time orders of {name}: {orders}"


@pytest.mark.parametrize("dimension", [2, 3])
def test_the_jacobian_of_a_bdf2_step_matches_finite_differences(dimension):
    run = run_scene(JACOBIAN, "-timeScheme", "bdf2", defines={"dimension": dimension})
    assert "BDF2 step, dtStorage" in run.stdout
    assert "all blocks agree" in run.stdout


def _line_source(scheme, tol):
    return run_scene(LINE_SOURCE, "-newtonLog", 0, "-tEnd", 3600, "-snapshots", 1800, "-timeScheme", scheme,
                     "-dtTol", tol, "-hCath", 2e-4, "-hFront", 4e-3, "-hFar", 6e-3,
                     "-tolFront", 1, "-tolPressure", 1, "-tolMass", 1).norms


@pytest.fixture(scope="module")
def line_source_runs():
    """The line source (rigid, FCT) for 1 h on a coarser mesh: BDF2 at dtTol 2e-3, Euler at
    1e-2 and 2e-3."""
    return {"bdf2": _line_source("bdf2", 2e-3), "euler loose": _line_source("euler", 1e-2),
            "euler": _line_source("euler", 2e-3)}


def test_bdf2_keeps_the_drug_bounded_and_its_balance_closed(line_source_runs):
    """c within [0, c0] to 1e-3 relative; stored + out = infused to round-off; the bounds of
    the extrapolated history move drug between neighbours, and the little that finds no room
    (counted in cBounded) is below 1e-6 of the infused drug."""
    n = line_source_runs["bdf2"]
    c0 = 3.7
    assert n["cMin"].min() > -1e-3 * c0 and n["cMax"].max() < (1 + 1e-3) * c0, (n["cMin"], n["cMax"])
    infused = -n["cOut_catheter"][-1]
    assert abs(n["cBalance"][-1]) < 1e-10 * infused
    assert abs(n["cBounded"][-1]) < 1e-6 * infused, n["cBounded"]


def test_euler_converges_to_the_bdf2_answer(line_source_runs):
    """Implicit Euler's answers approach BDF2's as its tolerance tightens, at its own rate
    (global error ~ dtTol^(1/2): 5x tighter, 2.2x closer), and are within 3 % at dtTol 2e-3:
    the schemes solve the same problem, BDF2 with the smaller error."""
    bdf2, loose, tight = line_source_runs["bdf2"], line_source_runs["euler loose"], line_source_runs["euler"]
    for column in ("rFront", "Vd10", "Vd50", "cMass", "cL2"):
        far = np.abs(loose[column][1:] - bdf2[column][1:]) / bdf2[column][1:]
        near = np.abs(tight[column][1:] - bdf2[column][1:]) / bdf2[column][1:]
        assert np.all(near < 0.03), (column, near)
        assert np.all((near < 0.6 * far) | (near < 1e-3)), (column, far, near)
    np.testing.assert_allclose(bdf2["pICatheter"], tight["pICatheter"], rtol=1e-4)


def _start(mesh, out, *extra):
    cmd = ["FreeFem++", "-nw", "-ns", "-v", "0", SQUARE, "-DwithDeformation=1", "-mesh", mesh, "-tEnd", 3600,
           "-snapshots", 1800, "-dt0", 60, "-checkpointInterval", 0, "-timeScheme", "bdf2", "-out", out, *extra]
    return subprocess.Popen([str(c) for c in cmd], cwd=ROOT, env=freefem_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_a_run_resumed_among_bdf2_steps_ends_as_the_whole_run(tmp_path):
    """Killed after a BDF2 step whose error came from the four last states, the resumed run
    (history Uprev, Uprev2, dtPrev2 and the outflow recursion from the checkpoint) writes the
    same logs and norms as the whole run, to the last bit."""
    mesh = str(tmp_path / "square.mesh")
    write_medit_2d(mesh, *square_mesh(12))
    whole = str(tmp_path / "whole")
    proc = _start(mesh, whole)
    assert proc.wait(timeout=900) == 0, proc.stderr.read()
    steps = [l.split("\t") for l in open(os.path.join(whole, "steps.tsv")).read().splitlines()[1:]]
    assert len([s for s in steps if s[3] == "accepted"]) >= 10
    killed = str(tmp_path / "killed")
    reached = kill_after_checkpoint(_start(mesh, killed), killed, 6)
    resumed = _start(mesh, killed, "-restart", 1)
    stdout, stderr = resumed.communicate(timeout=900)
    assert resumed.returncode == 0, stderr
    assert "resumed from" in stdout and reached < len(steps)
    assert_same_logs(whole, killed)
    assert read_norms(os.path.join(killed, "norms.tsv"))["t"][-1] == 3600


@pytest.mark.parametrize("value", ["crank", "BDF2", ""])
def test_an_unknown_time_scheme_is_refused_by_name(value):
    run = run_scene(TERZAGHI, "-timeScheme", value, check=False)
    assert run.returncode == 2, run.stdout[-2000:]
    assert "-timeScheme must be 'euler' or 'bdf2'" in run.stderr, run.stderr
    assert not os.path.exists(run.out)


def test_the_default_slice_settings_are_within_one_percent_in_time():
    """The scene's own time settings (scheme, tolerance, norm) on the coarse slice for 3 days
    against the same scheme at an 8x tighter tolerance: V_d (10 % and 50 %), the catheter
    pressure and max |u| within 1 %. With the global error ~ dtTol^(p/(p+1)) the tight run
    keeps 8^(-2/3) = 1/4 of the default's error with BDF2 (1/2.8 with Euler), so the default's
    error is at most 4/3 (1.55) times the distance between the two: that distance must stay
    below 0.75 % (0.65 %)."""
    default = run_scene(SLICE, "-geometry", "brain-slice-coarse", "-vtk", 0)
    scheme = read_summary(default.out)["time scheme"].split()[0]
    tol = float(re.search(r"dtTol ([-+\d.eE]+)", read_summary(default.out)["time scheme"]).group(1))
    tight = run_scene(SLICE, "-geometry", "brain-slice-coarse", "-vtk", 0, "-dtTol", tol / 8, "-timeScheme", scheme)
    limit = 0.0075 if scheme == "bdf2" else 0.0065
    for column in ("Vd10", "Vd50", "pIInfusion", "uMax"):
        distance = abs(default.norms[column][-1] - tight.norms[column][-1]) / abs(tight.norms[column][-1])
        assert distance < limit, f"{scheme} at dtTol {tol}: {column} {100 * distance:.3g} % from dtTol {tol / 8}"


RING = "scenarios/studies/accuracy-ring.edp"
RING_TIMES = (450, 900)   # its output times [s]
RING_COARSE = ("-hCath", 4e-4, "-hFront", 1.2e-2, "-hFar", 2.4e-2, "-tEnd", RING_TIMES[-1], "-snapshots", RING_TIMES[0],
               "-vtk", 0)


def _growths(out):
    """dt_n+1/dt_n of the accepted steps of a run's steps.tsv, leaving out the
    instantaneous first step and the steps that land on an output time or follow one."""
    with open(os.path.join(out, "steps.tsv")) as f:
        rows = [line.rstrip("\n").split("\t") for line in f][1:]
    t, dt = np.array([[float(r[1]), float(r[2])] for r in rows if r[3] == "accepted"]).T
    landing = np.isin(np.round(t, 6), RING_TIMES)
    keep = ~landing[2:] & ~landing[1:-1]
    return (dt[2:] / dt[1:-1])[keep]


def _factorizations(out):
    return int(re.search(r"\((\d+) Jacobian factorizations\)", read_summary(out)["newton iterations"]).group(1))


def test_dthold_keeps_small_growths_back_and_saves_factorizations():
    """-dtHold 2: the controller never grows a step by less than 2x (it keeps the length), so
    that equal steps reuse the factorized Jacobian: fewer factorizations than the same
    tolerance without the hold, and the same answer within the tolerance's accuracy."""
    free = run_scene(RING, *RING_COARSE)
    held = run_scene(RING, *RING_COARSE, "-dtHold", 2)
    ratio = _growths(held.out)
    assert ((ratio <= 1 + 1e-6) | (ratio >= 2 - 1e-6)).all(), ratio    # (steps.tsv holds 9 digits)
    assert (ratio >= 2 - 1e-6).any()     # it does grow
    growth_free = _growths(free.out)
    assert ((growth_free > 1 + 1e-6) & (growth_free < 2 - 1e-6)).any()   # the control: small growths happen
    assert _factorizations(held.out) < _factorizations(free.out)
    for column in ("pIInfusion", "Vd10", "Vd50"):
        a, b = free.norms[column][-1], held.norms[column][-1]
        assert abs(b / a - 1) < 0.01, (column, a, b)


@pytest.mark.parametrize("value", ["0.5", "3"])
def test_dthold_outside_one_to_dtgrowth_is_refused(value):
    run = run_scene(RING, *RING_COARSE, "-dtHold", value, check=False)
    assert run.returncode == 2 and "-dtHold must lie in [1, dtGrowth]" in run.stdout + run.stderr
