"""What a run leaves in its -out folder is true even when things go wrong: a full disk stops
the run with a clear error and leaves the last good checkpoint resumable; two runs cannot
share a folder; a fresh run does not mix with an earlier one's snapshots; a resume refuses
other physics; failure messages say what exists."""
import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest

from tools.ffrun import ROOT, freefem_env, read_norms, run_scene
from tests.meshes import square_mesh_file

SQUARE = "tests/scenes/square.edp"
SLICE = "scenarios/brain-slice-2d.edp"
# the coarse brain slice, fixed steps (fast, and the same steps whatever happens to the disk)
SLICE_ARGS = ("-geometry", "brain-slice-coarse", "-tEnd", 900, "-dtControl", "fixed", "-dt0", 60,
              "-dtMax", 60, "-snapshots", ",".join(str(t) for t in range(120, 900, 120)),
              "-checkpointInterval", 0)


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    return square_mesh_file(tmp_path_factory, 6)


def error_lines(text):
    return [l for l in text.splitlines() if l.startswith("error: ")]


def fnv1a64(data):
    h = 14695981039346656037
    for byte in data:
        h = ((h ^ byte) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def checkpoint_is_sealed(path):
    """The checksum line at the end of a checkpoint matches the bytes before it."""
    data = open(path, "rb").read()
    body, _, last = data.rstrip(b"\n").rpartition(b"\n")
    words = last.split()
    if len(words) != 5 or words[:2] != [b"checksum", b"fnv1a64"]:
        return False
    body += b"\n"
    return int(words[4]) == len(body) and int(words[2], 16) == fnv1a64(body)


def steps_taken(path):
    """step, t, dt, status and Newton iterations of each line of a steps.tsv"""
    with open(path) as f:
        return [l.split("\t")[:5] for l in f.read().splitlines()]


def assert_same_norms(a, b, rtol=1e-9):
    """Equal up to round-off (two runs of the same input differ in the last digits: the
    sparse direct solver's order of operations is not fixed)."""
    assert sorted(a) == sorted(b) and len(a["t"]) == len(b["t"])
    for name in a:
        # (the drug balance and the bounded drug are round-off residues of the drug mass)
        scale = max(np.abs(b["cMass" if name in ("cBalance", "cBounded") else name]).max(), 1e-300)
        assert np.allclose(a[name], b[name], rtol=0, atol=rtol * scale), name


# ---- a full disk -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def slice_reference(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("slice") / "whole")
    run_scene(SLICE, *SLICE_ARGS, out=out)
    return out


@pytest.fixture
def small_disk(tmp_path):
    mount_point = tmp_path / "disk"
    mount_point.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    try:
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount_point)],
                       check=True, capture_output=True)
    except (OSError, subprocess.CalledProcessError) as e:
        pytest.skip(f"cannot mount a tmpfs here: {getattr(e, 'stderr', e)}")

    def resize(kilobytes):
        subprocess.run(["mount", "-o", f"remount,size={kilobytes}k", str(mount_point)], check=True)

    yield mount_point, resize
    for attempt in range(20):   # (busy for a moment after the run's last process ends)
        if subprocess.run(["umount", str(mount_point)], capture_output=True).returncode == 0:
            break
        time.sleep(0.5)
    else:
        subprocess.run(["umount", "-l", str(mount_point)], check=False)


def folder_kilobytes(path):
    return sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path)) // 1024


@pytest.mark.parametrize("share", [0.45, 0.8])
def test_a_full_disk_stops_the_run_and_its_checkpoint_resumes(slice_reference, small_disk, share):
    mount_point, resize = small_disk
    # room for a share of what the whole run leaves: the disk fills mid-run
    resize(max(64, int(share * folder_kilobytes(slice_reference))))
    out = str(mount_point / "run")
    full = run_scene(SLICE, *SLICE_ARGS, out=out, check=False)
    assert full.returncode == 2, full.stdout[-3000:]
    errors = error_lines(full.stderr)
    assert len(errors) == 1 and "No space left on device" in errors[0], full.stderr
    assert re.match(r"error: cannot write " + re.escape(out) + r"/\S+: ", errors[0]), errors[0]
    assert "resumes the run with -restart 1" in errors[0], errors[0]
    # the summary's status, rewritten in place (there is no room for a new file)
    summary = os.path.join(out, "summary.txt")
    assert not os.path.exists(summary) or open(summary).readline().split()[:2] == ["status", "failed:"], \
        open(summary).read()
    # what is left is whole: each snapshot the collection lists, its norms row, the checkpoint
    listed = re.findall(r'file="(fields-\d{4}\.vtu)"', open(os.path.join(out, "fields.pvd")).read())
    assert 1 <= len(listed) < len(read_norms(os.path.join(slice_reference, "norms.tsv"))["t"])
    for name in listed:   # whole: closed, and as long as the undisturbed run's (binary data)
        with open(os.path.join(out, name), "rb") as f:
            assert f.read().endswith(b"</VTKFile>\n"), name
        assert os.path.getsize(os.path.join(out, name)) == os.path.getsize(os.path.join(slice_reference, name))
    assert not [f for f in os.listdir(out) if f.startswith("tmp-")]
    written = read_norms(os.path.join(out, "norms.tsv"))
    whole = read_norms(os.path.join(slice_reference, "norms.tsv"))
    assert len(written["t"]) == len(listed)
    assert_same_norms(written, {name: column[:len(listed)] for name, column in whole.items()})
    assert checkpoint_is_sealed(os.path.join(out, "checkpoint.txt"))
    # with room on the disk, the resumed run ends as the undisturbed one
    resize(8192)
    resumed = run_scene(SLICE, *SLICE_ARGS, "-restart", 1, out=out)
    assert "resumed from" in resumed.stdout
    assert "status             completed" in resumed.file("summary.txt")
    assert_same_norms(read_norms(os.path.join(out, "norms.tsv")), whole)
    assert steps_taken(os.path.join(out, "steps.tsv")) == steps_taken(os.path.join(slice_reference, "steps.tsv"))
    assert sorted(f for f in os.listdir(out) if f.endswith(".vtu")) == \
        sorted(f for f in os.listdir(slice_reference) if f.endswith(".vtu"))


@pytest.mark.parametrize("damage", ["truncated", "flipped", "unsealed"])
def test_a_damaged_checkpoint_is_refused_and_nothing_changes(mesh_file, tmp_path, damage):
    out = str(tmp_path / "run")
    run_scene(SQUARE, "-mesh", mesh_file, "-tEnd", 1800, out=out)
    path = os.path.join(out, "checkpoint.txt")
    data = bytearray(open(path, "rb").read())
    if damage == "truncated":   # what a full disk left before: cut inside the numbers
        data = data[: len(data) // 2]
    elif damage == "flipped":
        k = len(data) // 2
        data[k] = ord("7") if data[k] != ord("7") else ord("3")
    else:   # as a version without the checksum line wrote it
        data = data[: data.rstrip(b"\n").rfind(b"\n") + 1]
    open(path, "wb").write(data)
    before = {f: open(os.path.join(out, f), "rb").read() for f in os.listdir(out)}
    run = run_scene(SQUARE, "-mesh", mesh_file, "-tEnd", 3600, "-restart", 1, out=out, check=False)
    assert run.returncode == 2
    errors = error_lines(run.stderr)
    reason = {"truncated": "truncated", "flipped": "checksum does not match", "unsealed": "has no checksum line"}[damage]
    assert errors and path in errors[0] and reason in errors[0] and "cannot be resumed" in errors[0], run.stderr
    assert {f: open(os.path.join(out, f), "rb").read() for f in os.listdir(out)} == before


# ---- one run per folder ----------------------------------------------------------------
def _start(mesh_file, out, *extra):
    """A square run of a few seconds (deforming, 360 fixed steps)."""
    cmd = ["FreeFem++", "-nw", "-ns", "-v", "0", SQUARE, "-DwithDeformation=1", "-mesh", mesh_file,
           "-dtControl", "fixed", "-dt0", 10, "-dtMax", 10, "-tEnd", 3600, "-out", out, *extra]
    return subprocess.Popen([str(c) for c in cmd], cwd=ROOT, env=freefem_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_steps(proc, out, steps=5):
    deadline = time.time() + 300
    while time.time() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the first run ended (status {proc.returncode}) too soon: {proc.stderr.read()}")
        try:
            with open(os.path.join(out, "steps.tsv")) as f:
                if len(f.readlines()) > steps:
                    return
        except OSError:
            pass
        time.sleep(0.05)
    pytest.fail("the first run made no progress")


def test_a_second_run_into_a_busy_folder_is_refused(mesh_file, tmp_path):
    out = str(tmp_path / "shared")
    first = _start(mesh_file, out)
    _wait_for_steps(first, out)
    assert open(os.path.join(out, "run.lock")).read().split()[0] == str(first.pid)
    second = run_scene(SQUARE, "-mesh", mesh_file, "-KIbar", "2e-7", out=out, check=False)
    assert second.returncode == 2
    errors = error_lines(second.stderr)
    assert errors and out in errors[0] and f"process {first.pid}" in errors[0], second.stderr
    assert first.wait(timeout=600) == 0, first.stderr.read()
    # the folder holds the first run alone, and its lock is gone
    assert re.search(r"^KIbar \.+ 1e-07 ", open(os.path.join(out, "params.txt")).read(), re.M)
    assert read_norms(os.path.join(out, "norms.tsv"))["t"][-1] == 3600
    assert not os.path.exists(os.path.join(out, "run.lock"))


def test_the_lock_of_a_killed_run_is_taken_over(mesh_file, tmp_path):
    out = str(tmp_path / "killed")
    first = _start(mesh_file, out)
    _wait_for_steps(first, out)
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=60)
    assert os.path.exists(os.path.join(out, "run.lock"))   # left behind, held by nobody
    second = run_scene(SQUARE, "-mesh", mesh_file, out=out)
    assert f"left by process {first.pid}" in second.stdout
    assert not os.path.exists(os.path.join(out, "run.lock"))


# ---- a fresh run into a used folder ---------------------------------------------------
def test_a_fresh_run_replaces_an_earlier_runs_outputs_and_keeps_other_files(mesh_file, tmp_path):
    out = str(tmp_path / "used")
    run_scene(SQUARE, "-mesh", mesh_file, "-snapshots", "600,1200,1800,2400", out=out)
    assert len([f for f in os.listdir(out) if f.endswith(".vtu")]) == 6
    for foreign in ("notes.txt", "fields-0001.png", "fields-0001.vtu.bak"):
        open(os.path.join(out, foreign), "w").write("the user's\n")
    run = run_scene(SQUARE, "-mesh", mesh_file, out=out)
    assert re.search(r"fresh run: removed \d+ outputs of an earlier run from " + re.escape(out), run.stdout)
    assert sorted(f for f in os.listdir(out) if f.endswith(".vtu")) == ["fields-0000.vtu", "fields-0001.vtu",
                                                                       "fields-0002.vtu"]
    assert list(run.norms["t"]) == [0, 1800, 3600]
    for foreign in ("notes.txt", "fields-0001.png", "fields-0001.vtu.bak"):
        assert open(os.path.join(out, foreign)).read() == "the user's\n"


# ---- a resume with other parameters ----------------------------------------------------
def test_a_resume_with_other_physics_is_refused_naming_the_keys(mesh_file, tmp_path):
    out = str(tmp_path / "run")
    run_scene(SQUARE, "-mesh", mesh_file, "-tEnd", 1800, out=out)
    before = {f: open(os.path.join(out, f), "rb").read() for f in os.listdir(out)}
    run = run_scene(SQUARE, "-mesh", mesh_file, "-tEnd", 3600, "-KIbar", "3e-7", "-cFixed", "bottom:1",
                    "-restart", 1, out=out, check=False)
    assert run.returncode == 2
    errors = error_lines(run.stderr)
    assert errors and "other parameters" in errors[0], run.stderr
    assert "-KIbar: 1e-07 -> 3e-07" in errors[0] and "-cFixed: 'bottom:c0' -> 'bottom:1'" in errors[0]
    assert "-tEnd:" not in errors[0]   # safe to change
    assert {f: open(os.path.join(out, f), "rb").read() for f in os.listdir(out)} == before


def test_a_resume_may_move_the_end_and_the_output_times(mesh_file, tmp_path):
    args = ("-mesh", mesh_file, "-dtControl", "fixed")
    straight = run_scene(SQUARE, *args, "-tEnd", 3600, "-snapshots", "1200,1800,2400", out=str(tmp_path / "straight"))
    out = str(tmp_path / "resumed")
    run_scene(SQUARE, *args, "-tEnd", 1800, "-snapshots", 1200, out=out)
    resumed = run_scene(SQUARE, *args, "-tEnd", 3600, "-snapshots", "2400", "-restart", 1, out=out)
    assert list(resumed.norms["t"]) == [0, 1200, 1800, 2400, 3600]
    assert_same_norms(resumed.norms, straight.norms)
    before = {f: open(os.path.join(out, f), "rb").read() for f in os.listdir(out)}
    early = run_scene(SQUARE, *args, "-tEnd", 1000, "-snapshots", 500, "-restart", 1, out=out, check=False)
    assert early.returncode == 2 and "is at t = 3600 s already" in early.stderr
    assert {f: open(os.path.join(out, f), "rb").read() for f in os.listdir(out)} == before


# ---- messages that say what is true ------------------------------------------------------
def test_an_error_is_shown_once_where_stdout_and_stderr_meet(mesh_file, tmp_path):
    cmd = ["FreeFem++", "-nw", "-ns", "-v", "0", SQUARE, "-mesh", mesh_file, "-KIbar", "-1",
           "-out", str(tmp_path / "x")]
    proc = subprocess.run(cmd, cwd=ROOT, env=freefem_env(), stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    assert proc.returncode == 2
    assert len(error_lines(proc.stdout)) == 1, proc.stdout
    with open(tmp_path / "log", "w") as log:   # stdout into a log file: the log has it too
        proc = subprocess.run(cmd, cwd=ROOT, env=freefem_env(), stdout=log, stderr=subprocess.PIPE, text=True)
    assert len(error_lines(proc.stderr)) == 1 and len(error_lines((tmp_path / "log").read_text())) == 1


def test_an_unknown_parameter_points_to_what_exists(mesh_file):
    run = run_scene(SQUARE, "-mesh", mesh_file, "-KIbarr", "1e-7", check=False)
    errors = error_lines(run.stderr)
    assert run.returncode == 2 and "did you mean -KIbar?" in errors[0], run.stderr
    assert "params.txt" not in errors[0] and not os.path.exists(run.out)
    run = run_scene(SQUARE, "-mesh", mesh_file, "-zzzzzz", "1", check=False)
    assert "freefem/run/params.idp" in error_lines(run.stderr)[0]


def test_a_failed_step_names_the_snapshots_and_checkpoint_that_exist(mesh_file, tmp_path):
    out = str(tmp_path / "failed")
    run = run_scene(SQUARE, "-mesh", mesh_file, "-dtControl", "fixed", "-forceNewtonFailure", 3,
                    "-maxRetries", 0, "-checkpointInterval", 0, out=out, check=False)
    assert run.returncode == 2
    errors = error_lines(run.stderr)
    assert errors and "the snapshot of t = 0 s is in " + out in errors[0], errors
    assert "snapshots up to" not in errors[0]
    assert sorted(f for f in os.listdir(out) if f.endswith(".vtu")) == ["fields-0000.vtu"]
    # the checkpoint the message names is the one in the folder
    named = re.search(r"its checkpoint of step (\d+) \(t = (\S+) s\) resumes the run", errors[0])
    assert named, errors[0]
    lines = open(os.path.join(out, "checkpoint.txt")).read().splitlines()
    step, t = int(lines[0].split()[1]), float(lines[2 + 3 * int(lines[1].split()[1])].split()[0])
    assert (int(named.group(1)), float(named.group(2))) == (step, pytest.approx(t, rel=1e-5))
    assert step == 2 and t > 0
