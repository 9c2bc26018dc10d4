"""Diffusion tensors as numbers: units, eigen-analysis, FA/MD, repair (pure numpy).

Units: tools store diffusivities in m^2/s (Camino), mm^2/s (FSL, MRtrix, scanners; brain
~0.7e-3), um^2/ms = 1e-3 mm^2/s (DTI-TK, many teem volumes, ``tend helix``; ~0.7) or um^2/s
(~700). ``diffusivity_scale`` picks the one unit that puts the median MD (trace/3) of the
brain voxels in the physical range of brain tissue, BRAIN_MEDIAN_MD = 5e-11..5e-9 m^2/s
(white matter 0.3e-9..1e-9, CSF ~3e-9), and refuses (factor None, with a sentence naming the
problem) volumes that fit no unit, hold only zero tensors, or mostly negative-definite ones.

Analysis (any leading shape ...):
  eig_sorted(T) -> (evals (..., 3) descending, evecs (..., 3, 3), column k for eigenvalue k)
  mean_diffusivity(evals), fractional_anisotropy(evals)
  repair_spd(T, floor) -> (T with eigenvalues >= floor, number of tensors changed)
  voxel_sizes(affine) -> (3,) [m]

DtiError(path, message) is the error of unusable tensor data (after the file was read);
preprocess/tensor_volume.py, calibrate.py and dti.py raise it.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["DtiError", "DIFFUSIVITY_UNITS", "UNIT_SOURCES", "BRAIN_MEDIAN_MD", "FLOOR_FRACTION",
           "MAX_REPAIR_SHARE", "eig_sorted", "mean_diffusivity", "fractional_anisotropy",
           "repair_spd", "diffusivity_scale", "voxel_sizes"]

# unit name -> factor to m^2/s, and the tools that store diffusivities in it
DIFFUSIVITY_UNITS = {"m2/s": 1.0, "mm2/s": 1e-6, "um2/ms": 1e-9, "um2/s": 1e-12}
UNIT_SOURCES = {"m2/s": "Camino", "mm2/s": "FSL, MRtrix, scanners",
                "um2/ms": "= 1e-3 mm^2/s: DTI-TK, many teem volumes", "um2/s": "micrometres"}
# [m^2/s] where the median MD of a brain volume lies: white matter 0.3e-9..1e-9, grey
# matter ~0.8e-9, CSF ~3e-9, fixed tissue down to ~0.1e-9. The units above differ by 1000x
# or more and this window spans 100x, so at most one unit puts a median inside it.
BRAIN_MEDIAN_MD = (5e-11, 5e-9)
# eigenvalue repair (calibrate.py): the floor is this fraction of the volume's own median
# MD (an absolute floor can swallow a whole volume stored in another unit), and a volume in
# which more than MAX_REPAIR_SHARE of the brain voxels fall below it is refused
FLOOR_FRACTION = 1e-3
MAX_REPAIR_SHARE = 0.05

class DtiError(ValueError):
    """Unusable DTI input (after the file itself was read)."""

    def __init__(self, path, message: str):
        self.path = os.fspath(path) if path is not None else "<dti>"
        self.message = message
        super().__init__(f"{self.path}: {message}")



def eig_sorted(T: np.ndarray):
    """Symmetric tensors (..., 3, 3) -> (evals (..., 3), evecs (..., 3, 3)).

    Eigenvalues descending; evecs[..., :, k] is the unit eigenvector of evals[..., k], signed
    so that its largest-magnitude component is positive (a deterministic choice). The input
    is symmetrised first; non-finite tensors give NaN.
    """
    T = np.asarray(T, dtype=np.float64)
    lead = T.shape[:-2]
    flat = T.reshape(-1, 3, 3)
    flat = 0.5 * (flat + np.swapaxes(flat, -1, -2))
    ok = np.all(np.isfinite(flat), axis=(1, 2))
    w = np.full((flat.shape[0], 3), np.nan)
    v = np.full((flat.shape[0], 3, 3), np.nan)
    if ok.any():
        wo, vo = np.linalg.eigh(flat[ok] if not ok.all() else flat)
        w[ok], v[ok] = wo[:, ::-1], vo[:, :, ::-1]
    big = np.argmax(np.abs(np.nan_to_num(v)), axis=1)                  # (N, 3)
    sign = np.sign(np.take_along_axis(v, big[:, None, :], axis=1))     # (N, 1, 3)
    sign[sign == 0] = 1.0
    v = v * sign
    return w.reshape(lead + (3,)), v.reshape(lead + (3, 3))


def mean_diffusivity(evals: np.ndarray) -> np.ndarray:
    """(..., 3) eigenvalues -> (...) mean diffusivity (same unit)."""
    return np.mean(np.asarray(evals, dtype=np.float64), axis=-1)


def fractional_anisotropy(evals: np.ndarray) -> np.ndarray:
    """(..., 3) eigenvalues -> (...) FA in [0, 1] (0 for the zero tensor).

    FA = sqrt(1/2) sqrt((l1-l2)^2 + (l2-l3)^2 + (l3-l1)^2) / sqrt(l1^2 + l2^2 + l3^2).
    """
    e = np.asarray(evals, dtype=np.float64)
    l1, l2, l3 = e[..., 0], e[..., 1], e[..., 2]
    num = np.sqrt(0.5 * ((l1 - l2) ** 2 + (l2 - l3) ** 2 + (l3 - l1) ** 2))
    den = np.sqrt(l1 ** 2 + l2 ** 2 + l3 ** 2)
    out = np.zeros_like(num)
    np.divide(num, den, out=out, where=den > 0)
    return np.minimum(out, 1.0)


def _rebuild(evals, evecs):
    return np.einsum("...ik,...k,...jk->...ij", evecs, evals, evecs)


def repair_spd(T: np.ndarray, floor: float, where=None):
    """Raise eigenvalues below ``floor`` (> 0) to floor, keeping the eigenvectors.

    T: (..., 3, 3) symmetric [any unit]; floor in the same unit; where: (...) bool, only
    those tensors are touched (default: all). Returns (repaired T, number of tensors changed).
    Tensors with a non-positive eigenvalue (noise, fitting artefacts) become positive definite.
    """
    if not floor > 0:
        raise ValueError("floor must be positive")
    T = np.asarray(T, dtype=np.float64)
    evals, evecs = eig_sorted(T)
    bad = np.any(evals < floor, axis=-1)
    if where is not None:
        bad &= np.asarray(where, dtype=bool)
    out = T.copy()
    if bad.any():
        out[bad] = _rebuild(np.maximum(evals[bad], floor), evecs[bad])
    return out, int(np.count_nonzero(bad))


def _unit_candidates(median_md: float) -> str:
    return ", ".join(f"{median_md * f:.3g} m^2/s as {u}" for u, f in DIFFUSIVITY_UNITS.items())


def _in_brain_range(md_si: float) -> bool:
    return BRAIN_MEDIAN_MD[0] <= md_si <= BRAIN_MEDIAN_MD[1]


def diffusivity_scale(tensors: np.ndarray, unit: str = "auto", valid=None):
    """-> (factor to m^2/s, sentence saying what was decided); factor None: no unit fits.

    tensors: (..., 3, 3) as stored; unit: 'auto' or a key of DIFFUSIVITY_UNITS;
    valid: (...) bool of the brain voxels (default: all). 'auto' takes the median MD
    (trace/3) of the brain voxels with diffusion data (not the zero tensor) and picks the
    one unit that puts it in BRAIN_MEDIAN_MD; zero, negative-definite or out-of-range
    volumes get None and a sentence naming what is wrong with them.
    """
    if unit != "auto" and unit not in DIFFUSIVITY_UNITS:
        raise ValueError(f"unknown diffusivity unit {unit!r}")
    T = np.asarray(tensors, dtype=np.float64)
    md = np.trace(T, axis1=-2, axis2=-1) / 3.0
    use = np.isfinite(md)
    if valid is not None:
        use &= np.asarray(valid, dtype=bool)
    n_brain = int(use.sum())
    data = use & np.any(T != 0, axis=(-2, -1))
    n_data = int(data.sum())
    positive = data & (md > 0)
    n_pos = int(positive.sum())
    if unit == "auto":
        if n_brain == 0:
            return None, "no brain voxel (confidence and mask leave none)"
        if n_data == 0:
            return None, (f"all {n_brain} brain voxels hold the zero tensor: the volume has no "
                          "diffusion data")
        if n_pos <= n_data // 2:
            return None, (f"{n_data - n_pos} of {n_data} brain voxels have a negative or zero "
                          "trace (negative-definite tensors): not diffusion tensors, or their "
                          "sign is flipped")
    if n_pos == 0:
        return DIFFUSIVITY_UNITS[unit], (f"diffusivities given in {unit} (--diffusivity-unit); "
                                         "no brain voxel has a positive trace")
    med = float(np.median(md[positive]))
    lo, hi = BRAIN_MEDIAN_MD
    if unit != "auto":
        factor = DIFFUSIVITY_UNITS[unit]
        check = ("in" if _in_brain_range(med * factor) else "OUTSIDE") + \
            f" the brain range {lo:g}..{hi:g} m^2/s"
        return factor, (f"diffusivities given in {unit} (--diffusivity-unit): median MD of "
                        f"{n_pos} brain voxels {med:.3g} -> {med * factor:.3g} m^2/s, {check}")
    fits = [u for u, f in DIFFUSIVITY_UNITS.items() if _in_brain_range(med * f)]
    if not fits:
        return None, (f"the median MD of {n_pos} brain voxels is {med:.3g} as stored, which fits "
                      f"no diffusivity unit ({_unit_candidates(med)}; brain tissue has "
                      f"{lo:g}..{hi:g} m^2/s: CSF ~3e-9, white matter 0.3e-9..1e-9); give the "
                      "unit with --diffusivity-unit")
    unit = fits[0]
    factor = DIFFUSIVITY_UNITS[unit]
    return factor, (f"median MD of {n_pos} brain voxels is {med:.3g} as stored: {unit} "
                    f"({UNIT_SOURCES[unit]}) puts it at {med * factor:.3g} m^2/s, in the brain "
                    f"range {lo:g}..{hi:g}; x {factor:g} -> m^2/s")


def voxel_sizes(affine: np.ndarray) -> np.ndarray:
    """(4, 4) affine -> (3,) lengths of the voxel axes [m]."""
    return np.linalg.norm(np.asarray(affine, dtype=float)[:3, :3], axis=0)
