"""Label volumes: reading them, world/voxel transforms, sampling, blurring, masks.

Shared by the mesh builders (slice_mesh.py, hemisphere_mesh.py) and fields.py (voxel values
at mesh vertices); contours.py (2-D outlines) and surfaces.py (3-D iso-surfaces) build on
it. Everything here is numpy. Conventions:

- A label volume is an integer array ``labels[i, j, k]`` with a (4, 4) ``affine`` that maps
  the voxel index (i, j, k, 1) to world coordinates in METRES (voxel centres sit at integer
  indices, as NRRD's ``space origin`` and NIfTI's sform define them).
- The project's tissue classes are those of preprocess/labels.py (0 background, 1 grey
  matter, 2 white matter, 3 CSF/ventricle); a user's segmentation may use other values.

``read_labels`` at the end reads NRRD/NIfTI files through the project readers
(preprocess/nrrd.py, preprocess/nifti.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


class InputError(ValueError):
    """Bad input data; main() prints `error: <file>: <problem>` and exits with status 2.

    path: the file to blame when known (else main names the input it was working on).
    """

    def __init__(self, message: str, path=None):
        super().__init__(message)
        self.message = message
        self.path = None if path is None else str(path)


@dataclass
class LabelVolume:
    """labels (X, Y, Z) int; affine (4, 4) voxel index -> world [m]; path for messages."""

    labels: np.ndarray
    affine: np.ndarray
    path: str = "<array>"


# --- transforms ------------------------------------------------------------------------------

def world_to_voxel(affine: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """xyz (N, 3) [m] -> continuous voxel indices (N, 3) through the inverse of affine (4, 4)."""
    inv = np.linalg.inv(np.asarray(affine, dtype=float))
    xyz = np.asarray(xyz, dtype=float)
    return xyz @ inv[:3, :3].T + inv[:3, 3]


def voxel_to_world(affine: np.ndarray, ijk: np.ndarray) -> np.ndarray:
    """ijk (N, 3) voxel indices -> world coordinates (N, 3) [m]."""
    affine = np.asarray(affine, dtype=float)
    return np.asarray(ijk, dtype=float) @ affine[:3, :3].T + affine[:3, 3]


def voxel_spacing(affine: np.ndarray) -> np.ndarray:
    """Voxel edge lengths (3,) [m]: the column norms of the linear part of affine."""
    return np.linalg.norm(np.asarray(affine, dtype=float)[:3, :3], axis=0)


# --- interpolation -----------------------------------------------------------------------------

def trilinear_stencil(shape: tuple, ijk: np.ndarray, tol: float = 1e-9):
    """Trilinear stencil of continuous voxel indices ijk (N, 3) in a grid of `shape` (3,).

    Returns (idx (N, 8, 3) int, w (N, 8) weights summing to 1, inside (N,) bool). A point is
    inside when every index lies in [0, n-1] (up to tol); outside points get a clamped
    stencil so that callers may still evaluate it. A grid axis of length 1 is allowed.
    """
    ijk = np.asarray(ijk, dtype=float)
    n = np.asarray(shape[:3], dtype=float)
    inside = np.all((ijk >= -tol) & (ijk <= n - 1 + tol), axis=1)
    c = np.clip(ijk, 0.0, n - 1)
    base = np.minimum(np.floor(c), np.maximum(n - 2, 0)).astype(int)
    f = c - base
    f[:, n == 1] = 0.0
    corners = np.array([[a, b, d] for a in (0, 1) for b in (0, 1) for d in (0, 1)])
    idx = base[:, None, :] + corners[None, :, :]
    idx = np.minimum(idx, (n - 1).astype(int))
    w = np.prod(np.where(corners[None, :, :] == 1, f[:, None, :], 1.0 - f[:, None, :]), axis=2)
    return idx, w, inside


def sample_linear(volume: np.ndarray, ijk: np.ndarray, outside: float = 0.0) -> np.ndarray:
    """Trilinear values of volume (X, Y, Z, ...) at voxel indices ijk (N, 3) -> (N, ...).

    Points outside the grid take the value `outside`.
    """
    volume = np.asarray(volume)
    idx, w, inside = trilinear_stencil(volume.shape, ijk)
    vals = volume[idx[..., 0], idx[..., 1], idx[..., 2]].astype(float)   # (N, 8, ...)
    w = w.reshape(w.shape + (1,) * (vals.ndim - 2))
    out = np.sum(w * vals, axis=1)
    out[~inside] = outside
    return out


def sample_nearest(volume: np.ndarray, ijk: np.ndarray, outside: int = 0) -> np.ndarray:
    """Nearest-voxel values of volume (X, Y, Z) at indices ijk (N, 3); `outside` off the grid."""
    volume = np.asarray(volume)
    r = np.rint(np.asarray(ijk, dtype=float)).astype(int)
    n = np.array(volume.shape[:3])
    inside = np.all((r >= 0) & (r < n), axis=1)
    r = np.clip(r, 0, n - 1)
    out = volume[r[:, 0], r[:, 1], r[:, 2]].astype(np.result_type(volume.dtype, np.int64)
                                                   if np.issubdtype(volume.dtype, np.integer)
                                                   else volume.dtype)
    out[~inside] = outside
    return out


def gaussian_blur(volume: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Separable Gaussian blur of volume (X, Y, Z) with per-axis sigma (3,) [voxels].

    Zero padding (the volume is a 0/1 indicator surrounded by background).
    """
    out = np.asarray(volume, dtype=float)
    for axis, s in enumerate(np.broadcast_to(np.asarray(sigma, dtype=float), (3,))):
        if s <= 0:
            continue
        r = max(1, int(np.ceil(3.0 * s)))
        x = np.arange(-r, r + 1)
        k = np.exp(-0.5 * (x / s) ** 2)
        k /= k.sum()
        pad = [(0, 0)] * out.ndim
        pad[axis] = (r, r)
        p = np.pad(out, pad)
        acc = np.zeros_like(out)
        n = out.shape[axis]
        for m, km in enumerate(k):
            acc += km * np.take(p, np.arange(m, m + n), axis=axis)
        out = acc
    return out


def dilate(mask: np.ndarray, voxels: int) -> np.ndarray:
    """Binary dilation of mask (X, Y, Z) by `voxels` steps of the 26-neighbourhood."""
    out = np.asarray(mask, dtype=bool)
    for _ in range(int(voxels)):
        p = np.pad(out, 1)
        acc = np.zeros_like(out)
        for a in range(3):
            for b in range(3):
                for c in range(3):
                    acc |= p[a:a + out.shape[0], b:b + out.shape[1], c:c + out.shape[2]]
        out = acc
    return out


def indicator(labels: np.ndarray, values) -> np.ndarray:
    """1.0 where labels is one of `values`, else 0.0 (same shape)."""
    return np.isin(labels, np.asarray(values)).astype(float)


# --- files --------------------------------------------------------------------------------------

def read_labels(path: str | Path) -> LabelVolume:
    """Read an integer label volume (.nrrd/.nhdr or .nii/.nii.gz) with its affine [m].

    Uses the project readers (preprocess/nrrd.py, preprocess/nifti.py; world frame RAS).
    Raises InputError naming the file for a missing, unreadable or non-3-D volume.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path)
    name = path.name.lower()
    try:
        if name.endswith((".nrrd", ".nhdr")):
            from preprocess import nrrd
            img = nrrd.read_nrrd(path)
        elif name.endswith((".nii", ".nii.gz")):
            from preprocess import nifti
            img = nifti.read_nifti(path)
        else:
            raise InputError("unknown label-volume format (expected .nrrd, .nhdr, .nii, .nii.gz)", path)
        data, affine = np.asarray(img.data), np.asarray(img.affine, dtype=float)
    except InputError:
        raise
    except ValueError as exc:          # NrrdError, NiftiError: .path and .message
        raise InputError(getattr(exc, "message", str(exc)), getattr(exc, "path", path)) from None
    except OSError as exc:
        raise InputError(exc.strerror or str(exc), path) from None
    while data.ndim > 3 and data.shape[-1] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise InputError(f"label volume must be 3-D, got shape {data.shape}", path)
    if not np.issubdtype(data.dtype, np.integer):
        if not np.all(data == np.rint(data)):
            raise InputError("label volume has non-integer values", path)
        data = data.astype(np.int32)
    return LabelVolume(data, affine, str(path))
