"""Tests of preprocess/nrrd.py: round trips, hand-written headers, geometry, errors, fuzzing."""

import bz2
import gzip
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from preprocess import nrrd
from preprocess.nrrd import NrrdError

DTYPES = ["int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
          "float32", "float64"]
ENCODINGS = ["raw", "gzip", "bzip2", "ascii", "hex"]


def _sample(dtype, shape=(3, 4, 2)):
    rng = np.random.default_rng(7)
    dt = np.dtype(dtype)
    if dt.kind == "f":
        return rng.normal(size=shape).astype(dt)
    info = np.iinfo(dt)
    # include the extreme values: they catch sign and width mistakes
    a = rng.integers(max(info.min, -1000), min(info.max, 1000), size=shape, endpoint=True).astype(dt)
    a.flat[0], a.flat[-1] = info.min, info.max
    return a


def _write_header(path, text, data=b""):
    path.write_bytes(text.encode("ascii") + data)
    return path


# --- round trips ---------------------------------------------------------------------------------

@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("encoding", ENCODINGS)
@pytest.mark.parametrize("detached", [False, True])
def test_round_trip_every_type_encoding_and_layout(tmp_path, dtype, encoding, detached):
    a = _sample(dtype)
    for endian in ("little", "big"):
        p = tmp_path / ("v.nhdr" if detached else "v.nrrd")
        nrrd.write_nrrd(p, a, encoding=encoding, endian=endian)
        img = nrrd.read_nrrd(p)
        assert img.data.shape == a.shape
        assert img.data.dtype == a.dtype
        assert np.array_equal(img.data, a)
        assert img.header.fields["encoding"] == encoding
        if a.dtype.itemsize > 1 and encoding != "ascii":
            assert img.header.fields["endian"] == endian


@pytest.mark.parametrize("kind,ncomp", [("3D-symmetric-matrix", 6),
                                        ("3D-masked-symmetric-matrix", 7),
                                        ("3D-matrix", 9)])
@pytest.mark.parametrize("detached", [False, True])
def test_tensor_layouts_round_trip(tmp_path, kind, ncomp, detached):
    rng = np.random.default_rng(1)
    T = rng.normal(size=(2, 3, 4, 3, 3))
    T = T + np.swapaxes(T, -1, -2)
    conf = rng.uniform(size=(2, 3, 4))
    if ncomp == 6:
        comp = nrrd.matrices_to_components(T)
    elif ncomp == 7:
        comp = nrrd.matrices_to_components(T, conf)
    else:
        comp = T.reshape(2, 3, 4, 9)
    data = np.moveaxis(comp, -1, 0).astype(np.float64)
    fields = {"space": "right-anterior-superior",
              "space directions": [None, (2.0, 0, 0), (0, 2.0, 0), (0, 0, 2.0)],
              "kinds": [kind, "space", "space", "space"], "space origin": (1.0, 2.0, 3.0)}
    p = tmp_path / ("t.nhdr" if detached else "t.nrrd")
    nrrd.write_nrrd(p, data, fields=fields, encoding="gzip")
    t = nrrd.read_nrrd_tensors(p)
    assert t.kind == kind
    assert np.allclose(t.tensors, T, rtol=1e-12, atol=1e-12)
    if ncomp == 7:
        assert np.allclose(t.confidence, conf, rtol=1e-12, atol=1e-12)
    else:
        assert t.confidence is None
    expected = np.diag([2e-3, 2e-3, 2e-3, 1.0])
    expected[:3, 3] = [1e-3, 2e-3, 3e-3]
    assert np.allclose(t.affine, expected, rtol=0, atol=1e-15)


def test_writer_writes_a_dti_header_like_teem(tmp_path):
    T = np.zeros((2, 3, 4, 3, 3))
    T[..., 0, 0] = 1.7e-3
    A = np.diag([1.5e-3, 1.5e-3, 2e-3, 1.0])
    A[:3, 3] = [-0.07425, -0.08925, -0.05925]
    nrrd.write_nrrd_tensors(tmp_path / "dt.nhdr", T, A, confidence=np.ones((2, 3, 4)))
    assert (tmp_path / "dt.nhdr").read_text() == (
        "NRRD0004\n"
        "# Complete NRRD file format specification at:\n"
        "# http://teem.sourceforge.net/nrrd/format.html\n"
        "type: float\n"
        "dimension: 4\n"
        "space: right-anterior-superior\n"
        "sizes: 7 2 3 4\n"
        "space directions: none (1.5,0,0) (0,1.5,0) (0,0,2)\n"
        "kinds: 3D-masked-symmetric-matrix space space space\n"
        "endian: little\n"
        "encoding: gzip\n"
        "space origin: (-74.25,-89.25,-59.25)\n"
        "measurement frame: (1,0,0) (0,1,0) (0,0,1)\n"
        "data file: dt.raw.gz\n")
    raw = gzip.decompress((tmp_path / "dt.raw.gz").read_bytes())
    vals = np.frombuffer(raw, "<f4").reshape(4, 3, 2, 7)
    assert np.allclose(vals[..., 0], 1.0, rtol=0, atol=0)             # confidence first
    assert np.allclose(vals[..., 1], 1.7e-3, rtol=1e-7, atol=0)       # then Dxx
    # attached: the same header without "data file", a blank line, then the gzip stream
    nrrd.write_nrrd_tensors(tmp_path / "dt.nrrd", T, A)
    buf = (tmp_path / "dt.nrrd").read_bytes()
    head, _, body = buf.partition(b"\n\n")
    assert b"data file" not in head and head.endswith(b"measurement frame: (1,0,0) (0,1,0) (0,0,1)")
    assert gzip.decompress(body) == raw


def test_gzip_output_is_deterministic(tmp_path):
    a = _sample("float32")
    nrrd.write_nrrd(tmp_path / "a.nrrd", a)
    nrrd.write_nrrd(tmp_path / "b.nrrd", a)
    assert (tmp_path / "a.nrrd").read_bytes() == (tmp_path / "b.nrrd").read_bytes()


# --- hand-written headers --------------------------------------------------------------------------

def test_attached_big_endian_short_with_comments_keys_and_skips(tmp_path):
    a = np.arange(12, dtype=">i2").reshape(3, 4)           # C order rows = slow axis 1
    text = ("NRRD0005\n"
            "# a comment\n"
            "content: test volume\n"
            "type: signed short int\n"
            "dimension: 2\n"
            "sizes: 4 3\n"
            "endian: big\n"
            "encoding: raw\n"
            "byte skip: 5\n"
            "modality:=DWMRI\n"
            "note:=two\\nlines\n"
            "\n")
    p = _write_header(tmp_path / "h.nrrd", text, b"HELLO" + a.tobytes())
    img = nrrd.read_nrrd(p)
    assert img.data.shape == (4, 3)
    assert np.array_equal(img.data, a.astype(np.int16).T)   # axis 0 fastest
    assert img.header.keyvalues == {"modality": "DWMRI", "note": "two\nlines"}
    assert img.header.comments == ["a comment"]
    assert img.header.fields["content"] == "test volume"


def test_detached_raw_with_line_skip_and_data_at_the_end(tmp_path):
    a = np.linspace(0, 1, 24, dtype="<f8")
    (tmp_path / "d.raw").write_bytes(b"junk line\nmore junk\n" + b"xx" + a.tobytes())
    text = ("NRRD0004\n"
            "type: double\n"
            "dimension: 3\n"
            "sizes: 2 3 4\n"
            "spacings: 0.5 0.5 2\n"
            "endian: little\n"
            "encoding: raw\n"
            "byte skip: -1\n"
            "data file: ./d.raw\n")
    p = _write_header(tmp_path / "sub.nhdr", text)
    img = nrrd.read_nrrd(p)
    assert np.array_equal(img.data.transpose().ravel(), a)
    # no space directions: diagonal affine from the spacings, mm assumed
    assert np.allclose(img.affine, np.diag([0.5e-3, 0.5e-3, 2e-3, 1.0]), rtol=0, atol=1e-15)
    # per-axis units scale the spacings
    p3 = _write_header(tmp_path / "u.nhdr", text.replace("spacings: 0.5 0.5 2",
                                                          'spacings: 0.5 0.5 2\nunits: "m" "um" "cm"'))
    assert np.allclose(nrrd.read_nrrd(p3).affine, np.diag([0.5, 0.5e-6, 2e-2, 1.0]), rtol=0, atol=1e-15)
    # line skip is applied before the (positive) byte skip
    text2 = text.replace("byte skip: -1", "line skip: 2\nbyte skip: 2")
    p2 = _write_header(tmp_path / "sub2.nhdr", text2)
    assert np.array_equal(nrrd.read_nrrd(p2).data, img.data)


def test_detached_gz_and_relative_path_from_another_folder(tmp_path, monkeypatch):
    a = np.arange(6, dtype="<u2")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "v.raw.gz").write_bytes(gzip.compress(a.tobytes()))
    text = ("NRRD0004\ntype: ushort\ndimension: 1\nsizes: 6\nendian: little\n"
            "encoding: gz\ndata file: data/v.raw.gz\n")
    p = _write_header(tmp_path / "v.nhdr", text)
    monkeypatch.chdir("/")
    assert np.array_equal(nrrd.read_nrrd(p).data, a)


def test_list_and_printf_data_files(tmp_path):
    a = np.arange(2 * 3 * 4, dtype="uint8").reshape(4, 3, 2)   # slowest axis = 4 slices
    for k in range(4):
        (tmp_path / f"slice{k + 1:02d}.raw").write_bytes(a[k].tobytes())
    text = ("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 3 4\nencoding: raw\n"
            "data file: slice%02d.raw 1 4 1\n")
    img = nrrd.read_nrrd(_write_header(tmp_path / "p.nhdr", text))
    assert np.array_equal(img.data, a.transpose())
    text = ("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 3 4\nencoding: raw\n"
            "data file: LIST\nslice01.raw\nslice02.raw\nslice03.raw\nslice04.raw\n")
    img = nrrd.read_nrrd(_write_header(tmp_path / "l.nhdr", text))
    assert np.array_equal(img.data, a.transpose())
    # a LIST of 2 files each holding 2 slices (subdim 3 would be one file)
    (tmp_path / "ab.raw").write_bytes(a[:2].tobytes())
    (tmp_path / "cd.raw").write_bytes(a[2:].tobytes())
    text = ("NRRD0004\ntype: uchar\ndimension: 4\nsizes: 2 3 2 2\nencoding: raw\n"
            "data file: LIST 3\nab.raw\ncd.raw\n")
    img = nrrd.read_nrrd(_write_header(tmp_path / "l2.nhdr", text))
    assert np.array_equal(img.data.transpose().ravel(), a.ravel())


def test_ascii_text_encoding_and_type_spellings(tmp_path):
    for spelling, dt in [("long long", "int64"), ("unsigned long long int", "uint64"),
                         ("int32_t", "int32"), ("signed char", "int8"), ("float", "float32")]:
        text = (f"NRRD0001\ntype: {spelling}\ndimension: 1\nsizes: 3\nencoding: text\n\n"
                "1 -2\n3\n" if dt[0] != "u" else
                f"NRRD0001\ntype: {spelling}\ndimension: 1\nsizes: 3\nencoding: txt\n\n"
                "1 18446744073709551615\n3\n")
        img = nrrd.read_nrrd(_write_header(tmp_path / "a.nrrd", text))
        assert img.data.dtype == np.dtype(dt)
        if dt == "uint64":
            assert img.data[1] == np.iinfo(np.uint64).max     # exact, not through float
        else:
            assert np.array_equal(img.data, np.array([1, -2, 3], dtype=dt))


def test_hex_encoding_hand_written(tmp_path):
    a = np.array([1.5, -2.0], dtype=">f4")
    hexdata = a.tobytes().hex().upper()
    text = ("NRRD0004\ntype: float\ndimension: 1\nsizes: 2\nendian: big\nencoding: hex\n\n"
            + hexdata[:6] + "\n" + hexdata[6:] + "\n")
    assert np.array_equal(nrrd.read_nrrd(_write_header(tmp_path / "h.nrrd", text)).data, a)


def test_measurement_frame_rotates_tensors_into_the_world(tmp_path):
    # a tensor with its principal axis along the measurement frame's x; the frame is the
    # world rotated by 90 degrees about z (its x axis is the world's y), so in world
    # coordinates the principal axis must be along y
    D = np.diag([3.0, 1.0, 1.0]) * 1e-3
    comp = nrrd.matrices_to_components(D[None, None, None], np.ones((1, 1, 1)))
    text = ("NRRD0004\ntype: double\ndimension: 4\nspace: right-anterior-superior\n"
            "sizes: 7 1 1 1\nspace directions: none (2,0,0) (0,2,0) (0,0,2)\n"
            "kinds: 3D-masked-symmetric-matrix space space space\nendian: little\n"
            "encoding: raw\nspace origin: (0,0,0)\n"
            "measurement frame: (0,1,0) (-1,0,0) (0,0,1)\n\n")
    p = _write_header(tmp_path / "mf.nrrd", text, comp.astype("<f8").tobytes())
    t = nrrd.read_nrrd_tensors(p)
    w, v = np.linalg.eigh(t.tensors[0, 0, 0])
    assert np.allclose(np.abs(v[:, -1]), [0, 1, 0], rtol=0, atol=1e-12)
    assert np.allclose(t.tensors[0, 0, 0], np.diag([1.0, 3.0, 1.0]) * 1e-3, rtol=0, atol=1e-15)
    # the writer stores world tensors in a given measurement frame and reading undoes it
    M = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    Tw = np.diag([1.0, 3.0, 1.0])[None, None, None] * 1e-3
    nrrd.write_nrrd_tensors(tmp_path / "w.nrrd", Tw, np.eye(4) * 1e-3 + np.diag([0, 0, 0, 1 - 1e-3]),
                            measurement_frame=M)
    assert np.allclose(nrrd.read_nrrd_tensors(tmp_path / "w.nrrd").tensors, Tw, rtol=1e-6, atol=1e-12)


def test_lps_space_and_space_units(tmp_path):
    D = np.zeros((3, 3))
    D[0, 2] = D[2, 0] = 1e-3          # x -> -x, y -> -y: the xz term changes sign, xy does not
    D[0, 1] = D[1, 0] = 0.5e-3
    D[0, 0] = D[1, 1] = D[2, 2] = 2e-3
    comp = nrrd.matrices_to_components(D[None, None, None])
    text = ("NRRD0004\ntype: double\ndimension: 4\nspace: LPS\nsizes: 6 1 1 1\n"
            "space directions: none (0,-1,0) (1,0,0) (0,0,1)\n"
            "kinds: 3D-symmetric-matrix space space space\nendian: little\nencoding: raw\n"
            'space units: "m" "m" "m"\nspace origin: (10,20,30)\n\n')
    t = nrrd.read_nrrd_tensors(_write_header(tmp_path / "lps.nrrd", text, comp.astype("<f8").tobytes()))
    expected = np.array([[0.0, -1, 0, -10], [1, 0, 0, -20], [0, 0, 1, 30], [0, 0, 0, 1]])
    assert np.allclose(t.affine, expected, rtol=0, atol=1e-12)
    assert np.isclose(t.tensors[0, 0, 0, 0, 2], -1e-3, rtol=0, atol=1e-15)
    assert np.isclose(t.tensors[0, 0, 0, 0, 1], 0.5e-3, rtol=0, atol=1e-15)
    assert np.isclose(t.tensors[0, 0, 0, 2, 2], 2e-3, rtol=0, atol=1e-15)


# --- errors --------------------------------------------------------------------------------------

GOOD = ("NRRD0004\ntype: float\ndimension: 4\nsizes: 7 2 2 2\n"
        "space directions: none (1,0,0) (0,1,0) (0,0,1)\nspace: RAS\n"
        "kinds: 3D-masked-symmetric-matrix space space space\nendian: little\nencoding: raw\n\n")


def _good_data(n=56):
    return np.ones(n, "<f4").tobytes()


@pytest.mark.parametrize("header,data,match", [
    (GOOD, _good_data(50), "truncated data"),
    (GOOD, _good_data(60), "field 'sizes': data hold 240 bytes"),
    (GOOD.replace("sizes: 7 2 2 2", "sizes: 7 2 2"), _good_data(), "field 'sizes': 3 values given but dimension is 4"),
    (GOOD.replace("type: float", "type: quad"), _good_data(), "field 'type': unknown type 'quad'"),
    (GOOD.replace("encoding: raw", "encoding: lzma"), _good_data(), "field 'encoding': unknown encoding"),
    (GOOD.replace("encoding: raw", "encoding: gzip"), b"\x1f\x8b\x08\x00garbage-not-deflate", "field 'encoding': corrupt gzip"),
    (GOOD.replace("encoding: raw", "encoding: gzip"),
     gzip.compress(np.random.default_rng(0).random(56).astype("<f4").tobytes())[:-30], "truncated gzip"),
    (GOOD.replace("dimension: 4\n", ""), _good_data(), "missing required field 'dimension'"),
    (GOOD.replace("type: float\n", ""), _good_data(), "missing required field 'type'"),
    (GOOD.replace("sizes: 7 2 2 2\n", ""), _good_data(), "missing required field 'sizes'"),
    (GOOD.replace("encoding: raw\n", ""), _good_data(), "missing required field 'encoding'"),
    (GOOD.replace("endian: little\n", ""), _good_data(), "missing required field 'endian'"),
    ("P5\n2 2\n255\n", b"abcd", "not an NRRD file"),
    ("NRRD0009\n" + GOOD.split("\n", 1)[1], _good_data(), "unsupported NRRD version"),
    (GOOD.replace("kinds:", "kinds: 3D-matrix space space space\nk:"), _good_data(), "unknown field|given twice|not a field"),
    (GOOD.replace("\n\n", "\n"), b"", "no data"),
])
def test_bad_input_names_file_and_problem(tmp_path, header, data, match):
    p = _write_header(tmp_path / "phantom.nrrd", header, data)
    with pytest.raises(NrrdError, match=match) as err:
        nrrd.read_nrrd_tensors(p)
    assert str(err.value).startswith(str(p) + ": ")


def test_non_finite_tensors_are_refused(tmp_path):
    data = np.ones(56, "<f4")
    data[9] = np.nan
    p = _write_header(tmp_path / "nan.nrrd", GOOD, data.tobytes())
    with pytest.raises(NrrdError, match="field 'data': 1 non-finite"):
        nrrd.read_nrrd_tensors(p)
    assert np.isnan(nrrd.read_nrrd(p).data).sum() == 1      # plain reading does not judge


def test_missing_data_file_and_sizes_message(tmp_path):
    p = _write_header(tmp_path / "phantom.nhdr", GOOD.replace("\n\n", "\ndata file: nothere.raw\n"))
    with pytest.raises(NrrdError, match="field 'data file': cannot read"):
        nrrd.read_nrrd(p)
    p = _write_header(tmp_path / "phantom.nhdr", GOOD.replace("sizes: 7 2 2 2", "sizes: 7 2 2"))
    with pytest.raises(NrrdError) as err:
        nrrd.read_nrrd(p)
    assert str(err.value) == f"{p}: field 'sizes': 3 values given but dimension is 4"


def test_bzip2_corrupt(tmp_path):
    p = _write_header(tmp_path / "b.nrrd", GOOD.replace("encoding: raw", "encoding: bz2"),
                      bz2.compress(_good_data())[:-10])
    with pytest.raises(NrrdError, match="truncated bzip2"):
        nrrd.read_nrrd(p)


# --- fuzzing ---------------------------------------------------------------------------------------

FIELD_WORDS = ["type", "dimension", "sizes", "encoding", "endian", "space", "space dimension",
               "space directions", "space origin", "space units", "measurement frame", "kinds",
               "spacings", "data file", "byte skip", "line skip", "labels", "centers",
               "axis mins", "thicknesses", "content", "min", "old max", "datafile", "x"]
VALUES = st.one_of(
    st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=30),
    st.sampled_from(["float", "4", "7 2 2 2", "raw", "gzip", "little", "RAS", "none (1,0,0) (0,1,0) (0,0,1)",
                     "(0,0,0)", '"mm" "mm" "mm"', "3D-masked-symmetric-matrix space space space",
                     "LIST", "f%03d.raw 1 3 1", "-1", "nan", "1e400", "(1,,2)", "((", "3", "???"]),
)
LINES = st.one_of(
    st.builds(lambda f, v: f"{f}: {v}", st.sampled_from(FIELD_WORDS), VALUES),
    st.builds(lambda k, v: f"{k}:={v}", st.text(max_size=8), st.text(max_size=8)),
    st.text(max_size=40),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(LINES, max_size=14))
def test_fuzz_header_parser_raises_only_nrrd_error(lines):
    try:
        h = nrrd.parse_header(["NRRD0004", *lines], "fuzz.nhdr")
    except NrrdError:
        return
    assert h.fields["dimension"] >= 1 and len(h.fields["sizes"]) == h.fields["dimension"]
    try:
        nrrd.affine_from_header(h, "fuzz.nhdr")
    except NrrdError:
        pass
    nrrd.format_header(h)


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=200), st.sampled_from([GOOD, GOOD.replace("raw", "gzip"),
                                                 GOOD.replace("raw", "ascii"), "", "NRRD0004\n"]))
def test_fuzz_files_give_nrrd_error_or_a_result(tmp_path, tail, head):
    p = tmp_path / "f.nrrd"
    p.write_bytes(head.encode() + tail)
    try:
        t = nrrd.read_nrrd_tensors(p)
    except NrrdError:
        return
    assert t.tensors.shape == (2, 2, 2, 3, 3)


def test_the_parts_of_the_reader_are_what_nrrd_exports():
    # nrrd.py is made of four modules; callers use `from preprocess import nrrd` only
    from preprocess import nrrd_geometry, nrrd_header, nrrd_payload, nrrd_vocabulary

    for part in (nrrd_vocabulary, nrrd_header, nrrd_payload, nrrd_geometry):
        for name in part.__all__:
            if hasattr(nrrd, name):
                assert getattr(nrrd, name) is getattr(part, name), (part.__name__, name)
        source = Path(part.__file__).read_text().splitlines()
        assert len(source) <= 600, part.__name__
    assert nrrd.NrrdError is nrrd_header.NrrdError is nrrd_payload.NrrdError
    # each part on its own: vocabulary -> header -> payload -> geometry
    h = nrrd_header.parse_header(["NRRD0001", "type: float", "dimension: 4", "sizes: 7 2 2 2",
                                  "spacings: nan 1.5 2 2.5", "endian: big", "encoding: raw"])
    assert nrrd_geometry.spatial_axes(h) == [1, 2, 3]
    assert nrrd_geometry.tensor_axis(h, "h") == (0, "3D-masked-symmetric-matrix")
    A, _ = nrrd_geometry.affine_from_header(h, "h")
    assert np.allclose(np.diag(A), [1.5e-3, 2e-3, 2.5e-3, 1.0], rtol=0, atol=1e-15)
    flat = np.arange(56, dtype=">f4")
    assert np.array_equal(nrrd_payload.decode_data(flat.tobytes(), h.dtype, 56, "raw"), flat)

