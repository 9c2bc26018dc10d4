"""Long runs lose nothing: a failed Newton step is retried smaller and the run ends
where an undisturbed run ends; a run killed mid-way resumes from its last checkpoint and ends
with exactly the norms, step log and Newton log of an uninterrupted run."""
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from postprocess.results import run_costs
from tools.ffrun import ROOT, freefem_env, read_norms, run_scene
from tests.meshes import square_mesh_file

SCENE = "tests/scenes/square.edp"
DEFORMING = {"withDeformation": 1}


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    return square_mesh_file(tmp_path_factory, 8)


def steps_table(run_or_dir):
    path = os.path.join(getattr(run_or_dir, "out", run_or_dir), "steps.tsv")
    with open(path) as f:
        header = f.readline().rstrip("\n").split("\t")
        return [dict(zip(header, line.rstrip("\n").split("\t"))) for line in f]


def test_a_forced_newton_failure_is_retried_smaller_and_changes_nothing(mesh_file):
    args = ("-mesh", mesh_file, "-tEnd", 3600, "-dt0", 300, "-dtMax", 600, "-snapshots", 1800)
    plain = run_scene(SCENE, *args, defines=DEFORMING)
    # (steps past the first ones, whose own error control may reject the shorter retry too)
    forced = run_scene(SCENE, *args, "-forceNewtonFailure", "4,7", defines=DEFORMING)
    rows = steps_table(forced)
    failed = [k for k, r in enumerate(rows) if r["status"].startswith("rejected: forced failure")]
    assert [int(rows[k]["step"]) for k in failed] == [4, 7]
    for k in failed:   # the retry is the same step, a quarter as long, and accepted
        retry = rows[k + 1]
        assert retry["step"] == rows[k]["step"] and retry["status"] == "accepted"
        assert float(retry["dt"]) == pytest.approx(0.25 * float(rows[k]["dt"]), rel=1e-6)
    summary = forced.file("summary.txt")
    assert "status             completed" in summary
    assert int(summary.split(" rejected")[0].split()[-1]) >= 2
    # the same answer at the snapshots, to the accuracy of the step-size control (dtTol 1e-2)
    for name in ("pIInfusion", "uMax", "cMass", "Vd10"):
        a, b = plain.norms[name][1:], forced.norms[name][1:]
        assert np.allclose(a, b, rtol=2e-2, atol=0), f"{name}: {a} vs {b}"
    assert np.array_equal(plain.norms["t"], forced.norms["t"])


def _start(mesh_file, out, *extra, stdout=subprocess.PIPE):
    cmd = ["FreeFem++", "-nw", "-ns", "-v", "0", SCENE, "-DwithDeformation=1", "-mesh", mesh_file,
           "-dtControl", "fixed", "-dt0", 10, "-dtMax", 10, "-tEnd", 3600, "-snapshots", "1200,2400",
           "-checkpointInterval", 0, "-out", out, *extra]
    return subprocess.Popen([str(c) for c in cmd], cwd=ROOT, env=freefem_env(),
                            stdout=stdout, stderr=subprocess.PIPE, text=True)


def _kill_after(proc, out, step, sig):
    """Send sig once the checkpoint of out has reached step (the run must still be going)."""
    path = os.path.join(out, "checkpoint.txt")
    deadline = time.time() + 600
    while time.time() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the run ended (status {proc.returncode}) before it could be killed at step {step}")
        try:
            with open(path) as f:
                reached = int(f.readline().split()[1])
        except (OSError, IndexError, ValueError):
            reached = -1
        if reached >= step:
            proc.send_signal(sig)
            proc.wait(timeout=60)
            return reached
        time.sleep(0.05)
    pytest.fail("the run made no progress")


def test_a_killed_run_resumes_from_its_checkpoint_to_the_same_end(mesh_file, tmp_path):
    whole = str(tmp_path / "whole")
    proc = _start(mesh_file, whole)
    assert proc.wait(timeout=900) == 0, proc.stderr.read()
    killed = str(tmp_path / "killed")
    _kill_after(_start(mesh_file, killed), killed, 150, signal.SIGTERM)   # after the 1st snapshot
    written = read_norms(os.path.join(killed, "norms.tsv"))
    assert len(written["t"]) >= 2 and os.path.exists(os.path.join(killed, "fields-0001.vtu"))
    _kill_after(_start(mesh_file, killed, "-restart", 1), killed, 300, signal.SIGKILL)   # after the 2nd
    resumed = _start(mesh_file, killed, "-restart", 1)
    stdout, stderr = resumed.communicate(timeout=900)
    assert resumed.returncode == 0, stderr
    assert "resumed from" in stdout
    for name in ("norms.tsv", "steps.tsv", "newton.tsv", "fields.pvd"):
        with open(os.path.join(whole, name)) as a, open(os.path.join(killed, name)) as b:
            lines_a, lines_b = a.read().splitlines(), b.read().splitlines()
        if name == "steps.tsv":   # its wall-clock column differs
            lines_a = ["\t".join(l.split("\t")[:7] + l.split("\t")[8:]) for l in lines_a]
            lines_b = ["\t".join(l.split("\t")[:7] + l.split("\t")[8:]) for l in lines_b]
        assert lines_a == lines_b, name
    assert sorted(f for f in os.listdir(whole) if f.endswith(".vtu")) == \
        sorted(f for f in os.listdir(killed) if f.endswith(".vtu"))


def test_a_run_logging_into_a_file_shows_every_step_as_it_ends(mesh_file, tmp_path):
    """FreeFEM's endl flushes no stream: without explicit flushes a run whose output goes to a
    log file shows its progress lines only when the buffer fills or the run ends (a
    million-dof run: hours). Killed at once after step 30's checkpoint, the log and the
    Newton log must already hold the steps before it, and the summary the costs so far."""
    out = str(tmp_path / "run")
    with open(tmp_path / "stdout.txt", "w") as log:
        reached = _kill_after(_start(mesh_file, out, stdout=log), out, 30, signal.SIGKILL)
    progress = [l for l in (tmp_path / "stdout.txt").read_text().splitlines() if l.startswith("step ")]
    assert len(progress) >= reached - 1 and progress[29].startswith("step 30 "), progress[-3:]
    with open(os.path.join(out, "newton.tsv")) as f:
        assert any(l.startswith(f"{reached}\t") for l in f)
    # the summary written after each checkpoint: the figures of the run so far (the kill can
    # fall between a checkpoint and its summary, which then still tells the step before)
    costs = run_costs(out)
    assert reached - 1 <= costs["steps"] <= reached, (costs["steps"], reached)
    assert costs["status"].startswith(f"running: {costs['steps']} steps done"), costs["status"]
    assert costs["wall"] > 0 and costs["peak_mb"] > 0


def test_restart_without_a_checkpoint_is_refused(mesh_file, tmp_path):
    out = str(tmp_path / "none")
    run = run_scene(SCENE, "-mesh", mesh_file, "-restart", 1, out=out, check=False)
    assert run.returncode == 2 and "there is no checkpoint" in run.stderr
    assert not os.path.exists(out)


def test_where_the_wall_clock_puts_the_checkpoints_changes_no_digit():
    """A checkpoint holds the pivot order MUMPS reuses, and wall-time checkpoints wait for a
    step that refactorizes anyway: a run that writes one at every such step (a tiny
    -checkpointInterval) ends with the same digits as one that writes them at its snapshots
    only. (Each used to start a pivot order of its own, so that the run's last digits
    depended on where the wall clock put them.) The coarse slice (Scotch orders its
    Jacobians), half an hour."""
    args = ("scenarios/brain-slice-2d.edp", "-geometry", "brain-slice-coarse", "-tEnd", 1800, "-snapshots", 900,
            "-vtk", 0)
    rare = run_scene(*args, "-checkpointInterval", 1e6)
    often = run_scene(*args, "-checkpointInterval", 1e-6)
    written = lambda run: int(next(l for l in run.file("summary.txt").splitlines()
                                   if l.startswith("checkpoints")).split()[1])
    assert written(often) > written(rare) + 3, (written(often), written(rare))
    for name in ("norms.tsv", "newton.tsv"):
        with open(os.path.join(rare.out, name)) as a, open(os.path.join(often.out, name)) as b:
            assert a.read() == b.read(), name
