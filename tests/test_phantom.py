"""Tests of preprocess/phantom.py: files as teem writes them, determinism, tissue values,
tract coherence, anatomy, catheter facts, and the pictures."""

import re
from pathlib import Path

import numpy as np
import pytest

from preprocess import calibrate, dti, nrrd, phantom

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """The default phantom (seed 0, 1.5 mm), written and read back as a user would."""
    out = tmp_path_factory.mktemp("phantom")
    assert phantom.main([str(out)]) == 0
    vol = dti.load_dti(out / "phantom-dti.nhdr")
    labels = nrrd.read_nrrd(out / "phantom-labels.nrrd")
    vessels = nrrd.read_nrrd(out / "phantom-vessels.nrrd")
    tt = calibrate.tissue_tensor_analysis(vol, labels.data > 0)
    return dict(out=out, vol=vol, labels=labels, vessels=vessels, tt=tt)


def world_grid(vol):
    idx = np.indices(vol.shape).reshape(3, -1).T
    xyz = idx @ vol.affine[:3, :3].T + vol.affine[:3, 3]
    return xyz.reshape(vol.shape + (3,)) * 1e3          # [mm]


def test_files_are_written_as_teem_writes_them(written):
    out = written["out"]
    assert sorted(p.name for p in out.iterdir()) == sorted(phantom.FILES)
    text = (out / "phantom-dti.nhdr").read_text()
    assert text == (
        "NRRD0004\n"
        "# Complete NRRD file format specification at:\n"
        "# http://teem.sourceforge.net/nrrd/format.html\n"
        "type: float\n"
        "dimension: 4\n"
        "space: right-anterior-superior\n"
        "sizes: 7 100 120 80\n"
        "space directions: none (1.5,0,0) (0,1.5,0) (0,0,1.5)\n"
        "kinds: 3D-masked-symmetric-matrix space space space\n"
        "endian: little\n"
        "encoding: gzip\n"
        "space origin: (-74.25,-89.25,-59.25)\n"
        "measurement frame: (1,0,0) (0,1,0) (0,0,1)\n"
        "data file: phantom-dti.raw.gz\n")
    for img in (written["labels"], written["vessels"]):
        assert img.data.dtype == np.uint8
        assert np.allclose(img.affine, written["vol"].affine, rtol=0, atol=1e-12)   # one frame
    assert set(np.unique(written["labels"].data)) == {0, 1, 2, 3}
    assert set(np.unique(written["vessels"].data)) == {0, 1}
    # stored like scanner data, in mm^2/s; confidence 1 in the brain, 0 outside
    assert "mm2/s" in written["vol"].unit_decision
    assert np.array_equal(written["vol"].confidence > 0, written["labels"].data > 0)


def test_same_seed_same_bytes_other_seed_other_folds(tmp_path):
    for d, seed in (("a", 3), ("b", 3), ("c", 4)):
        assert phantom.main([str(tmp_path / d), "--seed", str(seed), "--voxel-mm", "3"]) == 0
    for f in phantom.FILES:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    assert (tmp_path / "a" / "phantom-labels.nrrd").read_bytes() != \
        (tmp_path / "c" / "phantom-labels.nrrd").read_bytes()


def test_brain_volume_and_hemispheres(written):
    lab = written["labels"].data
    litres = np.count_nonzero(lab) * 1.5 ** 3 * 1e-6
    assert 1.0 <= litres <= 1.6
    xyz = world_grid(written["vol"])
    brain = lab > 0
    ext = [np.ptp(xyz[..., a][brain]) for a in range(3)]
    assert 130 < ext[0] < 150 and 160 < ext[1] < 180 and 95 < ext[2] < 115
    # the fissure separates the hemispheres above the callosum: no tissue at x = 0 up there
    top = (np.abs(xyz[..., 0]) < 1.0) & (xyz[..., 2] > 35)
    assert not brain[top].any()


def test_values_per_tissue(written):
    lab, tt = written["labels"].data, written["tt"]
    grey, white, csf = lab == 1, lab == 2, lab == 3
    assert 0.05 <= np.median(tt.fa[grey]) <= 0.15
    assert np.allclose(np.median(tt.md[grey]), phantom.MD_GREY, rtol=0.05, atol=0)
    assert np.allclose(np.median(tt.md[white]), phantom.MD_WHITE, rtol=0.05, atol=0)
    assert np.allclose(np.median(tt.md[csf]), phantom.MD_CSF, rtol=0.05, atol=0)
    assert np.percentile(tt.fa[csf], 99) < 0.05
    assert 0.35 < np.median(tt.fa[white]) < 0.7
    # tract cores: FA 0.5 .. 0.85
    xyz = world_grid(written["vol"])
    for centre in ((0, 0, 23), (0, 30, 17), (0, -38, 16), (36, 0, 19), (-36, 0, 19), (9, -10, 32),
                   (18, 0, 0)):
        d = np.linalg.norm(xyz - np.asarray(centre, float), axis=-1)
        near = (d < 2.5) & white
        assert near.any(), centre
        assert 0.5 <= np.median(tt.fa[near]) <= 0.85, centre
    # every voxel of the brain is positive definite
    assert np.all(tt.evals[lab > 0][:, 2] > 0)


def test_corpus_callosum_runs_left_right_at_the_midline(written):
    lab, tt = written["labels"].data, written["tt"]
    xyz = world_grid(written["vol"])
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    z_cc = 23.0 - 7.0 * ((y + 3.0) / 38.0) ** 2
    body = (np.abs(x) < 3) & (np.abs(z - z_cc) < 2) & (y > -38) & (y < 32) & (lab == 2)
    assert body.sum() > 50
    e1 = tt.evecs[..., :, 0][body]
    assert np.mean(np.abs(e1[:, 0]) > 0.9) > 0.95
    # further out the fibres rise: the x component falls, the z component grows, the sign
    # of e1_z e1_x follows the side (a symmetric arch)
    for side in (1, -1):
        lat = (np.abs(x - side * 15) < 2) & (np.abs(y) < 5) & (lab == 2) & \
              (np.abs(z - (23 + 0.013 * 225)) < 1.5)
        e = tt.evecs[..., :, 0][lat]
        assert lat.any() and np.median(np.abs(e[:, 0])) > 0.8
        assert np.median(np.sign(e[:, 0] * e[:, 2])) == side


def test_ventricles_one_per_hemisphere_butterfly(written):
    lab = written["labels"].data
    xyz = world_grid(written["vol"])
    k = int(np.argmin(np.abs(xyz[0, 0, :, 2] - phantom.DEFAULT_SLICE_Z_M * 1e3)))
    sl, x, y = lab[:, :, k] == 3, xyz[:, :, k, 0], xyz[:, :, k, 1]
    assert (sl & (x > 0)).sum() > 50 and (sl & (x < 0)).sum() > 50
    assert not (sl & (np.abs(x) < 2.0)).any()                        # the septum
    # wings: the ends (frontal horns, atria) lie farther out than the bodies
    body = np.abs(x[sl & (np.abs(y + 5) < 5)]).mean()
    front = np.abs(x[sl & (y > 15)]).mean()
    back = np.abs(x[sl & (y < -30)]).mean()
    assert front > body + 2 and back > body + 5
    litres = np.count_nonzero(lab == 3) * 1.5 ** 3 * 1e-6
    assert 0.005 < litres < 0.05


def test_vessels(written):
    v = written["vessels"].data > 0
    lab = written["labels"].data
    assert not (v & (lab == 0)).any()
    frac = v.sum() / (lab > 0).sum()
    assert 0.005 < frac < 0.05
    xyz = world_grid(written["vol"])
    assert v[xyz[..., 0] > 0].sum() > 500 and v[xyz[..., 0] < 0].sum() > 500
    k = int(np.argmin(np.abs(xyz[0, 0, :, 2] - phantom.DEFAULT_SLICE_Z_M * 1e3)))
    assert v[:, :, k].sum() > 20                                     # the slice shows vessels


def test_catheter_position(written):
    lab, tt = written["labels"].data, written["tt"]
    vol = written["vol"]
    inv = np.linalg.inv(vol.affine)
    c = np.array([*phantom.DEFAULT_CATHETER_XY_M, phantom.DEFAULT_SLICE_Z_M])
    assert np.allclose(c, phantom.DEFAULT_CATHETER_M, rtol=0, atol=0)
    i = tuple(np.rint(inv @ np.r_[c, 1.0])[:3].astype(int))
    assert lab[i] == 2 and written["vessels"].data[i] == 0
    xyz = world_grid(vol) * 1e-3
    d = np.linalg.norm(xyz - c, axis=-1)
    assert d[lab == 3].min() > 0.010          # >= 10 mm from the ventricles
    assert d[lab == 0].min() > 0.025          # >= 25 mm from the outside
    assert d[lab == 1].min() > 0.008          # the lentiform nucleus is the nearest grey
    # a tract running in the slice plane: the in-plane tensor is anisotropic, along y
    D2 = vol.tensors[i][:2, :2]
    w, v = np.linalg.eigh(D2)
    assert w[1] / w[0] > 1.5 and abs(v[1, 1]) > 0.9


def test_make_file_repeats_the_constants():
    mk = (REPO / "mk" / "dti.mk").read_text()
    z = float(re.search(r"^PHANTOM_SLICE_Z\s*:=\s*(\S+)", mk, re.M).group(1))
    xy = [float(t) for t in re.search(r"^PHANTOM_CATHETER_XY\s*:=\s*(.+)$", mk, re.M).group(1).split()]
    assert z == phantom.DEFAULT_SLICE_Z_M
    assert tuple(xy) == phantom.DEFAULT_CATHETER_XY_M


def test_noise_gives_scattered_but_usable_tensors():
    exact = phantom.make_phantom(seed=1, voxel_mm=3.0)
    noisy = phantom.make_phantom(seed=1, voxel_mm=3.0, noise=0.05)
    assert np.array_equal(exact.labels, noisy.labels)
    brain = exact.labels > 0
    assert not np.allclose(exact.tensors[brain], noisy.tensors[brain], rtol=0, atol=1e-12)
    fa_e = dti.fractional_anisotropy(dti.eig_sorted(exact.tensors)[0])
    fa_n = dti.fractional_anisotropy(dti.eig_sorted(noisy.tensors)[0])
    grey, white = exact.labels == 1, exact.labels == 2
    assert np.median(fa_n[grey]) > np.median(fa_e[grey])           # noise adds anisotropy
    assert np.median(fa_n[white]) > np.median(fa_n[grey]) + 0.2
    md_n = np.trace(noisy.tensors, axis1=-2, axis2=-1) / 3
    assert np.allclose(np.median(md_n[white]), phantom.MD_WHITE, rtol=0.1, atol=0)


def test_pictures(tmp_path, written):
    from preprocess import plots_dti
    out = written["out"]
    code = plots_dti.main([str(out / "phantom-dti.nhdr"), "--labels", str(out / "phantom-labels.nrrd"),
                           "--vessels", str(out / "phantom-vessels.nrrd"),
                           "--slice-z", str(phantom.DEFAULT_SLICE_Z_M), "--out", str(tmp_path),
                           "--catheter", *map(str, phantom.DEFAULT_CATHETER_XY_M),
                           "--glyph-step", "4"])
    assert code == 0
    for name in plots_dti.FIGURES:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
