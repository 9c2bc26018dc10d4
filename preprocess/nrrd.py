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

CLI: ``python -m preprocess.nrrd FILE`` prints the parsed header and data ranges.
"""

from __future__ import annotations

import argparse
import bz2
import gzip
import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from preprocess.atomic import write_bytes
from preprocess.compressed import ENCODINGS, InflateError, inflate

__all__ = [
    "NrrdError", "NrrdHeader", "NrrdImage", "NrrdTensors",
    "parse_header", "format_header", "decode_data", "encode_data",
    "affine_from_header", "components_to_matrices", "matrices_to_components",
    "read_nrrd", "read_header", "write_nrrd", "read_nrrd_tensors", "write_nrrd_tensors",
    "write_nrrd_volume", "spatial_axes",
]


class NrrdError(ValueError):
    """A file that is not valid NRRD, or that this reader cannot use.

    ``str(err)`` is ``"<path>: <message>"``; the message names the field when one is to blame.
    """

    def __init__(self, path, message: str):
        self.path = os.fspath(path) if path is not None else "<nrrd>"
        self.message = message
        super().__init__(f"{self.path}: {message}")


# --- vocabulary of the format ---------------------------------------------------------------

# canonical field name -> accepted spellings (teem compares them case-insensitively)
_FIELD_SPELLINGS = {
    "content": ("content",),
    "number": ("number",),
    "type": ("type",),
    "block size": ("block size", "blocksize"),
    "dimension": ("dimension",),
    "space": ("space",),
    "space dimension": ("space dimension", "spacedimension"),
    "sizes": ("sizes",),
    "spacings": ("spacings",),
    "thicknesses": ("thicknesses",),
    "axis mins": ("axis mins", "axismins"),
    "axis maxs": ("axis maxs", "axismaxs"),
    "space directions": ("space directions", "spacedirections"),
    "centers": ("centers", "centerings"),
    "kinds": ("kinds",),
    "labels": ("labels",),
    "units": ("units",),
    "min": ("min",),
    "max": ("max",),
    "old min": ("old min", "oldmin"),
    "old max": ("old max", "oldmax"),
    "endian": ("endian",),
    "encoding": ("encoding",),
    "line skip": ("line skip", "lineskip"),
    "byte skip": ("byte skip", "byteskip"),
    "sample units": ("sample units", "sampleunits"),
    "space units": ("space units", "spaceunits"),
    "space origin": ("space origin", "spaceorigin"),
    "measurement frame": ("measurement frame", "measurementframe"),
    "data file": ("data file", "datafile"),
}
_FIELD_OF = {s: name for name, spellings in _FIELD_SPELLINGS.items() for s in spellings}
# teem's writing order (the nrrdField enum); "data file" must be last (LIST form)
FIELD_ORDER = tuple(_FIELD_SPELLINGS)

# numpy type name -> NRRD spellings; the first one is what teem writes
_TYPE_SPELLINGS = {
    "int8": ("signed char", "int8", "int8_t"),
    "uint8": ("unsigned char", "uchar", "uint8", "uint8_t"),
    "int16": ("short", "short int", "signed short", "signed short int", "int16", "int16_t"),
    "uint16": ("unsigned short", "ushort", "unsigned short int", "uint16", "uint16_t"),
    "int32": ("int", "signed int", "int32", "int32_t"),
    "uint32": ("unsigned int", "uint", "uint32", "uint32_t"),
    "int64": ("long long int", "longlong", "long long", "signed long long",
              "signed long long int", "int64", "int64_t"),
    "uint64": ("unsigned long long int", "ulonglong", "unsigned long long",
               "uint64", "uint64_t"),
    "float32": ("float",),
    "float64": ("double",),
}
_TYPE_OF = {s: t for t, spellings in _TYPE_SPELLINGS.items() for s in spellings}

_ENCODING_OF = {"raw": "raw", "txt": "ascii", "text": "ascii", "ascii": "ascii", "hex": "hex",
                "gz": "gzip", "gzip": "gzip", "bz2": "bzip2", "bzip2": "bzip2"}
_KNOWN_UNSUPPORTED_ENCODINGS = ("zrl", "zstd")
_DATA_SUFFIX = {"raw": "raw", "ascii": "ascii", "hex": "hex", "gzip": "raw.gz",
                "bzip2": "raw.bz2"}

# canonical space -> (dimension, accepted spellings)
_SPACES = {
    "right-up": (2, ("right-up", "right up")),
    "right-down": (2, ("right-down", "right down")),
    "right-anterior-superior": (3, ("right-anterior-superior", "right anterior superior",
                                    "rightanteriorsuperior", "ras")),
    "left-anterior-superior": (3, ("left-anterior-superior", "left anterior superior",
                                   "leftanteriorsuperior", "las")),
    "left-posterior-superior": (3, ("left-posterior-superior", "left posterior superior",
                                    "leftposteriorsuperior", "lps")),
    "right-anterior-superior-time": (4, ("right-anterior-superior-time",
                                         "right anterior superior time",
                                         "rightanteriorsuperiortime", "rast")),
    "left-anterior-superior-time": (4, ("left-anterior-superior-time",
                                        "left anterior superior time",
                                        "leftanteriorsuperiortime", "last")),
    "left-posterior-superior-time": (4, ("left-posterior-superior-time",
                                         "left posterior superior time",
                                         "leftposteriorsuperiortime", "lpst")),
    "scanner-xyz": (3, ("scanner-xyz",)),
    "scanner-xyz-time": (4, ("scanner-xyz-time", "scanner-xyzt")),
    "3D-right-handed": (3, ("3d-right-handed", "3d right handed", "3drighthanded")),
    "3D-left-handed": (3, ("3d-left-handed", "3d left handed", "3dlefthanded")),
    "3D-right-handed-time": (4, ("3d-right-handed-time", "3d right handed time",
                                 "3drighthandedtime")),
    "3D-left-handed-time": (4, ("3d-left-handed-time", "3d left handed time",
                                "3dlefthandedtime")),
}
_SPACE_OF = {s: name for name, (_, spellings) in _SPACES.items() for s in spellings}
# sign flips that take the first three world axes of a space to RAS
_TO_RAS = {
    "right-anterior-superior": (1, 1, 1), "right-anterior-superior-time": (1, 1, 1),
    "left-anterior-superior": (-1, 1, 1), "left-anterior-superior-time": (-1, 1, 1),
    "left-posterior-superior": (-1, -1, 1), "left-posterior-superior-time": (-1, -1, 1),
}

_KIND_SPELLINGS = {
    "domain": (), "space": (), "time": (), "list": (), "point": (),
    "vector": ("contravariant-vector",), "covariant-vector": (), "normal": (), "stub": (),
    "scalar": (), "complex": (), "2-vector": (), "3-color": (),
    "RGB-color": ("rgbcolor", "rgb"), "HSV-color": ("hsvcolor", "hsv"), "XYZ-color": (),
    "4-color": (), "RGBA-color": ("rgbacolor", "rgba"), "3-vector": (), "3-gradient": (),
    "3-normal": (), "4-vector": (), "quaternion": (),
    "2D-symmetric-matrix": ("2d-sym-matrix", "2d-symmetric-tensor", "2d-sym-tensor"),
    "2D-masked-symmetric-matrix": ("2d-masked-sym-matrix", "2d-masked-symmetric-tensor",
                                   "2d-masked-sym-tensor"),
    "2D-matrix": ("2d-tensor",), "2D-masked-matrix": ("2d-masked-tensor",),
    "3D-symmetric-matrix": ("3d-sym-matrix", "3d-symmetric-tensor", "3d-sym-tensor"),
    "3D-masked-symmetric-matrix": ("3d-masked-sym-matrix", "3d-masked-symmetric-tensor",
                                   "3d-masked-sym-tensor"),
    "3D-matrix": ("3d-tensor",), "3D-masked-matrix": ("3d-masked-tensor",),
}
_KIND_OF = {}
for _k, _alts in _KIND_SPELLINGS.items():
    for _s in (_k, *_alts):
        _KIND_OF[_s.lower()] = _k
# kinds that fix the axis size
_KIND_SIZE = {"stub": 1, "scalar": 1, "complex": 2, "2-vector": 2, "3-color": 3,
              "RGB-color": 3, "HSV-color": 3, "XYZ-color": 3, "4-color": 4, "RGBA-color": 4,
              "3-vector": 3, "3-gradient": 3, "3-normal": 3, "4-vector": 4, "quaternion": 4,
              "2D-symmetric-matrix": 3, "2D-masked-symmetric-matrix": 4, "2D-matrix": 4,
              "2D-masked-matrix": 5, "3D-symmetric-matrix": 6,
              "3D-masked-symmetric-matrix": 7, "3D-matrix": 9, "3D-masked-matrix": 10}
TENSOR_KINDS = ("3D-symmetric-matrix", "3D-masked-symmetric-matrix", "3D-matrix",
                "3D-masked-matrix")
_SPATIAL_KINDS = ("domain", "space", "time")

_UNIT_TO_M = {"m": 1.0, "meter": 1.0, "metre": 1.0, "cm": 1e-2, "mm": 1e-3,
              "um": 1e-6, "µm": 1e-6, "micron": 1e-6, "nm": 1e-9}

# upper-triangle order of the six symmetric components (teem and FSL agree)
SYM6 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

_REQUIRED = ("dimension", "type", "sizes", "encoding")
_URL_COMMENT = ("Complete NRRD file format specification at:",
                "http://teem.sourceforge.net/nrrd/format.html")
_MAX_DIMENSION = 16          # teem's NRRD_DIM_MAX
_MAGIC_RE = re.compile(r"NRRD000([0-9])")
_VECTOR_RE = re.compile(r"\(([^()]*)\)|(\S+)")
_FORMAT_RE = re.compile(r"%[0-9]*d")


# --- layer 1: header text <-> header object (pure) -------------------------------------------

@dataclass
class NrrdHeader:
    """A parsed NRRD header.

    fields: canonical field name -> parsed value:
      "dimension" int; "type" numpy type name ("float32", ...); "encoding" one of
      raw/ascii/hex/gzip/bzip2; "endian" "little"/"big"; "sizes" tuple[int];
      "spacings"/"thicknesses"/"axis mins"/"axis maxs" tuple[float] (nan = none);
      "space directions" list[tuple[float] | None]; "space origin" tuple[float];
      "measurement frame" list of column vectors; "kinds"/"centers" list[str | None];
      "labels"/"units"/"space units" list[str]; "space" canonical space name;
      "space dimension" int; "line skip"/"byte skip" int; "min"... float; others str.
    data_files: data file names as written (None: data attached to the header);
    data_file_dim: the "subdim" of a multi-file data set.
    """

    version: int
    fields: dict = field(default_factory=dict)
    keyvalues: dict = field(default_factory=dict)
    comments: list = field(default_factory=list)
    data_files: list | None = None
    data_file_dim: int | None = None

    @property
    def dimension(self) -> int:
        return self.fields["dimension"]

    @property
    def sizes(self) -> tuple:
        return self.fields["sizes"]

    @property
    def dtype(self) -> np.dtype:
        """numpy dtype with the file's byte order."""
        dt = np.dtype(self.fields["type"])
        if dt.itemsize > 1:
            dt = dt.newbyteorder("<" if self.fields.get("endian", "little") == "little" else ">")
        return dt

    @property
    def space_dimension(self) -> int:
        return _space_dimension(self.fields)


def _space_dimension(fields: dict) -> int:
    if "space" in fields:
        return _SPACES[fields["space"]][0]
    return fields.get("space dimension", 0)


def _err(path, name, message):
    return NrrdError(path, f"field '{name}': {message}")


def _parse_int(path, name, desc, minimum=None):
    try:
        value = int(desc.strip())
    except ValueError:
        raise _err(path, name, f"expected an integer, got {desc.strip()!r}") from None
    if minimum is not None and value < minimum:
        raise _err(path, name, f"must be at least {minimum}, got {value}")
    return value


def _parse_float(path, name, desc):
    try:
        return float(desc)
    except ValueError:
        raise _err(path, name, f"expected a number, got {desc!r}") from None


def _split_count(path, name, desc, count):
    parts = desc.split()
    if len(parts) != count:
        raise _err(path, name, f"{len(parts)} values given but dimension is {count}")
    return parts


def _parse_vector(path, name, text, length):
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != length:
        raise _err(path, name, f"vector ({text}) has {len(parts)} components but "
                               f"space dimension is {length}")
    values = tuple(_parse_float(path, name, p) for p in parts)
    return values


def _parse_vectors(path, name, desc, length, allow_none):
    """'(a,b,c) none (d,e,f)' -> [tuple | None]."""
    out = []
    for m in _VECTOR_RE.finditer(desc):
        if m.group(1) is not None:
            out.append(_parse_vector(path, name, m.group(1), length))
        elif allow_none and m.group(2).lower() == "none":
            out.append(None)
        else:
            raise _err(path, name, f"expected '(x,y,z)'{' or none' if allow_none else ''}, "
                                   f"got {m.group(2)!r}")
    return out


def _parse_strings(path, name, desc):
    """Quoted strings ("mm" "mm") or, leniently, bare words."""
    if '"' not in desc:
        return desc.split()
    out, pos = [], 0
    for m in re.finditer(r'"((?:[^"\\]|\\.)*)"', desc):
        if desc[pos:m.start()].strip():
            raise _err(path, name, f"text outside quotes: {desc[pos:m.start()].strip()!r}")
        out.append(m.group(1).replace('\\"', '"'))
        pos = m.end()
    if desc[pos:].strip():
        raise _err(path, name, f"unbalanced quotes in {desc!r}")
    return out


def _unescape(text: str) -> str:
    # teem's airUnescape: "\\n" -> newline, "\\\\" -> backslash
    return re.sub(r"\\(.)", lambda m: "\n" if m.group(1) == "n" else m.group(1), text)


def _escape(text: str) -> str:
    return text.replace("\\", "\\\\").replace("\n", "\\n")


def parse_header(lines, path="<nrrd>") -> NrrdHeader:
    """Header lines (magic first, no terminating blank line) -> NrrdHeader.

    lines: list[str]. A ``data file: LIST`` line must be followed by the file names, one per
    line, up to the end of ``lines``. Raises NrrdError for every problem; field order is free
    (teem wants ``dimension`` first; accepting any order loses nothing).
    """
    if not lines:
        raise NrrdError(path, "not an NRRD file (empty)")
    magic = lines[0].rstrip("\r")
    m = _MAGIC_RE.fullmatch(magic)
    if not m:
        shown = magic[:16].encode("unicode_escape").decode("ascii")
        raise NrrdError(path, f"not an NRRD file (bad magic {shown!r}, expected NRRD0001..NRRD0005)")
    version = int(m.group(1))
    if not 1 <= version <= 5:
        raise NrrdError(path, f"unsupported NRRD version {magic!r} (this reader knows 1..5)")

    raw: dict[str, tuple[str, int]] = {}
    header = NrrdHeader(version=version)
    list_files = None
    for lineno, line in enumerate(lines[1:], start=2):
        line = line.rstrip("\r")
        if list_files is not None:
            if line:
                list_files.append(line)
            continue
        if line.startswith("#"):
            text = line[1:].strip()
            if text not in _URL_COMMENT:        # teem's advertisement is not content
                header.comments.append(text)
            continue
        if not line.strip():
            raise NrrdError(path, f"line {lineno}: blank line inside the header")
        colon = line.find(": ")
        name = _FIELD_OF.get(line[:colon].lower()) if colon > 0 else None
        if name is None and line.endswith(":") and ":=" not in line:
            name = _FIELD_OF.get(line[:-1].lower())   # a field with an empty description
            colon = len(line) - 1
        if name is None:
            if ":=" in line:
                key, value = line.split(":=", 1)
                header.keyvalues[_unescape(key)] = _unescape(value)
                continue
            shown = line[:40]
            if colon > 0:
                raise NrrdError(path, f"line {lineno}: unknown field {line[:colon]!r}")
            raise NrrdError(path, f"line {lineno}: not a field, key:=value or comment: {shown!r}")
        if name in raw:
            raise _err(path, name, f"given twice (lines {raw[name][1]} and {lineno})")
        desc = line[colon + 1:].strip()
        raw[name] = (desc, lineno)
        if name == "data file" and desc.split()[:1] and desc.split()[0].upper() in ("LIST", "SKIPLIST"):
            list_files = []

    for required in _REQUIRED:
        if required not in raw:
            raise NrrdError(path, f"missing required field '{required}'")
    f = header.fields
    f["dimension"] = _parse_int(path, "dimension", raw["dimension"][0], minimum=1)
    dim = f["dimension"]
    if dim > _MAX_DIMENSION:
        raise _err(path, "dimension", f"{dim} is more than {_MAX_DIMENSION}")

    tname = " ".join(raw["type"][0].split()).lower()
    if tname == "block":
        raise _err(path, "type", "type 'block' is not supported")
    if tname not in _TYPE_OF:
        raise _err(path, "type", f"unknown type {raw['type'][0]!r}")
    f["type"] = _TYPE_OF[tname]

    ename = raw["encoding"][0].lower()
    if ename in _KNOWN_UNSUPPORTED_ENCODINGS:
        raise _err(path, "encoding", f"encoding {ename!r} is not supported by this reader")
    if ename not in _ENCODING_OF:
        raise _err(path, "encoding", f"unknown encoding {raw['encoding'][0]!r}")
    f["encoding"] = _ENCODING_OF[ename]

    if "endian" in raw:
        e = raw["endian"][0].lower()
        if e not in ("little", "big"):
            raise _err(path, "endian", f"expected little or big, got {raw['endian'][0]!r}")
        f["endian"] = e
    elif np.dtype(f["type"]).itemsize > 1 and f["encoding"] != "ascii":
        raise NrrdError(path, f"missing required field 'endian' (type {raw['type'][0]!r} with "
                              f"{f['encoding']} encoding)")

    sizes = tuple(_parse_int(path, "sizes", s, minimum=1)
                  for s in _split_count(path, "sizes", raw["sizes"][0], dim))
    f["sizes"] = sizes

    if "space" in raw:
        sname = " ".join(raw["space"][0].split()).lower()
        if sname not in _SPACE_OF:
            raise _err(path, "space", f"unknown space {raw['space'][0]!r}")
        f["space"] = _SPACE_OF[sname]
    if "space dimension" in raw:
        sd = _parse_int(path, "space dimension", raw["space dimension"][0], minimum=1)
        if "space" in f and sd != _SPACES[f["space"]][0]:
            raise _err(path, "space dimension", f"{sd} contradicts space {f['space']!r}")
        f["space dimension"] = sd
    sdim = _space_dimension(f)
    space_fields = ("space directions", "space origin", "space units", "measurement frame")
    for name in space_fields:
        if name in raw and not sdim:
            raise _err(path, name, "needs a 'space' or 'space dimension' field")

    for name in ("spacings", "thicknesses", "axis mins", "axis maxs"):
        if name in raw:
            f[name] = tuple(_parse_float(path, name, s)
                            for s in _split_count(path, name, raw[name][0], dim))
    if "space directions" in raw:
        vecs = _parse_vectors(path, "space directions", raw["space directions"][0], sdim, True)
        if len(vecs) != dim:
            raise _err(path, "space directions", f"{len(vecs)} values given but dimension is {dim}")
        f["space directions"] = vecs
    if "space origin" in raw:
        vecs = _parse_vectors(path, "space origin", raw["space origin"][0], sdim, False)
        if len(vecs) != 1:
            raise _err(path, "space origin", f"expected one vector, got {len(vecs)}")
        f["space origin"] = vecs[0]
    if "measurement frame" in raw:
        vecs = _parse_vectors(path, "measurement frame", raw["measurement frame"][0], sdim, False)
        if len(vecs) != sdim:
            raise _err(path, "measurement frame", f"{len(vecs)} vectors given but space "
                                                  f"dimension is {sdim}")
        f["measurement frame"] = vecs
    if "space units" in raw:
        units = _parse_strings(path, "space units", raw["space units"][0])
        if len(units) != sdim:
            raise _err(path, "space units", f"{len(units)} values given but space dimension "
                                            f"is {sdim}")
        f["space units"] = units
    if "kinds" in raw:
        kinds = []
        for tok in _split_count(path, "kinds", raw["kinds"][0], dim):
            if tok.lower() in ("???", "none"):
                kinds.append(None)
            elif tok.lower() in _KIND_OF:
                kinds.append(_KIND_OF[tok.lower()])
            else:
                raise _err(path, "kinds", f"unknown kind {tok!r}")
        for ax, (kind, size) in enumerate(zip(kinds, sizes)):
            if kind in _KIND_SIZE and _KIND_SIZE[kind] != size:
                raise _err(path, "kinds", f"axis {ax} is {kind} ({_KIND_SIZE[kind]} values) "
                                          f"but its size is {size}")
        f["kinds"] = kinds
    if "centers" in raw:
        centers = []
        for tok in _split_count(path, "centers", raw["centers"][0], dim):
            t = tok.lower()
            if t not in ("cell", "node", "???", "none"):
                raise _err(path, "centers", f"expected cell, node, ??? or none, got {tok!r}")
            centers.append(t if t in ("cell", "node") else None)
        f["centers"] = centers
    for name in ("labels", "units"):
        if name in raw:
            vals = _parse_strings(path, name, raw[name][0])
            if len(vals) != dim:
                raise _err(path, name, f"{len(vals)} values given but dimension is {dim}")
            f[name] = vals
    for name in ("min", "max", "old min", "old max"):
        if name in raw:
            f[name] = _parse_float(path, name, raw[name][0])
    if "line skip" in raw:
        f["line skip"] = _parse_int(path, "line skip", raw["line skip"][0], minimum=0)
    if "byte skip" in raw:
        f["byte skip"] = _parse_int(path, "byte skip", raw["byte skip"][0])
        if f["byte skip"] < 0 and f["encoding"] not in ("raw", "gzip", "bzip2"):
            raise _err(path, "byte skip", f"negative byte skip needs raw or compressed "
                                          f"encoding, not {f['encoding']}")
    for name in ("content", "number", "sample units"):
        if name in raw:
            f[name] = raw[name][0]
    if "data file" in raw:
        _parse_data_file(path, header, raw["data file"][0], list_files)
    return header


def _parse_data_file(path, header, desc, list_files):
    dim = header.fields["dimension"]
    words = desc.split()
    if not words:
        raise _err(path, "data file", "no file name given")
    if list_files is not None:
        if words[0].upper() == "SKIPLIST":
            raise _err(path, "data file", "SKIPLIST is not supported")
        subdim = dim - 1 if len(words) == 1 else _parse_int(path, "data file", words[1], 1)
        if not list_files:
            raise _err(path, "data file", "LIST given but no file names follow it")
        header.data_files, header.data_file_dim = list_files, subdim
    elif _FORMAT_RE.search(desc) and len(words) >= 4:
        fmt = words[0]
        plain = fmt.replace("%%", "")
        if len(_FORMAT_RE.findall(plain)) != 1 or "%" in _FORMAT_RE.sub("", plain):
            raise _err(path, "data file", f"file name format {fmt!r} needs exactly one %d")
        lo, hi, step = (_parse_int(path, "data file", w) for w in words[1:4])
        subdim = _parse_int(path, "data file", words[4], 1) if len(words) > 4 else dim - 1
        if step == 0 or (hi - lo) * step < 0:
            raise _err(path, "data file", f"numbers {lo}..{hi} step {step} do not form a series")
        if not 1 <= subdim <= dim:
            raise _err(path, "data file", f"data file dimension {subdim} outside 1..{dim}")
        nfiles = (hi - lo) // step + 1
        need = math.prod(header.fields["sizes"][subdim:])
        if nfiles != need:
            raise _err(path, "data file", f"{nfiles} files but the sizes of the slow axes "
                                          f"need {need}")
        header.data_files = [fmt % i for i in range(lo, hi + (1 if step > 0 else -1), step)]
        header.data_file_dim = subdim
    else:
        header.data_files, header.data_file_dim = [desc], dim
    if not 1 <= header.data_file_dim <= dim:
        raise _err(path, "data file", f"data file dimension {header.data_file_dim} outside 1..{dim}")
    n = math.prod(header.fields["sizes"][header.data_file_dim:])
    if len(header.data_files) > 1 and len(header.data_files) != n:
        raise _err(path, "data file", f"{len(header.data_files)} files but the sizes of the "
                                      f"slow axes need {n}")


def _g(value: float) -> str:
    """A number as teem prints it (%.17g; NaN as 'NaN')."""
    if np.isnan(value):
        return "NaN"
    return "%.17g" % value


def _vec(v) -> str:
    return "none" if v is None else "(" + ",".join(_g(x) for x in v) + ")"


def format_header(header: NrrdHeader, url_comment: bool = True) -> str:
    """NrrdHeader -> header text as teem writes it (ends with a newline; no blank line).

    Order: magic, the two URL comment lines, fields in teem's order (data file last), the
    header's comments, then key:=value pairs.
    """
    f = header.fields
    out = [f"NRRD{header.version:04d}"]
    if url_comment:
        out += [f"# {line}" for line in _URL_COMMENT]
    for name in FIELD_ORDER:
        if name == "data file":
            continue
        if name == "endian" and np.dtype(f["type"]).itemsize == 1:
            continue   # teem writes endian only when it matters
        if name == "space dimension" and "space" in f:
            continue
        if name not in f:
            continue
        v = f[name]
        if name == "type":
            text = _TYPE_SPELLINGS[v][0]
        elif name in ("sizes",):
            text = " ".join(str(int(s)) for s in v)
        elif name in ("spacings", "thicknesses", "axis mins", "axis maxs"):
            text = " ".join(_g(s) for s in v)
        elif name in ("space directions", "measurement frame"):
            text = " ".join(_vec(x) for x in v)
        elif name == "space origin":
            text = _vec(v)
        elif name in ("kinds", "centers"):
            text = " ".join("???" if k is None else k for k in v)
        elif name in ("labels", "units", "space units"):
            text = " ".join('"' + s.replace('"', '\\"') + '"' for s in v)
        elif name in ("min", "max", "old min", "old max"):
            text = _g(v)
        else:
            text = str(v)
        out.append(f"{name}: {text}")
    if header.data_files is not None:
        files = header.data_files
        if len(files) == 1:
            out.append(f"data file: {files[0]}")
        else:
            sub = "" if header.data_file_dim in (None, f["dimension"] - 1) else f" {header.data_file_dim}"
            out.append(f"data file: LIST{sub}")
            out.extend(files)
    out += [f"# {c}" for c in header.comments]
    out += [f"{_escape(k)}:={_escape(v)}" for k, v in header.keyvalues.items()]
    return "\n".join(out) + "\n"


# --- layer 1: data bytes <-> arrays (pure) ---------------------------------------------------

def _skip_lines(buf: bytes, n: int, path) -> int:
    pos = 0
    for i in range(n):
        nl = buf.find(b"\n", pos)
        if nl < 0:
            raise _err(path, "line skip", f"data hold only {i} lines, {n} to skip")
        pos = nl + 1
    return pos


def _inflate_limit(need: int, byte_skip: int) -> int:
    """The most decompressed bytes a header allows: byte skip + data, or, with byte skip -k
    (data at the end of the stream, an unknown prefix before them), data + k-1 trailing
    bytes + a prefix no larger than the data."""
    if byte_skip >= 0:
        return byte_skip + need
    return 2 * need + (-byte_skip - 1)


def _inflate(buf: bytes, encoding: str, need: int, byte_skip: int, path) -> bytes:
    """Compressed data -> their bytes after a positive byte skip (all of them for a negative
    one), never inflating past what the header declares."""
    limit = _inflate_limit(need, byte_skip)
    try:
        return inflate(buf, encoding, limit, skip=max(byte_skip, 0))
    except InflateError as exc:
        if exc.reason != "too large":
            raise _err(path, "encoding", str(exc)) from None
        if byte_skip >= 0:
            declared = f"sizes and type declare {need}" + (f" after a byte skip of {byte_skip}"
                                                           if byte_skip else "")
        else:
            declared = (f"sizes and type declare {need}, and byte skip {byte_skip} allows at "
                        f"most {limit} in all")
        raise _err(path, "sizes", f"{encoding} data inflate to more than {limit} bytes "
                                  f"({declared}); stopped reading") from None


def _ascii_values(text: bytes, dtype: np.dtype, count: int, path) -> np.ndarray:
    """Whitespace-separated numbers -> (count,) array of dtype (native order)."""
    words = text.split()
    cut = bool(text) and not text[-1:].isspace()       # the file ends inside a word
    if len(words) < count:
        raise NrrdError(path, f"truncated data: {len(words)} ascii values, sizes need {count}"
                        + (f" (the file ends inside the value {words[-1].decode('latin-1')!r})"
                           if cut and words else ""))
    if len(words) > count:
        raise _err(path, "sizes", f"data hold {len(words)} ascii values but sizes need {count}")
    strings = [w.decode("latin-1") for w in words]
    try:
        values = np.array(strings, dtype=np.float64)
    except ValueError:
        k, word = next((k, w) for k, w in enumerate(strings) if not _is_number(w))
        if k == count - 1 and cut:
            raise NrrdError(path, f"truncated data: the file ends inside the last value "
                                  f"({word!r}, value {k + 1} of {count})") from None
        raise NrrdError(path, f"ascii value {k + 1} of {count} is {word!r}, not a "
                              "number") from None
    if dtype.kind == "f":
        return values.astype(dtype.newbyteorder("="))
    info = np.iinfo(dtype)
    if values.size and not (np.all(np.isfinite(values)) and np.all(values == np.round(values))
                            and values.min() >= info.min and values.max() <= info.max):
        raise NrrdError(path, f"ascii data hold values that are not {dtype.name} integers")
    # exact for 64-bit integers too: parse the words as Python ints when they are digits
    try:
        return np.array([int(w) for w in strings], dtype=dtype.newbyteorder("="))
    except ValueError:
        return values.astype(dtype.newbyteorder("="))


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def _skip_beyond_end(path, byte_skip: int, have: int, what: str):
    return _err(path, "byte skip", f"skips {byte_skip} bytes but the {what} hold only {have}")


def decode_data(buf: bytes, dtype: np.dtype, count: int, encoding: str, *, line_skip=0,
                byte_skip=0, path="<nrrd>") -> np.ndarray:
    """Bytes of one data file -> flat array (count,) of dtype (byte order of the file).

    line skip applies to the bytes as stored, byte skip to the decoded (decompressed) bytes;
    byte_skip -k (k >= 1) means the data end k-1 bytes before the end. Compressed data are
    never inflated beyond what byte skip, sizes and type declare (see _inflate_limit).
    """
    start = _skip_lines(buf, line_skip, path) if line_skip else 0
    need = count * dtype.itemsize
    if encoding in ("ascii", "hex"):
        if byte_skip > 0:
            if start + byte_skip > len(buf):
                raise _skip_beyond_end(path, byte_skip, len(buf) - start, "data")
            start += byte_skip
        text = buf[start:]
        if encoding == "hex":
            try:
                raw = bytes.fromhex(text.decode("ascii", "replace"))
            except ValueError:
                raise _err(path, "encoding", "hex data contain a character that is not a hex "
                                             "digit") from None
            return _exact(raw, 0, need, dtype, count, path)
        return _ascii_values(text, dtype, count, path)
    if encoding in ENCODINGS:
        body = _inflate(buf[start:], encoding, need, byte_skip, path)
        if byte_skip >= 0:
            if not body and byte_skip and need:
                raise _err(path, "byte skip", f"skips {byte_skip} bytes but the {encoding} "
                                              "data hold no more than that")
            return _exact(body, 0, need, dtype, count, path)
        begin = len(body) - need - (-byte_skip - 1)
        return _exact(body, begin, need, dtype, count, path, allow_tail=True)
    if byte_skip < 0:
        begin = len(buf) - need - (-byte_skip - 1)
    else:
        if start + byte_skip > len(buf):
            raise _skip_beyond_end(path, byte_skip, len(buf) - start, "data")
        begin = start + byte_skip
    return _exact(buf, begin, need, dtype, count, path, allow_tail=byte_skip < 0)


def _exact(body, begin, need, dtype, count, path, allow_tail=False):
    if begin < 0:
        raise NrrdError(path, f"truncated data: {len(body)} bytes, sizes and type need {need}")
    have = len(body) - begin
    if have < need:
        raise NrrdError(path, f"truncated data: {have} bytes after the skips, sizes and type "
                              f"need {need}")
    if have > need and not allow_tail:
        raise _err(path, "sizes", f"data hold {have} bytes but sizes and type need {need}")
    return np.frombuffer(body, dtype=dtype, count=count, offset=begin)


def encode_data(data: np.ndarray, encoding: str, endian: str = "little",
                gzip_level: int = 9) -> bytes:
    """Array shaped like ``sizes`` (axis 0 fastest) -> encoded bytes for one data file."""
    a = np.asarray(data)
    flat = np.ascontiguousarray(a.transpose()).reshape(-1)   # axis 0 fastest in the file
    if encoding == "ascii":
        fmt = "%.17g" if a.dtype.kind == "f" else "%d"
        return ("\n".join(fmt % v for v in flat.tolist()) + "\n").encode("ascii")
    dt = flat.dtype.newbyteorder("<" if endian == "little" else ">")
    raw = flat.astype(dt, copy=False).tobytes()
    if encoding == "raw":
        return raw
    if encoding == "hex":
        h = raw.hex()
        return ("\n".join(h[i:i + 70] for i in range(0, len(h), 70)) + "\n").encode("ascii")
    if encoding == "gzip":
        return gzip.compress(raw, compresslevel=gzip_level, mtime=0)   # mtime 0: same bytes each run
    if encoding == "bzip2":
        return bz2.compress(raw)
    raise ValueError(f"unknown encoding {encoding!r}")


# --- layer 1: geometry and tensors (pure) -----------------------------------------------------

def spatial_axes(header: NrrdHeader) -> list:
    """Indices of the axes that sample space (space direction given, or spatial kind, or,
    in headers with neither, a finite spacing: teem writes NaN for non-spatial axes)."""
    f = header.fields
    if "space directions" in f:
        return [i for i, v in enumerate(f["space directions"]) if v is not None]
    kinds = f.get("kinds")
    if kinds:
        ax = [i for i, k in enumerate(kinds) if k in _SPATIAL_KINDS]
        if ax:
            return ax
    spacings = f.get("spacings")
    if spacings is not None:
        ax = [i for i, s in enumerate(spacings) if np.isfinite(s)]
        if ax:
            return ax
    return list(range(f["dimension"]))


def affine_from_header(header: NrrdHeader, path="<nrrd>", to_ras: bool = True, axes=None):
    """NrrdHeader -> (affine (4,4) voxel index of the spatial axes -> world [m], notes).

    The columns of affine[:3,:3] belong to the spatial axes in file order (``axes``, default
    spatial_axes(header)). World is RAS when to_ras and the space is anatomical. Volumes
    with fewer than 3 spatial axes get unit columns for the missing ones; more than 3 is an
    error. notes: list[str] of the assumptions made (units assumed, spacings used, ...).
    """
    f = header.fields
    notes = []
    axes = spatial_axes(header) if axes is None else list(axes)
    if len(axes) > 3:
        raise _err(path, "space directions" if "space directions" in f else "sizes",
                   f"{len(axes)} spatial axes; only 3-D volumes have an affine here")
    A = np.eye(4)
    sdim = _space_dimension(f)
    if "space directions" in f:
        if sdim < 3 and len(axes) == 3:
            raise _err(path, "space dimension", f"space dimension {sdim} for a 3-D volume")
        for col, ax in enumerate(axes):
            A[:3, col] = _pad3(f["space directions"][ax])
        if len(axes) == 2:
            # a slice in 3-D space: a unit-length third axis normal to it
            n = np.cross(A[:3, 0], A[:3, 1])
            A[:3, 2] = n / (np.linalg.norm(n) or 1.0)
        A[:3, 3] = _pad3(f.get("space origin", (0.0,)))
        if "space origin" not in f:
            notes.append("no space origin: (0,0,0) assumed")
        units = f.get("space units")
        if units is None:
            scale = np.full(3, 1e-3)
            notes.append("no space units: mm assumed")
        else:
            scale = np.ones(3)
            for i, u in enumerate(units[:3]):
                key = u.strip().lower()
                if key not in _UNIT_TO_M:
                    raise _err(path, "space units", f"unknown length unit {u!r}")
                scale[i] = _UNIT_TO_M[key]
        A[:3, :] *= scale[:, None]
    else:
        spacings = f.get("spacings")
        mins = f.get("axis mins")
        units = f.get("units")
        assumed, unit_axes = False, []
        for col, ax in enumerate(axes):
            s = spacings[ax] if spacings is not None else float("nan")
            m = mins[ax] if mins is not None else float("nan")
            u = units[ax].strip().lower() if units is not None else ""
            if u not in _UNIT_TO_M:
                u, assumed = "mm", True
            if not np.isfinite(s):
                unit_axes.append(ax)
            A[col, col] = (1.0 if not np.isfinite(s) else s) * _UNIT_TO_M[u]
            A[col, 3] = (0.0 if not np.isfinite(m) else m) * _UNIT_TO_M[u]
        listed = ", ".join(map(str, axes))
        if len(unit_axes) == len(axes):
            notes.append(f"no space directions and no spacings of axes {listed}: unit spacing "
                         "(1 mm voxels) assumed, origin 0")
        else:
            notes.append(f"no space directions: diagonal affine from the spacings of axes "
                         f"{listed}" + (" (mm assumed)" if assumed else "")
                         + (f"; axes {', '.join(map(str, unit_axes))} have none: 1 mm assumed"
                            if unit_axes else ""))
    if not np.all(np.isfinite(A)):
        raise _err(path, "space directions" if "space directions" in f else "spacings",
                   "non-finite numbers in the geometry")
    if np.linalg.matrix_rank(A[:3, :3]) < 3:
        raise _err(path, "space directions", "the direction vectors are linearly dependent")
    space = f.get("space")
    if to_ras and space in _TO_RAS and _TO_RAS[space] != (1, 1, 1):
        A[:3, :] *= np.asarray(_TO_RAS[space], dtype=float)[:, None]
        notes.append(f"space {space} converted to right-anterior-superior")
    elif space is not None and space not in _TO_RAS:
        notes.append(f"space {space} is not anatomical: world axes kept as they are")
    return A, notes


def _pad3(v) -> np.ndarray:
    a = np.asarray(v, dtype=float)[:3]
    return np.pad(a, (0, 3 - a.size))


def components_to_matrices(comp: np.ndarray, kind: str):
    """(..., K) components -> (matrices (..., 3, 3), confidence (...) or None).

    kind: one of TENSOR_KINDS. Symmetric kinds use the order xx xy xz yy yz zz; full
    matrices are row-major. The masked kinds carry the confidence first.
    """
    comp = np.asarray(comp)
    conf = None
    if kind in ("3D-masked-symmetric-matrix", "3D-masked-matrix"):
        conf, comp = comp[..., 0], comp[..., 1:]
    T = np.empty(comp.shape[:-1] + (3, 3), dtype=np.float64)
    if kind in ("3D-symmetric-matrix", "3D-masked-symmetric-matrix"):
        for c, (i, j) in enumerate(SYM6):
            T[..., i, j] = comp[..., c]
            T[..., j, i] = comp[..., c]
    else:
        T[...] = comp.reshape(comp.shape[:-1] + (3, 3))
    return T, conf


def matrices_to_components(T: np.ndarray, confidence=None) -> np.ndarray:
    """(..., 3, 3) symmetric -> (..., 6) xx xy xz yy yz zz, or (..., 7) with confidence first."""
    T = np.asarray(T)
    comps = [T[..., i, j] for i, j in SYM6]
    if confidence is not None:
        comps.insert(0, np.broadcast_to(confidence, T.shape[:-2]))
    return np.stack(comps, axis=-1)


_GUESSED_KIND = {6: "3D-symmetric-matrix", 7: "3D-masked-symmetric-matrix", 9: "3D-matrix",
                 10: "3D-masked-matrix"}
_GUESSED_LAYOUT = {7: "teem's masked DT layout (confidence + 6 components)",
                   6: "6 symmetric components", 9: "9 matrix components",
                   10: "confidence + 9 matrix components"}


def _tensor_axis(header: NrrdHeader, path):
    """(component axis, kind) of a tensor volume, or raise NrrdError.

    Without a matrix kind (early NRRD0001 volumes have no kinds at all) the non-spatial
    axis, or else axis 0 of a 4-D volume, is the tensor axis when it has 6, 7, 9 or 10
    components.
    """
    f = header.fields
    kinds = f.get("kinds") or [None] * f["dimension"]
    for ax, k in enumerate(kinds):
        if k in TENSOR_KINDS:
            return ax, k
    for ax, k in enumerate(kinds):
        if k is not None and k.startswith("2D-"):
            raise _err(path, "kinds", f"axis {ax} holds {k}; 3-D tensors are needed")
    candidates = []
    if "space directions" in f:
        candidates = [i for i, v in enumerate(f["space directions"]) if v is None]
    if not candidates:
        candidates = [i for i, k in enumerate(kinds) if k not in _SPATIAL_KINDS]
    if not candidates and f["dimension"] == 4:
        candidates = [0]
    for ax in candidates:
        if f["sizes"][ax] in _GUESSED_KIND:
            return ax, _GUESSED_KIND[f["sizes"][ax]]
    raise _err(path, "kinds", f"no tensor axis found (kinds {kinds}, sizes {list(f['sizes'])}); "
                              "expected one axis of 6, 7 or 9 components")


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
    ax, kind = _tensor_axis(h, path)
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
