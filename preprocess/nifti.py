"""NIfTI-1 volumes (.nii, .nii.gz, .hdr/.img): read, write, and tensor layouts.

Header: the 348-byte NIfTI-1 header; the byte order is found from sizeof_hdr (348 read as
little or big endian). Data types uint8, int8, int16, uint16, int32, uint32, int64, uint64,
float32, float64; scl_slope/scl_inter are applied when the slope is non-zero; the data
start at vox_offset (a whole number of bytes, at least 352 in a .nii file) and must fill the
file exactly: a file of another size than vox_offset + prod(dim) x bytes per value is
refused (it was written with other dims), and .gz data are inflated no further than that
size (preprocess/compressed.py). The returned arrays are indexed
``data[i, j, k, ...]`` with i fastest in the file, as the standard stores them.

Affine (voxel index -> world position, RAS, in METRES): the sform when sform_code > 0, else
the qform (quaternion b, c, d; a = sqrt(1 - b^2 - c^2 - d^2); qfac = sign of pixdim[0]; the
offsets qoffset_x/y/z), else the ANALYZE way (diagonal pixdim, no offset). The spatial unit
comes from xyzt_units (m, mm, um); unknown units are taken as mm (and reported).

Tensor layouts (``read_nifti_tensors``):
  fsl        4-D (X, Y, Z, 6): Dxx Dxy Dxz Dyy Dyz Dzz (upper triangle; FSL dtifit's
             *_tensor.nii.gz);
  mrtrix     4-D (X, Y, Z, 6): Dxx Dyy Dzz Dxy Dxz Dyz (MRtrix dwi2tensor);
  symmatrix  5-D (X, Y, Z, 1, 6), intent_code 1005 NIFTI_INTENT_SYMMATRIX: the lower
             triangle row by row, A00 A10 A11 A20 A21 A22 = Dxx Dxy Dyy Dxz Dyz Dzz
             (nifti1.h, "INTERPRETATION OF VOXEL DATA").
  auto (default) picks symmatrix for a 5-D volume with dim5 = 6, fsl for a 4-D one.
Tensor frames -- the axes the six numbers refer to:
  fsl    the image's voxel axes, with x flipped when the determinant of the voxel-to-world
         matrix is positive (FSL's radiological voxel convention for bvecs, which dtifit
         tensors inherit); D_world = (R F) D (R F)^T, R the rotation part (polar factor) of
         the affine, F = diag(-1, 1, 1) or the identity;
  voxel  the image's voxel axes, no flip: D_world = R D R^T;
  world  already the world (scanner RAS) axes (MRtrix writes tensors this way).
  auto (default) is fsl for the fsl layout, world for mrtrix and symmatrix. The NIfTI
  standard itself says nothing about the frame of tensor components: when in doubt, check a
  known tract (e.g. the corpus callosum must come out left-right) and set the frame.

Errors are NiftiError(path, message).
"""

from __future__ import annotations

import argparse
import gzip
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from preprocess.atomic import write_bytes
from preprocess.compressed import InflateError, inflate

__all__ = ["NiftiError", "NiftiImage", "NiftiTensors", "parse_header", "quaternion_to_rotation",
           "rotation_to_quaternion", "header_affine", "tensors_from_components",
           "components_from_tensors", "frame_rotation", "read_nifti", "write_nifti",
           "read_nifti_tensors", "write_nifti_tensors", "LAYOUTS", "FRAMES"]

HEADER_SIZE = 348
INTENT_SYMMATRIX = 1005
LAYOUTS = ("auto", "fsl", "mrtrix", "symmatrix")
FRAMES = ("auto", "fsl", "voxel", "world")

_HEADER_FIELDS = [
    ("sizeof_hdr", "i4"), ("data_type", "S10"), ("db_name", "S18"), ("extents", "i4"),
    ("session_error", "i2"), ("regular", "S1"), ("dim_info", "u1"), ("dim", "i2", (8,)),
    ("intent_p1", "f4"), ("intent_p2", "f4"), ("intent_p3", "f4"), ("intent_code", "i2"),
    ("datatype", "i2"), ("bitpix", "i2"), ("slice_start", "i2"), ("pixdim", "f4", (8,)),
    ("vox_offset", "f4"), ("scl_slope", "f4"), ("scl_inter", "f4"), ("slice_end", "i2"),
    ("slice_code", "u1"), ("xyzt_units", "u1"), ("cal_max", "f4"), ("cal_min", "f4"),
    ("slice_duration", "f4"), ("toffset", "f4"), ("glmax", "i4"), ("glmin", "i4"),
    ("descrip", "S80"), ("aux_file", "S24"), ("qform_code", "i2"), ("sform_code", "i2"),
    ("quatern_b", "f4"), ("quatern_c", "f4"), ("quatern_d", "f4"), ("qoffset_x", "f4"),
    ("qoffset_y", "f4"), ("qoffset_z", "f4"), ("srow_x", "f4", (4,)), ("srow_y", "f4", (4,)),
    ("srow_z", "f4", (4,)), ("intent_name", "S16"), ("magic", "S4"),
]


def _header_dtype(byteorder: str) -> np.dtype:
    return np.dtype([(n, byteorder + t if t[0] in "iuf" else t, *s) for n, t, *s in _HEADER_FIELDS])


assert _header_dtype("<").itemsize == HEADER_SIZE

# NIfTI datatype code -> numpy type name
_DATATYPES = {2: "uint8", 4: "int16", 8: "int32", 16: "float32", 64: "float64", 256: "int8",
              512: "uint16", 768: "uint32", 1024: "int64", 1280: "uint64"}
_UNSUPPORTED = {1: "binary", 32: "complex64", 128: "RGB24", 1536: "float128",
                1792: "complex128", 2048: "complex256", 2304: "RGBA32"}
_CODE_OF = {v: k for k, v in _DATATYPES.items()}
_SPACE_UNIT_TO_M = {1: 1.0, 2: 1e-3, 3: 1e-6}
_SPACE_UNIT_NAME = {0: "unknown", 1: "m", 2: "mm", 3: "um"}

# component index -> (row, column) of each layout
_LAYOUT_INDEX = {
    "fsl": ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)),
    "mrtrix": ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)),
    "symmatrix": ((0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2)),
}


class NiftiError(ValueError):
    """A file that is not valid NIfTI-1, or that this reader cannot use."""

    def __init__(self, path, message: str):
        self.path = os.fspath(path) if path is not None else "<nifti>"
        self.message = message
        super().__init__(f"{self.path}: {message}")


# --- layer 1: pure functions -------------------------------------------------------------------

def parse_header(buf: bytes, path="<nifti>") -> dict:
    """First 348 bytes -> header dict (numpy scalars/arrays, native order) + '_byteorder'."""
    if len(buf) < HEADER_SIZE:
        raise NiftiError(path, f"not a NIfTI-1 file (only {len(buf)} bytes, a header has 348)")
    little = int(np.frombuffer(buf, "<i4", 1)[0])
    big = int(np.frombuffer(buf, ">i4", 1)[0])
    if little == HEADER_SIZE:
        order = "<"
    elif big == HEADER_SIZE:
        order = ">"
    elif 540 in (little, big):
        raise NiftiError(path, "NIfTI-2 files are not supported (sizeof_hdr 540)")
    else:
        raise NiftiError(path, f"not a NIfTI-1 file (sizeof_hdr is {little}, expected 348)")
    rec = np.frombuffer(buf[:HEADER_SIZE], _header_dtype(order), 1)[0]
    h = {name: rec[name] for name in rec.dtype.names}
    h["_byteorder"] = order
    magic = bytes(h["magic"])
    if magic not in (b"n+1\x00", b"ni1\x00", b"n+1", b"ni1"):
        raise NiftiError(path, f"field 'magic': {magic!r} is not n+1 or ni1 (ANALYZE 7.5 files "
                               "are not supported)")
    ndim = int(h["dim"][0])
    if not 1 <= ndim <= 7:
        raise NiftiError(path, f"field 'dim': dim[0] = {ndim} is outside 1..7")
    if any(int(d) < 1 for d in h["dim"][1:ndim + 1]):
        raise NiftiError(path, f"field 'dim': sizes {list(map(int, h['dim'][1:ndim + 1]))} "
                               "must all be positive")
    code = int(h["datatype"])
    if code in _UNSUPPORTED:
        raise NiftiError(path, f"field 'datatype': {_UNSUPPORTED[code]} data are not supported")
    if code not in _DATATYPES:
        raise NiftiError(path, f"field 'datatype': unknown datatype code {code}")
    return h


def quaternion_to_rotation(b: float, c: float, d: float) -> np.ndarray:
    """NIfTI quaternion (b, c, d) -> proper rotation (3, 3); a = sqrt(1 - b^2 - c^2 - d^2)."""
    b, c, d = float(b), float(c), float(d)
    s = b * b + c * c + d * d
    if s > 1.0:
        # rounding can push the stored (b, c, d) past unit length: a = 0, renormalise
        n = np.sqrt(s)
        b, c, d, a = b / n, c / n, d / n, 0.0
    else:
        a = np.sqrt(1.0 - s)
    return np.array([
        [a * a + b * b - c * c - d * d, 2 * b * c - 2 * a * d, 2 * b * d + 2 * a * c],
        [2 * b * c + 2 * a * d, a * a + c * c - b * b - d * d, 2 * c * d - 2 * a * b],
        [2 * b * d - 2 * a * c, 2 * c * d + 2 * a * b, a * a + d * d - c * c - b * b],
    ])


def rotation_to_quaternion(R: np.ndarray) -> tuple:
    """Proper rotation (3, 3) -> (b, c, d) with a >= 0 (the inverse of quaternion_to_rotation)."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    if t > 0:
        a = 0.5 * np.sqrt(1.0 + t)
        b, c, d = (R[2, 1] - R[1, 2]) / (4 * a), (R[0, 2] - R[2, 0]) / (4 * a), (R[1, 0] - R[0, 1]) / (4 * a)
    else:
        # the largest diagonal element keeps the square root away from zero
        k = int(np.argmax(np.diag(R)))
        if k == 0:
            b = 0.5 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
            a, c, d = (R[2, 1] - R[1, 2]) / (4 * b), (R[0, 1] + R[1, 0]) / (4 * b), (R[0, 2] + R[2, 0]) / (4 * b)
        elif k == 1:
            c = 0.5 * np.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])
            a, b, d = (R[0, 2] - R[2, 0]) / (4 * c), (R[0, 1] + R[1, 0]) / (4 * c), (R[1, 2] + R[2, 1]) / (4 * c)
        else:
            d = 0.5 * np.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])
            a, b, c = (R[1, 0] - R[0, 1]) / (4 * d), (R[0, 2] + R[2, 0]) / (4 * d), (R[1, 2] + R[2, 1]) / (4 * d)
    if a < 0:
        b, c, d = -b, -c, -d
    return float(b), float(c), float(d)


def header_affine(h: dict, path="<nifti>"):
    """Header dict -> (affine (4, 4) voxel -> world [m], source 'sform'|'qform'|'pixdim', notes)."""
    notes = []
    A = np.eye(4)
    if int(h["sform_code"]) > 0:
        A[0], A[1], A[2] = h["srow_x"], h["srow_y"], h["srow_z"]
        source = "sform"
    elif int(h["qform_code"]) > 0:
        R = quaternion_to_rotation(h["quatern_b"], h["quatern_c"], h["quatern_d"])
        pix = np.abs(np.asarray(h["pixdim"][1:4], dtype=float))
        qfac = -1.0 if float(h["pixdim"][0]) < 0 else 1.0
        A[:3, :3] = R * (pix * np.array([1.0, 1.0, qfac]))[None, :]
        A[:3, 3] = [h["qoffset_x"], h["qoffset_y"], h["qoffset_z"]]
        source = "qform"
    else:
        pix = np.asarray(h["pixdim"][1:4], dtype=float)
        A[:3, :3] = np.diag(np.where(pix > 0, pix, 1.0))
        source = "pixdim"
        notes.append("no sform or qform: diagonal pixdim affine (ANALYZE method)")
    unit = int(h["xyzt_units"]) & 7
    if unit not in _SPACE_UNIT_TO_M:
        notes.append(f"spatial unit code {unit} ({_SPACE_UNIT_NAME.get(unit, '?')}): mm assumed")
    A[:3, :] *= _SPACE_UNIT_TO_M.get(unit, 1e-3)
    if not np.all(np.isfinite(A)):
        raise NiftiError(path, f"field '{source}': non-finite numbers in the affine")
    if abs(np.linalg.det(A[:3, :3])) == 0.0:
        raise NiftiError(path, f"field '{source}': the affine is singular")
    return A, source, notes


def frame_rotation(affine: np.ndarray, frame: str) -> np.ndarray:
    """(3, 3) Q with D_world = Q D Q^T for tensor components given in ``frame``.

    affine: (4, 4) voxel -> world. R = U V^T from the SVD of its 3x3 part (the orthogonal
    factor, free of voxel size and shear); fsl adds F = diag(-1, 1, 1) when det > 0.
    """
    if frame == "world":
        return np.eye(3)
    L = np.asarray(affine, dtype=float)[:3, :3]
    U, _, Vt = np.linalg.svd(L)
    R = U @ Vt
    if frame == "voxel":
        return R
    if frame == "fsl":
        return R @ np.diag([-1.0, 1.0, 1.0]) if np.linalg.det(L) > 0 else R
    raise ValueError(f"unknown tensor frame {frame!r}")


def tensors_from_components(comp: np.ndarray, layout: str) -> np.ndarray:
    """(..., 6) components in ``layout`` (fsl, mrtrix, symmatrix) -> (..., 3, 3) symmetric."""
    comp = np.asarray(comp, dtype=np.float64)
    T = np.empty(comp.shape[:-1] + (3, 3))
    for c, (i, j) in enumerate(_LAYOUT_INDEX[layout]):
        T[..., i, j] = comp[..., c]
        T[..., j, i] = comp[..., c]
    return T


def components_from_tensors(T: np.ndarray, layout: str) -> np.ndarray:
    """(..., 3, 3) -> (..., 6) in ``layout``."""
    T = np.asarray(T)
    return np.stack([T[..., i, j] for i, j in _LAYOUT_INDEX[layout]], axis=-1)


# --- layer 2: files ------------------------------------------------------------------------------

@dataclass
class NiftiImage:
    """data indexed [i, j, k, ...] (shape dim[1..dim[0]]); affine (4, 4) voxel -> world [m]."""

    data: np.ndarray
    header: dict
    affine: np.ndarray
    affine_source: str
    notes: list = field(default_factory=list)
    path: str = ""


def _read_file(p: Path, path) -> bytes:
    try:
        return p.read_bytes()
    except OSError as exc:
        raise NiftiError(path, exc.strerror or str(exc)) from None


def _is_gzip(buf: bytes) -> bool:
    return buf[:2] == b"\x1f\x8b"


def _inflate(buf: bytes, limit: int, path, *, prefix: bool = False, what: str = "") -> bytes:
    """gzip data -> at most ``limit`` bytes (the header's own bytes, or what it declares)."""
    try:
        return inflate(buf, "gzip", limit, prefix=prefix)
    except InflateError as exc:
        if exc.reason == "too large":
            raise NiftiError(path, f"gzip data inflate to more than the {limit} bytes {what}; "
                                   "stopped reading") from None
        raise NiftiError(path, str(exc)) from None


def _header_bytes(p: Path, path) -> tuple:
    """-> (file bytes as stored, the first 348 bytes of the (inflated) file)."""
    buf = _read_file(p, path)
    head = _inflate(buf, HEADER_SIZE, path, prefix=True) if _is_gzip(buf) else buf[:HEADER_SIZE]
    return buf, head


def _vox_offset(h: dict, path, single_file: bool) -> int:
    v = float(h["vox_offset"])
    if not np.isfinite(v) or v < 0 or v != int(v):
        raise NiftiError(path, f"field 'vox_offset': {v!r} is not a byte offset (a whole "
                               "number >= 0)")
    return max(int(v), 352) if single_file else int(v)


def _data_bytes(buf: bytes, offset: int, need: int, path, shape, dt) -> bytes:
    """The bytes of a whole (.nii or .img, maybe gzip) file, checked against dim: exactly
    vox_offset + prod(dim) * bytes per value, inflating no more than that."""
    declared = f"vox_offset {offset} + dim {list(shape)} x {dt.itemsize}-byte {dt.name}"
    if _is_gzip(buf):
        buf = _inflate(buf, offset + need, path, what=f"the header declares ({declared})")
    have = len(buf) - offset
    if have != need:
        kind = "truncated data" if have < need else "data size does not match dim"
        raise NiftiError(path, f"{kind}: {max(have, 0)} bytes after vox_offset {offset}, "
                               f"dim {list(shape)} and datatype {dt.name} need {need} "
                               f"(file {len(buf)} bytes, {declared} = {offset + need})")
    return buf


def read_nifti(path) -> NiftiImage:
    """Read .nii, .nii.gz or a .hdr/.img pair -> NiftiImage (scaling applied).

    The data must fill the file exactly (vox_offset + prod(dim) * bytes per value): a file
    of another size was written with other dims, and is refused rather than read at wrong
    offsets. gzip data are never inflated beyond that size.
    """
    path = Path(path)
    buf, head = _header_bytes(path, path)
    h = parse_header(head, path)
    magic = bytes(h["magic"]).rstrip(b"\x00")
    ndim = int(h["dim"][0])
    shape = tuple(int(d) for d in h["dim"][1:ndim + 1])
    dt = np.dtype(_DATATYPES[int(h["datatype"])]).newbyteorder(h["_byteorder"])
    count = int(np.prod(shape, dtype=np.int64))
    need = count * dt.itemsize
    if magic == b"ni1":
        stem = path.name[:-len(".hdr.gz")] if path.name.endswith(".hdr.gz") else path.stem
        for cand in (path.with_name(stem + ".img"), path.with_name(stem + ".img.gz")):
            if cand.exists():
                data_path = cand
                break
        else:
            raise NiftiError(path, f"field 'magic': ni1 (separate image file) but {stem}.img is "
                                   "missing")
        offset = _vox_offset(h, path, single_file=False)
        body = _data_bytes(_read_file(data_path, data_path), offset, need, data_path, shape, dt)
    else:
        offset = _vox_offset(h, path, single_file=True)
        body = _data_bytes(buf, offset, need, path, shape, dt)
    flat = np.frombuffer(body, dtype=dt, count=count, offset=offset)
    data = flat.astype(dt.newbyteorder("=")).reshape(shape[::-1]).transpose()
    slope, inter = float(h["scl_slope"]), float(h["scl_inter"])
    if np.isfinite(slope) and slope != 0.0 and (slope != 1.0 or inter != 0.0):
        data = data * slope + (inter if np.isfinite(inter) else 0.0)
    affine, source, notes = header_affine(h, path)
    return NiftiImage(data=data, header=h, affine=affine, affine_source=source, notes=notes,
                      path=str(path))


def write_nifti(path, data, affine, *, intent_code: int = 0, intent_name: str = "",
                byteorder: str = "<", qform: bool = True, sform: bool = True,
                descrip: str = "") -> None:
    """Write ``data`` [i, j, k, ...] as a single-file NIfTI-1 (.nii, or gzip for .nii.gz).

    affine: (4, 4) voxel -> world [m]; written in mm (xyzt_units = mm) as sform (code 1)
    and as qform (code 1; pixdim = column lengths, qfac = sign of the determinant).
    """
    path = Path(path)
    data = np.asarray(data)
    if data.dtype.name not in _CODE_OF:
        raise ValueError(f"cannot write dtype {data.dtype} as NIfTI-1")
    A = np.asarray(affine, dtype=float).copy()
    A[:3, :] *= 1e3
    L = A[:3, :3]
    pix = np.linalg.norm(L, axis=0)
    R = L / pix
    qfac = 1.0
    if np.linalg.det(R) < 0:
        qfac, R = -1.0, R * np.array([1.0, 1.0, -1.0])
    U, _, Vt = np.linalg.svd(R)
    b, c, d = rotation_to_quaternion(U @ Vt)
    h = np.zeros(1, _header_dtype(byteorder))[0]
    h["sizeof_hdr"] = HEADER_SIZE
    h["regular"] = b"r"
    h["dim"][0] = data.ndim
    h["dim"][1:data.ndim + 1] = data.shape
    h["dim"][data.ndim + 1:] = 1
    h["intent_code"] = intent_code
    if intent_code == INTENT_SYMMATRIX:
        h["intent_p1"] = 3.0
    h["intent_name"] = intent_name.encode("ascii")[:15]
    h["datatype"] = _CODE_OF[data.dtype.name]
    h["bitpix"] = 8 * data.dtype.itemsize
    h["pixdim"][0] = qfac
    h["pixdim"][1:4] = pix
    h["pixdim"][4:] = 1.0
    h["vox_offset"] = 352.0
    h["scl_slope"] = 1.0
    h["xyzt_units"] = 2 | 8          # mm and s
    h["descrip"] = descrip.encode("ascii")[:79]
    h["qform_code"] = 1 if qform else 0
    h["sform_code"] = 1 if sform else 0
    h["quatern_b"], h["quatern_c"], h["quatern_d"] = b, c, d
    h["qoffset_x"], h["qoffset_y"], h["qoffset_z"] = A[:3, 3]
    h["srow_x"], h["srow_y"], h["srow_z"] = A[0], A[1], A[2]
    h["magic"] = b"n+1\x00"
    flat = np.ascontiguousarray(data.transpose()).reshape(-1)
    payload = h.tobytes() + b"\x00" * 4 + flat.astype(flat.dtype.newbyteorder(byteorder)).tobytes()
    if path.name.endswith(".gz"):
        payload = gzip.compress(payload, compresslevel=6, mtime=0)
    write_bytes(path, payload)


@dataclass
class NiftiTensors:
    """tensors (X, Y, Z, 3, 3) float64 in world (RAS) axes, in the file's diffusivity unit."""

    tensors: np.ndarray
    affine: np.ndarray
    layout: str
    frame: str
    notes: list
    path: str


def _resolve_layout(data: np.ndarray, layout: str, path) -> str:
    if layout == "auto":
        if data.ndim == 5 and data.shape[3] == 1 and data.shape[4] == 6:
            return "symmatrix"
        if data.ndim == 4 and data.shape[3] == 6:
            return "fsl"
        raise NiftiError(path, f"field 'dim': shape {data.shape} is not a tensor volume "
                               "(expected X Y Z 6, or X Y Z 1 6 with intent symmatrix)")
    if layout not in _LAYOUT_INDEX:
        raise ValueError(f"unknown layout {layout!r}")
    return layout


def read_nifti_tensors(path, *, layout: str = "auto", frame: str = "auto",
                       require_finite: bool = True) -> NiftiTensors:
    """Read a NIfTI tensor volume -> NiftiTensors in the world frame (see module docstring)."""
    img = read_nifti(path)
    data = img.data
    layout = _resolve_layout(data, layout, path)
    if layout == "symmatrix":
        if data.ndim != 5 or data.shape[3] != 1 or data.shape[4] != 6:
            raise NiftiError(path, f"field 'dim': symmatrix layout needs X Y Z 1 6, got {data.shape}")
        comp = data[:, :, :, 0, :]
        if int(img.header["intent_code"]) != INTENT_SYMMATRIX:
            img.notes.append("5-D volume without intent_code 1005 read as symmatrix")
    else:
        if data.ndim != 4 or data.shape[3] != 6:
            raise NiftiError(path, f"field 'dim': {layout} layout needs X Y Z 6, got {data.shape}")
        comp = data
    if require_finite:
        bad = int(np.count_nonzero(~np.isfinite(comp)))
        if bad:
            raise NiftiError(path, f"{bad} non-finite tensor components (NaN or infinity)")
    if frame == "auto":
        frame = "fsl" if layout == "fsl" else "world"
    T = tensors_from_components(comp, layout)
    Q = frame_rotation(img.affine, frame)
    if not np.allclose(Q, np.eye(3), rtol=0, atol=1e-12):
        T = np.einsum("ij,...jk,lk->...il", Q, T, Q)
    notes = img.notes + [f"affine from {img.affine_source}", f"layout {layout}, frame {frame}"]
    return NiftiTensors(tensors=T, affine=img.affine, layout=layout, frame=frame, notes=notes,
                        path=str(path))


def write_nifti_tensors(path, tensors, affine, *, layout: str = "fsl", frame: str = "fsl") -> None:
    """Write world-frame tensors (X, Y, Z, 3, 3) in ``layout`` and ``frame`` (inverse of read)."""
    T = np.asarray(tensors, dtype=np.float64)
    Q = frame_rotation(affine, frame)
    T = np.einsum("ji,...jk,kl->...il", Q, T, Q)
    comp = components_from_tensors(T, layout).astype(np.float32)
    if layout == "symmatrix":
        write_nifti(path, comp[:, :, :, None, :], affine, intent_code=INTENT_SYMMATRIX,
                    intent_name="DTI")
    else:
        write_nifti(path, comp, affine)


# --- layer 3: command line -------------------------------------------------------------------------

def main(argv=None) -> int:
    """python -m preprocess.nifti FILE: print the header essentials, affine and data range."""
    ap = argparse.ArgumentParser(prog="python -m preprocess.nifti", description=main.__doc__)
    ap.add_argument("file", help="a .nii, .nii.gz or .hdr file (no default)")
    args = ap.parse_args(argv)
    try:
        img = read_nifti(args.file)
    except NiftiError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    h = img.header
    print(f"shape {img.data.shape}  dtype {img.data.dtype}  intent {int(h['intent_code'])}  "
          f"byte order {'little' if h['_byteorder'] == '<' else 'big'}")
    print(f"affine from {img.affine_source} [m]:")
    for row in img.affine:
        print("  " + " ".join(f"{x: .6g}" for x in row))
    print(f"data range {img.data.min().item()!r} .. {img.data.max().item()!r}")
    for n in img.notes:
        print(f"note: {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
