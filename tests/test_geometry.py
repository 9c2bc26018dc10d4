"""Tests of the mesh builders (preprocess/geometry.py, slice_mesh.py, hemisphere_mesh.py) and
their numpy layers (mask.py, contours.py, surfaces.py): contours, iso-surfaces, meshes.

The meshes are built from a small synthetic label volume (an ellipsoid brain with two
ventricles, 2.5 mm voxels) and checked for invariants: labels present, element quality
above a bound, refinement at the catheter, area / volume close to the mask's.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest

from preprocess import contours as ct
from preprocess import geometry as g
from preprocess import hemisphere_mesh as hm
from preprocess import mask as mk
from preprocess import meshcheck, meshing, nrrd
from preprocess import slice_mesh as sm
from preprocess import surfaces as su

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable

# synthetic brain [m]: ellipsoid semi-axes, ventricles at x = +-15 mm
BRAIN_AXES = (0.05, 0.06, 0.04)
VENT_AXES = (0.005, 0.02, 0.01)
VENT_X = 0.015
CATHETER_2D = (-0.03, 0.01)
CATHETER_3D = (-0.03, 0.01, 0.0)


def synthetic_labels(spacing=2.5e-3, affine=None):
    """(labels (X, Y, Z) uint8, affine (4, 4) [m]): 0 outside, 1 grey, 2 white, 3 ventricles.

    The labels are defined in world coordinates, so any affine (default: axis-aligned grid
    of `spacing`) samples the same brain.
    """
    if affine is None:
        n = np.ceil(2 * (np.array(BRAIN_AXES) + 0.01) / spacing).astype(int) + 1
        affine = np.diag([spacing, spacing, spacing, 1.0])
        affine[:3, 3] = -0.5 * spacing * (n - 1)
    else:
        n = np.ceil(2 * (np.array(BRAIN_AXES) + 0.01) / spacing).astype(int) + 1
    ijk = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), axis=-1).reshape(-1, 3)
    x, y, z = mk.voxel_to_world(affine, ijk).T
    q = lambda c, a: sum(((v - cc) / aa) ** 2 for v, cc, aa in zip((x, y, z), c, a))
    lab = np.zeros(len(x), np.uint8)
    lab[q((0, 0, 0), BRAIN_AXES) < 1] = 1
    lab[q((0, 0, 0), [0.8 * a for a in BRAIN_AXES]) < 1] = 2
    for sx in (-1, 1):
        lab[q((sx * VENT_X, 0, 0), VENT_AXES) < 1] = 3
    return lab.reshape(tuple(n)), affine


@pytest.fixture(scope="module")
def volume():
    lab, aff = synthetic_labels()
    return mk.LabelVolume(lab, aff, "synthetic")


@pytest.fixture(scope="module")
def labels_file(tmp_path_factory, volume):
    p = tmp_path_factory.mktemp("labels") / "labels.nrrd"
    nrrd.write_nrrd_volume(p, volume.labels, volume.affine)
    return p


def options(**kw):
    o = {k: v[0] for k, v in g.OPTIONS.items()}
    o.update(kw)
    return o


def run_cli(*args):
    return subprocess.run([PY, "-m", "preprocess.geometry", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def read_msh(path):
    m = meshio.read(path)
    out = {}
    for block, phys in zip(m.cells, m.cell_data["gmsh:physical"]):
        c, p = out.get(block.type, (np.zeros((0, block.data.shape[1]), int), np.zeros(0, int)))
        out[block.type] = (np.vstack([c, block.data]), np.concatenate([p, phys]))
    return m.points, out


# --- contours and surfaces --------------------------------------------------------------------------

def test_smooth_loop_keeps_area_and_spacing():
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    rng = np.random.default_rng(1)
    noise = 0.003 * rng.standard_normal(t.size)             # staircase-like, 0.06 mm
    r = 0.02 * (1 + 0.05 * np.sin(3 * t) + noise)
    loop = np.column_stack([r * np.cos(t), r * np.sin(t)])
    smooth = ct.smooth_loop(loop, wavelength=4e-3, spacing=1e-3)
    assert np.isclose(ct.polygon_area(smooth), ct.polygon_area(loop), rtol=1e-12, atol=0)
    seg = np.linalg.norm(np.roll(smooth, -1, axis=0) - smooth, axis=1)
    assert np.allclose(seg, 1e-3, rtol=0.15, atol=0) and np.isclose(seg.mean(), 1e-3, rtol=0.03, atol=0)
    # the noise is gone, the 3-lobe shape (wavelength 42 mm) is kept
    ang = np.arctan2(smooth[:, 1], smooth[:, 0])
    rad = np.linalg.norm(smooth, axis=1)
    assert np.allclose(rad, 0.02 * (1 + 0.05 * np.sin(3 * ang)), rtol=0.004, atol=0)


def test_slice_outline_finds_cortex_and_ventricles(volume):
    out = sm.slice_outline(volume.labels, volume.affine, 0.0, pixel=1e-3, min_area=4e-6)
    assert len(out.holes) == 2
    assert ct.polygon_area(out.outer) > 0 and all(ct.polygon_area(h) < 0 for h in out.holes)
    # analytic areas of the ellipse sections (voxel staircase: a few per cent)
    brain = np.pi * BRAIN_AXES[0] * BRAIN_AXES[1]
    vents = 2 * np.pi * VENT_AXES[0] * VENT_AXES[1]
    assert np.isclose(ct.polygon_area(out.outer), brain, rtol=0.03, atol=0)
    assert np.isclose(-sum(ct.polygon_area(h) for h in out.holes), vents, rtol=0.25, atol=0)


def test_slice_outline_drops_small_islands_and_holes(volume):
    lab = volume.labels.copy()
    i, j, k = np.rint(mk.world_to_voxel(volume.affine, np.array([[0.0, 0.066, 0.0], [0.02, -0.03, 0.0]]))).astype(int).T
    lab[i[0], j[0] - 1:j[0] + 1, k[0]] = 1                       # a speck of tissue outside
    lab[i[1], j[1], k[1]] = 0                                    # a one-voxel hole in the tissue
    out = sm.slice_outline(lab, volume.affine, 0.0, pixel=1e-3, min_area=4e-6)
    assert len(out.holes) == 2
    kinds = sorted(d.split(" of ")[0] for d in out.dropped)
    assert kinds == ["hole", "tissue island"], out.dropped


def test_marching_tetrahedra_sphere_closed_outward():
    step, R = 0.1, 1.0
    ax = np.arange(-1.5, 1.5 + step / 2, step)
    X, Y, Z = np.meshgrid(ax, ax, ax, indexing="ij")
    F = R - np.sqrt(X ** 2 + Y ** 2 + Z ** 2)                 # > 0 inside
    pts, tris = su.marching_tetrahedra(F, 0.0, np.full(3, -1.5), step, tmin=0.0)
    e = np.sort(su.edges(tris), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    assert np.all(counts == 2)                                   # watertight, manifold
    assert np.isclose(su.signed_volume(pts, tris), 4 / 3 * np.pi, rtol=0.02, atol=0)
    assert np.allclose(np.linalg.norm(pts, axis=1), R, rtol=0, atol=0.01)
    assert len(np.unique(su.triangle_components(tris))) == 1


def test_clip_and_cap_close_the_half_sphere():
    step = 0.1
    ax = np.arange(-1.5, 1.5 + step / 2, step)
    X, Y, Z = np.meshgrid(ax, ax, ax, indexing="ij")
    F = 1.0 - np.sqrt(X ** 2 + Y ** 2 + Z ** 2)
    pts, tris = su.marching_tetrahedra(F, 0.0, np.full(3, -1.5), step)
    pts, tris = su.clip_by_plane(pts, tris, 0, 0.05, 1.0, snap=0.3 * step)
    pts, tris = su.collapse_short_boundary_edges(pts, tris, 0.2 * step)
    loops = su.boundary_loops(tris)
    assert len(loops) == 1 and np.allclose(pts[loops[0], 0], 0.05, rtol=0, atol=1e-14)
    cap_pts, cap = hm.cap_triangulation(pts, loops, 0, step)
    P = np.vstack([pts, cap_pts])
    c = P[cap]
    flip = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])[:, 0] < 0
    cap[flip] = cap[flip][:, ::-1]
    T = np.vstack([tris, cap])
    _, counts = np.unique(np.sort(su.edges(T), axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2)
    h = 1.0 - 0.05                                                # spherical cap removed
    v = 4 / 3 * np.pi - np.pi * h ** 2 * (3 - h) / 3
    assert np.isclose(su.signed_volume(P, T), v, rtol=0.03, atol=0)


# --- meshes -------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def slice_mesh(tmp_path_factory, volume):
    out = tmp_path_factory.mktemp("slice") / "slice.msh"
    rep = sm.build_slice(volume, out, options(z=0.0, catheter=CATHETER_2D, h_catheter=4e-4,
                                             h_far=6e-3, grading=0.4))
    return out, rep


def test_slice_mesh_labels_quality_refinement(slice_mesh):
    out, rep = slice_mesh
    pts, cells = read_msh(out)
    assert set(cells) >= {"triangle", "line"}
    assert set(np.unique(cells["triangle"][1])) == {1}
    assert set(np.unique(cells["line"][1])) == {1, 2, 3}
    assert np.allclose(pts[:, 2], 0.0, rtol=0, atol=0)
    assert rep["min_sicn"] > 0.5 and rep["min_gamma"] > 0.4
    assert rep["h_near_mean"] < 0.2 * rep["h_far_mean"]
    assert rep["h_near_max"] < 3 * 4e-4
    # catheter wall nodes on the circle
    cat = np.unique(cells["line"][0][cells["line"][1] == 3])
    r = np.linalg.norm(pts[cat, :2] - CATHETER_2D, axis=1)
    assert np.allclose(r, 5e-4, rtol=1e-9, atol=0)


def test_slice_mesh_area_matches_the_mask(slice_mesh, volume):
    """Mesh area + catheter hole vs the tissue pixels of the slice: within 2 %."""
    _, rep = slice_mesh
    k = int(np.argmin(np.abs(mk.voxel_to_world(volume.affine, np.column_stack([0 * np.arange(volume.labels.shape[2])] * 2 + [np.arange(volume.labels.shape[2])]))[:, 2])))
    tissue = np.isin(volume.labels[:, :, k], (1, 2)).sum() * 2.5e-3 ** 2
    assert np.isclose(rep["measure"] + np.pi * 5e-4 ** 2, tissue, rtol=0.02, atol=0)


@pytest.fixture(scope="module")
def hemi_mesh(tmp_path_factory, volume):
    out = tmp_path_factory.mktemp("hemi") / "hemi.msh"
    rep = hm.build_hemisphere(volume, out, options(catheter=CATHETER_3D, midline_x=0.0, side="left",
                                                  h_catheter=5e-4, h_far=1.2e-2, grading=0.4,
                                                  surface_spacing=2.5e-3, surface_blur=1.5e-3))
    return out, rep


def test_hemisphere_mesh_labels_quality_refinement(hemi_mesh):
    out, rep = hemi_mesh
    pts, cells = read_msh(out)
    assert set(np.unique(cells["tetra"][1])) == {1}
    assert set(np.unique(cells["triangle"][1])) == {1, 2, 3, 4}
    assert rep["min_sicn"] > 0.1 and rep["mean_sicn"] > 0.7
    assert rep["h_near_mean"] < 0.2 * rep["h_far_mean"]
    tri, lab = cells["triangle"]
    mid = np.unique(tri[lab == 4])
    assert np.allclose(pts[mid, 0], 0.0, rtol=0, atol=1e-12)      # the midline face is flat
    assert np.all(pts[:, 0] <= 1e-12)                              # the kept side is x < 0
    cat = np.unique(tri[lab == 3])
    r = np.linalg.norm(pts[cat] - CATHETER_3D, axis=1)
    assert np.allclose(r, 5e-4, rtol=1e-6, atol=0)
    # no tetrahedron is inverted (positive volume with gmsh's orientation)
    e = pts[cells["tetra"][0][:, 1:]] - pts[cells["tetra"][0][:, :1]]
    assert np.all(np.linalg.det(e) > 0)


def test_hemisphere_volume_matches_the_mask(hemi_mesh, volume):
    """Mesh volume + catheter cavity vs the tissue voxels at x < 0 (half of the x = 0 layer):
    within 3 %."""
    _, rep = hemi_mesh
    ijk = np.argwhere(np.isin(volume.labels, (1, 2)))
    x = mk.voxel_to_world(volume.affine, ijk)[:, 0]
    vmask = (np.count_nonzero(x < -1e-9) + 0.5 * np.count_nonzero(np.abs(x) <= 1e-9)) * 2.5e-3 ** 3
    assert np.isclose(rep["measure"] + 4 / 3 * np.pi * 5e-4 ** 3, vmask, rtol=0.03, atol=0)


def test_check_quality_refuses_inverted_and_degenerate():
    with pytest.raises(mk.InputError, match="inverted"):
        meshcheck.check_quality(-0.2, 0.2)
    with pytest.raises(mk.InputError, match="degenerate"):
        meshcheck.check_quality(0.05, 0.2)
    meshcheck.check_quality(0.3, 0.2)


def test_catheter_checks(volume):
    out = sm.smooth_outline(sm.slice_outline(volume.labels, volume.affine, 0.0, pixel=1e-3,
                                           min_area=4e-6), 4e-3, 1e-3)
    with pytest.raises(mk.InputError, match="outside the tissue"):
        sm.check_catheter_2d(out, (0.2, 0.0), 5e-4, 1e-3)
    with pytest.raises(mk.InputError, match="inside a ventricle"):
        sm.check_catheter_2d(out, (VENT_X, 0.0), 5e-4, 1e-3)
    right = max(out.holes, key=lambda h: h[:, 0].max())
    edge = right[np.argmax(right[:, 0])]
    with pytest.raises(mk.InputError, match="from the ventricle"):
        sm.check_catheter_2d(out, (edge[0] + 1.2e-3, edge[1]), 5e-4, 1e-3)
    sm.check_catheter_2d(out, CATHETER_2D, 5e-4, 1e-3)


# --- command line: good and bad input ---------------------------------------------------------------------

def test_cli_slice_and_check(tmp_path, labels_file):
    out = tmp_path / "s.msh"
    r = run_cli("slice", labels_file, out, "--z", 0, "--catheter", *CATHETER_2D,
                "--h-catheter", 5e-4, "--h-far", 8e-3)
    assert r.returncode == 0, r.stderr
    assert out.is_file() and "min_sicn" in r.stdout
    r = run_cli("check", out)
    assert r.returncode == 0 and "usable" in r.stdout


def test_cli_json_parameter_file(tmp_path, labels_file):
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"kind": "slice", "z": 0.0, "catheter": list(CATHETER_2D),
                                  "h_catheter": 5e-4, "h_far": 8e-3}))
    out = tmp_path / "p.msh"
    r = run_cli(params, labels_file, out, "--h-far", 1e-2)       # the flag wins over the file
    assert r.returncode == 0, r.stderr
    assert out.is_file()


def _assert_clean_failure(r, out: Path, blamed: str, phrase: str):
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"error: {blamed}: ") and phrase in lines[0], lines[0]
    assert "Traceback" not in r.stderr
    assert not out.exists()
    assert not list(out.parent.glob(".*tmp*"))


@pytest.mark.parametrize("catheter, phrase", [((0.2, 0.0), "outside the image"),
                                              ((0.0485, 0.0), "from the cortex"),
                                              ((VENT_X, 0.0), "lies in label 3")])
def test_cli_catheter_outside_tissue(tmp_path, labels_file, catheter, phrase):
    out = tmp_path / "bad.msh"
    r = run_cli("slice", labels_file, out, "--z", 0, "--catheter", *catheter)
    _assert_clean_failure(r, out, str(labels_file), phrase)


def test_cli_missing_file_and_bad_options(tmp_path, labels_file):
    out = tmp_path / "m.msh"
    r = run_cli("slice", tmp_path / "none.nrrd", out, "--z", 0, "--catheter", *CATHETER_2D)
    _assert_clean_failure(r, out, str(tmp_path / "none.nrrd"), "no such file")
    r = run_cli("slice", labels_file, out, "--catheter", *CATHETER_2D)
    _assert_clean_failure(r, out, str(labels_file), "--z")
    r = run_cli("slice", labels_file, out, "--z", 0, "--catheter", *CATHETER_2D, "--side", "right")
    _assert_clean_failure(r, out, str(labels_file), "does not apply")
    r = run_cli("slice", labels_file, out, "--z", 0.5, "--catheter", *CATHETER_2D)
    _assert_clean_failure(r, out, str(labels_file), "outside the image")


def test_cli_user_segmentation_nifti(tmp_path, volume):
    """A user's own label volume (NIfTI, other label values) meshes the same way."""
    from preprocess import nifti

    user = np.choose(volume.labels, [0, 5, 6, 9]).astype(np.uint8)     # 1 -> 5, 2 -> 6, 3 -> 9
    path = tmp_path / "seg.nii.gz"
    nifti.write_nifti(path, user, volume.affine)
    out = tmp_path / "u.msh"
    r = run_cli("slice", path, out, "--z", 0, "--catheter", *CATHETER_2D, "--tissue-labels", 5, 6,
                "--h-catheter", 5e-4, "--h-far", 8e-3)
    assert r.returncode == 0, r.stderr
    _, cells = read_msh(out)
    assert set(np.unique(cells["line"][1])) == {1, 2, 3}
    r = run_cli("slice", path, tmp_path / "v.msh", "--z", 0, "--catheter", *CATHETER_2D)
    assert r.returncode == 2 and "no tissue (labels [1, 2])" in r.stderr


def test_cli_check_refuses_mesh_without_catheter(tmp_path):
    import gmsh

    bad = tmp_path / "square.msh"
    with meshing.gmsh_session("square"):
        s = gmsh.model.occ.addRectangle(0, 0, 0, 1, 1)
        gmsh.model.occ.synchronize()
        gmsh.model.addPhysicalGroup(1, [c for _, c in gmsh.model.getBoundary([(2, s)])], 1)
        gmsh.model.addPhysicalGroup(2, [s], 1)
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.3)
        gmsh.model.mesh.generate(2)
        gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
        gmsh.write(str(bad))
    r = run_cli("check", bad)
    assert r.returncode == 2 and r.stderr.startswith(f"error: {bad}: ")
    assert "catheter = 3" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_default_parameter_files_are_valid():
    files = sorted((ROOT / "scenarios" / "geometry").glob("*.json"))
    assert {f.stem for f in files} >= {"brain-slice", "brain-slice-coarse", "hemisphere", "hemisphere-coarse"}
    for f in files:
        p = g.read_params(f)
        kind = p.pop("kind")
        opts = g.resolve_options(kind, p, {})
        assert len(opts["catheter"]) == (2 if kind == "slice" else 3)
