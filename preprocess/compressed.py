"""Bounded decompression of gzip and bzip2 data (NRRD and NIfTI payloads).

    inflate(buf, "gzip", limit)                 -> the whole stream's output, at most limit bytes
    inflate(buf, "gzip", limit, skip=n)         -> the output after its first n bytes
    inflate(buf, "gzip", limit, prefix=True)    -> the first limit bytes (a header)

The stream is inflated in chunks and never beyond ``limit + 1`` bytes: a small file that
would inflate to gigabytes (a decompression bomb, or a header whose sizes are wrong) stops
with InflateError as soon as it passes what the header declares, before it can fill the
memory. Skipped bytes are counted, not kept. Concatenated members (gzip, bzip2) are read
one after the other; trailing bytes that do not start another member are ignored, as
gzip(1) does.
"""

from __future__ import annotations

import bz2
import zlib

__all__ = ["InflateError", "inflate", "ENCODINGS"]

ENCODINGS = ("gzip", "bzip2")
_CHUNK = 1 << 24                        # largest piece inflated at once [bytes]
_MAGIC = {"gzip": b"\x1f\x8b", "bzip2": b"BZh"}


class InflateError(ValueError):
    """Compressed data that are corrupt, end early, or inflate beyond the limit.

    reason: "corrupt", "truncated" or "too large"; produced: bytes inflated when it stopped.
    """

    def __init__(self, reason: str, message: str, produced: int = 0):
        self.reason = reason
        self.produced = produced
        super().__init__(message)


def _decompressor(encoding: str):
    if encoding == "gzip":
        return zlib.decompressobj(wbits=47)      # 47: gzip or zlib header, detected
    if encoding == "bzip2":
        return bz2.BZ2Decompressor()
    raise ValueError(f"unknown compression {encoding!r}")


def _more_output_pending(d, encoding: str, piece: int, want: int) -> bool:
    """After one decompress call that did not reach the end: is there more to get?"""
    if encoding == "gzip":
        return bool(d.unconsumed_tail) or piece == want
    return not d.needs_input


def inflate(buf: bytes, encoding: str, limit: int, *, skip: int = 0,
            prefix: bool = False) -> bytes:
    """Inflate ``buf`` -> bytes [skip, end) of its output, reading at most limit + 1 bytes.

    limit: the largest output the caller accepts [bytes]; more raises InflateError
    ("too large"), or with ``prefix`` returns the first ``limit`` bytes (less if the stream
    is shorter). skip: leading output bytes dropped as they come (skip <= limit).
    """
    if limit < 0 or skip < 0:
        raise ValueError("limit and skip must not be negative")
    kept = bytearray()
    total = 0
    rest = bytes(buf)
    while rest:
        d = _decompressor(encoding)
        data = rest
        while True:
            want = min(_CHUNK, limit + 1 - total)
            try:
                piece = d.decompress(data, want)
            except (zlib.error, OSError, EOFError, ValueError) as exc:
                raise InflateError("corrupt", f"corrupt {encoding} data ({exc})", total) from None
            if total + len(piece) > skip:
                kept += piece[max(0, skip - total):]
            total += len(piece)
            if total > limit:
                if prefix:
                    return bytes(kept[:limit - skip])
                raise InflateError("too large", f"{encoding} data inflate to more than "
                                                f"{limit} bytes", total)
            if d.eof:
                break
            if not _more_output_pending(d, encoding, len(piece), want):
                if prefix:
                    return bytes(kept)
                raise InflateError("truncated", f"truncated {encoding} data (the stream ends "
                                                f"early, after {total} bytes)", total)
            data = d.unconsumed_tail if encoding == "gzip" else b""
        rest = d.unused_data
        if not rest.startswith(_MAGIC[encoding]):
            break
    return bytes(kept)
