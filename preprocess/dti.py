"""Inspect a diffusion tensor volume: eigen-analysis, FA/MD, the calibrated D and K.

The pieces live in preprocess/tensors.py (units, eigen-analysis, FA/MD, repair: pure
numpy), preprocess/tensor_volume.py (load_dti, load_mask: files -> DtiVolume in m^2/s and
the world frame) and preprocess/calibrate.py (A = D / (trace D / 3), masks, repair policy);
their names are importable from here too (``dti.load_dti``, ``dti.eig_sorted``, ...).

Diffusivity unit: picked by the physical range of brain diffusivity (m^2/s, mm^2/s,
um^2/ms = 1e-3 mm^2/s, um^2/s; see tensors.py) and printed as the summary's ``units`` line;
``--diffusivity-unit`` overrides it. A volume that fits no unit, or whose brain voxels hold
only zero or negative-definite tensors, is refused. Eigenvalues below ``--floor-fraction``
(default 1e-3) of the volume's median MD are raised to it; more than
``--max-repair-share`` (default 5 %) of the brain voxels needing that is an error.

CLI:
  python -m preprocess.dti inspect VOLUME --out DIR [--mask MASK] [--confidence-threshold 0.5]
         [--Dbar 1e-11] [--Kbar 1e-7] [--fa-isotropic-below 0.2] [--diffusivity-unit auto]
         [--floor-fraction 1e-3] [--max-repair-share 0.05]
writes DIR/{evals,evecs,fa,md,A,D,K,affine}.npy and DIR/summary.txt (all world frame,
[x, y, z] in file axis order), and prints the summary. Each file is written atomically
(preprocess/atomic.py). Bad input: one line ``error: <file>: <problem>`` on stderr, exit
status 2, and no output file left in DIR.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from preprocess import calibrate, nifti
from preprocess.atomic import atomic_path, write_text
from preprocess.tensor_volume import (INPUT_ERRORS, DtiVolume, add_repair_options,  # noqa: F401
                                      add_unit_option, load_dti, load_mask, one_line, positive)
from preprocess.tensors import (BRAIN_MEDIAN_MD, DIFFUSIVITY_UNITS, FLOOR_FRACTION,  # noqa: F401
                                MAX_REPAIR_SHARE, UNIT_SOURCES, DtiError, diffusivity_scale,
                                eig_sorted, fractional_anisotropy, mean_diffusivity, repair_spd,
                                voxel_sizes)

__all__ = ["DtiError", "DtiVolume", "DIFFUSIVITY_UNITS", "BRAIN_MEDIAN_MD", "eig_sorted",
           "mean_diffusivity", "fractional_anisotropy", "repair_spd", "diffusivity_scale",
           "voxel_sizes", "load_dti", "load_mask", "inspect_volume", "write_outputs", "main"]

OUTPUT_NAMES = ("evals.npy", "evecs.npy", "fa.npy", "md.npy", "A.npy", "D.npy", "K.npy",
                "affine.npy", "summary.txt")
_one_line = one_line          # the name other modules' CLIs used


# --- analysis ------------------------------------------------------------------------------------

def _fmt_range(a) -> str:
    a = np.asarray(a)
    if a.size == 0:
        return "(none)"
    return f"{a.min():.3g} .. {np.median(a):.3g} .. {a.max():.3g} (min .. median .. max)"


def inspect_volume(vol: DtiVolume, mask=None, *, confidence_threshold: float = 0.5,
                   Dbar: float = 1e-11, Kbar: float = 1e-7, fa_isotropic_below: float = 0.2,
                   floor_fraction: float = FLOOR_FRACTION,
                   max_repair_share: float = MAX_REPAIR_SHARE):
    """-> (arrays: dict name -> ndarray, summary: str) for the inspect CLI.

    mask: (X, Y, Z) bool brain mask or None. Dbar [m^2/s] and Kbar [m/s] scale the
    dimensionless tissue tensor A (calibrate.py) to D and K.
    """
    tt = calibrate.tissue_tensor_analysis(vol, mask, fa_isotropic_below=fa_isotropic_below,
                                          confidence_threshold=confidence_threshold,
                                          floor_fraction=floor_fraction,
                                          max_repair_share=max_repair_share)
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
        f"{' and inside the mask' if mask is not None else ''}, not the zero tensor); "
        f"{n - n_valid} masked ({tt.n_zero} of them zero tensors) -> A = I",
        f"repaired     {tt.n_repaired} valid tensors had an eigenvalue below {tt.floor:.3g} m^2/s "
        f"({floor_fraction:g} x the median MD; raised to it)",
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
    """Write DIR/<name>.npy for each array and DIR/summary.txt, each atomically."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, arr in arrays.items():
        final = outdir / f"{name}.npy"
        with atomic_path(final) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, np.asarray(arr))
        written.append(final)
    written.append(write_text(outdir / "summary.txt", summary))
    return written


def _remove_outputs(outdir: Path, remove_dir: bool = False):
    """After a failure: nothing in DIR may look like a valid result of this run."""
    if not outdir.is_dir():
        return
    for name in OUTPUT_NAMES:
        p = outdir / name
        if p.exists():
            p.unlink()
    for p in outdir.glob(f".*.tmp-{os.getpid()}*"):
        p.unlink()
    if remove_dir and not any(outdir.iterdir()):
        outdir.rmdir()


# --- command line ---------------------------------------------------------------------------------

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
    p.add_argument("--Dbar", type=positive, default=1e-11,
                   help="reference drug diffusivity Dbar (default 1e-11 m^2/s)")
    p.add_argument("--Kbar", type=positive, default=1e-7,
                   help="reference interstitial permeability Kbar (default 1e-7 m/s)")
    p.add_argument("--fa-isotropic-below", type=float, default=0.2,
                   help="voxels with FA below this are grey matter/CSF and get A = I "
                        "(default 0.2; dimensionless)")
    add_repair_options(p)
    add_unit_option(p)
    p.add_argument("--nifti-layout", choices=nifti.LAYOUTS, default="auto",
                   help="component order of a NIfTI tensor file (default auto: fsl for 4-D, "
                        "symmatrix for 5-D)")
    p.add_argument("--nifti-frame", choices=nifti.FRAMES, default="auto",
                   help="axes of NIfTI tensor components (default auto: fsl for the fsl "
                        "layout, world otherwise)")
    return ap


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
                                         floor_fraction=args.floor_fraction,
                                         max_repair_share=args.max_repair_share)
        write_outputs(outdir, arrays, summary)
    except (*INPUT_ERRORS, OSError) as exc:
        _remove_outputs(outdir, remove_dir=not existed)
        print(f"error: {one_line(exc)}", file=sys.stderr)
        return 2
    except BaseException:
        _remove_outputs(outdir, remove_dir=not existed)
        raise
    print(summary, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
