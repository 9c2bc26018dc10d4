"""Tests of preprocess/dti.py: eigen-analysis, FA/MD, SPD repair, units, loading, the CLI."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from preprocess import dti, nifti, nrrd

REPO = Path(__file__).resolve().parents[1]


def rotation_z(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# --- pure functions -----------------------------------------------------------------------------

def test_eig_sorted_descending_columns_and_reconstruction():
    R = rotation_z(30.0)
    T = R @ np.diag([3.0, 1.0, 2.0]) @ R.T * 1e-9
    evals, evecs = dti.eig_sorted(T[None])
    assert np.allclose(evals[0], [3e-9, 2e-9, 1e-9], rtol=1e-12, atol=0)
    # column k belongs to eigenvalue k: the first is the rotated x axis, the second z
    assert np.allclose(np.abs(evecs[0][:, 0]), np.abs(R[:, 0]), rtol=0, atol=1e-12)
    assert np.allclose(np.abs(evecs[0][:, 1]), [0, 0, 1], rtol=0, atol=1e-12)
    V = evecs[0]
    assert np.allclose(V.T @ V, np.eye(3), rtol=0, atol=1e-12)
    assert np.allclose(V @ np.diag(evals[0]) @ V.T, T, rtol=0, atol=1e-21)
    # sign convention: the largest component of every eigenvector is positive
    big = np.argmax(np.abs(V), axis=0)
    assert np.all(V[big, [0, 1, 2]] > 0)


def test_eig_sorted_keeps_leading_shape_and_non_finite():
    rng = np.random.default_rng(0)
    T = rng.normal(size=(2, 3, 4, 3, 3))
    T = T + np.swapaxes(T, -1, -2)
    T[1, 2, 3, 0, 0] = np.nan
    w, v = dti.eig_sorted(T)
    assert w.shape == (2, 3, 4, 3) and v.shape == (2, 3, 4, 3, 3)
    assert np.all(np.isnan(w[1, 2, 3])) and np.all(np.isfinite(w[0]))
    assert np.all(np.diff(w[0], axis=-1) <= 0)


def test_fa_and_md_hand_computed():
    e = np.array([[3.0, 1.0, 1.0], [1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                  [1.7, 0.3, 0.2]]) * 1e-9
    fa = dti.fractional_anisotropy(e)
    # diag(3,1,1): sqrt(1/2) sqrt(2^2 + 0 + 2^2) / sqrt(9 + 1 + 1) = sqrt(0.5) sqrt(8) / sqrt(11)
    assert np.isclose(fa[0], np.sqrt(0.5) * np.sqrt(8.0) / np.sqrt(11.0), rtol=1e-12, atol=0)
    assert np.isclose(fa[1], 0.0, rtol=0, atol=1e-12)
    assert np.isclose(fa[2], 1.0, rtol=1e-12, atol=0)
    assert fa[3] == 0.0
    # (1.7, 0.3, 0.2): squares of differences 1.96, 0.01, 2.25 -> sqrt(0.5 * 4.22) / sqrt(3.02)
    assert np.isclose(fa[4], np.sqrt(0.5 * 4.22) / np.sqrt(3.02), rtol=1e-12, atol=0)
    md = dti.mean_diffusivity(e)
    assert np.allclose(md, np.array([5 / 3, 1.0, 1 / 3, 0.0, 2.2 / 3]) * 1e-9, rtol=1e-12, atol=0)


def test_repair_spd_counts_and_raises_only_the_bad_eigenvalues():
    R = rotation_z(20.0)
    good = R @ np.diag([2.0, 1.0, 0.5]) @ R.T * 1e-9
    bad = R @ np.diag([2.0, 1.0, -0.5]) @ R.T * 1e-9
    zero = np.zeros((3, 3))
    T = np.stack([good, bad, zero, bad])
    where = np.array([True, True, True, False])
    out, n = dti.repair_spd(T, 1e-11, where=where)
    assert n == 2                                       # bad and zero; the last is not looked at
    assert np.allclose(out[0], good, rtol=0, atol=0)
    assert np.allclose(out[3], bad, rtol=0, atol=0)
    w, v = dti.eig_sorted(out[1])
    assert np.allclose(w, [2e-9, 1e-9, 1e-11], rtol=1e-9, atol=0)
    assert np.allclose(np.abs(v[:, 0]), np.abs(R[:, 0]), rtol=0, atol=1e-9)
    assert np.allclose(out[2], 1e-11 * np.eye(3), rtol=1e-12, atol=0)
    with pytest.raises(ValueError):
        dti.repair_spd(T, 0.0)


def test_diffusivity_unit_decision():
    T = np.broadcast_to(np.eye(3), (10, 3, 3))
    assert dti.diffusivity_scale(T * 0.8e-3)[0] == 1e-6        # mm^2/s
    assert dti.diffusivity_scale(T * 0.8e-9)[0] == 1.0         # m^2/s
    assert dti.diffusivity_scale(T * 800.0)[0] == 1e-12        # um^2/s
    f, text = dti.diffusivity_scale(T * 0.8e-9, "mm2/s")
    assert f == 1e-6 and "mm2/s" in text
    assert dti.diffusivity_scale(T * 0.0)[0] is None
    # only the brain voxels decide: background of large values is ignored
    T2 = np.concatenate([T * 0.8e-3, T * 5.0])
    valid = np.r_[np.ones(10, bool), np.zeros(10, bool)]
    assert dti.diffusivity_scale(T2, "auto", valid)[0] == 1e-6


# --- loading -------------------------------------------------------------------------------------------

def small_volume(tmp_path, name="v.nhdr", mf=None, value=None):
    """A 3x2x2 tensor volume in mm^2/s, principal axis along x, written as teem does."""
    T = np.zeros((3, 2, 2, 3, 3))
    T[...] = np.diag([1.7e-3, 0.3e-3, 0.3e-3]) if value is None else value
    conf = np.ones((3, 2, 2))
    conf[0, 0, 0] = 0.0
    A = np.diag([2e-3, 2e-3, 2e-3, 1.0])
    A[:3, 3] = [-0.01, 0.0, 0.02]
    nrrd.write_nrrd_tensors(tmp_path / name, T, A, confidence=conf)
    if mf is not None:
        # the same numbers, declared to be in the measurement frame mf (columns = its axes)
        text = (tmp_path / name).read_text()
        vec = " ".join("(" + ",".join(f"{v:.17g}" for v in col) + ")" for col in np.asarray(mf).T)
        text = text.replace("measurement frame: (1,0,0) (0,1,0) (0,0,1)", f"measurement frame: {vec}")
        (tmp_path / name).write_text(text)
    return tmp_path / name, T, A


def test_load_dti_nrrd_units_frame_and_confidence(tmp_path):
    p, T, A = small_volume(tmp_path)
    vol = dti.load_dti(p)
    assert vol.tensors.shape == (3, 2, 2, 3, 3) and vol.tensors.dtype == np.float64
    assert np.allclose(vol.tensors, T * 1e-6, rtol=1e-6, atol=0)          # mm^2/s -> m^2/s
    assert "mm2/s" in vol.unit_decision
    assert np.allclose(vol.affine, A, rtol=0, atol=1e-15)
    assert vol.confidence[0, 0, 0] == 0.0 and vol.confidence[1, 1, 1] == 1.0
    assert np.allclose(dti.load_dti(p, diffusivity_unit="m2/s").tensors, T, rtol=1e-6, atol=0)


def test_load_dti_nifti_fsl(tmp_path):
    T = np.zeros((2, 2, 2, 3, 3))
    T[...] = np.diag([1.7e-3, 0.3e-3, 0.3e-3])
    T[..., 0, 1] = T[..., 1, 0] = 0.2e-3
    A = np.diag([2e-3, 2e-3, 2e-3, 1.0])
    nifti.write_nifti_tensors(tmp_path / "dti_tensor.nii.gz", T, A)    # fsl layout and frame
    vol = dti.load_dti(tmp_path / "dti_tensor.nii.gz")
    assert vol.confidence is None
    assert np.allclose(vol.tensors, T * 1e-6, rtol=1e-6, atol=1e-16)


# --- the inspect CLI -------------------------------------------------------------------------------

def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "preprocess.dti", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def test_inspect_writes_world_frame_outputs(tmp_path):
    # stored in a measurement frame rotated by 90 degrees about z: the world principal
    # axis of the tensor that is along x in the file's frame is y
    p, T, A = small_volume(tmp_path, mf=rotation_z(90.0))
    out = tmp_path / "out"
    r = run_cli("inspect", p, "--out", out, "--Dbar", "2e-11", "--Kbar", "3e-8")
    assert r.returncode == 0, r.stderr
    assert (out / "summary.txt").read_text() == r.stdout
    assert "3 x 2 x 2 voxels" in r.stdout and "mm2/s" in r.stdout and "11 valid" in r.stdout
    evals, evecs = np.load(out / "evals.npy"), np.load(out / "evecs.npy")
    fa, md = np.load(out / "fa.npy"), np.load(out / "md.npy")
    D, K, Am = np.load(out / "D.npy"), np.load(out / "K.npy"), np.load(out / "A.npy")
    assert evals.shape == (3, 2, 2, 3) and evecs.shape == D.shape == K.shape == (3, 2, 2, 3, 3)
    assert np.allclose(evals[1, 1, 1], [1.7e-9, 0.3e-9, 0.3e-9], rtol=1e-6, atol=0)
    assert np.allclose(np.abs(evecs[1, 1, 1][:, 0]), [0, 1, 0], rtol=0, atol=1e-6)
    assert np.isclose(md[1, 1, 1], 2.3e-9 / 3, rtol=1e-6, atol=0)
    assert np.isclose(fa[1, 1, 1], dti.fractional_anisotropy(np.array([1.7, 0.3, 0.3])), rtol=1e-6, atol=0)
    # calibrated: gamma_i,D = Dbar gamma_i / mean(gamma), along world y
    g = np.array([1.7, 0.3, 0.3]) / (2.3 / 3)
    assert np.allclose(D[1, 1, 1], 2e-11 * np.diag([g[1], g[0], g[2]]), rtol=1e-5, atol=1e-17)
    assert np.allclose(K[1, 1, 1], 3e-8 * np.diag([g[1], g[0], g[2]]), rtol=1e-5, atol=1e-14)
    # the zero-confidence voxel is masked: isotropic
    assert np.allclose(Am[0, 0, 0], np.eye(3), rtol=0, atol=0)
    assert np.allclose(np.load(out / "affine.npy"), A, rtol=0, atol=1e-15)
    assert not list(out.glob(".*tmp*"))


def _assert_failed_cleanly(r, out, name):
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ") and name in lines[0]
    assert "Traceback" not in r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_inspect_bad_inputs_fail_with_one_line(tmp_path):
    out = tmp_path / "out"
    p, _, _ = small_volume(tmp_path, "phantom.nhdr")
    cases = []
    bad = tmp_path / "magic.nrrd"
    bad.write_bytes(b"P5\n1 1\n255\n\x00")
    cases.append((bad, "not an NRRD file"))
    trunc = tmp_path / "trunc.nhdr"
    trunc.write_text(p.read_text().replace("phantom.raw.gz", "trunc.raw.gz"))
    (tmp_path / "trunc.raw.gz").write_bytes((tmp_path / "phantom.raw.gz").read_bytes()[:-20])
    cases.append((trunc, "gzip"))
    sizes = tmp_path / "sizes.nhdr"
    sizes.write_text(p.read_text().replace("sizes: 7 3 2 2", "sizes: 7 3 2"))
    cases.append((sizes, "field 'sizes': 3 values given but dimension is 4"))
    nan_p, _, _ = small_volume(tmp_path, "nan.nhdr", value=np.full((3, 3), np.nan))
    cases.append((nan_p, "non-finite"))
    cases.append((tmp_path / "missing.nhdr", "no such file"))
    (tmp_path / "x.vtk").write_text("# vtk DataFile Version 3.0\n")
    cases.append((tmp_path / "x.vtk", "unknown volume format"))
    for path, problem in cases:
        r = run_cli("inspect", path, "--out", out)
        _assert_failed_cleanly(r, out, path.name)
        assert problem in r.stderr, r.stderr


def test_inspect_failure_removes_stale_outputs(tmp_path):
    p, _, _ = small_volume(tmp_path)
    out = tmp_path / "out"
    assert run_cli("inspect", p, "--out", out).returncode == 0
    assert (out / "D.npy").exists()
    mask = tmp_path / "mask.nrrd"
    nrrd.write_nrrd_volume(mask, np.ones((2, 2, 2), np.uint8), np.eye(4))    # wrong shape
    r = run_cli("inspect", p, "--out", out, "--mask", mask)
    _assert_failed_cleanly(r, out, "mask.nrrd")
    assert "shape" in r.stderr


def test_inspect_main_in_process(tmp_path, capsys):
    p, _, A = small_volume(tmp_path)
    mask = tmp_path / "mask.nrrd"
    m = np.ones((3, 2, 2), np.uint8)
    m[2] = 0
    nrrd.write_nrrd_volume(mask, m, A)
    assert dti.main(["inspect", str(p), "--out", str(tmp_path / "o"), "--mask", str(mask)]) == 0
    assert "7 valid" in capsys.readouterr().out         # 12 - 1 low confidence - 4 outside mask
    assert np.allclose(np.load(tmp_path / "o" / "A.npy")[2], np.eye(3), rtol=0, atol=0)
