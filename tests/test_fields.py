"""Tests of preprocess/fields.py: log-Euclidean interpolation, world -> voxel mapping, the
FreeFEM array format (with a FreeFEM read-back), and the command line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from preprocess import fields as fl
from preprocess import mask as mk
from preprocess import nrrd
from tests.test_convert import FREEFEM, run_freefem, slice_and_hemi  # noqa: F401 (fixture)
from tests.test_geometry import synthetic_labels

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def random_spd(rng, shape, spread=2.0):
    """SPD tensors (shape + (3, 3)) with eigenvalues in [1/spread, spread], random frames."""
    n = int(np.prod(shape))
    Q, _ = np.linalg.qr(rng.standard_normal((n, 3, 3)))
    w = np.exp(rng.uniform(-np.log(spread), np.log(spread), (n, 3)))
    return np.einsum("nik,nk,njk->nij", Q, w, Q).reshape(shape + (3, 3))


def rotation(a, b, c):
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(c), -np.sin(c)], [0, np.sin(c), np.cos(c)]])
    return Rz @ Ry @ Rx


AFFINE = np.eye(4)
AFFINE[:3, :3] = rotation(0.4, -0.3, 0.7) @ np.diag([1.5e-3, 2e-3, 3e-3])   # rotated, anisotropic
AFFINE[:3, 3] = [0.01, -0.02, 0.005]


# --- interpolation ----------------------------------------------------------------------------------

def test_log_exp_round_trip():
    A = random_spd(np.random.default_rng(0), (50,), spread=20.0)
    assert np.allclose(fl.spd_exp(fl.spd_log(A)), A, rtol=1e-12, atol=1e-12)
    assert np.allclose(fl.vec6_to_sym(fl.sym_to_vec6(A)), A, rtol=1e-14, atol=1e-14)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), spread=st.floats(1.0, 50.0),
       frac=arrays(np.float64, (20, 3), elements=st.floats(0.0, 1.0)))
def test_interpolation_keeps_spd_and_trace(seed, spread, frac):
    rng = np.random.default_rng(seed)
    A = random_spd(rng, (3, 3, 3), spread)
    ijk = frac * 2.0                                             # anywhere in the 3x3x3 grid
    out = fl.vertex_fields(A, np.eye(4), ijk)["A"]
    assert np.allclose(out, np.swapaxes(out, 1, 2), rtol=0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(out) > 0)
    assert np.allclose(np.trace(out, axis1=1, axis2=2), 3.0, rtol=1e-12, atol=0)
    fa = fl.fractional_anisotropy(out)
    assert np.all((fa >= 0) & (fa <= 1))


def test_constant_field_and_voxel_centres_exact():
    rng = np.random.default_rng(3)
    A0 = random_spd(rng, (1,))[0]
    A0 *= 3 / np.trace(A0)
    const = np.broadcast_to(A0, (4, 3, 5, 3, 3)).copy()
    pts = mk.voxel_to_world(AFFINE, rng.uniform(0, [3, 2, 4], (30, 3)))
    out = fl.vertex_fields(const, AFFINE, pts)["A"]
    assert np.allclose(out, A0, rtol=1e-12, atol=1e-13)
    A = random_spd(rng, (4, 3, 5))
    A *= 3 / np.trace(A, axis1=-2, axis2=-1)[..., None, None]
    ijk = np.array([[0, 0, 0], [3, 2, 4], [1, 2, 3], [2, 0, 1]])
    out = fl.vertex_fields(A, AFFINE, mk.voxel_to_world(AFFINE, ijk))["A"]
    assert np.allclose(out, A[ijk[:, 0], ijk[:, 1], ijk[:, 2]], rtol=1e-11, atol=1e-12)


def test_identity_and_isotropic_give_identity():
    I = np.broadcast_to(np.eye(3), (3, 3, 3, 3, 3)).copy()
    iso = I * np.linspace(0.5, 4, 27).reshape(3, 3, 3)[..., None, None]   # c(x) I, varying c
    pts = np.random.default_rng(4).uniform(0, 2, (25, 3))
    for field in (I, iso):
        f = fl.vertex_fields(field, np.eye(4), pts)
        assert np.allclose(f["A"], np.eye(3), rtol=0, atol=1e-13)
        assert np.allclose(f["fa"], 0.0, rtol=0, atol=1e-7)


def test_world_to_voxel_with_rotated_anisotropic_affine():
    """log A linear in WORLD coordinates is reproduced exactly by log-Euclidean trilinear
    interpolation at any world point, through the inverse of a rotated, anisotropic affine
    with an origin."""
    rng = np.random.default_rng(5)
    L0, Lx, Ly, Lz = (fl.spd_log(random_spd(rng, (1,))[0]) for _ in range(4))
    shape = (5, 4, 6)
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3)
    w = mk.voxel_to_world(AFFINE, ijk) / 0.01                    # O(1) coefficients
    L = L0 + w[:, 0, None, None] * Lx + w[:, 1, None, None] * Ly + w[:, 2, None, None] * Lz
    A = fl.spd_exp(L).reshape(shape + (3, 3))
    q = mk.voxel_to_world(AFFINE, rng.uniform(0, np.array(shape) - 1, (40, 3)))
    wq = q / 0.01
    expect = fl.spd_exp(L0 + wq[:, 0, None, None] * Lx + wq[:, 1, None, None] * Ly + wq[:, 2, None, None] * Lz)
    expect *= 3 / np.trace(expect, axis1=1, axis2=2)[:, None, None]
    got = fl.vertex_fields(A, AFFINE, q)["A"]
    assert np.allclose(got, expect, rtol=1e-10, atol=1e-12)
    # scalar trilinear sampling of a linear function is exact as well
    f = (w @ np.array([1.0, -2.0, 0.5]) + 3.0).reshape(shape)
    assert np.allclose(mk.sample_linear(f, mk.world_to_voxel(AFFINE, q)), wq @ [1.0, -2.0, 0.5] + 3.0,
                       rtol=1e-12, atol=1e-12)


def test_outside_vertices_error_or_grey_matter():
    A = random_spd(np.random.default_rng(6), (3, 3, 3))
    pts = np.array([[1.0, 1.0, 1.0], [2.5, 1.0, 1.0], [1.0, -0.7, 1.0], [0.5, 0.5, 0.5]])
    with pytest.raises(mk.InputError, match=r"2 of 4 mesh vertices lie outside the image, e\.g\. at \(2\.5, 1, 1\)"):
        fl.vertex_fields(A, np.eye(4), pts)
    brain = np.zeros((3, 3, 3))
    brain[:2, :2, :2] = 1                                        # vertex (2, 2, 2) region is not brain
    with pytest.raises(mk.InputError, match="brain mask"):
        fl.vertex_fields(A, np.eye(4), np.array([[0.2, 0.2, 0.2], [2.0, 2.0, 2.0]]), brain=brain)
    vessels = np.ones((3, 3, 3))
    f = fl.vertex_fields(A, np.eye(4), pts, vessels=vessels, outside="grey-matter")
    assert list(f["outside"]) == [False, True, True, False]
    assert np.allclose(f["A"][1:3], np.eye(3), rtol=0, atol=0)
    assert list(f["vascular"]) == [1.0, 0.0, 0.0, 1.0]


# --- the FreeFEM array format ------------------------------------------------------------------------

def test_array_format_round_trip():
    rng = np.random.default_rng(7)
    v = np.concatenate([rng.standard_normal(23) * 10.0 ** rng.integers(-300, 300, 23), [0.0, -0.0, 1 / 3]])
    text = fl.format_freefem_array(v)
    assert text.split()[0] == str(len(v))
    back = fl.parse_freefem_array(text)
    assert np.array_equal(back, v)                               # %.17g: bit-exact
    with pytest.raises(ValueError, match="announces"):
        fl.parse_freefem_array("3\n1 2\n")
    assert np.array_equal(fl.interleave(np.arange(18.0).reshape(2, 3, 3), 2), [0, 1, 4, 9, 10, 13])
    assert np.array_equal(fl.interleave(np.arange(9.0).reshape(1, 3, 3), 3), [0, 1, 2, 4, 5, 8])


@pytest.mark.skipif(FREEFEM is None, reason="FreeFem++ not installed")
@pytest.mark.parametrize("name, dim, ncomp", [("s", 2, 3), ("h", 3, 6)])
def test_freefem_reads_the_field_files(tmp_path, slice_and_hemi, name, dim, ncomp):
    """fields.py writes, FreeFEM reads with `f >> a` (and into [P1, P1, P1]) on the .mesh:
    component c of vertex v is x + 100 y + 10 c, compared with FreeFEM's own x, y."""
    from preprocess.convert import read_medit

    mesh = slice_and_hemi / f"{name}.mesh"
    P, _ = read_medit(mesh)
    vals = (P[:, 0] + 100 * P[:, 1])[:, None] + 10.0 * np.arange(ncomp)[None, :]
    ff = tmp_path / f"{name}-A.txt"
    fl.write_freefem_array(ff, vals.ravel())
    out = run_freefem("-mesh", mesh, "-dim", dim, "-field", ff, "-ncomp", ncomp)
    assert float(out["field-error"][0]) <= 1e-12
    key = "P1P1P1" if ncomp == 3 else "P1x6"                     # read into the vector space
    assert np.allclose([float(v) for v in out[key]], 0.0, rtol=0, atol=1e-10)


# --- command line ----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def dti_files(tmp_path_factory):
    """Synthetic DTI (NRRD, mm^2/s as scanners write): white matter with fibres along y,
    grey matter isotropic; labels and a vessel slab at x > 20 mm."""
    d = tmp_path_factory.mktemp("dti")
    lab, aff = synthetic_labels()
    D = np.zeros(lab.shape + (3, 3))
    D[lab == 1] = np.diag([0.8e-3] * 3)
    D[lab == 2] = np.diag([0.4e-3, 1.4e-3, 0.4e-3])
    D[lab == 3] = np.diag([3e-3] * 3)
    nrrd.write_nrrd_tensors(d / "dti.nhdr", D, aff, confidence=(lab > 0).astype(float))
    nrrd.write_nrrd_volume(d / "labels.nrrd", lab, aff)
    ijk = np.argwhere(np.ones(lab.shape, bool))
    ves = (mk.voxel_to_world(aff, ijk)[:, 0] > 0.02).reshape(lab.shape).astype(np.uint8) * (lab > 0)
    nrrd.write_nrrd_volume(d / "vessels.nrrd", ves.astype(np.uint8), aff)
    return d


def run_fields(*args):
    return subprocess.run([PY, "-m", "preprocess.fields", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_cli_writes_the_contract_files(tmp_path, dti_files, slice_and_hemi):
    from preprocess.convert import read_medit

    for name, dim, extra in (("s", 2, ["--slice-z", 0.0]), ("h", 3, [])):
        prefix = tmp_path / name
        r = run_fields(dti_files / "dti.nhdr", slice_and_hemi / f"{name}.mesh", prefix, *extra,
                       "--labels", dti_files / "labels.nrrd", "--vessels", dti_files / "vessels.nrrd")
        assert r.returncode == 0, r.stderr
        P, _ = read_medit(slice_and_hemi / f"{name}.mesh")
        n = len(P)
        A = fl.read_freefem_array(Path(f"{prefix}-A.txt")).reshape(n, 3 if dim == 2 else 6)
        vas = fl.read_freefem_array(Path(f"{prefix}-vascular.txt"))
        fa = fl.read_freefem_array(Path(f"{prefix}-fa.txt"))
        assert len(vas) == n and len(fa) == n
        assert np.all((vas >= 0) & (vas <= 1)) and np.all((fa >= 0) & (fa <= 1))
        x = P[:, 0]
        deep = np.linalg.norm(P / [0.05, 0.06, 0.04][:P.shape[1]], axis=1) < 0.75      # > 1 voxel inside
        assert np.all(vas[x < 0.015] == 0) and np.all(vas[deep & (x > 0.026)] > 0.999)
        Axx, Axy, Ayy = (A[:, 0], A[:, 1], A[:, 2]) if dim == 2 else (A[:, 0], A[:, 1], A[:, 3])
        assert np.all(Axx * Ayy - Axy ** 2 > 0)                   # in-plane block SPD
        # white-matter core (r < 0.7 of the brain, away from the ventricles): fibres along y
        core = np.linalg.norm(P / [0.05, 0.06, 0.04][:P.shape[1]], axis=1) < 0.6
        core &= np.abs(np.abs(x) - 0.015) > 0.01
        assert core.sum() > 5
        assert np.allclose(Ayy[core], 3 * 1.4 / 2.2, rtol=1e-5, atol=0)
        assert np.allclose(Axy[core], 0.0, rtol=0, atol=1e-6)


def test_cli_errors_leave_no_output(tmp_path, dti_files, slice_and_hemi):
    prefix = tmp_path / "bad"
    mesh = slice_and_hemi / "s.mesh"
    cases = [((dti_files / "dti.nhdr", mesh, prefix), str(mesh), "needs the slice height"),
             ((dti_files / "dti.nhdr", mesh, prefix, "--slice-z", 0.3), str(mesh), "lie outside the image"),
             ((tmp_path / "none.nhdr", mesh, prefix, "--slice-z", 0.0), str(tmp_path / "none.nhdr"), "no such file"),
             ((dti_files / "dti.nhdr", tmp_path / "none.mesh", prefix, "--slice-z", 0.0), str(tmp_path / "none.mesh"),
              "no such file")]
    for args, blamed, phrase in cases:
        r = run_fields(*args)
        assert r.returncode == 2, r.stderr
        line = r.stderr.strip()
        assert "\n" not in line and line.startswith(f"error: {blamed}: ") and phrase in line, line
        assert not list(tmp_path.glob("bad*")) and not list(tmp_path.glob(".bad*"))
