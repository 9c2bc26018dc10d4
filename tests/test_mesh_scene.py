"""scenarios/mesh.edp and its front-end scenarios/mesh.py (make run-mesh): a user's own
labelled gmsh mesh, made here with gmsh, named labels, the dimension from the file, effects
switched from the command line, and the answers of the two example kinds (a rigid infusion,
a consolidation) against closed forms."""
import math
import os
import subprocess
import sys

import pytest

from tests.test_cavity import closed_form
from tools.ffrun import ROOT, freefem_env, read_norms, run_scene

FRONT = os.path.join(ROOT, "scenarios", "mesh.py")
SCENE = "scenarios/mesh.edp"
A, B = 5e-4, 1e-2          # cavity and outer radius of the annulus [m]
K = 1e-7 / (993 * 9.81)    # KIbar/gammaIR, the defaults


def _gmsh(path, dim, *args):
    subprocess.run([sys.executable, "scenarios/verify/cavity_mesh.py", str(path), "--dim", str(dim), *args],
                   cwd=ROOT, check=True)
    return str(path)


@pytest.fixture(scope="module")
def annulus(tmp_path_factory):
    return _gmsh(tmp_path_factory.mktemp("annulus") / "annulus.msh", 2, "--a", str(A), "--b", str(B),
                 "--h-cavity", "5e-5", "--h-far", "1e-3")


@pytest.fixture(scope="module")
def octant(tmp_path_factory):
    return _gmsh(tmp_path_factory.mktemp("octant") / "octant.msh", 3)


def _front(mesh, *args, out):
    cmd = [sys.executable, FRONT, "--brain-extent", "1e-3", "1", mesh, *map(str, args), "-out", str(out)]
    return subprocess.run(cmd, cwd=ROOT, env=freefem_env(), capture_output=True, text=True, timeout=900)


def _params(out):
    with open(os.path.join(out, "params.txt")) as f:
        return f.read()


def test_rigid_infusion_on_a_gmsh_annulus_by_label_names(annulus, tmp_path):
    """The .msh's physical names are the labels; the rigid skeleton's pressure is steady at
    once: Q/(2 pi k) ln(b/a), Q = |vbarI| times the discrete cavity perimeter."""
    out = tmp_path / "rigid"
    proc = _front(annulus, "-DwithDeformation=0", "-pIFlux", "cavity:vbarI", "-pIFixed", "outer:0",
                  "-cFixed", "cavity:c0", "-cOutflow", "outer", "-tEnd", 3600, "-snapshots", 1800, out=out)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert os.path.exists(annulus[:-4] + ".mesh")          # converted by preprocess/convert.py
    assert "outer=1,cavity=3" in _params(out)
    norms = read_norms(os.path.join(out, "norms.tsv"))
    assert "uL2" not in norms and "cL2" in norms           # the effects asked for
    perimeter = 2 * math.pi * A                             # the polygon's is 0.1 % shorter
    expected = 3.33e-7 * perimeter / (2 * math.pi * K) * math.log(B / A)
    assert norms["pIInfusion"][-1] == pytest.approx(expected, rel=0.01)
    infused = -norms["cOut_cavity"][-1]
    assert infused > 0 and abs(norms["cBalance"][-1]) < 2e-8 * infused   # (Newton tolerance, test_hard)


def test_consolidation_of_a_loaded_cavity_reaches_lames_solution(annulus, tmp_path):
    """No drug, the cavity wall loaded by 1 kPa, the rim fixed and drained: at steady state the
    pore pressure is gone and u_r(a) is the drained hollow cylinder's (Lame)."""
    out = tmp_path / "consolidation"
    proc = _front(annulus, "-DwithDrug=0", "-uFixed", "outer", "-traction", "cavity:1000", "-pIFixed", "outer:0",
                  "-dtControl", "fixed", "-dt0", 1e9, "-dtMax", 1e9, "-tEnd", 1e9, out=out)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    norms = read_norms(os.path.join(out, "norms.tsv"))
    _, u = closed_form(2, A, B, 0.0, K, 1e3, 5e3, False, traction=1000.0)
    assert u(A) > 0                                       # the loaded cavity grows
    assert norms["uMax"][-1] == pytest.approx(u(A), rel=0.01)
    assert abs(norms["pIMax"][-1]) < 1e-6 * 1000


def test_a_3d_mesh_is_detected_by_the_front_end(octant, tmp_path):
    out = tmp_path / "octant"
    proc = _front(octant, "-DwithDrug=0", "-DwithDeformation=0", "-pIFlux", "cavity:vbarI", "-pIFixed", "outer:0",
                  "-tEnd", 60, "-snapshots", 60, out=out)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "-Ddimension=3" in proc.stdout.splitlines()[0]
    with open(os.path.join(out, "summary.txt")) as f:
        assert "dimension          3" in f.read()
    assert "outer=1,cavity=3,symx=4,symy=5,symz=6" in _params(out)


def test_the_scene_names_the_dimension_to_give(octant, tmp_path):
    """Run directly without -Ddimension on a 3-D mesh written by gmsh itself (medit format,
    its own layout) and with -Ddimension=3 on a 2-D one: refused, naming the file and the
    option, before any output is written."""
    import gmsh
    mesh3 = str(tmp_path / "octant-by-gmsh.mesh")
    gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(octant)
        gmsh.write(mesh3)
    finally:
        gmsh.finalize()
    run = run_scene(SCENE, "-mesh", mesh3, check=False)
    assert run.returncode == 2
    assert f"error: {mesh3}: a 3-D mesh: run the scene with -Ddimension=3" in run.stdout + run.stderr
    assert not os.path.exists(run.out)
    flat = str(tmp_path / "square.mesh")
    with open(flat, "w") as f:
        f.write("MeshVersionFormatted 2\nDimension 2\nVertices\n3\n0 0 0\n0.05 0 0\n0 0.05 0\n"
                "Triangles\n1\n1 2 3 1\nEdges\n3\n1 2 1\n2 3 1\n3 1 1\nEnd\n")
    run = run_scene(SCENE, "-mesh", flat, defines={"dimension": 3}, check=False)
    assert run.returncode == 2 and "a 2-D mesh: run the scene with -Ddimension=2" in run.stdout + run.stderr


@pytest.mark.parametrize("name,content,message", [
    ("missing.msh", None, "mesh file not found"),
    ("notes.txt", "hello", "unknown mesh format"),
    ("broken.msh", "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n2\n1 0 0\n", "cannot be read"),
])
def test_the_front_end_refuses_bad_files(tmp_path, name, content, message):
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    proc = _front(str(path), out=tmp_path / "out")
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith(f"error: {path}: ") and message in proc.stderr, proc.stderr
    assert not (tmp_path / "out").exists()
