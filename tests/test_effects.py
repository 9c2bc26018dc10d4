"""Only the effects a scene asks for are simulated: their unknowns exist, the others do not,
and the outputs name exactly the active fields."""
import pytest

from postprocess.results import read_snapshot, snapshots
from tools.ffrun import run_scene
from tests.meshes import square_mesh_file

SCENE = "tests/scenes/square.edp"


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    return square_mesh_file(tmp_path_factory, 4)


def unknowns(run):
    line = [l for l in run.stdout.splitlines() if l.startswith("unknowns:")][0]
    return {name for name in ("u", "pI", "pB", "c") if f" {name} (" in " " + line.split(":", 1)[1]}


@pytest.mark.parametrize("defines,expected,fields", [
    ({"withDeformation": 0}, {"pI", "c"}, {"pI", "c", "q", "K"}),
    ({"withDeformation": 0, "withDrug": 0}, {"pI"}, {"pI", "q", "K"}),
    ({"withDeformation": 1}, {"u", "pI", "c"}, {"u", "nI", "nS", "pI", "c", "q", "K"}),
    ({"withDeformation": 1, "withBlood": 1}, {"u", "pI", "pB", "c"}, {"u", "nI", "nS", "pI", "pB", "c", "q", "K"}),
    ({"withDeformation": 0, "withBlood": 1, "withDrug": 0}, {"pI", "pB"}, {"pI", "pB", "q", "K"}),
])
def test_only_active_unknowns_exist(mesh_file, defines, expected, fields):
    args = ["-mesh", mesh_file]
    if defines.get("withDrug", 1) == 0:
        args += ["-cFixed", "", "-cOutflow", ""]
    run = run_scene(SCENE, *args, defines=defines)
    assert unknowns(run) == expected
    summary = run.file("summary.txt")
    ndof = {name: int(summary.split(f"+ {name} ")[1].split()[0]) if f"+ {name} " in summary else None
            for name in ("pI", "pB", "c")}
    for name in ("pB", "c"):
        assert (ndof[name] > 0) == (name in expected), summary
    snap = read_snapshot(snapshots(run.out)[-1][1])
    assert set(snap.fields) == fields
    header = run.file("norms.tsv").splitlines()[0].split()
    assert ("uL2" in header) == ("u" in expected) and ("cL2" in header) == ("c" in expected)
    assert ("pBL2" in header) == ("pB" in expected)
