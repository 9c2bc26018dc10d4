"""A user's own DTI data, written the way other tools write it: teem (early NRRD0001 without
kinds, big endian, byte skip -1; `tend helix` volumes in 1e-3 mm^2/s), FSL/NIfTI, and the
units of Camino, FSL/MRtrix, DTI-TK. Nothing may come out silently wrong: the unit is picked
by the physical range of brain diffusivity and said, and every refusal names the problem."""

from __future__ import annotations

import gzip
import math
import subprocess
import sys
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
import pytest

from preprocess import calibrate, dti, fields, nifti, nrrd

REPO = Path(__file__).resolve().parents[1]


# --- volumes as other tools write them ---------------------------------------------------------

def brain_tensors(shape=(8, 9, 10), md=0.75e-9, seed=0):
    """White-matter-like tensors [m^2/s]: eigenvalues (1.6, 0.4, 0.25) x md / 0.75, random
    frames, and a CSF voxel in each corner; (X, Y, Z, 3, 3)."""
    rng = np.random.default_rng(seed)
    n = int(np.prod(shape))
    Q, _ = np.linalg.qr(rng.standard_normal((n, 3, 3)))
    w = np.array([1.6, 0.4, 0.25]) * (md / 0.75) * rng.uniform(0.9, 1.1, (n, 1))
    T = np.einsum("nik,nk,njk->nij", Q, w, Q).reshape(tuple(shape) + (3, 3))
    for c in ((0, 0, 0), (-1, -1, -1)):
        T[c] = 3e-9 * np.eye(3)
    return T


def masked_components(T, conf=None) -> np.ndarray:
    """(X, Y, Z, 3, 3) -> (7, X, Y, Z) float32: teem's confidence + Dxx Dxy Dxz Dyy Dyz Dzz."""
    conf = np.ones(T.shape[:3]) if conf is None else conf
    c = [conf] + [T[..., i, j] for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))]
    return np.stack(c).astype(np.float32)


def tend_helix(size=(20, 21, 22), R=50.0, r=30.0, S=100.0, bnd=10.0, ev=(0.006, 0.002, 0.001)):
    """What `tend helix -s X Y Z` computes (without the twist): inside a tube of radius r
    around a helix of radius R and pitch S the eigenvalues ev (along, around, radial),
    outside the isotropic 0.5, blended by an erf of width bnd; grid 4R / size per voxel,
    origin -2R + 2R / size. Values as teem stores them (1e-3 mm^2/s); -> (comp, i2w, orig)."""
    size = np.asarray(size)
    h = 4 * R / size
    orig = -2 * R + 2 * R / size
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in size], indexing="ij"), -1).reshape(-1, 3)
    pos = idx * h + orig
    th = np.linspace(-3 * np.pi, 3 * np.pi, 1500)
    curve = np.stack([R * np.cos(th), R * np.sin(th), S * th / (2 * np.pi)], -1)
    best = np.empty(len(pos), dtype=int)
    for k in range(0, len(pos), 2000):        # nearest point of the helix, in blocks
        d2 = ((pos[k:k + 2000, None, :] - curve[None]) ** 2).sum(-1)
        best[k:k + 2000] = d2.argmin(1)
    t = th[best]
    off = pos - curve[best]
    fv = np.stack([-R * np.sin(t), R * np.cos(t), np.full_like(t, S / (2 * np.pi))], -1)
    fv /= np.linalg.norm(fv, axis=1)[:, None]
    rv = off - (off * fv).sum(1)[:, None] * fv
    rv /= np.maximum(np.linalg.norm(rv, axis=1), 1e-12)[:, None]
    uv = np.cross(rv, fv)
    erf = np.vectorize(math.erf)
    inside = 0.5 - 0.5 * erf((np.linalg.norm(off, axis=1) - r) / (bnd + 0.0001))
    lam = [0.5 + inside * (e - 0.5) for e in ev]
    T = (lam[0][:, None, None] * fv[:, :, None] * fv[:, None, :]
         + lam[1][:, None, None] * uv[:, :, None] * uv[:, None, :]
         + lam[2][:, None, None] * rv[:, :, None] * rv[:, None, :])
    T = T.reshape(tuple(size) + (3, 3))
    return masked_components(T), np.diag(h), orig, inside.reshape(tuple(size))


def write_tend_helix(path: Path) -> Path:
    """The helix in a NRRD0004 file as `tend helix` saves it (teem's nrrdSave)."""
    comp, i2w, orig, _ = tend_helix()
    sd = " ".join("(" + ",".join(f"{v:.17g}" for v in i2w[:, k]) + ")" for k in range(3))
    text = ("NRRD0004\n# Complete NRRD file format specification at:\n"
            "# http://teem.sourceforge.net/nrrd/format.html\n"
            "type: float\ndimension: 4\nspace: right-anterior-superior\n"
            f"sizes: 7 {comp.shape[1]} {comp.shape[2]} {comp.shape[3]}\n"
            f"space directions: none {sd}\n"
            "centers: ??? cell cell cell\n"
            "kinds: 3D-masked-symmetric-matrix space space space\n"
            "endian: little\nencoding: raw\n"
            "space origin: (" + ",".join(f"{v:.17g}" for v in orig) + ")\n"
            "measurement frame: (1,0,0) (0,1,0) (0,0,1)\n\n")
    path.write_bytes(text.encode() + _payload(comp, "little"))
    return path


def _payload(comp, endian="big") -> bytes:
    """(7, X, Y, Z) -> raw bytes, axis 0 fastest (teem's raster order)."""
    return np.ascontiguousarray(comp.transpose()).astype(">f4" if endian == "big" else "<f4").tobytes()


def write_early_nrrd(path: Path, comp, *, spacings=None, encoding="raw", attached=False,
                     byte_skip=None, junk=b"") -> Path:
    """A teem volume of the NRRD0001 days (gk2-rcc-mask.nhdr, dt-helix.nhdr): dimension 4,
    sizes 7 X Y Z, no kinds, no space directions, big endian; `spacings: nan dx dy dz` or
    none; optionally `byte skip: -1` after a junk prefix in the data file."""
    lines = ["NRRD0001", "content: gk2-rcc-mask", "type: float", "dimension: 4",
             "sizes: " + " ".join(str(n) for n in comp.shape)]
    if spacings is not None:
        lines.append("spacings: nan " + " ".join(f"{s:g}" for s in spacings))
    lines += ["endian: big", f"encoding: {encoding}"]
    if byte_skip is not None:
        lines.append(f"byte skip: {byte_skip}")
    data = junk + _payload(comp, "big")
    if encoding == "gzip":
        data = gzip.compress(data)
    if attached:
        path.write_bytes(("\n".join(lines) + "\n\n").encode() + data)
    else:
        name = path.with_suffix(".raw.gz" if encoding == "gzip" else ".raw").name
        path.write_text("\n".join(lines + [f"data file: ./{name}"]) + "\n")
        (path.parent / name).write_bytes(data)
    return path


def write_teem_nrrd4(path: Path, T, conf=None) -> Path:
    """Tensors as they are (no unit change) in teem's NRRD0004 DT layout, 2 mm voxels."""
    A = np.diag([2e-3, 2e-3, 2e-3, 1.0])
    nrrd.write_nrrd_tensors(path, T, A, confidence=conf)
    return path


def run(module, *args):
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def assert_refused(r, path, *phrases):
    """Exit 2, one line `error: <file>: <problem>`, no traceback."""
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}"), r.stderr
    assert "Traceback" not in r.stderr
    for p in phrases:
        assert p in lines[0], lines[0]


# --- 1. the diffusivity unit, by the physical range of brain diffusivity -------------------------

@pytest.mark.parametrize("unit, factor", [("m2/s", 1.0), ("mm2/s", 1e-6), ("um2/ms", 1e-9),
                                          ("um2/s", 1e-12)])
def test_each_tools_unit_is_recognised_by_the_brain_range(tmp_path, unit, factor):
    T = brain_tensors()
    vol = dti.load_dti(write_teem_nrrd4(tmp_path / "v.nhdr", T / factor))
    assert f": {unit} (" in vol.unit_decision
    assert np.allclose(vol.tensors, T, rtol=1e-6, atol=0)                 # back in m^2/s
    tt = calibrate.tissue_tensor_analysis(vol)
    assert tt.n_repaired == 0
    assert np.allclose(tt.fa, dti.fractional_anisotropy(dti.eig_sorted(T)[0]), rtol=1e-5, atol=0)


def test_tend_helix_volume_keeps_its_anisotropy(tmp_path):
    p = write_tend_helix(tmp_path / "helix.nrrd")
    _, _, _, inside = tend_helix()
    r = run("preprocess.dti", "inspect", p, "--out", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert "um2/ms" in r.stdout and "0 valid tensors had an eigenvalue below" in r.stdout
    fa = np.load(tmp_path / "out" / "fa.npy")
    A = np.load(tmp_path / "out" / "A.npy")
    # the eigenvalues tend helix blends: ev (0.006 0.002 0.001) in the tube, 0.5 outside
    lam = np.stack([0.5 + inside * (e - 0.5) for e in (0.006, 0.002, 0.001)], -1)
    assert np.allclose(fa, dti.fractional_anisotropy(lam), rtol=1e-4, atol=1e-5)
    core = inside > 0.999
    assert core.sum() > 100 and np.all(fa[core] > 0.6)
    aniso = fa > 0.2
    assert np.allclose(np.linalg.eigvalsh(A[aniso])[:, -1],
                       lam[aniso].max(-1) / lam[aniso].mean(-1), rtol=1e-4, atol=0)
    md = np.load(tmp_path / "out" / "md.npy")
    assert np.isclose(np.median(md), 0.5e-9, rtol=0.02)                   # 0.5 um^2/ms


@pytest.mark.parametrize("stored_md", [1e-2, 20.0, 1e-7])
def test_diffusivities_that_fit_no_unit_are_refused(tmp_path, stored_md):
    T = brain_tensors() * (stored_md / 0.75e-9)
    p = write_teem_nrrd4(tmp_path / "odd.nhdr", T)
    with pytest.raises(dti.DtiError, match="fits no diffusivity unit"):
        dti.load_dti(p)
    r = run("preprocess.dti", "inspect", p, "--out", tmp_path / "out")
    assert_refused(r, p, "fits no diffusivity unit", "--diffusivity-unit")
    assert not (tmp_path / "out").exists()
    # the user who knows the unit says so, and is told the result is outside the range
    vol = dti.load_dti(p, diffusivity_unit="mm2/s")
    assert "OUTSIDE the brain range" in vol.unit_decision


def test_repair_floor_is_relative_to_the_volumes_own_diffusivity():
    # fixed tissue, m^2/s: MD 0.1e-9, the smallest eigenvalue ~5e-12 is real anisotropy; an
    # absolute floor of 1e-11 raised it in every voxel
    T = brain_tensors(md=0.1e-9)
    vol = dti.DtiVolume(tensors=T, confidence=None, affine=np.eye(4), path="fixed.nhdr")
    tt = calibrate.tissue_tensor_analysis(vol)
    assert tt.n_repaired == 0
    assert np.isclose(tt.floor, calibrate.FLOOR_FRACTION * np.median(tt.md), rtol=1e-12, atol=0)
    assert np.allclose(tt.fa, dti.fractional_anisotropy(dti.eig_sorted(T)[0]), rtol=1e-9, atol=0)


def test_a_volume_needing_much_repair_is_refused(tmp_path):
    T = brain_tensors()
    flat = T.reshape(-1, 3, 3)
    flat[::10] -= 0.5e-9 * np.eye(3)           # 10 % of the voxels get a negative eigenvalue
    vol = dti.DtiVolume(tensors=T, confidence=None, affine=np.eye(4), path="noisy.nhdr")
    with pytest.raises(dti.DtiError, match=r"more than 5% would need repair"):
        calibrate.tissue_tensor_analysis(vol)
    # 71: the first of them is a CSF corner (3e-9), which stays positive
    assert calibrate.tissue_tensor_analysis(vol, max_repair_share=0.2).n_repaired == 71
    p = write_teem_nrrd4(tmp_path / "noisy.nhdr", T * 1e6)
    assert_refused(run("preprocess.dti", "inspect", p, "--out", tmp_path / "o"), p,
                   "71 of 720 valid voxels (9.9%)")
    assert_refused(run("preprocess.calibrate", p, tmp_path / "A.npz"), p, "would need repair")


def test_zero_tensors_are_background_not_brain_needing_repair(tmp_path):
    # FSL dtifit writes the zero tensor outside its brain mask, and no confidence
    T = brain_tensors()
    T[:3] = 0.0
    nifti.write_nifti_tensors(tmp_path / "dti_tensor.nii.gz", T * 1e6, np.diag([2e-3] * 3 + [1]))
    vol = dti.load_dti(tmp_path / "dti_tensor.nii.gz")
    assert ": mm2/s (" in vol.unit_decision
    tt = calibrate.tissue_tensor_analysis(vol)
    assert tt.n_zero == 3 * 9 * 10 and tt.n_repaired == 0
    assert not tt.valid[:3].any() and np.allclose(tt.A[:3], np.eye(3), rtol=0, atol=0)


def _triangle_mesh(path: Path, z_mm_box=(2.0, 12.0)):
    """A small 2-D medit mesh (two triangles) inside the volumes of these tests [m]."""
    a, b = (v * 1e-3 for v in z_mm_box)
    path.write_text("MeshVersionFormatted 2\nDimension 2\nVertices\n4\n"
                    f"{a} {a} 1\n{b} {a} 1\n{b} {b} 1\n{a} {b} 1\n"
                    "Triangles\n2\n1 2 3 1\n1 3 4 1\nEnd\n")
    return path


def test_diffusivity_unit_reaches_the_fields_step(tmp_path):
    T = brain_tensors() * (1e-2 / 0.75e-9)               # a median that fits no unit
    p = write_teem_nrrd4(tmp_path / "odd.nhdr", T)
    mesh = _triangle_mesh(tmp_path / "m.mesh")
    r = run("preprocess.fields", p, mesh, tmp_path / "f", "--slice-z", 0.008)
    assert_refused(r, p, "fits no diffusivity unit")
    r = run("preprocess.fields", p, mesh, tmp_path / "f", "--slice-z", 0.008,
            "--diffusivity-unit", "m2/s")
    assert r.returncode == 0, r.stderr
    assert "diffusivities given in m2/s (--diffusivity-unit)" in r.stdout
    A = fields.read_freefem_array(tmp_path / "f-A.txt")
    assert A.size == 12 and np.all(np.isfinite(A))
    # the plain case says which unit it picked
    good = write_teem_nrrd4(tmp_path / "good.nhdr", brain_tensors() * 1e6)
    r = run("preprocess.fields", good, mesh, tmp_path / "g", "--slice-z", 0.008)
    assert r.returncode == 0, r.stderr
    assert ": mm2/s (" in r.stdout


def test_make_passes_the_diffusivity_unit_to_every_tensor_step():
    dry = subprocess.run(["make", "-n", "-B", "build/fields/brain-slice-coarse-A.txt",
                          "figures-dti", "DTI_UNIT=um2/ms"], cwd=REPO, capture_output=True,
                         text=True, timeout=120)
    assert dry.returncode == 0, dry.stderr
    text = dry.stdout.replace("\\\n", " ")
    steps = [line for line in text.splitlines()
             if "preprocess.fields" in line or "preprocess.plots_dti" in line]
    assert len(steps) == 2 and all("--diffusivity-unit um2/ms" in s for s in steps), steps


# --- 2. early NRRD: teem's masked DT layout without kinds ---------------------------------------

EARLY_CASES = {
    "detached raw, spacings": dict(spacings=(1.5, 2.0, 2.5)),
    "attached raw, no spacings": dict(attached=True),
    "detached gzip, spacings": dict(spacings=(1.5, 2.0, 2.5), encoding="gzip"),
    "attached gzip, no spacings": dict(encoding="gzip", attached=True),
    "byte skip -1 after junk": dict(spacings=(1.5, 2.0, 2.5), byte_skip=-1, junk=b"x" * 37),
    "attached byte skip -1": dict(attached=True, byte_skip=-1),
}


@pytest.mark.parametrize("case", EARLY_CASES)
def test_early_nrrd_tensor_volume_is_read_as_teems_layout(tmp_path, case):
    kw = EARLY_CASES[case]
    T = brain_tensors((5, 6, 7)) * 1e9                    # um^2/ms, as teem's volumes
    conf = np.ones((5, 6, 7))
    conf[0] = 0.0
    name = "gk2-rcc-mask.nrrd" if kw.get("attached") else "gk2-rcc-mask.nhdr"
    p = write_early_nrrd(tmp_path / name, masked_components(T, conf), **kw)
    t = nrrd.read_nrrd_tensors(p)
    assert t.kind == "3D-masked-symmetric-matrix"
    assert np.allclose(t.tensors, T, rtol=1e-6, atol=0)
    assert np.array_equal(t.confidence, conf)
    h = np.array(kw.get("spacings", (1.0, 1.0, 1.0))) * 1e-3
    assert np.allclose(t.affine, np.diag([*h, 1.0]), rtol=0, atol=1e-15)
    assert any("teem's masked DT layout" in n for n in t.notes)
    said = "diagonal affine from the spacings" if "spacings" in kw else "unit spacing (1 mm voxels)"
    assert any(said in n for n in t.notes), t.notes
    r = run("preprocess.dti", "inspect", p, "--out", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert "um2/ms" in r.stdout and said in r.stdout and "teem's masked DT layout" in r.stdout
    assert f"{5 * 6 * 7 - 6 * 7} valid" in r.stdout


# --- 3. NIfTI whose header does not describe its data ------------------------------------------

def _nifti(tmp_path, name, dims_written, dims_data, vox_offset=352.0):
    from tests.test_nifti import make_header, write

    data = np.arange(int(np.prod(dims_data)), dtype="<f4").tobytes()
    return write(tmp_path / name, make_header(dims_written, vox_offset=vox_offset), data)


def test_nifti_dims_that_do_not_match_the_data_are_refused(tmp_path):
    p = _nifti(tmp_path, "dims.nii", (2, 2, 2, 6), (3, 3, 3, 6))
    with pytest.raises(nifti.NiftiError, match=r"data size does not match dim") as err:
        nifti.read_nifti(p)
    msg = str(err.value)
    assert msg.startswith(str(p)) and "[2, 2, 2, 6]" in msg and "648 bytes" in msg and "need 192" in msg
    gz = tmp_path / "dims.nii.gz"
    gz.write_bytes(gzip.compress(p.read_bytes()))
    assert_refused(run("preprocess.dti", "inspect", gz, "--out", tmp_path / "o"), gz,
                   "[2, 2, 2, 6]", "more than the 544 bytes the header declares")


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -16.0, 352.5])
def test_nifti_vox_offset_that_is_not_an_offset_is_refused(tmp_path, value):
    p = _nifti(tmp_path, "off.nii", (2, 2, 2, 6), (2, 2, 2, 6), vox_offset=value)
    r = run("preprocess.dti", "inspect", p, "--out", tmp_path / "o")
    assert_refused(r, p, "field 'vox_offset'", "not a byte offset")


# --- 4. decompression bombs ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def bomb():
    """gzip of 200 MB of zeros (about 200 kB), made in 1 MB pieces."""
    c = zlib.compressobj(9, zlib.DEFLATED, 31)
    zeros = bytes(1 << 20)
    parts = [c.compress(zeros) for _ in range(200)]
    return b"".join(parts) + c.flush()


def _peak_mb(read):
    tracemalloc.start()
    try:
        read()
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak / 2 ** 20


def test_nrrd_gzip_bomb_stops_at_the_declared_size(tmp_path, bomb):
    assert len(bomb) < 400_000
    (tmp_path / "b.raw.gz").write_bytes(bomb)
    p = tmp_path / "b.nhdr"
    p.write_text("NRRD0004\ntype: float\ndimension: 4\nsizes: 7 4 4 4\nendian: little\n"
                 "encoding: gzip\ndata file: b.raw.gz\n")

    def read():
        with pytest.raises(nrrd.NrrdError, match="inflate to more than 1792 bytes"):
            nrrd.read_nrrd(p)
    assert _peak_mb(read) < 20
    # attached, with byte skip -1 (the data at the end): bounded too
    q = tmp_path / "b.nrrd"
    q.write_bytes(p.read_text().replace("data file: b.raw.gz\n", "byte skip: -1\n\n").encode() + bomb)
    assert _peak_mb(lambda: pytest.raises(nrrd.NrrdError, nrrd.read_nrrd, q)) < 20


def test_nifti_gzip_bomb_stops_at_the_declared_size(tmp_path, bomb):
    from tests.test_nifti import make_header

    # the header's 348 bytes + 4 extension bytes + zeros: dims 4 x 4 x 4 x 6 declare 1536
    c = zlib.compressobj(9, zlib.DEFLATED, 31)
    head = c.compress(make_header((4, 4, 4, 6)) + bytes(4))
    p = tmp_path / "bomb.nii.gz"
    p.write_bytes(head + b"".join(c.compress(bytes(1 << 20)) for _ in range(200)) + c.flush())

    def read():
        with pytest.raises(nifti.NiftiError, match="inflate to more than the 1888 bytes"):
            nifti.read_nifti(p)
    assert _peak_mb(read) < 20


# --- 5. messages that name the real problem ------------------------------------------------------

def test_zero_and_negative_definite_volumes_are_named_as_such(tmp_path):
    T = brain_tensors() * 1e6
    zero = write_teem_nrrd4(tmp_path / "zero.nhdr", np.zeros_like(T))
    r = run("preprocess.dti", "inspect", zero, "--out", tmp_path / "o")
    assert_refused(r, zero, "hold the zero tensor", "no diffusion data")
    assert "unit" not in r.stderr
    neg = write_teem_nrrd4(tmp_path / "neg.nhdr", -T)
    r = run("preprocess.dti", "inspect", neg, "--out", tmp_path / "o")
    assert_refused(r, neg, "negative-definite", "720 of 720")
    assert "unit" not in r.stderr


def test_a_huge_byte_skip_is_named(tmp_path):
    comp = masked_components(brain_tensors((3, 3, 3)) * 1e6)
    for encoding in ("raw", "gzip"):
        p = write_early_nrrd(tmp_path / f"skip-{encoding}.nhdr", comp, encoding=encoding,
                             byte_skip=10 ** 12)
        r = run("preprocess.dti", "inspect", p, "--out", tmp_path / "o")
        assert_refused(r, p, "field 'byte skip'", "skips 1000000000000 bytes")
        assert " -" not in r.stderr.split(": ", 2)[-1]          # no negative count


def test_a_short_ascii_tensor_file_is_named_truncated(tmp_path):
    T = brain_tensors((3, 3, 3))                 # m^2/s (Camino): every value has an exponent
    nrrd.write_nrrd_tensors(tmp_path / "t.nhdr", T, np.diag([2e-3] * 3 + [1]), encoding="ascii")
    data = tmp_path / "t.ascii"
    text = data.read_bytes().rstrip()
    cut = text.rfind(b"e-")                      # the file ends inside the last number: "7.4e"
    data.write_bytes(text[:cut + 1])
    r = run("preprocess.dti", "inspect", tmp_path / "t.nhdr", "--out", tmp_path / "o")
    assert_refused(r, tmp_path / "t.nhdr", "truncated data", "ends inside the last value")
    assert "not a number" not in r.stderr
