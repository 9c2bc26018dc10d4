"""The first steps of a run are error-controlled like every other: the steps without a history
of previous states (from t = 0, and from t = 0+ after the instantaneous step) measure their
local error by step doubling, so a huge -dt0 is cut down instead of running a scene
unchecked; no log shows a time error that was not measured; a non-finite -dt0 is refused;
a run stopped by -dtMin says so; a run resumed from a checkpoint taken among these steps
ends exactly as the uninterrupted run."""
import math
import os
import subprocess

import pytest

from postprocess.results import read_table
from tests.meshes import square_mesh, write_medit_2d
from tests.resume import assert_same_logs, kill_after_checkpoint
from tools.ffrun import ROOT, freefem_env, read_norms, run_scene

SLICE = "scenarios/brain-slice-2d.edp"
SQUARE = "tests/scenes/square.edp"
FIRST_HOUR = ("-geometry", "brain-slice-coarse", "-tEnd", 3600, "-snapshots", 3600)


def relative_error(value, reference):
    return abs(value / reference - 1.0)


@pytest.fixture(scope="module")
def huge_first_step():
    """The coarse slice's first hour with a first step of the whole hour."""
    return run_scene(SLICE, *FIRST_HOUR, "-dt0", 3600)


def test_a_huge_first_step_is_cut_and_the_first_hour_matches_a_tight_reference(huge_first_step):
    """Unchecked, the one-hour first step left pI 8 % and V_d50 18 % off at 1 h."""
    reference = run_scene(SLICE, *FIRST_HOUR, "-dtTol", 2e-3)
    for name in ("pIInfusion", "Vd50", "Vd10"):
        value, expected = huge_first_step.norms[name][-1], reference.norms[name][-1]
        assert relative_error(value, expected) < 0.02, (name, value, expected)
    steps = read_table(os.path.join(huge_first_step.out, "steps.tsv"))
    first_real_step = steps["step"] == 2   # (step 1 is the instantaneous step of -dtStart)
    assert steps["dt"][first_real_step][0] == pytest.approx(3600, rel=1e-6)
    assert steps["status"][first_real_step][0].startswith("rejected: local time error")
    assert steps["status"][first_real_step][-1] == "accepted"


def test_every_accepted_adaptive_step_shows_a_measured_time_error(huge_first_step):
    """Steps 2 and 3 (from t = 0+, no history) printed 'time error 0'; the instantaneous
    step of -dtStart, whose error is not controlled, says so instead of printing 0."""
    steps = read_table(os.path.join(huge_first_step.out, "steps.tsv"))
    accepted = steps["status"] == "accepted"
    errors = steps["timeError"][accepted].astype(float)
    assert math.isnan(errors[0]), errors[:3]
    assert all(math.isfinite(e) and 0 < e <= 2e-2 for e in errors[1:]), errors[:5]   # (2 dtTol)
    progress = [l for l in huge_first_step.stdout.splitlines() if l.startswith("step ")]
    assert len(progress) == accepted.sum()
    assert " time error n/a (the instantaneous step of -dtStart)" in progress[0], progress[0]
    assert all("(step doubling)" in l for l in progress[1:3]), progress[1:3]
    assert not any(" time error 0 " in l or "n/a" in l for l in progress[1:]), progress[1:4]


def test_a_rejection_whose_error_did_not_fall_halves_log_dt_toward_the_last_step(huge_first_step):
    """Right after the instantaneous step the relative error grew as dt fell (from 3600 s:
    0.12 at 177 s, 0.14 at 46 s, 0.15 at 0.2 s), and the controller's cuts of at most 5x took
    7 to 9 rejections of three solves each; where the error did not fall since the step's
    last rejection, the next try is at most sqrt(dt dtPrev), and never below dtPrev."""
    steps = read_table(os.path.join(huge_first_step.out, "steps.tsv"))
    dt_prev = steps["dt"][steps["step"] == 1][0]   # the instantaneous step
    second = steps["step"] == 2
    dts, errors, status = steps["dt"][second], steps["timeError"][second], steps["status"][second]
    by_error = [st.startswith("rejected: local time error") for st in status]
    jumps = 0
    for k in range(1, len(dts) - 1):
        if by_error[k - 1] and by_error[k] and errors[k] >= errors[k - 1]:
            assert dt_prev < dts[k + 1] <= math.sqrt(dts[k] * dt_prev) * (1 + 1e-9), (k, dts, errors)
            jumps += 1
        elif by_error[k]:
            assert dts[k + 1] >= 0.2 * dts[k] * (1 - 1e-9), (k, dts, errors)   # the factor's cut
    assert jumps >= 1, (dts, errors)
    assert status[-1] == "accepted" and len(dts) <= 8, (dts, status)


def test_a_fixed_step_run_says_its_time_error_is_not_measured():
    run = run_scene(SLICE, "-geometry", "brain-slice-coarse", "-tEnd", 600, "-snapshots", 600,
                    "-dtControl", "fixed", "-dt0", 300)
    progress = [l for l in run.stdout.splitlines() if l.startswith("step ")]
    assert progress and all(" time error n/a " in l for l in progress), progress
    steps = read_table(os.path.join(run.out, "steps.tsv"))
    assert all(math.isnan(float(e)) for e in steps["timeError"]), steps["timeError"]


@pytest.mark.parametrize("args", [("-dt0", "1e400"), ("-dt0", "1e400", "-dtMax", "1e400"),
                                  ("-dt0", "-1e400")])
def test_an_infinite_first_step_is_refused(args):
    """FreeFEM reads 1e400 as inf; with -dtMax inf too, such a run went on with one step."""
    run = run_scene(SLICE, *FIRST_HOUR, *args, check=False)
    assert run.returncode == 2, run.stdout[-2000:]
    assert "-dt0" in run.stderr and "not a finite number" in run.stderr, run.stderr
    assert not os.path.exists(run.out)


def test_a_run_stopped_by_dtMin_says_so():
    """The forced failure of step 2 asks for dt0/4 = 15 s, below -dtMin 50 s: one failure, and
    the message said 'failed 1 times' as if the retries had run out."""
    run = run_scene(SLICE, *FIRST_HOUR, "-dt0", 60, "-dtMin", 50, "-forceNewtonFailure", 2, check=False)
    assert run.returncode == 2
    assert "would be below -dtMin 50 s" in run.stderr and "the next try, dt = 15 s" in run.stderr, run.stderr
    assert "failed 1 times" not in run.stderr, run.stderr


def _start(mesh, out, *extra):
    cmd = ["FreeFem++", "-nw", "-ns", "-v", "0", SQUARE, "-DwithDeformation=1", "-mesh", mesh, "-tEnd", 60,
           "-snapshots", 30, "-checkpointInterval", 0, "-out", out, *extra]
    return subprocess.Popen([str(c) for c in cmd], cwd=ROOT, env=freefem_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_a_run_resumed_among_the_step_doubling_steps_ends_as_the_whole_run(tmp_path):
    """Killed after its first step (the instantaneous one; the next is cut down by rejections of
    the step-doubling estimate), the resumed run writes the same logs as the whole run.
    (On the small square, whose runs repeat to the last bit; the slice's do not.)"""
    mesh = str(tmp_path / "square.mesh")
    write_medit_2d(mesh, *square_mesh(16))
    whole = str(tmp_path / "whole")
    proc = _start(mesh, whole)
    assert proc.wait(timeout=900) == 0, proc.stderr.read()
    killed = str(tmp_path / "killed")
    reached = kill_after_checkpoint(_start(mesh, killed), killed, 1)
    assert 1 <= reached <= 2, f"killed after step {reached}: not among the steps without history"
    resumed = _start(mesh, killed, "-restart", 1)
    stdout, stderr = resumed.communicate(timeout=900)
    assert resumed.returncode == 0, stderr
    assert "resumed from" in stdout
    assert_same_logs(whole, killed)
    assert read_norms(os.path.join(killed, "norms.tsv"))["t"][-1] == 60


def test_the_slices_first_controlled_step_is_taken_at_its_first_try():
    """The scene's -dt0 is twice the instantaneous step: its first controlled step is
    accepted as tried (from 60 s it was rejected five times, three solves each, a quarter of
    the 3-day coarse run's Newton iterations)."""
    run = run_scene(SLICE, "-geometry", "brain-slice-coarse", "-tEnd", 10, "-snapshots", 10, "-vtk", 0)
    steps = read_table(os.path.join(run.out, "steps.tsv"))
    second = steps["step"] == 2
    assert list(steps["status"][second]) == ["accepted"], list(steps["status"][second])
    assert steps["dt"][second][0] == pytest.approx(2e-3, rel=1e-9)
