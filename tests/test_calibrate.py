"""Tests of preprocess/calibrate.py: the DTI mapping (docs/model.md) and the tissue tensor chain."""

from types import SimpleNamespace

import numpy as np

from preprocess import calibrate, dti, nrrd


def rot(axis, deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = [k for k in range(3) if k != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def test_normalized_tensor_has_trace_3_and_the_same_eigenvectors():
    R = rot(2, 35.0) @ rot(0, 20.0)
    T = R @ np.diag([1.7, 0.5, 0.3]) @ R.T * 1e-9
    A = calibrate.normalized_tensor(T)
    assert np.isclose(np.trace(A), 3.0, rtol=1e-12, atol=0)
    w, v = dti.eig_sorted(A)
    w0, v0 = dti.eig_sorted(T)
    assert np.allclose(w, w0 / (2.5e-9 / 3), rtol=1e-12, atol=0)          # gamma_i / mean(gamma)
    assert np.allclose(np.abs(np.sum(v * v0, axis=0)), 1.0, rtol=0, atol=1e-12)
    # zero, negative-trace and non-finite tensors give the identity
    bad = np.stack([np.zeros((3, 3)), -np.eye(3), np.full((3, 3), np.nan)])
    assert np.allclose(calibrate.normalized_tensor(bad), np.eye(3), rtol=0, atol=0)


def test_calibration_eq15_hand_computed():
    # D = diag(3, 1, 1) 1e-9: mean(gamma) = 5/3 1e-9, gamma_i / mean = (1.8, 0.6, 0.6)
    D = np.diag([3.0, 1.0, 1.0]) * 1e-9
    A = calibrate.normalized_tensor(D)
    assert np.allclose(A, np.diag([1.8, 0.6, 0.6]), rtol=1e-12, atol=0)
    DD = calibrate.calibrate(A, 1e-11)
    KI = calibrate.calibrate(A, 1e-7)
    assert np.allclose(DD, np.diag([1.8e-11, 0.6e-11, 0.6e-11]), rtol=1e-12, atol=0)
    assert np.allclose(KI, np.diag([1.8e-7, 0.6e-7, 0.6e-7]), rtol=1e-12, atol=0)
    # mean of the calibrated eigenvalues is the reference value
    assert np.isclose(np.trace(DD) / 3, 1e-11, rtol=1e-12, atol=0)


def test_masks():
    fa = np.array([0.1, 0.3, 0.5, np.nan])
    valid = np.array([True, True, False, True])
    iso = calibrate.isotropic_mask(fa, valid, fa_isotropic_below=0.2)
    assert iso.tolist() == [True, False, True, True]
    v = calibrate.valid_mask((4,), confidence=np.array([1.0, 0.5, 0.49, 1.0]),
                             mask=np.array([1, 1, 1, 0]))
    assert v.tolist() == [True, True, False, False]


def _volume():
    """2x2x2 voxels: white matter (FA ~0.7), grey matter (FA ~0.1), a masked voxel, a
    voxel with a negative eigenvalue, CSF, and three more white-matter voxels."""
    R = rot(2, 30.0)
    wm = R @ np.diag([1.6, 0.35, 0.35]) @ R.T * 1e-9
    gm = np.diag([0.87, 0.78, 0.75]) * 1e-9
    neg = np.diag([1.5, 0.4, -0.1]) * 1e-9
    csf = 3e-9 * np.eye(3)
    T = np.stack([wm, gm, wm, neg, csf, wm, wm, wm]).reshape(2, 2, 2, 3, 3)
    conf = np.ones((2, 2, 2))
    conf.reshape(-1)[2] = 0.2
    return SimpleNamespace(tensors=T, confidence=conf), wm


def test_tissue_tensor_field_chain():
    vol, wm = _volume()
    mask = np.ones((2, 2, 2), bool)
    mask.reshape(-1)[7] = False
    tt = calibrate.tissue_tensor_analysis(vol, mask, fa_isotropic_below=0.2,
                                          confidence_threshold=0.5, floor_fraction=0.01,
                                          max_repair_share=0.2)
    # the floor is relative: 1 % of the median MD of the six valid voxels (wm x3, gm, neg,
    # csf: 0.6, 0.767, 0.767, 0.767, 0.8, 3 (1e-9) -> 0.767e-9)
    assert np.isclose(tt.median_md, 2.3e-9 / 3, rtol=1e-12, atol=0)
    assert np.isclose(tt.floor, 0.01 * 2.3e-9 / 3, rtol=1e-12, atol=0)
    A = tt.A.reshape(8, 3, 3)
    iso = tt.isotropic.reshape(-1)
    assert iso.tolist() == [False, True, True, False, True, False, False, True]
    assert tt.n_repaired == 1
    # invariants everywhere: symmetric, trace 3, positive definite
    assert np.allclose(A, np.swapaxes(A, -1, -2), rtol=0, atol=1e-12)
    assert np.allclose(np.trace(A, axis1=1, axis2=2), 3.0, rtol=1e-12, atol=0)
    assert np.all(np.linalg.eigvalsh(A) > 0)
    assert np.allclose(A[iso], np.eye(3), rtol=0, atol=0)
    assert np.allclose(A[0], calibrate.normalized_tensor(wm), rtol=1e-10, atol=1e-12)
    # the repaired voxel keeps its eigenvectors, smallest eigenvalue floor / mean
    w = np.linalg.eigvalsh(A[3])
    assert np.isclose(w[0], tt.floor / ((1.5e-9 + 0.4e-9 + tt.floor) / 3), rtol=1e-8, atol=0)
    assert np.allclose(calibrate.tissue_tensor_field(vol, mask, floor_fraction=0.01,
                                                     max_repair_share=0.2), tt.A, rtol=0, atol=0)


def test_calibrate_cli(tmp_path, capsys):
    vol, _ = _volume()
    A = np.eye(4) * 2e-3
    A[3, 3] = 1
    nrrd.write_nrrd_tensors(tmp_path / "v.nhdr", vol.tensors * 1e6, A, confidence=vol.confidence)
    out = tmp_path / "fields" / "A.npz"
    assert calibrate.main([str(tmp_path / "v.nhdr"), str(out), "--Dbar", "2e-12",
                           "--max-repair-share", "0.2"]) == 0
    z = np.load(out)
    assert z["A"].shape == (2, 2, 2, 3, 3)
    assert np.allclose(z["D"], 2e-12 * z["A"], rtol=1e-12, atol=0)
    assert np.allclose(z["affine"], A, rtol=0, atol=1e-15)
    assert "1 tensors repaired" in capsys.readouterr().out
    assert calibrate.main([str(tmp_path / "none.nhdr"), str(out)]) == 2
    assert "error: " in capsys.readouterr().err
