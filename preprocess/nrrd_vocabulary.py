"""NRRD's vocabulary: field, type, encoding, space and kind names as teem spells them.

Shared by the parts of the NRRD reader and writer (preprocess/nrrd.py and the
nrrd_header, nrrd_payload and nrrd_geometry modules it is made of); NrrdError is the error
of all of them.
"""

from __future__ import annotations

import os
import re

__all__ = ["NrrdError", "FIELD_ORDER", "TENSOR_KINDS", "SYM6"]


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


def _space_dimension(fields: dict) -> int:
    if "space" in fields:
        return _SPACES[fields["space"]][0]
    return fields.get("space dimension", 0)


def _err(path, name, message):
    return NrrdError(path, f"field '{name}': {message}")
