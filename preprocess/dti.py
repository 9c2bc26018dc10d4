"""Diffusion tensor volumes: load them in SI units and the world frame, and analyse them.

``load_dti(path)`` reads .nrrd/.nhdr (preprocess/nrrd.py) or .nii/.nii.gz (preprocess/nifti.py)
and returns a DtiVolume:
  tensors     (X, Y, Z, 3, 3) float64 [m^2/s], world frame (RAS: x right, y anterior,
              z superior): NRRD's measurement frame applied (D_world = M D M^T), NIfTI's
              voxel/FSL frame rotated to world (see nifti.py);
  confidence  (X, Y, Z) float64 or None (teem's 7th component, 1 = trusted);
  affine      (4, 4) voxel index (i, j, k, 1) -> world position [m];
  arrays are indexed [i, j, k] in the file's axis order.

Diffusivity unit: scanners and teem store mm^2/s (brain tissue ~0.8e-3 mm^2/s). With
``diffusivity_unit="auto"`` the median of trace/3 over the brain voxels (positive trace,
confidence >= 0.5) decides: above 1e-1 -> um^2/s, above 1e-5 -> mm^2/s, else m^2/s; the
decision is returned in DtiVolume.unit_decision and printed by the CLI.

Analysis (pure functions, any leading shape ...):
  eig_sorted(T) -> (evals (..., 3) descending, evecs (..., 3, 3), column k for eigenvalue k)
  mean_diffusivity(evals), fractional_anisotropy(evals)
  repair_spd(T, floor) -> (T with eigenvalues >= floor, number of tensors changed)

CLI:
  python -m preprocess.dti inspect VOLUME --out DIR [--mask MASK] [--confidence-threshold 0.5]
         [--Dbar 1e-11] [--Kbar 1e-7] [--fa-isotropic-below 0.2] [--diffusivity-unit auto]
writes DIR/{evals,evecs,fa,md,A,D,K,affine}.npy and DIR/summary.txt (all world frame,
[x, y, z] in file axis order), and prints the summary. Files are written under temporary
names and renamed at the end. Bad input: one line ``error: <file>: <problem>`` on stderr,
exit status 2, and no output file left in DIR.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from preprocess import nifti, nrrd

__all__ = ["DtiError", "DtiVolume", "DIFFUSIVITY_UNITS", "eig_sorted", "mean_diffusivity",
           "fractional_anisotropy", "repair_spd", "diffusivity_scale", "voxel_sizes",
           "load_dti", "load_mask", "inspect_volume", "write_outputs", "main"]

# unit name -> factor to m^2/s
DIFFUSIVITY_UNITS = {"m2/s": 1.0, "mm2/s": 1e-6, "um2/s": 1e-12}
OUTPUT_NAMES = ("evals.npy", "evecs.npy", "fa.npy", "md.npy", "A.npy", "D.npy", "K.npy",
                "affine.npy", "summary.txt")


class DtiError(ValueError):
    """Unusable DTI input (after the file itself was read)."""

    def __init__(self, path, message: str):
        self.path = os.fspath(path) if path is not None else "<dti>"
        self.message = message
        super().__init__(f"{self.path}: {message}")


INPUT_ERRORS = (DtiError, nrrd.NrrdError, nifti.NiftiError)


@dataclass
class DtiVolume:
    """World-frame diffusion tensors; see the module docstring for the conventions."""

    tensors: np.ndarray
    confidence: np.ndarray | None
    affine: np.ndarray
    path: str
    unit_decision: str = ""
    notes: list = field(default_factory=list)
    source: str = ""

    @property
    def shape(self) -> tuple:
        return self.tensors.shape[:3]


# --- layer 1: pure functions ---------------------------------------------------------------------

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


def diffusivity_scale(tensors: np.ndarray, unit: str = "auto", valid=None):
    """-> (factor to m^2/s, sentence saying what was decided).

    tensors: (..., 3, 3) as stored; unit: 'auto' or a key of DIFFUSIVITY_UNITS;
    valid: (...) bool of the brain voxels used by 'auto' (default: positive trace).
    """
    if unit != "auto":
        if unit not in DIFFUSIVITY_UNITS:
            raise ValueError(f"unknown diffusivity unit {unit!r}")
        return DIFFUSIVITY_UNITS[unit], f"diffusivities given in {unit} (--diffusivity-unit)"
    md = np.trace(np.asarray(tensors), axis1=-2, axis2=-1) / 3.0
    use = md > 0
    if valid is not None:
        use &= np.asarray(valid, dtype=bool)
    if not use.any():
        return None, "no brain voxel with a positive trace"
    med = float(np.median(md[use]))
    if med > 1e-1:
        unit = "um2/s"
    elif med > 1e-5:
        unit = "mm2/s"
    else:
        unit = "m2/s"
    factor = DIFFUSIVITY_UNITS[unit]
    return factor, (f"median trace/3 of {int(use.sum())} brain voxels is {med:.3g}: {unit} "
                    f"assumed (x {factor:g} -> m^2/s)")


def voxel_sizes(affine: np.ndarray) -> np.ndarray:
    """(4, 4) affine -> (3,) lengths of the voxel axes [m]."""
    return np.linalg.norm(np.asarray(affine, dtype=float)[:3, :3], axis=0)


# --- layer 2: files ------------------------------------------------------------------------------

def _format_of(path: Path) -> str:
    name = path.name.lower()
    if name.endswith((".nrrd", ".nhdr")):
        return "nrrd"
    if name.endswith((".nii", ".nii.gz", ".hdr")):
        return "nifti"
    raise DtiError(path, "unknown volume format (expected .nrrd, .nhdr, .nii or .nii.gz)")


def load_dti(path, *, diffusivity_unit: str = "auto", nifti_layout: str = "auto",
             nifti_frame: str = "auto", confidence_threshold: float = 0.5) -> DtiVolume:
    """Read a tensor volume -> DtiVolume in m^2/s and the world frame.

    nifti_layout / nifti_frame: see preprocess/nifti.py (ignored for NRRD).
    confidence_threshold: which voxels count as brain for the automatic unit decision.
    Raises NrrdError, NiftiError or DtiError (all ValueError) naming the file.
    """
    path = Path(path)
    if not path.exists():
        raise DtiError(path, "no such file")
    fmt = _format_of(path)
    if fmt == "nrrd":
        t = nrrd.read_nrrd_tensors(path, require_finite=True)
        tensors, conf, affine, notes = t.tensors, t.confidence, t.affine, list(t.notes)
        source = f"nrrd, {t.kind}"
    else:
        t = nifti.read_nifti_tensors(path, layout=nifti_layout, frame=nifti_frame)
        tensors, conf, affine, notes = t.tensors, None, t.affine, list(t.notes)
        source = f"nifti, {t.layout} layout, {t.frame} frame"
    valid = None if conf is None else conf >= confidence_threshold
    factor, decision = diffusivity_scale(tensors, diffusivity_unit, valid)
    if factor is None:
        raise DtiError(path, f"cannot decide the diffusivity unit: {decision}")
    if factor != 1.0:
        tensors = tensors * factor
    return DtiVolume(tensors=tensors, confidence=conf, affine=affine, path=str(path),
                     unit_decision=decision, notes=notes, source=source)


def load_mask(path, shape, affine) -> np.ndarray:
    """Read a brain-mask/label volume on the tensor grid -> bool (X, Y, Z), True = brain.

    Any non-zero value is brain. The grid must match ``shape`` and ``affine`` (1 um).
    """
    path = Path(path)
    if not path.exists():
        raise DtiError(path, "no such file")
    if _format_of(path) == "nrrd":
        img = nrrd.read_nrrd(path, require_finite=True)
        data, A = img.data, img.affine
    else:
        img = nifti.read_nifti(path)
        data, A = img.data, img.affine
    data = np.asarray(data)
    while data.ndim > 3 and data.shape[-1] == 1:
        data = data[..., 0]
    if data.shape != tuple(shape):
        raise DtiError(path, f"mask has shape {data.shape}, the tensor volume {tuple(shape)}")
    if not np.allclose(A, affine, rtol=0, atol=1e-6):
        raise DtiError(path, "mask grid (affine) differs from the tensor volume's by more than 1 um")
    return data != 0


def _fmt_range(a) -> str:
    a = np.asarray(a)
    if a.size == 0:
        return "(none)"
    return f"{a.min():.3g} .. {np.median(a):.3g} .. {a.max():.3g} (min .. median .. max)"


def inspect_volume(vol: DtiVolume, mask=None, *, confidence_threshold: float = 0.5,
                   Dbar: float = 1e-11, Kbar: float = 1e-7, fa_isotropic_below: float = 0.2,
                   floor: float = 1e-11):
    """-> (arrays: dict name -> ndarray, summary: str) for the inspect CLI.

    mask: (X, Y, Z) bool brain mask or None. Dbar [m^2/s] and Kbar [m/s] scale the
    dimensionless tissue tensor A (calibrate.py) to D and K.
    """
    from preprocess import calibrate   # calibrate imports this module

    tt = calibrate.tissue_tensor_analysis(vol, mask, fa_isotropic_below=fa_isotropic_below,
                                          confidence_threshold=confidence_threshold, floor=floor)
    arrays = {"evals": tt.evals, "evecs": tt.evecs, "fa": tt.fa, "md": tt.md, "A": tt.A,
              "D": calibrate.calibrate(tt.A, Dbar), "K": calibrate.calibrate(tt.A, Kbar),
              "affine": np.asarray(vol.affine, dtype=np.float64)}
    X, Y, Z = vol.shape
    h = voxel_sizes(vol.affine) * 1e3
    corners = np.array([[i, j, k, 1.0] for i in (0, X - 1) for j in (0, Y - 1) for k in (0, Z - 1)])
    world = (corners @ np.asarray(vol.affine).T)[:, :3] * 1e3
    v = tt.valid
    n = X * Y * Z
    n_valid = int(v.sum())
    aniso = v & ~tt.isotropic
    lines = [
        f"volume       {vol.path}  ({vol.source})",
        f"grid         {X} x {Y} x {Z} voxels, spacing {h[0]:.4g} x {h[1]:.4g} x {h[2]:.4g} mm",
        "world frame  RAS (x right, y anterior, z superior); affine voxel -> world [m]:",
        *[("             " + " ".join(f"{x:>11.6g}" for x in row)) for row in vol.affine],
        f"extent [mm]  x {world[:, 0].min():.2f}..{world[:, 0].max():.2f}  "
        f"y {world[:, 1].min():.2f}..{world[:, 1].max():.2f}  "
        f"z {world[:, 2].min():.2f}..{world[:, 2].max():.2f}  (voxel centres)",
        f"units        {vol.unit_decision}",
        *[f"note         {s}" for s in vol.notes],
        f"voxels       {n} total; {n_valid} valid (confidence >= {confidence_threshold:g}"
        f"{' and inside the mask' if mask is not None else ''}); {n - n_valid} masked -> A = I",
        f"repaired     {tt.n_repaired} valid tensors had an eigenvalue below {floor:g} m^2/s "
        "(raised to it)",
        f"isotropic    {int((v & tt.isotropic).sum())} valid voxels with FA < "
        f"{fa_isotropic_below:g} (grey matter, CSF) -> A = I; {int(aniso.sum())} anisotropic",
        f"MD [m^2/s]   valid: {_fmt_range(tt.md[v])}",
        f"FA           valid: {_fmt_range(tt.fa[v])}",
        f"lambda1      valid: {_fmt_range(tt.evals[..., 0][v])} m^2/s",
        f"lambda3      valid: {_fmt_range(tt.evals[..., 2][v])} m^2/s",
        f"calibration  A = D/(trace D/3) (trace 3); D = Dbar A, Dbar = {Dbar:g} m^2/s; "
        f"K = Kbar A, Kbar = {Kbar:g} m/s",
        f"A            anisotropic voxels: largest eigenvalue {_fmt_range(np.linalg.eigvalsh(tt.A[aniso])[:, -1] if aniso.any() else [])}",
    ]
    return arrays, "\n".join(lines) + "\n"


def write_outputs(outdir, arrays: dict, summary: str) -> list:
    """Write DIR/<name>.npy for each array and DIR/summary.txt; temporary names, then rename."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    tmps = []
    try:
        for name, arr in arrays.items():
            tmp = outdir / f".{name}.npy.tmp-{os.getpid()}"
            with open(tmp, "wb") as fh:
                np.save(fh, np.asarray(arr))
            tmps.append((tmp, outdir / f"{name}.npy"))
        tmp = outdir / f".summary.txt.tmp-{os.getpid()}"
        tmp.write_text(summary)
        tmps.append((tmp, outdir / "summary.txt"))
        for tmp, final in tmps:
            os.replace(tmp, final)
    finally:
        for tmp, _ in tmps:
            if tmp.exists():
                tmp.unlink()
    return [final for _, final in tmps]


def _remove_outputs(outdir: Path, remove_dir: bool = False):
    """After a failure: nothing in DIR may look like a valid result of this run."""
    if not outdir.is_dir():
        return
    for name in OUTPUT_NAMES:
        p = outdir / name
        if p.exists():
            p.unlink()
    for p in outdir.glob(f".*.tmp-{os.getpid()}"):
        p.unlink()
    if remove_dir and not any(outdir.iterdir()):
        outdir.rmdir()


# --- layer 3: command line -------------------------------------------------------------------------

def _positive(text):
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return v


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m preprocess.dti",
                                 description="Inspect a DTI tensor volume (NRRD or NIfTI).")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("inspect", help="eigen-analysis, FA/MD, calibrated D and K, summary",
                       description="Write DIR/{evals,evecs,fa,md,A,D,K,affine}.npy and "
                                   "DIR/summary.txt; print the summary.")
    p.add_argument("volume", help="tensor volume: .nrrd, .nhdr, .nii, .nii.gz (no default)")
    p.add_argument("--out", required=True, help="output folder (required; created if missing)")
    p.add_argument("--mask", help="brain mask or label volume on the same grid; non-zero = "
                                  "brain (default: none, confidence only)")
    p.add_argument("--confidence-threshold", type=float, default=0.5,
                   help="voxels with confidence below this are masked (default 0.5, as teem's "
                        "tend; dimensionless)")
    p.add_argument("--Dbar", type=_positive, default=1e-11,
                   help="reference drug diffusivity Dbar (default 1e-11 m^2/s)")
    p.add_argument("--Kbar", type=_positive, default=1e-7,
                   help="reference interstitial permeability Kbar (default 1e-7 m/s)")
    p.add_argument("--fa-isotropic-below", type=float, default=0.2,
                   help="voxels with FA below this are grey matter/CSF and get A = I "
                        "(default 0.2; dimensionless)")
    p.add_argument("--eigenvalue-floor", type=_positive, default=1e-11,
                   help="eigenvalues below this are raised to it (default 1e-11 m^2/s, about "
                        "1%% of brain MD)")
    p.add_argument("--diffusivity-unit", choices=("auto", *DIFFUSIVITY_UNITS), default="auto",
                   help="unit of the stored diffusivities (default auto: decided from the "
                        "median trace/3 of the brain voxels)")
    p.add_argument("--nifti-layout", choices=nifti.LAYOUTS, default="auto",
                   help="component order of a NIfTI tensor file (default auto: fsl for 4-D, "
                        "symmatrix for 5-D)")
    p.add_argument("--nifti-frame", choices=nifti.FRAMES, default="auto",
                   help="axes of NIfTI tensor components (default auto: fsl for the fsl "
                        "layout, world otherwise)")
    return ap


def _one_line(exc) -> str:
    if isinstance(exc, OSError):
        text = f"{exc.filename}: {exc.strerror}" if exc.filename else str(exc)
    else:
        text = str(exc)
    return " ".join(text.split())


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    outdir = Path(args.out)
    existed = outdir.exists()
    try:
        vol = load_dti(args.volume, diffusivity_unit=args.diffusivity_unit,
                       nifti_layout=args.nifti_layout, nifti_frame=args.nifti_frame,
                       confidence_threshold=args.confidence_threshold)
        mask = load_mask(args.mask, vol.shape, vol.affine) if args.mask else None
        arrays, summary = inspect_volume(vol, mask, confidence_threshold=args.confidence_threshold,
                                         Dbar=args.Dbar, Kbar=args.Kbar,
                                         fa_isotropic_below=args.fa_isotropic_below,
                                         floor=args.eigenvalue_floor)
        write_outputs(outdir, arrays, summary)
    except (*INPUT_ERRORS, OSError) as exc:
        _remove_outputs(outdir, remove_dir=not existed)
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except BaseException:
        _remove_outputs(outdir, remove_dir=not existed)
        raise
    print(summary, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
