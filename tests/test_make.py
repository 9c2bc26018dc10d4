"""The make targets users drive by hand: RESUME=1 continues a stopped scene run from its
checkpoint (a multi-day run spread over several sittings), and only when asked and when a
checkpoint is there. Dry runs (make -n) of the hemisphere target into a scratch folder."""
import os
import shutil
import subprocess
import tempfile

from tools.ffrun import ROOT


def scene_command(folder, *make_args):
    """The FreeFEM command `make hemisphere` would run into folder."""
    dry = subprocess.run(["make", "-n", "hemisphere", "HEMI_GEOMETRY=hemisphere-coarse", f"HEMI={folder}", *make_args],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert dry.returncode == 0, dry.stderr
    return next(l for l in dry.stdout.splitlines() if "hemisphere-3d.edp" in l)


def test_resume_continues_from_a_checkpoint_only_when_asked_and_when_there_is_one():
    base = os.path.join(ROOT, "results", "test")
    os.makedirs(base, exist_ok=True)
    folder = os.path.relpath(tempfile.mkdtemp(prefix="resume-", dir=base), ROOT)
    try:
        assert "-restart" not in scene_command(folder, "RESUME=1")          # nothing to resume
        open(os.path.join(ROOT, folder, "checkpoint.txt"), "w").close()
        assert scene_command(folder, "RESUME=1").rstrip().endswith(f"-out {folder} -restart 1")
        assert "-restart" not in scene_command(folder)                      # not asked: a fresh run
    finally:
        shutil.rmtree(os.path.join(ROOT, folder))


def test_hemi_args_reach_the_hemisphere_scene():
    folder = os.path.join("results", "test", "hemi-args")
    command = scene_command(folder, "HEMI_ARGS=-checkpointInterval 0 -vtk 0")
    assert "-geometry hemisphere-coarse -checkpointInterval 0 -vtk 0 -out " + folder in command
    assert "-checkpointInterval" not in scene_command(folder)
