"""NRRD data: the bytes of one data file <-> a flat array (pure).

decode_data applies line skip and byte skip (negative: the data end the file), decodes raw,
ascii, hex, gzip and bzip2, and checks the count against sizes and type; compressed data
are never inflated beyond what the header declares (preprocess/compressed.py).
encode_data writes an array shaped like sizes (axis 0 fastest) in one encoding.
"""

from __future__ import annotations

import bz2
import gzip

import numpy as np

from preprocess.compressed import ENCODINGS, InflateError, inflate
from preprocess.nrrd_vocabulary import NrrdError, _err

__all__ = ["decode_data", "encode_data"]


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
