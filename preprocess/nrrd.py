"""NRRD volumes (teem's "nearly raw raster data", magics NRRD0001..NRRD0005): read and write.

The format (http://teem.sourceforge.net/nrrd/format.html) is an ASCII header

    NRRD0004
    # comment
    <field>: <description>
    <key>:=<value>
    <blank line>            (only when the data follow in the same file, ".nrrd")
    <data ...>

or a detached header (".nhdr") whose ``data file:`` names the file(s) holding the data.
Axis 0 is the FASTEST axis in the file; the arrays returned here are shaped like ``sizes``
(``data[i0, i1, ...]`` with i0 the fastest index), i.e. in the file's axis order.

What is read: every field of the specification; all type spellings; encodings raw, gzip
("gz"), bzip2 ("bz2"), ascii ("text", "txt") and hex; little/big endian; ``line skip`` and
``byte skip`` (including negative values: -1 = the data end at the end of the file);
``data file`` as one name, as a printf-style ``fmt min max step [subdim]`` series, and as
``LIST [subdim]`` followed by one name per line; relative data file names are resolved
against the header's folder. Comments and ``key:=value`` pairs are kept. Compressed data are
inflated in chunks and never beyond byte skip + sizes x type (preprocess/compressed.py): a
stream that inflates further is refused as soon as it does.

What is written: headers as teem writes them (magic, the two "Complete NRRD file format
specification" comment lines, the fields in teem's field order, then comments, then
key/value pairs; numbers with ``%.17g``), attached (.nrrd) or detached (.nhdr + data file).

Geometry: ``affine_from_header`` returns the (4, 4) map voxel index -> world position in
METRES. ``space units`` "mm" (also assumed when missing), "m", "cm", "um" are converted.
Anatomical spaces are converted to right-anterior-superior (RAS): LPS flips x and y, LAS
flips x; "scanner-xyz" and "3D-right/left-handed" are kept as they are. Without ``space
directions`` the per-axis ``spacings`` (default 1 mm) and ``axis mins`` give a diagonal
affine.

Tensors (``read_nrrd_tensors``): the component axis is the one with a matrix kind
(3D-symmetric-matrix: Dxx Dxy Dxz Dyy Dyz Dzz; 3D-masked-symmetric-matrix: confidence +
those six; 3D-matrix: nine, row-major; 3D-masked-matrix: confidence + nine), or else the
non-spatial axis (``space directions: none``, or a NaN spacing) with 6, 7 or 9 components,
or else axis 0 of a 4-D volume: early teem volumes (NRRD0001, ``sizes: 7 X Y Z``, no kinds,
no space directions) are teem's masked layout, and their affine comes from the spacings of
the other three axes, or 1 mm voxels (a note says which). The tensors come
out in the world frame, D_world = M D M^T with M the measurement frame (its vectors are the
COLUMNS of M, teem's convention), then converted to RAS like the affine.

Errors are NrrdError(path, message), e.g.
``phantom.nhdr: field 'sizes': 3 values given but dimension is 4``.

Parts: nrrd_vocabulary.py (names of fields, types, spaces, kinds; NrrdError),
nrrd_header.py (header text <-> NrrdHeader), nrrd_payload.py (data bytes <-> arrays,
encodings, skips), nrrd_geometry.py (affine, tensor components); this module reads and
writes files and re-exports their public names (``from preprocess import nrrd`` is all a
caller needs).

CLI: ``python -m preprocess.nrrd FILE`` prints the parsed header and data ranges.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from preprocess.atomic import write_bytes
from preprocess.nrrd_geometry import (_GUESSED_LAYOUT, affine_from_header,  # noqa: F401
                                      components_to_matrices, matrices_to_components,
                                      spatial_axes, tensor_axis)
from preprocess.nrrd_header import NrrdHeader, format_header, parse_header
from preprocess.nrrd_payload import decode_data, encode_data
from preprocess.nrrd_vocabulary import (_DATA_SUFFIX, _ENCODING_OF, _TO_RAS,  # noqa: F401
                                        _TYPE_SPELLINGS, FIELD_ORDER, SYM6, TENSOR_KINDS,
                                        NrrdError, _err, _space_dimension)

__all__ = [
    "NrrdError", "NrrdHeader", "NrrdImage", "NrrdTensors",
    "parse_header", "format_header", "decode_data", "encode_data",
    "affine_from_header", "components_to_matrices", "matrices_to_components",
    "read_nrrd", "read_header", "write_nrrd", "read_nrrd_tensors", "write_nrrd_tensors",
    "write_nrrd_volume", "spatial_axes",
]


# --- layer 2: files ---------------------------------------------------------------------------

@dataclass
class NrrdImage:
    """data: ndarray shaped like header.sizes (axis 0 = fastest in the file), native order."""

    data: np.ndarray
    header: NrrdHeader
    path: str

    @property
    def affine(self) -> np.ndarray:
        """(4, 4) voxel index -> world (RAS) [m] of the spatial axes."""
        return affine_from_header(self.header, self.path)[0]


def _split_header_bytes(buf: bytes, path):
    """-> (header lines, offset of attached data or None when the header runs to EOF)."""
    if not buf.startswith(b"NRRD"):
        shown = buf[:8].decode("latin-1").encode("unicode_escape").decode("ascii")
        raise NrrdError(path, f"not an NRRD file (bad magic {shown!r}, expected NRRD0001..NRRD0005)")
    lines, pos = [], 0
    while pos < len(buf):
        nl = buf.find(b"\n", pos)
        end = len(buf) if nl < 0 else nl
        line = buf[pos:end].rstrip(b"\r")
        nxt = len(buf) if nl < 0 else nl + 1
        if not line:
            return [b.decode("latin-1") for b in lines], nxt
        lines.append(line)
        pos = nxt
    return [b.decode("latin-1") for b in lines], None


def read_header(path):
    """Read and parse the header of a .nrrd or .nhdr file -> (NrrdHeader, raw bytes, data offset)."""
    path = Path(path)
    try:
        buf = path.read_bytes()
    except OSError as exc:
        raise NrrdError(path, exc.strerror or str(exc)) from None
    lines, offset = _split_header_bytes(buf, path)
    header = parse_header(lines, path)
    return header, buf, offset


def read_nrrd(path, *, require_finite: bool = False) -> NrrdImage:
    """Read a .nrrd (attached) or .nhdr (detached) file -> NrrdImage.

    require_finite: raise NrrdError when the data hold NaN or infinity.
    """
    path = Path(path)
    header, buf, offset = read_header(path)
    f = header.fields
    dtype = header.dtype
    total = math.prod(f["sizes"])
    skips = dict(line_skip=f.get("line skip", 0), byte_skip=f.get("byte skip", 0))
    if header.data_files is None:
        if offset is None:
            raise NrrdError(path, "no data: the header has no 'data file' field and no blank "
                                  "line followed by data")
        flat = decode_data(buf[offset:], dtype, total, f["encoding"], path=path, **skips)
    else:
        nfiles = len(header.data_files)
        per = total // nfiles
        pieces = []
        for name in header.data_files:
            p = Path(name)
            if not p.is_absolute():
                p = path.parent / p
            try:
                chunk = p.read_bytes()
            except OSError as exc:
                raise _err(path, "data file", f"cannot read {p}: {exc.strerror or exc}") from None
            try:
                pieces.append(decode_data(chunk, dtype, per, f["encoding"], path=p, **skips))
            except NrrdError as exc:
                # name the header the user gave, and the data file that is to blame
                raise NrrdError(path, f"data file {name}: {exc.message}") from None
        flat = pieces[0] if nfiles == 1 else np.concatenate(pieces)
    data = flat.astype(flat.dtype.newbyteorder("="))   # a writeable copy in native order
    # file order is axis 0 fastest: reverse for C order, transpose back to the sizes order
    data = data.reshape(f["sizes"][::-1]).transpose()
    if require_finite and data.dtype.kind == "f":
        bad = int(np.count_nonzero(~np.isfinite(data)))
        if bad:
            raise _err(path, "data", f"{bad} non-finite values (NaN or infinity)")
    return NrrdImage(data=data, header=header, path=str(path))


def write_nrrd(path, data, *, fields: dict | None = None, encoding: str = "gzip",
               endian: str = "little", detached: bool | None = None,
               data_filename: str | None = None, comments=(), keyvalues=None,
               version: int = 4, url_comment: bool = True) -> NrrdHeader:
    """Write ``data`` (shaped like sizes, axis 0 fastest) to a .nrrd or .nhdr file.

    fields: extra header fields by canonical name with parsed values (e.g. "kinds",
    "space", "space directions", "space origin", "measurement frame"); "type",
    "dimension", "sizes", "encoding" and "endian" come from data and the arguments.
    detached: default True for a .nhdr path. data_filename: the detached data file's name
    (relative to the header's folder); default "<stem>.<suffix>" as teem names it.
    Each file is written to a temporary name and renamed.
    """
    path = Path(path)
    data = np.asarray(data)
    if data.dtype.name not in _TYPE_SPELLINGS:
        raise ValueError(f"cannot write dtype {data.dtype} as NRRD")
    encoding = _ENCODING_OF.get(encoding, encoding)
    if encoding not in _DATA_SUFFIX:
        raise ValueError(f"unknown encoding {encoding!r}")
    if detached is None:
        detached = path.suffix.lower() == ".nhdr"
    header = NrrdHeader(version=version, comments=list(comments),
                        keyvalues=dict(keyvalues or {}))
    hf = {"type": data.dtype.name, "dimension": data.ndim, "sizes": tuple(data.shape)}
    hf.update(fields or {})
    hf["encoding"] = encoding
    if data.dtype.itemsize > 1 and encoding != "ascii":
        hf["endian"] = endian
    header.fields = {k: hf[k] for k in FIELD_ORDER if k in hf}
    payload = encode_data(data, encoding, endian)
    if detached:
        name = data_filename or f"{path.stem}.{_DATA_SUFFIX[encoding]}"
        header.data_files, header.data_file_dim = [name], data.ndim
        target = Path(name) if Path(name).is_absolute() else path.parent / name
        write_bytes(target, payload)
        write_bytes(path, format_header(header, url_comment).encode("latin-1"))
    else:
        text = format_header(header, url_comment) + "\n"
        write_bytes(path, text.encode("latin-1") + payload)
    return header


@dataclass
class NrrdTensors:
    """A tensor volume from an NRRD file.

    tensors: (X, Y, Z, 3, 3) float64 in the world frame (measurement frame applied, RAS for
             anatomical spaces), in the file's diffusivity unit (usually mm^2/s);
    confidence: (X, Y, Z) float64 or None; affine: (4, 4) voxel -> world [m];
    kind: tensor kind found; notes: assumptions made while reading.
    """

    tensors: np.ndarray
    confidence: np.ndarray | None
    affine: np.ndarray
    kind: str
    notes: list
    header: NrrdHeader
    path: str


def read_nrrd_tensors(path, *, require_finite: bool = True) -> NrrdTensors:
    """Read a 4-D NRRD tensor volume (teem's 7-component layout or 6/9 components)."""
    img = read_nrrd(path, require_finite=require_finite)
    h = img.header
    f = h.fields
    if f["dimension"] != 4:
        raise _err(path, "dimension", f"a tensor volume has dimension 4, this one {f['dimension']}")
    ax, kind = tensor_axis(h, path)
    spatial = [i for i in range(4) if i != ax]
    if "space directions" in f and any(f["space directions"][i] is None for i in spatial):
        raise _err(path, "space directions", f"the tensor axis is {ax}, so the other axes need "
                                             "direction vectors")
    comp = np.moveaxis(img.data, ax, -1)
    T, conf = components_to_matrices(comp, kind)
    if kind in ("3D-matrix", "3D-masked-matrix"):
        T = 0.5 * (T + np.swapaxes(T, -1, -2))   # diffusion tensors are symmetric
    affine, notes = affine_from_header(h, path, axes=spatial)
    if kind not in (f.get("kinds") or ()):
        n = f["sizes"][ax]
        notes.insert(0, f"no matrix kind: the {n} components of axis {ax} read as "
                        f"{_GUESSED_LAYOUT[n]}")
    if ax != 0:
        notes.append(f"tensor components on axis {ax}")
    if "measurement frame" in f:
        if _space_dimension(f) != 3:
            raise _err(path, "measurement frame", "needs a 3-D space for 3-D tensors")
        M = np.column_stack([np.asarray(v, dtype=float) for v in f["measurement frame"]])
        if not np.all(np.isfinite(M)):
            raise _err(path, "measurement frame", "non-finite numbers")
        if not np.allclose(M, np.eye(3), rtol=0, atol=1e-12):
            T = np.einsum("ij,...jk,lk->...il", M, T, M)
            notes.append("measurement frame applied")
    else:
        notes.append("no measurement frame: tensors taken in world axes")
    space = f.get("space")
    if space in _TO_RAS and _TO_RAS[space] != (1, 1, 1):
        S = np.asarray(_TO_RAS[space], dtype=float)
        T = T * S[:, None] * S[None, :]
    return NrrdTensors(tensors=T, confidence=None if conf is None else conf.astype(np.float64),
                       affine=affine, kind=kind, notes=notes, header=h, path=str(path))


def _affine_mm(affine) -> np.ndarray:
    """(4, 4) affine [m] -> [mm], rounded to 1e-9 mm so that m -> mm rounding noise
    (e.g. 59.250000000000007) does not reach the header."""
    A = np.asarray(affine, dtype=float).copy()
    A[:3, :] = np.round(A[:3, :] * 1e3, 9)
    return A + 0.0        # no negative zeros in the header


def write_nrrd_tensors(path, tensors, affine, *, confidence=None, measurement_frame=None,
                       encoding: str = "gzip", data_filename: str | None = None,
                       content: str | None = None, comments=()) -> NrrdHeader:
    """Write world-frame tensors (X, Y, Z, 3, 3) the way teem writes a DTI volume.

    Header: NRRD0004, type float, dimension 4, space right-anterior-superior, sizes 7 X Y Z,
    space directions none + three vectors [mm], kinds 3D-masked-symmetric-matrix space space
    space, endian little, encoding gzip, space origin [mm], measurement frame. The values
    are written as given (no unit change; real scanner data are in mm^2/s).
    affine: (4, 4) voxel -> RAS world [m]. confidence: (X, Y, Z), default 1 everywhere.
    measurement_frame: (3, 3), columns = frame vectors in world; default identity. The
    tensors are stored in that frame, D_file = M^T D M, so that reading gives them back.
    """
    T = np.asarray(tensors, dtype=np.float64)
    if T.ndim != 5 or T.shape[-2:] != (3, 3):
        raise ValueError(f"tensors must be (X, Y, Z, 3, 3), got {T.shape}")
    M = np.eye(3) if measurement_frame is None else np.asarray(measurement_frame, dtype=float)
    if not np.allclose(M, np.eye(3), rtol=0, atol=1e-12):
        T = np.einsum("ji,...jk,kl->...il", M, T, M)
    conf = np.ones(T.shape[:3]) if confidence is None else np.asarray(confidence, dtype=float)
    comp = matrices_to_components(T, conf).astype(np.float32)     # (X, Y, Z, 7)
    data = np.moveaxis(comp, -1, 0)                                # (7, X, Y, Z)
    A = _affine_mm(affine)
    fields = {
        "space": "right-anterior-superior",
        "space directions": [None] + [tuple(A[:3, i]) for i in range(3)],
        "kinds": ["3D-masked-symmetric-matrix", "space", "space", "space"],
        "space origin": tuple(A[:3, 3]),
        "measurement frame": [tuple(M[:, i]) for i in range(3)],
    }
    if content:
        fields["content"] = content
    return write_nrrd(path, data, fields=fields, encoding=encoding, data_filename=data_filename,
                      comments=comments)


def write_nrrd_volume(path, volume, affine, *, encoding: str = "gzip", content=None,
                      comments=(), keyvalues=None) -> NrrdHeader:
    """Write a scalar 3-D volume (X, Y, Z) with its affine (4, 4) voxel -> RAS [m]."""
    v = np.asarray(volume)
    A = _affine_mm(affine)
    fields = {"space": "right-anterior-superior",
              "space directions": [tuple(A[:3, i]) for i in range(3)],
              "kinds": ["space", "space", "space"],
              "space origin": tuple(A[:3, 3])}
    if content:
        fields["content"] = content
    return write_nrrd(path, v, fields=fields, encoding=encoding, comments=comments,
                      keyvalues=keyvalues)


# --- layer 3: command line ---------------------------------------------------------------------

def main(argv=None) -> int:
    """python -m preprocess.nrrd FILE: print the parsed header and the data range."""
    ap = argparse.ArgumentParser(prog="python -m preprocess.nrrd", description=main.__doc__)
    ap.add_argument("file", help="a .nrrd or .nhdr file (no default)")
    ap.add_argument("--header-only", action="store_true",
                    help="parse the header only, do not read the data (default: off)")
    args = ap.parse_args(argv)
    try:
        if args.header_only:
            header = read_header(args.file)[0]
            img = None
        else:
            img = read_nrrd(args.file)
            header = img.header
        print(format_header(header, url_comment=False), end="")
        if img is not None:
            d = img.data
            print(f"# data: shape {d.shape}, dtype {d.dtype}, min {d.min().item()!r}, "
                  f"max {d.max().item()!r}")
            if len(spatial_axes(header)) <= 3:
                A, notes = affine_from_header(header, args.file)
                print("# affine [m]:\n" + "\n".join("#   " + " ".join(f"{x: .6g}" for x in row)
                                                   for row in A))
                for n in notes:
                    print(f"# note: {n}")
    except NrrdError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
