"""Tests of preprocess/convert.py: gmsh .msh -> medit .mesh, order and labels kept, and
FreeFEM reading the result (tests/ff/read-mesh.edp)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest

from preprocess import convert
from preprocess import geometry as g
from preprocess import mask as mk
from preprocess.hemisphere_mesh import build_hemisphere
from preprocess.meshing import gmsh_session
from preprocess.slice_mesh import build_slice
from tests.test_geometry import CATHETER_2D, CATHETER_3D, synthetic_labels

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
FREEFEM = shutil.which("FreeFem++")
FF_ENV = {**os.environ, "FF_LOADPATH": os.environ.get("FF_LOADPATH", "/usr/lib/freefem++"),
          "FF_INCLUDEPATH": os.environ.get("FF_INCLUDEPATH", "/usr/include/freefem++/idp")}


def run_convert(*args):
    return subprocess.run([PY, "-m", "preprocess.convert", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def run_freefem(*args):
    r = subprocess.run([FREEFEM, "-nw", "-ns", "-v", "0", "tests/ff/read-mesh.edp", *map(str, args)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120, env=FF_ENV)
    assert r.returncode == 0, r.stdout + r.stderr
    return {ln.split()[0]: ln.split()[1:] for ln in r.stdout.splitlines() if ln.strip()}


def medit_sections(path: Path) -> dict:
    """Keyword -> rows (lists of tokens) of an ASCII medit file."""
    tok = path.read_text().split("\n")
    out, i = {}, 0
    while i < len(tok):
        w = tok[i].split()
        if w and w[0] in ("Vertices", "Edges", "Triangles", "Tetrahedra"):
            n = int(tok[i + 1])
            out.setdefault(w[0], []).extend(r.split() for r in tok[i + 2:i + 2 + n])
            i += 2 + n
        else:
            if w and w[0] == "Dimension":
                out["Dimension"] = int(w[1]) if len(w) > 1 else int(tok[i + 1])
            i += 1
    return out


def handmade_2d(path: Path):
    """A 2-D gmsh 2.2 file (a 5 cm square, brain-sized) with an unused vertex, two triangle
    blocks and point cells."""
    pts = 0.05 * np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [5, 5, 0], [0.5, 0.5, 0]], float)
    cells = [("vertex", np.array([[4]])),
             ("triangle", np.array([[0, 1, 5], [1, 2, 5]])),
             ("line", np.array([[0, 1], [1, 2]])),
             ("triangle", np.array([[2, 3, 5], [3, 0, 5]])),
             ("line", np.array([[2, 3], [3, 0]]))]
    phys = [np.array([9]), np.array([1, 1]), np.array([1, 1]), np.array([1, 1]), np.array([3, 3])]
    geom = [np.array([1]), np.array([1, 1]), np.array([1, 2]), np.array([2, 2]), np.array([3, 4])]
    meshio.write(path, meshio.Mesh(pts, cells, cell_data={"gmsh:physical": phys, "gmsh:geometrical": geom}),
                 file_format="gmsh22", binary=False)
    return pts, cells, phys


def test_handmade_2d_order_labels_unused_vertex(tmp_path):
    msh, mesh = tmp_path / "h.msh", tmp_path / "h.mesh"
    pts, cells, phys = handmade_2d(msh)
    r = run_convert(msh, mesh)
    assert r.returncode == 0, r.stderr
    s = medit_sections(mesh)
    assert s["Dimension"] == 2
    V = np.array(s["Vertices"], float)
    assert V.shape == (5, 3)                                     # x y ref: the unused vertex is gone
    assert np.allclose(V[:, :2], pts[[0, 1, 2, 3, 5], :2], rtol=0, atol=0)
    T = np.array(s["Triangles"], int)
    assert T.shape == (4, 4)                                     # 3 vertices + exactly one label
    old = np.vstack([cells[1][1], cells[3][1]])                  # block order kept
    new = {0: 0, 1: 1, 2: 2, 3: 3, 5: 4}
    assert np.array_equal(T[:, :3] - 1, np.vectorize(new.get)(old))
    assert np.all(T[:, 3] == 1)
    E = np.array(s["Edges"], int)
    assert E.shape == (4, 3) and list(E[:, 2]) == [1, 1, 3, 3]
    assert np.array_equal(E[:, :2] - 1, np.vstack([cells[2][1], cells[4][1]]))


def test_arrays_round_trip_3d_generated(tmp_path):
    """gmsh 3-D mesh (a 10 cm cube with a cavity): nodes and tetrahedra in the .msh order
    survive; lines are dropped."""
    import gmsh

    msh, mesh = tmp_path / "cube.msh", tmp_path / "cube.mesh"
    with gmsh_session("cube"):
        v = gmsh.model.occ.addBox(0, 0, 0, 0.1, 0.1, 0.1)
        s = gmsh.model.occ.addSphere(0.05, 0.05, 0.05, 0.01)
        gmsh.model.occ.cut([(3, v)], [(3, s)])
        gmsh.model.occ.synchronize()
        faces = [t for _, t in gmsh.model.getEntities(2)]
        gmsh.model.addPhysicalGroup(2, faces[:-1], 1)
        gmsh.model.addPhysicalGroup(2, faces[-1:], 3)
        gmsh.model.addPhysicalGroup(1, [t for _, t in gmsh.model.getEntities(1)][:2], 7)
        gmsh.model.addPhysicalGroup(3, [t for _, t in gmsh.model.getEntities(3)], 1)
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.03)
        gmsh.model.mesh.generate(3)
        gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
        gmsh.write(str(msh))
    points, blocks = convert.read_msh_blocks(msh)
    r = run_convert(msh, mesh)
    assert r.returncode == 0, r.stderr
    P, cells = convert.read_medit(mesh)
    assert P.shape[1] == 3 and set(cells) == {"tetra", "triangle"}
    used = np.unique(np.concatenate([c.ravel() for t, c, _ in blocks if t in ("tetra", "triangle")]))
    assert np.allclose(P, points[used], rtol=0, atol=0)          # 17 digits: exact
    old_tets = np.vstack([c for t, c, _ in blocks if t == "tetra"])
    assert np.array_equal(used[cells["tetra"][0]], old_tets)
    assert set(np.unique(cells["triangle"][1])) == {1, 3}
    assert set(np.unique(cells["tetra"][1])) == {1}


def test_required_labels_and_bad_input(tmp_path):
    msh, out = tmp_path / "h.msh", tmp_path / "h.mesh"
    handmade_2d(msh)
    r = run_convert(msh, out, "--require-labels", 1, 2, 3)
    assert r.returncode == 2 and not out.exists()
    assert r.stderr.strip() == f"error: {msh}: the mesh lacks the boundary label(s) ventricle = 2 (it has [1, 3])"
    r = run_convert(tmp_path / "none.msh", out)
    assert r.returncode == 2 and r.stderr.startswith(f"error: {tmp_path / 'none.msh'}: no such file")
    assert "Traceback" not in r.stderr and not out.exists()
    junk = tmp_path / "junk.msh"
    junk.write_text("not a mesh\n")
    r = run_convert(junk, out)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and not out.exists()


@pytest.fixture(scope="module")
def slice_and_hemi(tmp_path_factory):
    d = tmp_path_factory.mktemp("ffmeshes")
    lab, aff = synthetic_labels()
    vol = mk.LabelVolume(lab, aff)
    o = {k: v[0] for k, v in g.OPTIONS.items()}
    build_slice(vol, d / "s.msh", {**o, "z": 0.0, "catheter": CATHETER_2D, "h_catheter": 5e-4, "h_far": 8e-3})
    build_hemisphere(vol, d / "h.msh", {**o, "catheter": CATHETER_3D, "midline_x": 0.0, "h_catheter": 6e-4,
                                          "h_far": 1.5e-2, "grading": 0.5, "surface_spacing": 3e-3,
                                          "surface_blur": 1.5e-3})
    for n, req in (("s", ()), ("h", (1, 3, 4))):
        r = run_convert(d / f"{n}.msh", d / f"{n}.mesh", "--require-labels", *req)
        assert r.returncode == 0, r.stderr
    return d


@pytest.mark.skipif(FREEFEM is None, reason="FreeFem++ not installed")
@pytest.mark.parametrize("name, dim, labels", [("s", 2, {1, 2, 3}), ("h", 3, {1, 2, 3, 4})])
def test_freefem_reads_the_mesh(slice_and_hemi, name, dim, labels):
    mesh = slice_and_hemi / f"{name}.mesh"
    P, cells = convert.read_medit(mesh)
    region, boundary = ("triangle", "line") if dim == 2 else ("tetra", "triangle")
    out = run_freefem("-mesh", mesh, "-dim", dim)
    assert [int(v) for v in out["counts"]] == [len(P), len(cells[region][0]), len(cells[boundary][0])]
    assert {int(v) for v in out["labels"]} == labels
    assert {int(v) for v in out["region"]} == {1}
    assert np.allclose([float(v) for v in out["first"]], P[0, :dim], rtol=1e-15, atol=0)
    assert np.allclose([float(v) for v in out["last"]], P[-1, :dim], rtol=1e-15, atol=0)
