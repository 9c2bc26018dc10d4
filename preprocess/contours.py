"""Planar tissue outlines: sampling a label volume on a plane, iso-lines, polygon geometry,
Fourier smoothing of closed loops (used by slice_mesh.py).

Contours are closed polylines stored as (N, 2) arrays [m] WITHOUT the repeated first point;
a positive signed area means counter-clockwise.
"""

from __future__ import annotations

import numpy as np

from preprocess.mask import InputError, sample_linear, voxel_to_world, world_to_voxel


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
