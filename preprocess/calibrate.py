"""Tissue tensors from DTI: the calibration of docs/model.md (paper eq. 15-16, Ehlers & Wagner).

Per voxel the water diffusion tensor D = sum_i gamma_i v_i (x) v_i gives
    gamma_i,D = Dbar gamma_i / mean(gamma),   gamma_i,K = Kbar gamma_i / mean(gamma),
with the same eigenvectors v_i and mean(gamma) the mean of that voxel's three eigenvalues.
Both are a scale times ONE dimensionless tensor,
    A = D / (trace(D)/3) = sum_i (gamma_i / mean(gamma)) v_i (x) v_i     (trace A = 3),
so the solver takes Dbar and Kbar as scene parameters and forms DD = Dbar A and
KI0 = Kbar A itself; this module produces A.

Grey matter is isotropic (docs/model.md): voxels with FA below ``fa_isotropic_below`` (default
0.2: grey matter and CSF) and voxels that are not valid (confidence below the threshold,
outside the brain mask) get A = I.

Functions (the other modules and fields.py rely on these signatures):
  normalized_tensor(T)                    (..., 3, 3) -> A (..., 3, 3), trace 3
  calibrate(A, scale)                     -> scale * A (e.g. Dbar [m^2/s] or Kbar [m/s])
  valid_mask(shape, confidence, ...)      -> (X, Y, Z) bool, the voxels DTI is trusted in
  isotropic_mask(fa, valid, ...)          -> (X, Y, Z) bool, the voxels that get A = I
  tissue_tensor_analysis(vol, mask, ...)  -> TissueTensors (A, evals, evecs, fa, md, masks)
  tissue_tensor_field(vol, mask, ...)     -> A (X, Y, Z, 3, 3): repair, mask, classify,
                                             normalise

CLI: ``python -m preprocess.calibrate VOLUME OUT.npz [--mask MASK] [--Dbar ...] [--Kbar ...]``
writes A (X,Y,Z,3,3), D = Dbar A, K = Kbar A, isotropic (X,Y,Z) bool, fa, affine [m].
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from preprocess import tensor_volume as tv
from preprocess import tensors as tn
from preprocess.atomic import atomic_path

__all__ = ["normalized_tensor", "calibrate", "valid_mask", "isotropic_mask", "TissueTensors",
           "tissue_tensor_analysis", "tissue_tensor_field", "main"]

FA_ISOTROPIC_BELOW = 0.2
CONFIDENCE_THRESHOLD = 0.5
FLOOR_FRACTION = tn.FLOOR_FRACTION          # of the volume's median MD
MAX_REPAIR_SHARE = tn.MAX_REPAIR_SHARE      # of the valid voxels


# --- layer 1: pure functions ---------------------------------------------------------------------

def normalized_tensor(T: np.ndarray) -> np.ndarray:
    """(..., 3, 3) symmetric [any unit] -> A = T / (trace(T)/3) (..., 3, 3), dimensionless.

    A has trace 3 and the eigenvectors of T; its eigenvalues are gamma_i / mean(gamma).
    Tensors with a non-positive or non-finite trace give the identity.
    """
    T = np.asarray(T, dtype=np.float64)
    m = np.trace(T, axis1=-2, axis2=-1) / 3.0
    ok = np.isfinite(m) & (m > 0) & np.all(np.isfinite(T), axis=(-2, -1))
    A = np.broadcast_to(np.eye(3), T.shape).copy()
    A[ok] = T[ok] / m[ok][..., None, None]
    return A


def calibrate(A: np.ndarray, scale: float) -> np.ndarray:
    """A (..., 3, 3) dimensionless -> scale * A (Dbar [m^2/s] gives DD, Kbar [m/s] gives KI0)."""
    return float(scale) * np.asarray(A, dtype=np.float64)


def valid_mask(shape, confidence=None, confidence_threshold: float = CONFIDENCE_THRESHOLD,
               mask=None) -> np.ndarray:
    """-> (X, Y, Z) bool: confidence >= threshold (if given) and inside ``mask`` (if given)."""
    v = np.ones(tuple(shape), dtype=bool)
    if confidence is not None:
        v &= np.asarray(confidence) >= confidence_threshold
    if mask is not None:
        v &= np.asarray(mask, dtype=bool)
    return v


def isotropic_mask(fa: np.ndarray, valid=None,
                   fa_isotropic_below: float = FA_ISOTROPIC_BELOW) -> np.ndarray:
    """(X, Y, Z) FA -> bool: True where A = I (FA below the threshold, or not valid)."""
    iso = ~(np.asarray(fa) >= fa_isotropic_below)     # NaN FA counts as isotropic
    if valid is not None:
        iso |= ~np.asarray(valid, dtype=bool)
    return iso


@dataclass
class TissueTensors:
    """The whole chain's results on the voxel grid (X, Y, Z).

    A (..., 3, 3) dimensionless; evals (..., 3) descending [m^2/s] and evecs (..., 3, 3)
    (column k) of the repaired world tensors; fa, md [m^2/s]; valid, isotropic bool;
    n_repaired: valid tensors whose eigenvalues were raised to ``floor`` [m^2/s], which is
    floor_fraction x median_md (the median MD of the valid voxels); n_zero: voxels holding
    the zero tensor (no data, masked).
    """

    A: np.ndarray
    evals: np.ndarray
    evecs: np.ndarray
    fa: np.ndarray
    md: np.ndarray
    valid: np.ndarray
    isotropic: np.ndarray
    n_repaired: int
    floor: float
    median_md: float = float("nan")
    n_zero: int = 0


def repair_floor(md: np.ndarray, valid: np.ndarray,
                 floor_fraction: float = FLOOR_FRACTION) -> tuple:
    """-> (floor [unit of md], median MD of the valid voxels with a positive MD)."""
    pos = np.asarray(valid, dtype=bool) & (md > 0)
    if not pos.any():
        return float("nan"), float("nan")
    med = float(np.median(md[pos]))
    return floor_fraction * med, med


def tissue_tensor_analysis(vol, mask=None, *, fa_isotropic_below: float = FA_ISOTROPIC_BELOW,
                           confidence_threshold: float = CONFIDENCE_THRESHOLD,
                           floor_fraction: float = FLOOR_FRACTION,
                           max_repair_share: float = MAX_REPAIR_SHARE) -> TissueTensors:
    """DtiVolume (or anything with .tensors [m^2/s], .confidence, .path) -> TissueTensors.

    Steps: valid voxels (confidence, mask, not the zero tensor); repair of their eigenvalues
    below floor_fraction x their median MD; eigen-analysis, FA, MD; isotropic
    classification; A = normalised tensor, I where isotropic. Raises tn.DtiError when more
    than max_repair_share of the valid voxels need the repair, or none is positive.
    """
    T = np.asarray(vol.tensors, dtype=np.float64)
    shape = T.shape[:-2]
    zero = ~np.any(T != 0, axis=(-2, -1))
    valid = valid_mask(shape, getattr(vol, "confidence", None), confidence_threshold, mask)
    n_zero = int(np.count_nonzero(zero & valid))
    valid &= ~zero
    path = getattr(vol, "path", None)
    evals, evecs = tn.eig_sorted(T)
    floor, median_md = repair_floor(tn.mean_diffusivity(evals), valid, floor_fraction)
    n_valid = int(valid.sum())
    if n_valid and not np.isfinite(floor):
        raise tn.DtiError(path, f"none of the {n_valid} valid voxels has a positive mean "
                                 "diffusivity (negative-definite tensors)")
    bad = valid & np.any(evals < floor, axis=-1) if n_valid else valid
    n_repaired = int(np.count_nonzero(bad))
    if n_repaired > max_repair_share * n_valid:
        n_neg = int(np.count_nonzero(valid & np.any(evals <= 0, axis=-1)))
        raise tn.DtiError(path, f"{n_repaired} of {n_valid} valid voxels "
                                 f"({n_repaired / n_valid:.1%}) have an eigenvalue below "
                                 f"{floor:.3g} m^2/s ({floor_fraction:g} x their median MD "
                                 f"{median_md:.3g}; {n_neg} of them zero or negative): more than "
                                 f"{max_repair_share:.0%} would need repair, so the tensors are "
                                 "not usable as they are (a noisy fit, a wrong brain mask or "
                                 "confidence, or not diffusion tensors)")
    if n_repaired:
        evals[bad] = np.maximum(evals[bad], floor)
    fa = tn.fractional_anisotropy(evals)
    md = tn.mean_diffusivity(evals)
    iso = isotropic_mask(fa, valid, fa_isotropic_below)
    # A from the (repaired) spectrum: gamma_i / mean(gamma) on the same eigenvectors
    A = np.broadcast_to(np.eye(3), shape + (3, 3)).copy()
    aniso = ~iso
    if aniso.any():
        g = evals[aniso] / md[aniso][:, None]
        V = evecs[aniso]
        A[aniso] = np.einsum("nik,nk,njk->nij", V, g, V)
    return TissueTensors(A=A, evals=evals, evecs=evecs, fa=fa, md=md, valid=valid,
                         isotropic=iso, n_repaired=n_repaired, floor=floor,
                         median_md=median_md, n_zero=n_zero)


def tissue_tensor_field(vol, mask=None, *, fa_isotropic_below: float = FA_ISOTROPIC_BELOW,
                        confidence_threshold: float = CONFIDENCE_THRESHOLD,
                        floor_fraction: float = FLOOR_FRACTION,
                        max_repair_share: float = MAX_REPAIR_SHARE) -> np.ndarray:
    """DtiVolume -> A (X, Y, Z, 3, 3): repair, mask, classify, normalise (trace 3 each).

    mask: (X, Y, Z) bool brain mask (e.g. labels > 0) or None. DD = Dbar A, KI0 = Kbar A.
    """
    return tissue_tensor_analysis(vol, mask, fa_isotropic_below=fa_isotropic_below,
                                  confidence_threshold=confidence_threshold,
                                  floor_fraction=floor_fraction,
                                  max_repair_share=max_repair_share).A


# --- layer 3: command line -------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m preprocess.calibrate",
                                 description="DTI volume -> dimensionless tissue tensors A "
                                             "(and D = Dbar A, K = Kbar A) in an .npz file.")
    ap.add_argument("volume", help="tensor volume .nrrd/.nhdr/.nii/.nii.gz (no default)")
    ap.add_argument("out", help="output .npz file (no default)")
    ap.add_argument("--mask", help="brain mask/label volume on the same grid, non-zero = brain "
                                   "(default: none)")
    ap.add_argument("--Dbar", type=float, default=1e-11,
                    help="reference drug diffusivity (default 1e-11 m^2/s)")
    ap.add_argument("--Kbar", type=float, default=1e-7,
                    help="reference interstitial permeability (default 1e-7 m/s)")
    ap.add_argument("--fa-isotropic-below", type=float, default=FA_ISOTROPIC_BELOW,
                    help="FA below which A = I (default 0.2; dimensionless)")
    ap.add_argument("--confidence-threshold", type=float, default=CONFIDENCE_THRESHOLD,
                    help="confidence below which a voxel is masked (default 0.5)")
    tv.add_repair_options(ap)
    tv.add_unit_option(ap)
    args = ap.parse_args(argv)
    out = Path(args.out)
    try:
        vol = tv.load_dti(args.volume, diffusivity_unit=args.diffusivity_unit,
                           confidence_threshold=args.confidence_threshold)
        mask = tv.load_mask(args.mask, vol.shape, vol.affine) if args.mask else None
        tt = tissue_tensor_analysis(vol, mask, fa_isotropic_below=args.fa_isotropic_below,
                                    confidence_threshold=args.confidence_threshold,
                                    floor_fraction=args.floor_fraction,
                                    max_repair_share=args.max_repair_share)
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(out) as tmp:
            np.savez_compressed(tmp, A=tt.A, D=calibrate(tt.A, args.Dbar),
                                K=calibrate(tt.A, args.Kbar), isotropic=tt.isotropic, fa=tt.fa,
                                affine=vol.affine)
    except (*tv.INPUT_ERRORS, OSError) as exc:
        print(f"error: {tv.one_line(exc)}", file=sys.stderr)
        return 2
    print(f"{out}: A for {int((~tt.isotropic).sum())} anisotropic and {int(tt.isotropic.sum())} "
          f"isotropic voxels; {tt.n_repaired} tensors repaired; {vol.unit_decision}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
