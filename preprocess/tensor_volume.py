"""Tensor volumes from files: load them in SI units and the world frame.

``load_dti(path)`` reads .nrrd/.nhdr (preprocess/nrrd.py) or .nii/.nii.gz (preprocess/nifti.py)
and returns a DtiVolume:
  tensors     (X, Y, Z, 3, 3) float64 [m^2/s], world frame (RAS: x right, y anterior,
              z superior): NRRD's measurement frame applied (D_world = M D M^T), NIfTI's
              voxel/FSL frame rotated to world (see nifti.py);
  confidence  (X, Y, Z) float64 or None (teem's 7th component, 1 = trusted);
  affine      (4, 4) voxel index (i, j, k, 1) -> world position [m];
  unit_decision  the sentence saying which diffusivity unit was taken and why
              (preprocess/tensors.py: picked by the brain range of MD, or --diffusivity-unit);
  notes       what the readers assumed (missing kinds, spacings, frames);
  arrays are indexed [i, j, k] in the file's axis order.

``load_mask`` reads a brain mask on the same grid. The command-line pieces every tool that
reads tensors shares (``add_unit_option``, ``add_repair_options``, ``one_line``) are here
too, so that --diffusivity-unit means the same everywhere.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from preprocess import nifti, nrrd
from preprocess.tensors import (DIFFUSIVITY_UNITS, FLOOR_FRACTION, MAX_REPAIR_SHARE, DtiError,
                                diffusivity_scale)

__all__ = ["DtiVolume", "INPUT_ERRORS", "load_dti", "load_mask", "add_unit_option",
           "add_repair_options", "positive", "share", "one_line"]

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
        raise DtiError(path, decision)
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


def positive(text):
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return v


def share(text):
    v = float(text)
    if not 0 <= v <= 1:
        raise argparse.ArgumentTypeError(f"must be in 0..1, got {text}")
    return v


def add_unit_option(parser: argparse.ArgumentParser) -> None:
    """--diffusivity-unit, the same for every command that reads tensors."""
    parser.add_argument("--diffusivity-unit", choices=("auto", *DIFFUSIVITY_UNITS),
                        default="auto",
                        help="unit of the stored diffusivities: m2/s (Camino), mm2/s (FSL, "
                             "MRtrix), um2/ms = 1e-3 mm2/s (DTI-TK, teem), um2/s (default "
                             "auto: the unit that puts the median MD of the brain voxels in "
                             "the brain range 5e-11..5e-9 m^2/s)")


def add_repair_options(parser: argparse.ArgumentParser) -> None:
    """--floor-fraction and --max-repair-share, the same for dti inspect and calibrate."""
    parser.add_argument("--floor-fraction", type=positive, default=FLOOR_FRACTION,
                        help="eigenvalues below this fraction of the volume's median MD are "
                             f"raised to it (default {FLOOR_FRACTION:g}; dimensionless)")
    parser.add_argument("--max-repair-share", type=share, default=MAX_REPAIR_SHARE,
                        help="refuse the volume when more than this share of the brain voxels "
                             f"need that repair (default {MAX_REPAIR_SHARE:g}; 0..1)")


def one_line(exc) -> str:
    if isinstance(exc, OSError):
        text = f"{exc.filename}: {exc.strerror}" if exc.filename else str(exc)
    else:
        text = str(exc)
    return " ".join(text.split())
