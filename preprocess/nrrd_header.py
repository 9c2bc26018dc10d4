"""NRRD headers: header text <-> NrrdHeader (pure; see preprocess/nrrd.py for the format).

parse_header(lines, path) parses every field of the specification (all spellings, NRRD0001
to NRRD0005, comments, key:=value pairs, the three forms of ``data file``) and raises
NrrdError naming the field; format_header(header) writes it back as teem does.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from preprocess.nrrd_vocabulary import (_ENCODING_OF, _FIELD_OF, _FORMAT_RE, _KIND_OF,
                                        _KIND_SIZE, _KNOWN_UNSUPPORTED_ENCODINGS, _MAGIC_RE,
                                        _MAX_DIMENSION, _REQUIRED, _SPACE_OF, _SPACES,
                                        _TYPE_OF, _TYPE_SPELLINGS, _URL_COMMENT, _VECTOR_RE,
                                        FIELD_ORDER, NrrdError, _err, _space_dimension)

__all__ = ["NrrdHeader", "parse_header", "format_header"]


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
