"""A user's mesh that FreeFEM would stop on, or one in the wrong unit, is refused by
`python -m preprocess.geometry check`, by `python -m preprocess.convert` and so by the make
chain, naming the element. The meshes are written as other tools write them: medit files by
hand, gmsh 2.2 files as text and through meshio."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest

from tests.meshes import cube_mesh, square_mesh, write_gmsh22, write_medit_2d, write_medit_3d

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
SIZE = 0.06                                   # [m] side of the test "brains"


def run(module, *args):
    return subprocess.run([PY, "-m", module, *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


def one_error_line(r, path) -> str:
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}: "), r.stderr
    assert "Traceback" not in r.stderr
    return lines[0]


def square(kind: str):
    """(verts, tris, edges) of a SIZE square with labels 1..4 (catheter = 3 on top), spoiled
    by `kind`; the spoiled triangle (0-based) or None."""
    verts, tris, edges = square_mesh(6, SIZE)
    spoiled = None
    if kind == "nan":
        verts[17, 1] = np.nan
        spoiled = int(np.flatnonzero(np.any(tris == 17, axis=1))[0])
    elif kind == "clockwise":
        spoiled = 23
        tris[spoiled] = tris[spoiled][::-1]
    elif kind == "mm":
        verts = verts * 1e3
    return verts, tris, edges, spoiled


def write_2d(path: Path, verts, tris, edges, writer: str):
    if writer == "medit":                     # by hand, as a mesher's export
        write_medit_2d(str(path), verts, tris, edges)
    elif writer == "gmsh-text":
        write_gmsh22(path, verts, [(2, tris, np.ones(len(tris))), (1, edges[:, :2], edges[:, 2])])
    else:                                     # meshio's gmsh 2.2 writer
        pts = np.column_stack([verts, np.zeros(len(verts))])
        labels = [np.ones(len(tris), int), edges[:, 2]]
        meshio.write(path, meshio.Mesh(pts, [("triangle", tris), ("line", edges[:, :2])],
                                       cell_data={"gmsh:physical": labels, "gmsh:geometrical": labels}),
                     file_format="gmsh22", binary=False)


WRITERS_2D = [("medit", ".mesh"), ("gmsh-text", ".msh"), ("meshio", ".msh")]


@pytest.mark.parametrize("writer, suffix", WRITERS_2D)
def test_check_accepts_the_unspoiled_square(tmp_path, writer, suffix):
    path = tmp_path / f"ok{suffix}"
    verts, tris, edges, _ = square("ok")
    write_2d(path, verts, tris, edges, writer)
    r = run("preprocess.geometry", "check", path)
    assert r.returncode == 0 and f"{path}: usable" in r.stdout, r.stderr
    assert "60 x 60 mm" in r.stdout


@pytest.mark.parametrize("writer, suffix", WRITERS_2D)
def test_check_refuses_a_nan_coordinate_naming_the_triangle(tmp_path, writer, suffix):
    path = tmp_path / f"nan{suffix}"
    verts, tris, edges, k = square("nan")
    write_2d(path, verts, tris, edges, writer)
    line = one_error_line(run("preprocess.geometry", "check", path), path)
    vertices = " ".join(str(v + 1) for v in tris[k])
    assert f"triangle {k + 1} (vertices {vertices}) has vertex 18 at" in line and "nan" in line, line


@pytest.mark.parametrize("writer, suffix", WRITERS_2D)
def test_check_refuses_a_clockwise_triangle_naming_it(tmp_path, writer, suffix):
    path = tmp_path / f"cw{suffix}"
    verts, tris, edges, k = square("clockwise")
    write_2d(path, verts, tris, edges, writer)
    line = one_error_line(run("preprocess.geometry", "check", path), path)
    vertices = " ".join(str(v + 1) for v in tris[k])
    assert f"1 of {len(tris)} triangles are inverted" in line, line
    assert f"triangle {k + 1} (vertices {vertices}), is clockwise" in line, line
    area_mm2 = 0.5 * (SIZE / 6) ** 2 * 1e6
    assert f"signed area {-area_mm2:.3g} mm^2" in line, line


@pytest.mark.parametrize("writer, suffix", WRITERS_2D)
def test_check_refuses_a_mesh_in_millimetres_and_suggests_the_scale(tmp_path, writer, suffix):
    path = tmp_path / f"mm{suffix}"
    verts, tris, edges, _ = square("mm")
    write_2d(path, verts, tris, edges, writer)
    line = one_error_line(run("preprocess.geometry", "check", path), path)
    assert "the mesh spans 60 x 60 m" in line and "in millimetres?" in line, line
    assert "scaled by 0.001 it would span 6 cm" in line, line
    # a region that is really that large is accepted when its extent is given
    r = run("preprocess.geometry", "check", path, "--brain-extent", 1, 100)
    assert r.returncode == 0, r.stderr


def spoiled_cube(kind: str):
    verts, tets, faces = cube_mesh(3, SIZE)
    spoiled = None
    if kind == "inverted":
        spoiled = 40
        tets[spoiled] = tets[spoiled][[1, 0, 2, 3]]
    elif kind == "nan":
        verts[21, 2] = np.nan
        spoiled = int(np.flatnonzero(np.any(tets == 21, axis=1))[0])
    elif kind == "mm":
        verts = verts * 1e3
    return verts, tets, faces, spoiled


@pytest.mark.parametrize("suffix", [".mesh", ".msh"])
@pytest.mark.parametrize("kind, phrase", [("ok", None), ("inverted", "is inverted (negative volume)"),
                                          ("nan", "has vertex 22 at"), ("mm", "in millimetres?")])
def test_check_3d(tmp_path, suffix, kind, phrase):
    path = tmp_path / f"{kind}{suffix}"
    verts, tets, faces, k = spoiled_cube(kind)
    if suffix == ".mesh":
        write_medit_3d(path, verts, tets, faces)
    else:
        write_gmsh22(path, verts, [(4, tets, np.ones(len(tets))), (2, faces[:, :3], faces[:, 3])])
    r = run("preprocess.geometry", "check", path)
    if phrase is None:
        assert r.returncode == 0 and "usable" in r.stdout, r.stderr
        return
    line = one_error_line(r, path)
    assert phrase in line, line
    if k is not None:
        vertices = " ".join(str(v + 1) for v in tets[k])
        assert f"tetrahedron {k + 1} (vertices {vertices})" in line, line


@pytest.mark.parametrize("kind", ["nan", "clockwise", "mm"])
def test_convert_and_the_make_chain_stop_before_freefem(tmp_path, kind):
    """The .mesh FreeFEM reads is never written from such a mesh, by convert or by make's
    rule for build/mesh/<name>.mesh (mk/mesh.mk), which the scenes depend on."""
    msh = tmp_path / "user.msh"
    verts, tris, edges, _ = square(kind)
    write_2d(msh, verts, tris, edges, "meshio")
    out = tmp_path / "user.mesh"
    line = one_error_line(run("preprocess.convert", msh, out), msh)
    assert not out.exists() and not list(tmp_path.glob(".*tmp*"))
    r = subprocess.run(["make", f"MESH_DIR={tmp_path}", str(out)], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode != 0 and line in r.stderr, r.stdout + r.stderr
    assert not out.exists()


def test_sicn_is_gmsh_minsicn():
    """meshcheck's quality is gmsh's own minSICN, element by element, in 2-D and 3-D."""
    import gmsh

    from preprocess import meshcheck
    from preprocess.meshing import gmsh_session

    for dim in (2, 3):
        with gmsh_session("q"):
            if dim == 2:
                gmsh.model.occ.addDisk(0, 0, 0, 0.05, 0.03)
            else:
                gmsh.model.occ.addBox(0, 0, 0, 0.05, 0.03, 0.04)
            gmsh.model.occ.synchronize()
            gmsh.option.setNumber("Mesh.MeshSizeMax", 0.01)
            gmsh.option.setNumber("Mesh.Optimize", 0)
            gmsh.model.mesh.generate(dim)
            tags, nodes = gmsh.model.mesh.getElementsByType(2 if dim == 2 else 4)
            ntags, coords, _ = gmsh.model.mesh.getNodes()
            index = np.full(int(ntags.max()) + 1, -1)
            index[ntags] = np.arange(len(ntags))
            cells = index[nodes.reshape(len(tags), -1)]
            expected = np.asarray(gmsh.model.mesh.getElementQualities(tags, "minSICN"))
        points = coords.reshape(-1, 3)[:, :dim]
        ours = meshcheck.signed_inverse_condition_number(points, cells)
        assert expected.min() < 0.9 * expected.max()                  # a spread of qualities
        np.testing.assert_allclose(ours, expected, rtol=1e-12, atol=1e-14)
        flipped = cells[:, [1, 0] + list(range(2, dim + 1))]
        np.testing.assert_allclose(meshcheck.signed_inverse_condition_number(points, flipped), -ours,
                                   rtol=1e-12, atol=1e-14)
