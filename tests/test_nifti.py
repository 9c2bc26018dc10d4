"""Tests of preprocess/nifti.py: headers built field by field, affines, tensor layouts, errors."""

import gzip
import struct

import numpy as np
import pytest

from preprocess import nifti
from preprocess.nifti import NiftiError


def make_header(dim, datatype=16, bitpix=32, pixdim=(1.0, 1.0, 1.0, 1.0), vox_offset=352.0,
                scl=(0.0, 0.0), xyzt_units=2, qform_code=0, sform_code=0, quatern=(0, 0, 0),
                qoffset=(0, 0, 0), srow=((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0)),
                intent_code=0, qfac=1.0, endian="<", magic=b"n+1\x00"):
    """A NIfTI-1 header written field by field with struct (offsets of nifti1.h)."""
    e = endian
    dims = list(dim) + [1] * (7 - len(dim))
    h = b"".join([
        struct.pack(e + "i", 348), b"\x00" * 10, b"\x00" * 18, struct.pack(e + "i", 0),
        struct.pack(e + "h", 0), b"r", b"\x00",
        struct.pack(e + "8h", len(dim), *dims),
        struct.pack(e + "3f", 0, 0, 0), struct.pack(e + "h", intent_code),
        struct.pack(e + "h", datatype), struct.pack(e + "h", bitpix), struct.pack(e + "h", 0),
        struct.pack(e + "8f", qfac, *pixdim, *([1.0] * (7 - len(pixdim)))),
        struct.pack(e + "f", vox_offset), struct.pack(e + "2f", *scl),
        struct.pack(e + "h", 0), b"\x00", bytes([xyzt_units]),
        struct.pack(e + "4f", 0, 0, 0, 0), struct.pack(e + "2i", 0, 0),
        b"\x00" * 80, b"\x00" * 24,
        struct.pack(e + "2h", qform_code, sform_code),
        struct.pack(e + "3f", *quatern), struct.pack(e + "3f", *qoffset),
        struct.pack(e + "12f", *srow[0], *srow[1], *srow[2]),
        b"\x00" * 16, magic,
    ])
    assert len(h) == 348
    return h


def write(path, header, data: bytes, pad_to=352):
    path.write_bytes(header + b"\x00" * (pad_to - 348) + data)
    return path


# --- affines -----------------------------------------------------------------------------------

def test_qform_quaternion_affine(tmp_path):
    # 90 degrees about z: (b, c, d) = (0, 0, sin 45); voxel i runs along world +y
    s = np.sin(np.pi / 4)
    h = make_header((2, 2, 2), pixdim=(2.0, 3.0, 4.0), qform_code=1, quatern=(0, 0, s),
                    qoffset=(10, 20, 30))
    img = nifti.read_nifti(write(tmp_path / "q.nii", h, np.zeros(8, "<f4").tobytes()))
    expected = np.array([[0, -3, 0, 10], [2, 0, 0, 20], [0, 0, 4, 30], [0, 0, 0, 1]]) * \
        np.array([1e-3, 1e-3, 1e-3, 1])[:, None]
    expected[3, 3] = 1
    assert img.affine_source == "qform"
    assert np.allclose(img.affine, expected, rtol=0, atol=1e-9)
    # qfac -1 flips the third column
    h = make_header((2, 2, 2), pixdim=(2.0, 3.0, 4.0), qform_code=1, quatern=(0, 0, s), qfac=-1)
    img = nifti.read_nifti(write(tmp_path / "q2.nii", h, np.zeros(8, "<f4").tobytes()))
    assert np.allclose(img.affine[:3, 2], [0, 0, -4e-3], rtol=0, atol=1e-12)


def test_sform_is_preferred_and_units(tmp_path):
    srow = ((0, 0, -1.5, 90), (2, 0, 0, -100), (0, 2.5, 0, -50))
    for units, scale in ((1, 1.0), (2, 1e-3), (3, 1e-6)):
        h = make_header((2, 2, 2), qform_code=1, quatern=(0, 0, 0), sform_code=2, srow=srow,
                        xyzt_units=units | 8)
        img = nifti.read_nifti(write(tmp_path / "s.nii", h, np.zeros(8, "<f4").tobytes()))
        assert img.affine_source == "sform"
        assert np.allclose(img.affine[:3], np.array(srow) * scale, rtol=0, atol=1e-12 * max(1, scale))
    # neither: ANALYZE-style diagonal from pixdim, unknown unit taken as mm
    h = make_header((2, 2, 2), pixdim=(1.5, 1.5, 3.0), xyzt_units=0)
    img = nifti.read_nifti(write(tmp_path / "p.nii", h, np.zeros(8, "<f4").tobytes()))
    assert img.affine_source == "pixdim"
    assert np.allclose(img.affine, np.diag([1.5e-3, 1.5e-3, 3e-3, 1]), rtol=0, atol=1e-15)
    assert any("mm assumed" in n for n in img.notes)


def test_rotation_quaternion_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        R = q * np.sign(np.linalg.det(q))
        b, c, d = nifti.rotation_to_quaternion(R)
        assert np.allclose(nifti.quaternion_to_rotation(b, c, d), R, rtol=0, atol=1e-12)
    for R in (np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])):   # a = 0
        assert np.allclose(nifti.quaternion_to_rotation(*nifti.rotation_to_quaternion(R)), R,
                           rtol=0, atol=1e-12)


# --- data: types, scaling, offset, byte order, gzip -------------------------------------------------

@pytest.mark.parametrize("code,dtype", [(2, "u1"), (4, "i2"), (8, "i4"), (16, "f4"), (64, "f8"),
                                        (256, "i1"), (512, "u2"), (768, "u4"), (1024, "i8")])
@pytest.mark.parametrize("endian", ["<", ">"])
def test_datatypes_and_byte_order(tmp_path, code, dtype, endian):
    a = np.arange(24).reshape(4, 3, 2)                     # [k, j, i] in C order
    h = make_header((2, 3, 4), datatype=code, bitpix=8 * np.dtype(dtype).itemsize, endian=endian)
    p = write(tmp_path / "d.nii", h, a.astype(endian + dtype).tobytes())
    img = nifti.read_nifti(p)
    assert img.data.shape == (2, 3, 4)
    assert np.array_equal(img.data, a.transpose())        # i fastest


def test_scaling_vox_offset_and_gzip(tmp_path):
    a = np.arange(8, dtype="<i2")
    h = make_header((2, 2, 2), datatype=4, bitpix=16, scl=(0.5, -1.0), vox_offset=400.0)
    raw = h + b"\x00" * 52 + a.tobytes()
    (tmp_path / "s.nii.gz").write_bytes(gzip.compress(raw))
    img = nifti.read_nifti(tmp_path / "s.nii.gz")
    assert np.allclose(img.data.transpose().ravel(), 0.5 * a - 1.0, rtol=0, atol=0)


def test_hdr_img_pair(tmp_path):
    a = np.arange(8, dtype="<f4")
    (tmp_path / "v.hdr").write_bytes(make_header((2, 2, 2), vox_offset=0.0, magic=b"ni1\x00"))
    (tmp_path / "v.img").write_bytes(a.tobytes())
    assert np.array_equal(nifti.read_nifti(tmp_path / "v.hdr").data.transpose().ravel(), a)


@pytest.mark.parametrize("name", ["w.nii", "w.nii.gz"])
def test_writer_round_trip(tmp_path, name):
    rng = np.random.default_rng(5)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    for det in (1, -1):
        A = np.eye(4)
        A[:3, :3] = (q * np.sign(np.linalg.det(q))) @ np.diag([1.0, 2.0, 2.5 * det]) * 1e-3
        A[:3, 3] = [0.01, -0.02, 0.03]
        x = rng.normal(size=(3, 4, 5)).astype(np.float32)
        for byteorder in "<>":
            nifti.write_nifti(tmp_path / name, x, A, byteorder=byteorder)
            img = nifti.read_nifti(tmp_path / name)
            assert np.array_equal(img.data, x)
            assert np.allclose(img.affine, A, rtol=0, atol=1e-9)
            h = dict(img.header, sform_code=0)                 # the qform must agree
            assert np.allclose(nifti.header_affine(h)[0], A, rtol=0, atol=1e-8)


# --- tensors -----------------------------------------------------------------------------------------

def test_fsl_layout_order_and_frame(tmp_path):
    # dtifit order: Dxx Dxy Dxz Dyy Dyz Dzz, in voxel axes with x flipped when det > 0
    comp = np.array([1.0, 0.1, 0.2, 2.0, 0.3, 3.0], dtype="<f4")
    h = make_header((1, 1, 1, 6), sform_code=1)            # identity sform: det > 0
    p = write(tmp_path / "dti_tensor.nii", h, comp.tobytes())
    t = nifti.read_nifti_tensors(p)
    assert (t.layout, t.frame) == ("fsl", "fsl")
    F = np.diag([-1.0, 1.0, 1.0])
    Dvox = np.array([[1.0, 0.1, 0.2], [0.1, 2.0, 0.3], [0.2, 0.3, 3.0]])
    assert np.allclose(t.tensors[0, 0, 0], F @ Dvox @ F, rtol=1e-6, atol=1e-7)
    # voxel frame: no flip; radiological storage (det < 0): no flip either, R = diag(-1, 1, 1)
    assert np.allclose(nifti.read_nifti_tensors(p, frame="voxel").tensors[0, 0, 0], Dvox,
                       rtol=1e-6, atol=1e-7)
    h = make_header((1, 1, 1, 6), sform_code=1, srow=((-1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0)))
    t = nifti.read_nifti_tensors(write(tmp_path / "r.nii", h, comp.tobytes()))
    assert np.allclose(t.tensors[0, 0, 0], F @ Dvox @ F, rtol=1e-6, atol=1e-7)


def test_symmatrix_5d_lower_triangle(tmp_path):
    # intent 1005, dim5 = 6, row by row lower triangle: A00 A10 A11 A20 A21 A22
    comp = np.array([1.0, 0.1, 2.0, 0.2, 0.3, 3.0], dtype="<f4")
    h = make_header((1, 1, 1, 1, 6), intent_code=1005, sform_code=1)
    t = nifti.read_nifti_tensors(write(tmp_path / "sym.nii", h, comp.tobytes()))
    assert (t.layout, t.frame) == ("symmatrix", "world")
    assert np.allclose(t.tensors[0, 0, 0], [[1.0, 0.1, 0.2], [0.1, 2.0, 0.3], [0.2, 0.3, 3.0]],
                       rtol=1e-6, atol=1e-7)


def test_rotated_voxel_frame(tmp_path):
    # voxel axes rotated 90 degrees about z: a tensor along voxel x is along world y
    A = np.array([[0.0, -2e-3, 0, 0], [2e-3, 0, 0, 0], [0, 0, 2e-3, 0], [0, 0, 0, 1]])
    Dvox = np.diag([3.0, 1.0, 1.0])[None, None, None]
    comp = nifti.components_from_tensors(Dvox, "fsl").astype(np.float32)
    nifti.write_nifti(tmp_path / "rot.nii", comp, A)
    t = nifti.read_nifti_tensors(tmp_path / "rot.nii", frame="voxel")
    assert np.allclose(t.tensors[0, 0, 0], np.diag([1.0, 3.0, 1.0]), rtol=0, atol=1e-6)


@pytest.mark.parametrize("layout", ["fsl", "mrtrix", "symmatrix"])
@pytest.mark.parametrize("frame", ["fsl", "voxel", "world"])
def test_tensor_write_read_round_trip(tmp_path, layout, frame):
    rng = np.random.default_rng(2)
    T = rng.normal(size=(2, 3, 2, 3, 3))
    T = T + np.swapaxes(T, -1, -2)
    A = np.array([[0.0, 0, 2e-3, 0.01], [-1.5e-3, 0, 0, 0.02], [0, 1.5e-3, 0, 0], [0, 0, 0, 1]])
    nifti.write_nifti_tensors(tmp_path / "t.nii.gz", T, A, layout=layout, frame=frame)
    t = nifti.read_nifti_tensors(tmp_path / "t.nii.gz", layout=layout, frame=frame)
    assert np.allclose(t.tensors, T, rtol=1e-5, atol=1e-6)


# --- errors --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("make,match", [
    (lambda p: p.write_bytes(b"\x00" * 100), "only 100 bytes"),
    (lambda p: p.write_bytes(struct.pack("<i", 540) + b"\x00" * 600), "NIfTI-2"),
    (lambda p: p.write_bytes(struct.pack("<i", 123) + b"\x00" * 400), "sizeof_hdr is 123"),
    (lambda p: write(p, make_header((2, 2, 2)), b"\x00" * 10), "truncated data"),
    (lambda p: write(p, make_header((2, 2, 2), datatype=32, bitpix=64), b"\x00" * 64), "complex64"),
    (lambda p: write(p, make_header((2, 2, 2), magic=b"abc\x00"), b"\x00" * 32), "field 'magic'"),
    (lambda p: write(p, make_header((2, 0, 2)), b""), "field 'dim'"),
])
def test_bad_files(tmp_path, make, match):
    p = tmp_path / "bad.nii"
    make(p)
    with pytest.raises(NiftiError, match=match) as err:
        nifti.read_nifti(p)
    assert str(err.value).startswith(str(p))


def test_corrupt_gzip_and_non_finite_tensors(tmp_path):
    # a download cut short: header and part of the data (random, so it does not compress)
    data = np.random.default_rng(0).random(400).astype("<f4").tobytes()
    whole = gzip.compress(make_header((10, 10, 4)) + b"\x00" * 4 + data)
    (tmp_path / "c.nii.gz").write_bytes(whole[:len(whole) // 2])
    with pytest.raises(NiftiError, match="truncated gzip"):
        nifti.read_nifti(tmp_path / "c.nii.gz")
    bad = bytearray(whole)
    bad[-8:-4] = bytes(b ^ 0xFF for b in bad[-8:-4])         # the CRC-32 of the gzip trailer
    (tmp_path / "c.nii.gz").write_bytes(bytes(bad))
    with pytest.raises(NiftiError, match="corrupt gzip"):
        nifti.read_nifti(tmp_path / "c.nii.gz")
    comp = np.array([1.0, 0, 0, np.inf, 0, 1.0], dtype="<f4")
    p = write(tmp_path / "inf.nii", make_header((1, 1, 1, 6)), comp.tobytes())
    with pytest.raises(NiftiError, match="1 non-finite"):
        nifti.read_nifti_tensors(p)
    p = write(tmp_path / "five.nii", make_header((1, 1, 1, 5)), comp[:5].tobytes())
    with pytest.raises(NiftiError, match="not a tensor volume"):
        nifti.read_nifti_tensors(p)
