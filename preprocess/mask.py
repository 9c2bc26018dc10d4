"""Label volumes, world/voxel transforms, contours and iso-surfaces, for mesh generation.

Shared by geometry.py (brain outlines and surfaces) and fields.py (voxel values at mesh
vertices). Everything here is numpy; gmsh is used only in geometry.py. Conventions:

- A label volume is an integer array ``labels[i, j, k]`` with a (4, 4) ``affine`` that maps
  the voxel index (i, j, k, 1) to world coordinates in METRES (voxel centres sit at integer
  indices, as NRRD's ``space origin`` and NIfTI's sform define them).
- Project labels: 0 background, 1 grey matter, 2 white matter, 3 CSF/ventricle. Tissue is
  grey or white matter; ventricles are holes (2-D) or cavities (3-D) of the tissue.
- Contours are closed polylines stored as (N, 2) arrays WITHOUT the repeated first point.
- Triangle surfaces are (points (P, 3), tris (T, 3)); a closed surface is oriented with its
  normals pointing out of the tissue, so that its signed volume is positive.

Layer 1 (pure numpy) comes first; ``read_labels`` at the end reads NRRD/NIfTI files through
the project readers (preprocess/nrrd.py, preprocess/nifti.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

TISSUE_LABELS = (1, 2)
VENTRICLE_LABELS = (3,)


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


# --- planar slices and contours ----------------------------------------------------------------

def slice_grid(affine: np.ndarray, shape: tuple, z: float, spacing: float):
    """World grid (xs (nx,), ys (ny,)) [m] covering the image footprint in the plane z.

    The footprint is the bounding box of the 8 image corners; the grid step is `spacing`.
    """
    corners = np.array([[a, b, c] for a in (0, shape[0] - 1) for b in (0, shape[1] - 1)
                        for c in (0, shape[2] - 1)], dtype=float)
    w = voxel_to_world(affine, corners)
    lo, hi = w.min(axis=0), w.max(axis=0)
    if not lo[2] - 1e-12 <= z <= hi[2] + 1e-12:
        raise InputError(f"slice z = {z:g} m is outside the image (z in [{lo[2]:g}, {hi[2]:g}] m)")
    xs = np.arange(lo[0], hi[0] + 0.5 * spacing, spacing)
    ys = np.arange(lo[1], hi[1] + 0.5 * spacing, spacing)
    return xs, ys


def sample_plane(volume: np.ndarray, affine: np.ndarray, xs: np.ndarray, ys: np.ndarray,
                 z: float) -> np.ndarray:
    """Trilinear values of volume on the world grid (xs, ys) at height z -> (ny, nx)."""
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, float(z))])
    return sample_linear(volume, world_to_voxel(affine, pts)).reshape(X.shape)


def contour_loops(xs: np.ndarray, ys: np.ndarray, F: np.ndarray, level: float = 0.5) -> list:
    """Closed iso-lines F = level of F (ny, nx) on the grid (xs, ys) -> list of (N, 2) loops.

    F is padded with a frame of -inf-like values so that every line closes.
    """
    from contourpy import contour_generator

    dx = xs[1] - xs[0] if len(xs) > 1 else 1.0
    dy = ys[1] - ys[0] if len(ys) > 1 else 1.0
    xp = np.concatenate([[xs[0] - dx], xs, [xs[-1] + dx]])
    yp = np.concatenate([[ys[0] - dy], ys, [ys[-1] + dy]])
    Fp = np.pad(np.asarray(F, dtype=float), 1, constant_values=min(F.min(), level) - 1.0)
    gen = contour_generator(xp, yp, Fp, line_type="Separate")
    loops = []
    for line in gen.lines(level):
        line = np.asarray(line, dtype=float)
        if np.allclose(line[0], line[-1]):
            line = line[:-1]
        # drop repeated points (a contour through a grid node repeats it)
        keep = np.ones(len(line), dtype=bool)
        keep[1:] = np.any(np.abs(np.diff(line, axis=0)) > 1e-15, axis=1)
        line = line[keep]
        if len(line) >= 3:
            loops.append(line)
    return loops


def polygon_area(loop: np.ndarray) -> float:
    """Signed area of a closed polygon (N, 2) [m^2]; positive when counter-clockwise."""
    x, y = loop[:, 0], loop[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def polygon_centroid(loop: np.ndarray) -> np.ndarray:
    """Area centroid (2,) of a closed simple polygon (N, 2)."""
    x, y = loop[:, 0], loop[:, 1]
    cr = x * np.roll(y, -1) - np.roll(x, -1) * y
    a = 0.5 * cr.sum()
    return np.array([np.sum((x + np.roll(x, -1)) * cr), np.sum((y + np.roll(y, -1)) * cr)]) / (6 * a)


def points_in_polygon(points: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """Even-odd rule: (M,) bool, True where points (M, 2) lie inside the closed loop (N, 2)."""
    p = np.atleast_2d(points)
    x0, y0 = loop[:, 0], loop[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    px, py = p[:, 0:1], p[:, 1:2]
    cond = (y0 > py) != (y1 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
    return (np.sum(cond & (px < xint), axis=1) % 2) == 1


def distance_to_polyline(points: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """Distance (M,) from points (M, 2) to the closed polyline loop (N, 2)."""
    p = np.atleast_2d(points)[:, None, :]
    a = loop[None, :, :]
    b = np.roll(loop, -1, axis=0)[None, :, :]
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=2), 1e-300), 0, 1)
    d = p - (a + t[..., None] * ab)
    return np.sqrt(np.min(np.sum(d * d, axis=2), axis=1))


def resample_loop(loop: np.ndarray, n: int) -> np.ndarray:
    """n points (n, 2) equally spaced in arc length along the closed loop (N, 2)."""
    closed = np.vstack([loop, loop[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    t = np.linspace(0.0, s[-1], n, endpoint=False)
    return np.column_stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])])


def perimeter(loop: np.ndarray) -> float:
    """Length of the closed polyline loop (N, 2)."""
    return float(np.sum(np.linalg.norm(np.roll(loop, -1, axis=0) - loop, axis=1)))


def smooth_loop(loop: np.ndarray, wavelength: float, spacing: float) -> np.ndarray:
    """Fourier-smoothed, area-preserving, resampled copy of a closed loop (N, 2) [m].

    The loop is resampled finely in arc length, Fourier modes with a wavelength shorter than
    `wavelength` [m] are removed (Gaussian roll-off), the result is resampled to points
    `spacing` [m] apart (at least 12) and scaled about its centroid so that its area equals
    the input's. Orientation is kept.
    """
    L = perimeter(loop)
    nfine = max(64, int(np.ceil(4 * L / min(spacing, wavelength))))
    fine = resample_loop(loop, nfine)
    z = fine[:, 0] + 1j * fine[:, 1]
    Z = np.fft.fft(z)
    k = np.fft.fftfreq(nfine, d=1.0 / nfine)           # mode number: wavelength L/|k|
    if wavelength > 0:
        kc = L / wavelength
        Z *= np.exp(-0.5 * (k / kc) ** 2)
    z = np.fft.ifft(Z)
    sm = np.column_stack([z.real, z.imag])
    out = resample_loop(sm, max(12, int(np.ceil(perimeter(sm) / spacing))))
    a0, a1 = polygon_area(loop), polygon_area(out)
    if a1 * a0 <= 0:
        raise InputError("contour smoothing destroyed a loop: lower the smoothing wavelength")
    c = polygon_centroid(out)
    return c + (out - c) * np.sqrt(a0 / a1)


def nesting_depth(loops: list) -> np.ndarray:
    """For each loop, how many other loops contain it (0 = outer boundary, 1 = hole, ...)."""
    depth = np.zeros(len(loops), dtype=int)
    for i, li in enumerate(loops):
        for j, lj in enumerate(loops):
            if i != j and points_in_polygon(li[:1], lj)[0]:
                depth[i] += 1
    return depth


# --- iso-surfaces of volumes and triangle surfaces ------------------------------------------------

# Kuhn (Freudenthal) split of the unit cube into 6 tetrahedra along the main diagonal; the
# same split in every cube makes the iso-surface watertight and manifold.
_CUBE = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)])


def _kuhn_tets() -> np.ndarray:
    tets = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        v = np.zeros(3, dtype=int)
        path = [v.copy()]
        for ax in perm:
            v[ax] = 1
            path.append(v.copy())
        tets.append([int(np.flatnonzero((_CUBE == p).all(axis=1))[0]) for p in path])
    return np.array(tets)


_TETS = _kuhn_tets()


def _tet_cases() -> list:
    """For each of the 16 inside/outside patterns of a tetrahedron, its triangles as lists of
    3 local edges (a, b) with a inside and b outside."""
    cases = []
    for m in range(16):
        ins = [v for v in range(4) if m >> v & 1]
        out = [v for v in range(4) if not m >> v & 1]
        if len(ins) in (0, 4):
            cases.append([])
        elif len(ins) == 1:
            cases.append([[(ins[0], o) for o in out]])
        elif len(ins) == 3:
            cases.append([[(i, out[0]) for i in ins]])
        else:
            (i1, i2), (o1, o2) = ins, out
            quad = [(i1, o1), (i1, o2), (i2, o2), (i2, o1)]
            cases.append([quad[:3], [quad[0], quad[2], quad[3]]])
    return cases


_CASES = _tet_cases()


def marching_tetrahedra(F: np.ndarray, level: float, origin: np.ndarray, step: float,
                        tmin: float = 0.1):
    """Iso-surface F = level of a grid F (nx, ny, nz) with nodes origin + step * (i, j, k).

    Returns points (P, 3) and triangles (T, 3), oriented with normals pointing from F > level
    to F < level. Edge intersections are kept at least tmin of an edge away from the grid
    nodes, which bounds the triangles away from zero size (shift below tmin * step).
    """
    F = np.asarray(F, dtype=float)
    nx, ny, nz = F.shape
    ins = F > level
    # cubes crossed by the surface
    c = np.zeros((nx - 1, ny - 1, nz - 1), dtype=np.int8)
    anyin = np.zeros_like(c, dtype=bool)
    allin = np.ones_like(c, dtype=bool)
    for a, b, d in _CUBE:
        sub = ins[a:nx - 1 + a, b:ny - 1 + b, d:nz - 1 + d]
        anyin |= sub
        allin &= sub
    cubes = np.argwhere(anyin & ~allin)
    if len(cubes) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=int)
    flat = lambda ijk: (ijk[..., 0] * ny + ijk[..., 1]) * nz + ijk[..., 2]
    corner = flat(cubes[:, None, :] + _CUBE[None, :, :])            # (C, 8) node ids
    tv = corner[:, _TETS].reshape(-1, 4)                              # (6C, 4) node ids
    Ff = F.ravel()
    inside = Ff[tv] > level
    case = (inside * (1 << np.arange(4))).sum(axis=1)
    edges_a, edges_b = [], []
    for m in range(1, 15):
        sel = tv[case == m]
        for tri in _CASES[m]:
            edges_a.append(np.stack([sel[:, e[0]] for e in tri], axis=1))
            edges_b.append(np.stack([sel[:, e[1]] for e in tri], axis=1))
    ea, eb = np.concatenate(edges_a), np.concatenate(edges_b)        # (T, 3) inside / outside
    key = ea.astype(np.int64) * (nx * ny * nz) + eb
    ukey, inv = np.unique(key.ravel(), return_inverse=True)
    a, b = ukey // (nx * ny * nz), ukey % (nx * ny * nz)
    t = np.clip((level - Ff[a]) / (Ff[b] - Ff[a]), tmin, 1.0 - tmin)
    ijk = lambda n: np.column_stack([n // (ny * nz), (n // nz) % ny, n % nz]).astype(float)
    pts = origin + step * (ijk(a) + t[:, None] * (ijk(b) - ijk(a)))
    tris = inv.reshape(-1, 3)
    # orient: normal along (outside node - inside node) of the first edge of each triangle
    nrm = np.cross(pts[tris[:, 1]] - pts[tris[:, 0]], pts[tris[:, 2]] - pts[tris[:, 0]])
    out_dir = ijk(eb[:, 0]) - ijk(ea[:, 0]) + ijk(eb[:, 1]) - ijk(ea[:, 1]) + ijk(eb[:, 2]) - ijk(ea[:, 2])
    flip = np.sum(nrm * out_dir, axis=1) < 0
    tris[flip] = tris[flip][:, ::-1]
    return pts, tris


def edges(tris: np.ndarray) -> np.ndarray:
    """Directed edges (3T, 2) of triangles (T, 3), in the order (0-1, 1-2, 2-0) per triangle."""
    return np.stack([tris, np.roll(tris, -1, axis=1)], axis=2).reshape(-1, 2)


def taubin_smooth(pts: np.ndarray, tris: np.ndarray, iterations: int, fixed=None,
                  lam: float = 0.5, mu: float = -0.53) -> np.ndarray:
    """Taubin (lambda|mu) smoothing of a triangle surface; nearly volume-preserving.

    pts (P, 3), tris (T, 3); vertices flagged in `fixed` (P,) do not move.
    """
    e = edges(tris)
    e = np.unique(np.sort(e, axis=1), axis=0)
    n = len(pts)
    deg = np.bincount(e.ravel(), minlength=n).astype(float)
    deg[deg == 0] = 1.0
    move = np.ones(n, dtype=bool) if fixed is None else ~np.asarray(fixed)
    p = pts.copy()
    for _ in range(iterations):
        for f in (lam, mu):
            acc = np.zeros_like(p)
            np.add.at(acc, e[:, 0], p[e[:, 1]])
            np.add.at(acc, e[:, 1], p[e[:, 0]])
            d = acc / deg[:, None] - p
            p[move] += f * d[move]
    return p


def triangle_components(tris: np.ndarray) -> np.ndarray:
    """Connected component id (T,) of each triangle, triangles joined by shared edges."""
    T = len(tris)
    e = np.sort(edges(tris), axis=1)
    owner = np.repeat(np.arange(T), 3)
    order = np.lexsort((e[:, 1], e[:, 0]))
    es, os_ = e[order], owner[order]
    same = np.all(es[1:] == es[:-1], axis=1)
    a, b = os_[:-1][same], os_[1:][same]
    parent = np.arange(T)
    while True:                                   # label propagation to the minimum id
        m = np.minimum(parent[a], parent[b])
        changed = False
        for side in (a, b):
            upd = m < parent[side]
            if np.any(upd):
                np.minimum.at(parent, side[upd], m[upd])
                changed = True
        parent = parent[parent]
        if not changed:
            break
    _, comp = np.unique(parent, return_inverse=True)
    return comp


def signed_volume(pts: np.ndarray, tris: np.ndarray) -> float:
    """Volume enclosed by the closed, outward-oriented triangle surface [m^3]."""
    p = pts[tris]
    return float(np.sum(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2]))) / 6.0)


def surface_area(pts: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Area (T,) of each triangle [m^2]."""
    p = pts[tris]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def clip_by_plane(pts: np.ndarray, tris: np.ndarray, axis: int, value: float, sign: float,
                  snap: float):
    """Part of a triangle surface where sign * (p[axis] - value) <= 0, cut exactly.

    Vertices within `snap` [m] of the plane are moved onto it first (no slivers); triangles
    crossing the plane are split (Sutherland-Hodgman). Returns (pts (P', 3), tris (T', 3))
    with unused vertices removed and orientation kept.
    """
    pts = pts.copy()
    s = sign * (pts[:, axis] - value)
    on = np.abs(s) < snap
    pts[on, axis] = value
    s[on] = 0.0
    st = s[tris]
    keep = np.all(st <= 0, axis=1) & ~np.all(st == 0, axis=1)
    cut = np.any(st < 0, axis=1) & np.any(st > 0, axis=1)
    new_pts, new_tris, cache = [], [], {}
    n0 = len(pts)

    def crossing(a, b):
        k = (min(a, b), max(a, b))
        if k not in cache:
            t = s[a] / (s[a] - s[b])
            p = pts[a] + t * (pts[b] - pts[a])
            p[axis] = value
            cache[k] = n0 + len(new_pts)
            new_pts.append(p)
        return cache[k]

    for tri in tris[cut]:
        poly = []
        for k in range(3):
            a, b = int(tri[k]), int(tri[(k + 1) % 3])
            if s[a] <= 0:
                poly.append(a)
            if s[a] * s[b] < 0:
                poly.append(crossing(a, b))
        for k in range(1, len(poly) - 1):
            new_tris.append([poly[0], poly[k], poly[k + 1]])
    allp = np.vstack([pts] + ([np.array(new_pts)] if new_pts else []))
    allt = np.vstack([tris[keep]] + ([np.array(new_tris, dtype=int)] if new_tris else []))
    used = np.unique(allt)
    remap = np.full(len(allp), -1)
    remap[used] = np.arange(len(used))
    return allp[used], remap[allt]


def collapse_short_boundary_edges(pts: np.ndarray, tris: np.ndarray, tol: float):
    """Merge the two ends of every boundary edge shorter than tol [m] (to their midpoint).

    Clipping can leave boundary edges of almost zero length, which gmsh cannot mesh a
    face against. Triangles that become degenerate are removed. Returns (pts, tris).
    """
    pts, tris = pts.copy(), tris.copy()
    for _ in range(100):
        e = edges(tris)
        fwd = set(map(tuple, e.tolist()))
        bnd = np.array([(a, b) for a, b in e.tolist() if (b, a) not in fwd], dtype=int).reshape(-1, 2)
        if len(bnd) == 0:
            break
        short = bnd[np.linalg.norm(pts[bnd[:, 0]] - pts[bnd[:, 1]], axis=1) < tol]
        if len(short) == 0:
            break
        target = np.arange(len(pts))
        busy = np.zeros(len(pts), dtype=bool)
        for a, b in short:
            if busy[a] or busy[b]:
                continue
            busy[a] = busy[b] = True
            pts[b] = 0.5 * (pts[a] + pts[b])
            target[a] = b
        tris = target[tris]
        tris = tris[(tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])]
    used = np.unique(tris)
    remap = np.full(len(pts), -1)
    remap[used] = np.arange(len(used))
    return pts[used], remap[tris]


def boundary_loops(tris: np.ndarray) -> list:
    """Closed boundary loops of an oriented triangle surface, as vertex-index arrays that
    follow the triangles' orientation. Raises InputError at a non-manifold boundary vertex."""
    e = edges(tris)
    fwd = {(int(a), int(b)) for a, b in e}
    bnd = [(a, b) for a, b in fwd if (b, a) not in fwd]
    nxt = {}
    for a, b in bnd:
        if a in nxt:
            raise InputError("the clipped surface has a non-manifold boundary vertex at the midline "
                             "plane; move the midline or change surface_spacing")
        nxt[a] = b
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt.get(v)
            if v is None:
                raise InputError("the clipped surface has an open boundary chain")
        loops.append(np.array(loop))
    return loops


def edge_adjacency(tris: np.ndarray):
    """Pairs of triangles sharing an edge: (edges (M, 2) sorted vertex pairs, t0 (M,), t1 (M,))."""
    E = np.sort(edges(tris), axis=1)
    own = np.repeat(np.arange(len(tris)), 3)
    o = np.lexsort((E[:, 1], E[:, 0]))
    Es, Os = E[o], own[o]
    same = np.all(Es[1:] == Es[:-1], axis=1)
    return Es[:-1][same], Os[:-1][same], Os[1:][same]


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
