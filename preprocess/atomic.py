"""Atomic file output: a file is either the old one or the new one, never half written.

    with atomic_path(out) as tmp:        # tmp: a hidden name in out's folder, same suffix
        np.save(tmp, array)              # (meshio, gmsh and matplotlib pick the format by it)
    write_text(path, text); write_bytes(path, data)

The temporary file is flushed to disk and renamed over the target only when the block ends
without an exception; on any error (a full disk raises OSError from the write or the fsync)
it is removed and the error propagates, so the previous file stays as it was.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "write_text", "write_bytes", "temporary_name"]


def temporary_name(path) -> Path:
    """The hidden temporary name used for `path`: .<stem>.tmp-<pid><suffix> in its folder."""
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside `path`; rename it over `path` if the block succeeds."""
    path = Path(path)
    tmp = temporary_name(path)
    try:
        yield tmp
        if not tmp.exists():
            raise OSError(f"{path}: nothing was written")
        _fsync(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path, text: str) -> Path:
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            fh.write(text)
    return Path(path)


def write_bytes(path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
    return Path(path)
