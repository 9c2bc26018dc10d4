"""A synthetic brain DTI phantom, written as teem writes DTI volumes.

    python -m preprocess.phantom OUTDIR [--seed 0] [--voxel-mm 1.5] [--noise 0.0]
                                        [--folding mild]

writes, all on the same grid and in the same world frame (RAS, millimetres in the files):
  OUTDIR/phantom-dti.nhdr + phantom-dti.raw.gz  7-component 3D-masked-symmetric-matrix
        tensors (confidence, Dxx, Dxy, Dxz, Dyy, Dyz, Dzz), float, gzip, diffusivities in
        mm^2/s like scanner data, identity measurement frame; confidence 1 in the brain,
        0 outside;
  OUTDIR/phantom-labels.nrrd   uint8: 0 background, 1 grey matter, 2 white matter,
        3 CSF (lateral ventricles);
  OUTDIR/phantom-vessels.nrrd  uint8: 1 vascular, 0 not (an angiography-like segmentation).

Anatomy (world coordinates in mm, origin at the centre of the brain, x right, y anterior,
z superior; the default grid is 100 x 120 x 80 voxels of 1.5 mm, centres from
(-74.25, -89.25, -59.25) to (74.25, 89.25, 59.25) mm):
  brain: two hemispheres of a super-ellipsoid about 140 x 170 x 105 mm (flatter base,
    narrower frontal pole), an interhemispheric fissure 3 mm wide down to the corpus
    callosum, mildly folded cortex (ribbon 3..6 mm thick); volume about 1.3 litre;
  grey matter: cortical ribbon (FA ~0.1, radial), thalamus, caudate head, lentiform
    nucleus (FA ~0.12); MD 0.8e-9 m^2/s;
  white matter (MD 0.7e-9 m^2/s): tensors are mixtures of fibre populations (FA 0.8 each)
    weighted by how close the voxel is to each tract, so tract cores have FA 0.6..0.8 and
    crossings lower FA, as in real data:
      corpus callosum, an arch over the ventricles (genu y = +35, splenium y = -41) whose
        fibres run left-right at the midline, rise laterally and curve forward (forceps
        minor) and backward (forceps major) at its ends;
      projection fibres (internal capsule -> corona radiata), fanning out upwards from a
        focus below each hemisphere;
      superior longitudinal fasciculus (anterior-posterior, x = +-34 mm, z ~ 17 mm),
      cingulum (anterior-posterior above the callosum, x = +-9 mm),
      inferior longitudinal fasciculus (anterior-posterior, temporal-occipital, z ~ -10 mm);
  CSF: lateral ventricles, one per hemisphere, butterfly-shaped in axial slices,
    isotropic MD 3.0e-9 m^2/s;
  vessels: per hemisphere a middle-cerebral-artery-like tree (trunk through the Sylvian
    region, branching over the convexity), anterior and posterior cerebral arteries;
    radius 1.6 mm (trunks) down to 1 mm, kept inside the brain.
--noise S adds Rician noise of standard deviation S (relative to the b=0 signal) to
simulated diffusion-weighted signals (b = 1000 s/mm^2, 30 directions) and refits the
tensors by log-linear least squares, so noisy tensors may be non-positive-definite.
--seed changes the cortical folding, the vessel branching and the noise, not the tracts.

Catheter facts for meshes and scenes (same for every seed and voxel size):
  DEFAULT_SLICE_Z_M = 0.016 m: the axial slice through the bodies of the lateral
    ventricles, the genu and splenium of the corpus callosum, the corona radiata and the
    superior longitudinal fasciculus;
  DEFAULT_CATHETER_XY_M = (0.032, -0.004) m: right hemisphere, white matter at the medial
    edge of the superior longitudinal fasciculus (FA ~0.5, principal direction anterior-
    posterior, in the slice plane), 20 mm lateral of the ventricle, 36 mm from the cortex;
  DEFAULT_CATHETER_M = (0.032, -0.004, 0.016) m, the same point in 3-D.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from preprocess import nrrd
from preprocess.labels import CSF, GREY_MATTER, TISSUE_NAMES, WHITE_MATTER

__all__ = ["Phantom", "make_phantom", "write_phantom", "main", "DEFAULT_SLICE_Z_M", "DEFAULT_CATHETER_XY_M",
           "DEFAULT_CATHETER_M", "MD_GREY", "MD_WHITE", "MD_CSF", "fibre_tensor",
           "gradient_directions"]

DEFAULT_SLICE_Z_M = 0.016
DEFAULT_CATHETER_XY_M = (0.032, -0.004)
DEFAULT_CATHETER_M = (*DEFAULT_CATHETER_XY_M, DEFAULT_SLICE_Z_M)
FIELD_OF_VIEW_MM = (150.0, 180.0, 120.0)
MD_GREY, MD_WHITE, MD_CSF = 0.8e-9, 0.7e-9, 3.0e-9          # [m^2/s]
FA_GREY, FA_DEEP_GREY, FA_TRACT = 0.10, 0.12, 0.85
B_VALUE = 1.0e9                                               # [s/m^2] = 1000 s/mm^2
FILES = ("phantom-dti.nhdr", "phantom-dti.raw.gz", "phantom-labels.nrrd", "phantom-vessels.nrrd")


# --- layer 1: pure functions (all lengths in mm unless said otherwise) ----------------------------

def fibre_tensor(e: np.ndarray, md: float, fa) -> np.ndarray:
    """Unit directions (N, 3) -> cylindrical tensors (N, 3, 3) with mean md and FA fa
    (a number or (N,)).

    lambda_par = md + 2 delta, lambda_perp = md - delta, delta = md fa / sqrt(3 - 2 fa^2).
    """
    fa = np.asarray(fa, dtype=np.float64)
    delta = md * fa / np.sqrt(3.0 - 2.0 * fa * fa)
    lpar, lperp = md + 2.0 * delta, md - delta
    e = np.asarray(e, dtype=np.float64)
    dl = np.broadcast_to(lpar - lperp, e.shape[:1])[:, None, None]
    return (np.broadcast_to(lperp, e.shape[:1])[:, None, None] * np.eye(3)
            + dl * e[:, :, None] * e[:, None, :])


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _sigmoid(t):
    return 0.5 * (1.0 + np.tanh(t))


def brain_rho(x, y, z):
    """Super-ellipsoid 'radius' (1 on the brain surface) of points [mm]."""
    ax = 70.0 - 5.0 * (y / 85.0)                # narrower frontal pole
    cz = np.where(z > 0, 58.0, 46.0)             # flatter base
    p = 2.3
    return (np.abs(x / ax) ** p + np.abs(y / 85.0) ** p + np.abs(z / cz) ** p) ** (1.0 / p)


def _cc_arch(y0):
    """Corpus callosum along its midline parameter y0 [mm] -> (z centre, half-thickness,
    lateral rise kappa [1/mm], forceps bend gamma [1/mm], lateral reach [mm])."""
    u = np.clip((y0 + 3.0) / 38.0, -1.0, 1.0)    # -1 splenium (y=-41) .. +1 genu (y=+35)
    u4 = u ** 4
    return (23.0 - 7.0 * u * u, 2.8 + 2.0 * u4, 0.013 * (1.0 - 0.8 * u4), 0.03 * u ** 3,
            48.0 - 16.0 * u4)      # gamma = 0.03 u^3 is repeated in _tract_weights' bisection


def _ventricle(x, y, z):
    """Lateral ventricles: bool, one per hemisphere, butterfly-shaped in axial slices
    (narrow bodies beside the septum, frontal horns and atria diverging)."""
    v = (y + 5.0) / 35.0
    spread = np.where(v > 0, 7.0, 14.0)          # atria diverge more than the frontal horns
    xc = 7.5 + spread * v * v
    w = 5.0 + np.where(v > 0, 1.0, 2.0) * v * v
    zc = 14.0 - 3.0 * v * v
    hz = 5.0 + 2.0 * v * v
    taper = np.sqrt(np.clip(1.0 - v ** 4, 0.0, 1.0))
    d = ((np.abs(x) - xc) / w) ** 2 + ((z - zc) / hz) ** 2
    return (d <= taper ** 2) & (np.abs(v) < 1.0)


def _ellipsoid(x, y, z, c, s):
    return ((np.abs(x) - c[0]) / s[0]) ** 2 + ((y - c[1]) / s[1]) ** 2 + ((z - c[2]) / s[2]) ** 2 <= 1.0


def _deep_grey(x, y, z):
    """Thalamus, caudate head, lentiform nucleus (both hemispheres)."""
    return (_ellipsoid(x, y, z, (9.0, -14.0, 4.0), (6.0, 12.0, 8.0))
            | _ellipsoid(x, y, z, (18.0, 14.0, 11.0), (4.0, 8.0, 6.0))
            | _ellipsoid(x, y, z, (26.0, 2.0, 0.0), (6.0, 14.0, 9.0)))


def _fissure(x, y, z, half_width=1.5):
    """Interhemispheric fissure: everywhere at the midline except the callosal bridge below
    the corpus callosum (and the diencephalon under it)."""
    z_cc, th = _cc_arch(y)[:2]
    bridge = (y > -44.0) & (y < 38.0) & (z < z_cc + th)
    return (np.abs(x) < half_width) & ~bridge


def _folding(x, y, z, rng_phases):
    """Smooth pattern in [-1, 1] on the sphere of directions (gyri)."""
    r = np.sqrt(x * x + y * y + z * z) + 1e-9
    th = np.arccos(np.clip(z / r, -1, 1))
    ph = np.arctan2(y, x)
    a = rng_phases
    f = (np.sin(7 * ph + a[0]) * np.sin(6 * th + a[1])
         + 0.6 * np.sin(11 * ph + 3 * th + a[2]) + 0.4 * np.sin(5 * th - 9 * ph + a[3]))
    return f / 2.0


# centrelines (|x|, y, z) [mm] of the tube-shaped association tracts, right hemisphere
SLF_POINTS = ((33, 46, 13), (35, 25, 17), (36, 0, 19), (37, -25, 18), (38, -40, 10),
              (40, -44, -2), (42, -36, -11), (43, -18, -15))         # SLF + arcuate limb
CINGULUM_POINTS = ((9, 40, 10), (9, 36, 23), (9, 20, 31), (9, -10, 32), (9, -35, 28),
                   (9, -46, 16), (11, -42, 2), (15, -28, -10))
ILF_POINTS = ((40, 12, -24), (41, -10, -16), (39, -40, -7), (31, -62, 0))


def _smooth_polyline(points, n: int = 6) -> np.ndarray:
    """Control points (K, 3) -> dense centreline (Catmull-Rom spline through them)."""
    P = np.asarray(points, dtype=float)
    P = np.vstack([2 * P[0] - P[1], P, 2 * P[-1] - P[-2]])
    t = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
    out = []
    for k in range(1, len(P) - 2):
        p0, p1, p2, p3 = P[k - 1], P[k], P[k + 1], P[k + 2]
        out.append(0.5 * (2 * p1 + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t ** 2
                          + (-p0 + 3 * p1 - 3 * p2 + p3) * t ** 3))
    out.append(P[-2][None, :])
    return np.vstack(out)


def _tube(q: np.ndarray, centre: np.ndarray, reach: float):
    """Points q (N, 3) -> (distance to the polyline (N,), unit tangent there (N, 3)).

    Points farther than ``reach`` from the centreline's bounding box get distance inf
    (and are skipped, which keeps this fast); beyond the ends the distance keeps growing,
    so a tract fades out there instead of stopping at a flat face.
    """
    best = np.full(len(q), np.inf)
    tang = np.zeros((len(q), 3))
    for a, b in zip(centre[:-1], centre[1:]):
        d = b - a
        L2 = float(d @ d)
        if L2 == 0.0:
            continue
        # only the points near this segment's box can be within reach of it
        idx = np.nonzero(np.all((q > np.minimum(a, b) - reach) & (q < np.maximum(a, b) + reach),
                                axis=1))[0]
        qn = q[idx]
        t = np.clip((qn - a) @ d / L2, 0.0, 1.0)
        r = qn - (a + t[:, None] * d)
        dist = np.sqrt(np.einsum("ij,ij->i", r, r))
        closer = dist < best[idx]
        best[idx[closer]] = dist[closer]
        tang[idx[closer]] = d / np.sqrt(L2)
    return best, tang


def _tract_weights(x, y, z):
    """Fibre populations at points [mm] -> list of (weight (N,), direction (N, 3), FA (N,)).

    The named tracts have FA 0.85 per population and dominate their cores; the projection
    fan is everywhere (weight >= 0.25), FA 0.45 at its periphery to 0.7 in its core, so
    white matter away from tracts has FA ~0.45 and crossings have lower FA, as in real data.
    """
    s = np.where(x >= 0, 1.0, -1.0)
    ax = np.abs(x)
    out = []

    # corpus callosum: sheet z = z_cc(y0) + kappa x^2 along curves y = y0 + gamma(y0) x^2
    # (only points that can be near the sheet: it stays within |x| < 60, -5 < z < 55 mm)
    w = np.zeros_like(x)
    e = np.tile([1.0, 0.0, 0.0], (len(x), 1))
    near = (ax < 60.0) & (z > -5.0) & (z < 55.0)
    xn, yn, zn, xx = x[near], y[near], z[near], x[near] ** 2
    # y = y0 + gamma(y0) x^2 rises monotonically with y0: bisection finds the fibre's y0
    lo, hi = np.full_like(yn, -120.0), np.full_like(yn, 120.0)
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        u = np.clip((mid + 3.0) / 38.0, -1.0, 1.0)
        above = mid + 0.03 * u ** 3 * xx > yn
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    y0 = 0.5 * (lo + hi)
    zc, th, kap, gam, reach = _cc_arch(y0)
    dz = (zn - zc - kap * xx) / np.sqrt(1.0 + (2 * kap * xn) ** 2 + (2 * gam * xn) ** 2)
    w[near] = (5.0 * np.exp(-0.5 * (dz / th) ** 2) * _sigmoid((y0 + 42.0) / 2.0)
               * _sigmoid((36.0 - y0) / 2.0) * _sigmoid((reach - np.abs(xn)) / 5.0))
    e[near] = _unit(np.stack([np.ones_like(xn), 2 * gam * xn, 2 * kap * xn], -1))
    out.append((w, e, np.full_like(x, FA_TRACT)))

    # projection fibres: fan from a focus below each hemisphere (internal capsule, corona)
    F = np.stack([9.0 * s, np.full_like(x, -8.0), np.full_like(x, -50.0)], -1)
    d = _unit(np.stack([x, y, z], -1) - F)
    axis = _unit(np.stack([0.23 * s, np.zeros_like(x), np.ones_like(x)], -1))
    ang = np.arccos(np.clip(np.sum(d * axis, -1), -1, 1))
    core = np.exp(-0.5 * (ang / 0.55) ** 2)
    out.append((0.25 + 0.9 * core, d, 0.45 + 0.25 * core))

    # association tracts: tubes along smooth centrelines, mirrored into the left hemisphere
    q = np.stack([ax, y, z], -1)
    for points, radius, peak in ((SLF_POINTS, 5.0, 4.0), (CINGULUM_POINTS, 3.0, 4.0),
                                 (ILF_POINTS, 5.0, 3.0)):
        dist, t = _tube(q, _smooth_polyline(points), 4.0 * radius)
        t[:, 0] *= s                                   # mirror the tangent with the point
        out.append((peak * np.exp(-(dist / radius) ** 2), t, np.full_like(x, FA_TRACT)))
    return out


def white_matter_tensors(x, y, z, md=MD_WHITE) -> np.ndarray:
    """Points (N,) [mm] -> (N, 3, 3) [m^2/s]: weighted mixture of the fibre populations."""
    D = np.zeros(x.shape + (3, 3))
    wsum = np.zeros(x.shape)
    for w, e, fa in _tract_weights(x, y, z):
        D += w[:, None, None] * fibre_tensor(e, md, fa)
        wsum += w
    return D / wsum[:, None, None]


def gradient_directions(n: int = 30) -> np.ndarray:
    """(n, 3) unit gradient directions spread over a half sphere (Fibonacci spiral)."""
    k = np.arange(n) + 0.5
    zc = 1.0 - k / n                     # z in (0, 1]: antipodal directions are redundant
    r = np.sqrt(1.0 - zc * zc)
    ph = np.pi * (3.0 - np.sqrt(5.0)) * k
    return np.stack([r * np.cos(ph), r * np.sin(ph), zc], -1)


def add_rician_noise(T: np.ndarray, sigma: float, rng, b: float = B_VALUE, n_dirs: int = 30):
    """Tensors (N, 3, 3) [m^2/s] -> refitted noisy tensors (N, 3, 3).

    Signals S = exp(-b g^T D g) (S0 = 1) at one b=0 and n_dirs gradient directions get
    Rician noise |S + sigma (n1 + i n2)|; D is refitted by log-linear least squares.
    """
    g = gradient_directions(n_dirs)
    # design: ln S = ln S0 - b (gx^2 Dxx + 2 gx gy Dxy + 2 gx gz Dxz + gy^2 Dyy + 2 gy gz Dyz + gz^2 Dzz)
    Bm = np.column_stack([g[:, 0] ** 2, 2 * g[:, 0] * g[:, 1], 2 * g[:, 0] * g[:, 2],
                          g[:, 1] ** 2, 2 * g[:, 1] * g[:, 2], g[:, 2] ** 2])
    X = np.vstack([np.r_[1.0, np.zeros(6)], np.column_stack([np.ones(n_dirs), -b * Bm])])
    d6 = np.stack([T[:, 0, 0], T[:, 0, 1], T[:, 0, 2], T[:, 1, 1], T[:, 1, 2], T[:, 2, 2]], -1)
    S = np.exp(-b * d6 @ Bm.T)
    S = np.column_stack([np.ones(len(T)), S])
    n1 = rng.standard_normal(S.shape)
    n2 = rng.standard_normal(S.shape)
    S = np.sqrt((S + sigma * n1) ** 2 + (sigma * n2) ** 2)
    coef = np.log(np.maximum(S, 1e-6)) @ np.linalg.pinv(X).T       # (N, 7): ln S0, D6
    c = coef[:, 1:]
    out = np.empty_like(T)
    for k, (i, j) in enumerate(nrrd.SYM6):
        out[:, i, j] = c[:, k]
        out[:, j, i] = c[:, k]
    return out


def _segment_mask(shape, origin, h, p0, p1, r):
    """Voxels (index box, bool) within distance r of the segment p0-p1 [mm]."""
    lo = np.floor((np.minimum(p0, p1) - r - origin) / h).astype(int)
    hi = np.ceil((np.maximum(p0, p1) + r - origin) / h).astype(int) + 1
    lo = np.clip(lo, 0, shape)
    hi = np.clip(hi, 0, shape)
    if np.any(hi <= lo):
        return None
    g = [origin[a] + h * np.arange(lo[a], hi[a]) for a in range(3)]
    P = np.stack(np.meshgrid(*g, indexing="ij"), -1)
    d = p1 - p0
    t = np.clip(((P - p0) @ d) / max(d @ d, 1e-12), 0.0, 1.0)
    dist = np.linalg.norm(P - (p0 + t[..., None] * d), axis=-1)
    return (slice(lo[0], hi[0]), slice(lo[1], hi[1]), slice(lo[2], hi[2])), dist <= r


R_MIN = 1.0     # [mm] smallest vessel radius: thinner ones would break up on a 1.5 mm grid


def _below_surface(q: np.ndarray, depth: float) -> np.ndarray:
    """Point q [mm] moved along its ray to ``depth`` below the brain surface.

    brain_rho is nearly homogeneous of degree 1, so q / rho(q) is the surface point on the ray.
    """
    surf = q / max(float(brain_rho(*q)), 1e-6)
    n = np.linalg.norm(surf)
    return surf * (1.0 - depth / n) if n > depth else q


def vessel_segments(rng) -> list:
    """A deterministic (given rng) arterial tree -> list of (p0, p1, radius) [mm].

    Cortical arteries run along the brain surface, 4 mm below it (in the sulci and the
    cortical ribbon), branching in two at each node; every node also sends a penetrating
    (medullary) branch 10-24 mm straight inwards; lenticulostriate arteries rise from the
    middle cerebral trunk into the basal ganglia.
    """
    segs = []

    def grow(p, d, length, r, depth, medial_x=None):
        q = p + d * length
        if medial_x is not None:
            q[0] = medial_x                              # stay on the medial surface
            if brain_rho(*q) > 0.97:
                q = _below_surface(q, 4.0)
                q[0] = medial_x
        else:
            q = _below_surface(q, 4.0)
        if not brain_rho(*q) < 1.0:
            return
        segs.append((p.copy(), q.copy(), r))
        if medial_x is None:
            inward = -q / (np.linalg.norm(q) or 1.0)
            segs.append((q.copy(), q + inward * rng.uniform(10.0, 24.0), R_MIN))
        if depth == 0:
            return
        d = _unit(q - p)
        for sgn in (-1.0, 1.0):
            perp = np.cross(d, q / (np.linalg.norm(q) or 1.0))      # tangential to the surface
            if medial_x is not None:
                perp = np.cross(d, np.array([1.0, 0.0, 0.0]))
            perp /= np.linalg.norm(perp) or 1.0
            ang = np.deg2rad(rng.uniform(20.0, 45.0))
            nd = _unit(np.cos(ang) * d + sgn * np.sin(ang) * perp)
            grow(q, nd, length * rng.uniform(0.72, 0.88), max(r * 0.82, R_MIN), depth - 1, medial_x)

    for s in (1.0, -1.0):
        # middle cerebral artery: trunk through the Sylvian region, three divisions over the
        # lateral convexity
        a, b = np.array([10 * s, 6.0, -24.0]), np.array([40 * s, 4.0, -10.0])
        segs.append((a, b, 1.6))
        for t in (0.25, 0.35, 0.45, 0.55, 0.65):
            base = a + t * (b - a)
            top = base + np.array([s * rng.uniform(-4.0, 2.0), rng.uniform(-8.0, 8.0),
                                   rng.uniform(30.0, 40.0)])
            mid = 0.5 * (base + top) + np.array([s * 3.0, 0.0, 0.0])   # bowed outwards
            segs += [(base, mid, R_MIN), (mid, top, R_MIN)]
        for dvec in ((0.0, 0.6, 0.8), (0.0, -0.3, 0.95), (0.0, -0.9, 0.2)):
            grow(b, _unit(np.array(dvec)), 20.0, 1.3, 4)
        # anterior cerebral artery: up in front of the genu, back over the callosum
        xm = 3.5 * s
        pts = [np.array([xm, 14.0, -20.0]), np.array([xm, 33.0, 2.0]), np.array([xm, 38.0, 20.0]),
               np.array([xm, 18.0, 32.0]), np.array([xm, -20.0, 32.0]), np.array([xm, -42.0, 24.0])]
        for p0, p1 in zip(pts[:-1], pts[1:]):
            segs.append((p0, p1, 1.1))
        for k, dvec in ((2, (0.0, 0.8, 0.6)), (3, (0.0, 0.3, 1.0)), (4, (0.0, -0.4, 1.0))):
            grow(pts[k], _unit(np.array(dvec)), 16.0, 1.0, 3, medial_x=xm)
        # posterior cerebral artery: back to the occipital lobe
        pts = [np.array([6 * s, -12.0, -28.0]), np.array([18 * s, -40.0, -20.0]),
               np.array([16 * s, -64.0, -8.0])]
        for p0, p1 in zip(pts[:-1], pts[1:]):
            segs.append((p0, p1, 1.2))
        grow(pts[2], _unit(np.array([0.2 * s, -0.5, 0.8])), 16.0, 1.0, 3)
        grow(pts[1], _unit(np.array([0.6 * s, -0.3, 0.0])), 16.0, 1.0, 3)
    return segs


@dataclass
class Phantom:
    """tensors (X, Y, Z, 3, 3) [m^2/s] world frame; confidence (X, Y, Z); labels, vessels
    (X, Y, Z) uint8; affine (4, 4) voxel -> world [m]."""

    tensors: np.ndarray
    confidence: np.ndarray
    labels: np.ndarray
    vessels: np.ndarray
    affine: np.ndarray


def phantom_grid(voxel_mm: float = 1.5):
    """-> (shape (3,), affine (4, 4) voxel -> world [m]) of a grid centred on the brain."""
    shape = tuple(int(round(f / voxel_mm)) for f in FIELD_OF_VIEW_MM)
    A = np.eye(4)
    A[:3, :3] *= voxel_mm * 1e-3
    A[:3, 3] = [-(n - 1) / 2.0 * voxel_mm * 1e-3 for n in shape]
    return shape, A


def make_phantom(seed: int = 0, voxel_mm: float = 1.5, noise: float = 0.0,
                 folding: str = "mild") -> Phantom:
    """Build the phantom in memory (see the module docstring)."""
    rng = np.random.default_rng(seed)
    shape, A = phantom_grid(voxel_mm)
    origin = A[:3, 3] * 1e3
    x, y, z = np.meshgrid(*[origin[a] + voxel_mm * np.arange(shape[a]) for a in range(3)],
                          indexing="ij")
    rho = brain_rho(x, y, z)
    r = np.sqrt(x * x + y * y + z * z)
    depth = r * (1.0 / np.maximum(rho, 1e-6) - 1.0)          # along the ray to the surface
    phases = rng.uniform(0, 2 * np.pi, 4)
    f = _folding(x, y, z, phases) if folding != "none" else np.zeros_like(x)
    surface_shift = 1.2 * f if folding != "none" else 0.0
    brain = depth > surface_shift
    fiss = _fissure(x, y, z)
    brain &= ~fiss
    if folding == "deep":
        # sulcal clefts: narrow background grooves 8 mm deep along the folding pattern's zeros
        brain &= ~((np.abs(f) < 0.06) & (depth < 8.0))
    # depth below the medial (fissure) surface, where the fissure separates the hemispheres
    z_cc, th = _cc_arch(y)[:2]
    near_fissure = ~((y > -44.0) & (y < 38.0) & (z < z_cc + th))
    medial = np.where(near_fissure, np.abs(x) - 1.5, np.inf)
    cortex_depth = np.minimum(depth - surface_shift, medial)
    ribbon = 3.0 + 1.5 * (1.0 + f) if folding != "none" else np.full_like(x, 4.0)
    grey = brain & (cortex_depth < ribbon)
    deep = brain & _deep_grey(x, y, z) & ~grey
    vent = brain & _ventricle(x, y, z)
    labels = np.zeros(shape, np.uint8)
    labels[brain] = WHITE_MATTER
    labels[grey | deep] = GREY_MATTER
    labels[vent] = CSF

    T = np.zeros(shape + (3, 3))
    wm = labels == WHITE_MATTER
    T[wm] = white_matter_tensors(x[wm], y[wm], z[wm])
    # cortical grey matter: weak radial anisotropy (x on the medial surfaces)
    g = grey & ~vent
    radial = _unit(np.stack([x[g], y[g], z[g]], -1))
    on_medial = (medial < depth - surface_shift)[g]
    radial[on_medial] = np.array([1.0, 0.0, 0.0])
    T[g] = fibre_tensor(radial, MD_GREY, FA_GREY)
    dg = deep & ~vent & ~grey
    T[dg] = fibre_tensor(np.tile([0.0, 0.0, 1.0], (int(dg.sum()), 1)), MD_GREY, FA_DEEP_GREY)
    T[vent] = MD_CSF * np.eye(3)
    inside = labels > 0
    if noise > 0:
        T[inside] = add_rician_noise(T[inside], noise, rng)

    vessels = np.zeros(shape, bool)
    for p0, p1, rad in vessel_segments(rng):
        hit = _segment_mask(shape, origin, voxel_mm, p0, p1, rad)
        if hit is not None:
            vessels[hit[0]] |= hit[1]
    vessels &= inside
    return Phantom(tensors=T, confidence=inside.astype(np.float64), labels=labels,
                   vessels=vessels.astype(np.uint8), affine=A)


# --- layer 2: files --------------------------------------------------------------------------------

def write_phantom(outdir, ph: Phantom, description: str = "") -> list:
    """Write the three volumes (four files) into outdir; returns their paths."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    nrrd.write_nrrd_tensors(outdir / "phantom-dti.nhdr", ph.tensors * 1e6, ph.affine,
                            confidence=ph.confidence, data_filename="phantom-dti.raw.gz")
    note = [description] if description else []
    nrrd.write_nrrd_volume(outdir / "phantom-labels.nrrd", ph.labels, ph.affine,
                           comments=note + ["labels: " + ", ".join(f"{k} {name}" for k, name in
                                                                   sorted(TISSUE_NAMES.items()))])
    nrrd.write_nrrd_volume(outdir / "phantom-vessels.nrrd", ph.vessels, ph.affine,
                           comments=note + ["vessels: 1 vascular, 0 non-vascular"])
    return [outdir / f for f in FILES]


# --- layer 3: command line -------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m preprocess.phantom",
                                 description="Write the synthetic brain DTI phantom "
                                             "(phantom-dti.nhdr/.raw.gz, phantom-labels.nrrd, "
                                             "phantom-vessels.nrrd) into OUTDIR.")
    ap.add_argument("outdir", help="output folder (no default; created if missing)")
    ap.add_argument("--seed", type=int, default=0,
                    help="random seed for folding, vessel branching and noise (default 0)")
    ap.add_argument("--voxel-mm", type=float, default=1.5,
                    help="voxel size (default 1.5 mm; 150 x 180 x 120 mm field of view)")
    ap.add_argument("--noise", type=float, default=0.0,
                    help="Rician noise sigma relative to the b=0 signal (default 0.0 = exact "
                         "tensors; 0.02 is SNR 50)")
    ap.add_argument("--folding", choices=("none", "mild", "deep"), default="mild",
                    help="cortical folding: none, mild (undulating surface and ribbon), deep "
                         "(plus 8 mm sulcal clefts) (default mild)")
    args = ap.parse_args(argv)
    if not 0.5 <= args.voxel_mm <= 5.0:
        print(f"error: --voxel-mm {args.voxel_mm}: must be between 0.5 and 5 mm", file=sys.stderr)
        return 2
    if args.noise < 0:
        print(f"error: --noise {args.noise}: must not be negative", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    ph = make_phantom(seed=args.seed, voxel_mm=args.voxel_mm, noise=args.noise,
                      folding=args.folding)
    desc = (f"ced phantom: seed {args.seed}, voxel {args.voxel_mm:g} mm, noise {args.noise:g}, "
            f"folding {args.folding}")
    try:
        files = write_phantom(args.outdir, ph, desc)
    except OSError as exc:
        print(f"error: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return 2
    vol_l = np.count_nonzero(ph.labels) * args.voxel_mm ** 3 * 1e-6
    counts = np.bincount(ph.labels.ravel(), minlength=4)
    print(f"phantom {ph.labels.shape[0]} x {ph.labels.shape[1]} x {ph.labels.shape[2]} voxels of "
          f"{args.voxel_mm:g} mm; brain {vol_l:.3f} l (grey {counts[GREY_MATTER]}, white "
          f"{counts[WHITE_MATTER]}, CSF {counts[CSF]} voxels); vessels {int(ph.vessels.sum())} voxels; "
          f"{time.perf_counter() - t0:.1f} s")
    for f in files:
        print(f"  {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
