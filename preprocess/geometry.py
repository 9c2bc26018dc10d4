"""Brain meshes for the CED solver, built with gmsh from a label volume: options and CLI.

Two scenes (the model: docs/model.md):

- ``slice`` (preprocess/slice_mesh.py): a horizontal (axial) slice at world height z, its
  cortex and ventricle contours smoothed, a circular catheter hole, refined towards it.
- ``hemisphere`` (preprocess/hemisphere_mesh.py): the tissue on one side of the midline plane
  x = x_mid, its smoothed iso-surface capped by a flat face, filled with tetrahedra refined
  towards a spherical catheter-tip cavity.

Boundary labels (physical groups, preprocess/labels.py; the region label is 1):

=========  =====  =================================================
label      value  where
=========  =====  =================================================
cortex     1      outer tissue boundary
ventricle  2      ventricle walls (holes / cavities)
catheter   3      catheter wall (circle in 2-D, sphere in 3-D)
midline    4      symmetry plane of the hemisphere (3-D only)
=========  =====  =================================================

Coordinates are world metres, those of the label volume's affine. The .msh is written in
gmsh's ASCII format 2.2 (what FreeFEM's gmshload reads); preprocess/convert.py turns it into
the medit .mesh the solver loads. Every mesh is checked before it is written, and ``check``
runs the same checks on a user's mesh (preprocess/meshcheck.py): finite coordinates,
positively oriented elements, the labels present, the size of a human brain in metres, no
element with a scaled-Jacobian quality (gmsh's minSICN) below ``min_quality``.

CLI (inputs first, output last; the first word is the scene or a JSON parameter file):

    python -m preprocess.geometry slice LABELS.nrrd OUT.msh --z 0.0 --catheter X Y
    python -m preprocess.geometry hemisphere LABELS.nrrd OUT.msh --midline-x 0 --side right --catheter X Y Z
    python -m preprocess.geometry scenarios/geometry/brain-slice.json LABELS.nrrd OUT.msh
    python -m preprocess.geometry check USER.msh|USER.mesh [--dim 2|3]

A JSON parameter file holds ``"kind": "slice" | "hemisphere"`` and any of the options below
under their underscore names (``"h_catheter": 2e-4``); flags given on the command line win.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from preprocess import convert, meshcheck, meshing
from preprocess import mask as mk
from preprocess.hemisphere_mesh import build_hemisphere
from preprocess.labels import CATHETER, REQUIRED_BOUNDARIES, TISSUE, VENTRICLES
from preprocess.mask import InputError
from preprocess.slice_mesh import build_slice


# Options of the two scenes: name -> (default, unit/meaning). Defaults suit a human-size brain.
OPTIONS = {
    # both scenes
    "catheter": (None, "catheter centre [m]: X Y (slice) or X Y Z (hemisphere); required"),
    "catheter_radius": (5e-4, "[m] catheter radius"),
    "catheter_clearance": (1e-3, "[m] least distance from the catheter wall to another boundary"),
    "h_catheter": (2e-4, "[m] element size at the catheter wall"),
    "h_far": (3e-3, "[m] element size far from the catheter"),
    "grading": (0.3, "[-] growth of the element size per unit distance from the catheter"),
    "tissue_labels": (list(TISSUE), "label values that are tissue (grey, white matter)"),
    "min_quality": (meshcheck.MIN_QUALITY, "[-] refuse a mesh whose least element minSICN is below this"),
    # slice
    "z": (None, "[m] world height of the axial slice; required for a slice"),
    "pixel": (None, "[m] step of the plane sampling grid (default: least voxel spacing)"),
    "contour_spacing": (1e-3, "[m] spacing of the spline control points on the contours"),
    "smoothing": (4e-3, "[m] contour details with a shorter wavelength are smoothed away"),
    "min_area": (4e-6, "[m^2] drop tissue islands and holes of smaller area (reported)"),
    # hemisphere
    "midline_x": (None, "[m] x of the midline plane (default: centre of the tissue)"),
    "side": ("left", "hemisphere kept: left (x < midline) or right (x > midline), RAS world frame"),
    "surface_spacing": (1.5e-3, "[m] step of the grid the iso-surface is extracted on"),
    "surface_blur": (1.0e-3, "[m] Gaussian blur (sigma) of the tissue indicator before that"),
    "surface_smoothing": (20, "[-] Taubin smoothing iterations of the extracted surface"),
    "ventricle_labels": (list(VENTRICLES), "label values of the ventricles (CSF), the cavities labelled 2"),
    "min_volume": (2e-8, "[m^3] drop tissue islands and cavities of smaller volume (reported)"),
    "feature_angle": (40.0, "[deg] surface angle that gmsh keeps as an edge when remeshing"),
}
SLICE_ONLY = {"z", "pixel", "contour_spacing", "smoothing", "min_area"}
HEMI_ONLY = {"midline_x", "side", "ventricle_labels", "surface_spacing", "surface_blur", "surface_smoothing",
             "min_volume", "feature_angle"}


# --- user meshes --------------------------------------------------------------------------------

def check_mesh_file(path: Path, dim: int | None = None, required=REQUIRED_BOUNDARIES,
                    min_quality: float = meshcheck.MIN_QUALITY, bounds=meshcheck.BRAIN_EXTENT_M) -> dict:
    """Check a user's gmsh .msh or medit .mesh for the solver (meshcheck.check_mesh: finite,
    oriented, labelled, brain-sized, no degenerate element). Returns the report, with the
    element sizes near the catheter and far from it."""
    try:
        points, cells, found = convert.read_mesh(path)
        if dim is not None and found != dim:
            raise InputError(f"expected a {dim}-D mesh, found a {found}-D one")
        rep = meshcheck.check_mesh(points, cells, found, required, min_quality, bounds)
    except InputError as exc:
        raise InputError(exc.message, exc.path or path) from None
    region, boundary = meshcheck.CELL_TYPES[found]
    facets, facet_labels = cells[boundary]
    wall = points[np.unique(facets[facet_labels == CATHETER]), :found]
    if len(wall):
        centre = wall.mean(axis=0)
        radius = float(np.linalg.norm(wall - centre, axis=1).mean())
        rep.update(meshing.size_statistics(points[:, :found], cells[region][0], centre, radius,
                                           near=2 * radius, far=10 * radius))
    return rep


# --- command line -------------------------------------------------------------------------------

def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m preprocess.geometry",
        description="Brain meshes for the CED solver (gmsh .msh 2.2, coordinates in metres).",
        epilog="Examples: 'slice LABELS.nrrd OUT.msh --z 0.016 --catheter 0.032 -0.004'; "
               "'scenarios/geometry/hemisphere.json LABELS.nrrd OUT.msh'; 'check USER.msh'.")
    ap.add_argument("what", help="'slice', 'hemisphere', a JSON parameter file (with \"kind\"), "
                                 "or 'check' (validate a user .msh or .mesh)")
    ap.add_argument("files", nargs="+", help="LABELS OUT.msh (label volume .nrrd/.nhdr/.nii[.gz], "
                                             "output mesh), or MESH.msh|MESH.mesh for 'check'")
    for name, (default, text) in OPTIONS.items():
        flag = "--" + name.replace("_", "-")
        if name == "catheter":
            ap.add_argument(flag, type=float, nargs="+", help=text)
        elif name in ("tissue_labels", "ventricle_labels"):
            ap.add_argument(flag, type=int, nargs="+", help=f"{text} (default {default})")
        elif name == "side":
            ap.add_argument(flag, choices=("left", "right"), help=f"{text} (default {default})")
        else:
            ap.add_argument(flag, type=float, help=f"{text} (default {default})")
    ap.add_argument("--dim", type=int, choices=(2, 3), help="check: expected mesh dimension "
                                                             "(default: the file's)")
    ap.add_argument("--require-labels", type=int, nargs="+", default=list(REQUIRED_BOUNDARIES),
                    help="check: boundary labels that must be present (default "
                         + " ".join(map(str, REQUIRED_BOUNDARIES)) + ")")
    meshcheck.add_extent_option(ap)
    return ap


def resolve_options(kind: str, params: dict, cli: dict) -> dict:
    """Option values of a scene: OPTIONS defaults < JSON params < command-line flags.

    Raises InputError for unknown keys or keys of the other scene.
    """
    other = HEMI_ONLY if kind == "slice" else SLICE_ONLY
    opts = {k: v[0] for k, v in OPTIONS.items()}
    for source, values in (("parameter file", params), ("command line", cli)):
        for k, v in values.items():
            if v is None:
                continue
            if k not in OPTIONS:
                raise InputError(f"unknown option {k!r} in the {source}")
            if k in other:
                raise InputError(f"option {k!r} does not apply to a {kind} mesh ({source})")
            opts[k] = v
    return opts


def read_params(path: Path) -> dict:
    """A JSON parameter file -> dict with "kind" and options (keys starting with '_' are
    comments)."""
    if not path.is_file():
        raise InputError("no such file", path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"not valid JSON ({exc})", path) from None
    if not isinstance(data, dict) or data.get("kind") not in ("slice", "hemisphere"):
        raise InputError('needs "kind": "slice" or "hemisphere"', path)
    return {k: v for k, v in data.items() if not k.startswith("_")}


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    blame = args.files[0]
    out = None
    try:
        if args.what == "check":
            if len(args.files) != 1:
                raise InputError("check takes one mesh file", "<command line>")
            blame = args.files[0]
            quality = OPTIONS["min_quality"][0] if args.min_quality is None else args.min_quality
            rep = check_mesh_file(Path(args.files[0]), args.dim, tuple(args.require_labels), quality,
                                  tuple(args.brain_extent))
            print(f"{args.files[0]}: usable\n{meshcheck.format_report(rep)}")
            return 0
        if args.what in ("slice", "hemisphere"):
            kind, params = args.what, {}
        else:
            blame = args.what
            params = read_params(Path(args.what))
            kind = params.pop("kind")
        if len(args.files) != 2:
            raise InputError("expected LABELS OUT.msh", "<command line>")
        labels_path, out = Path(args.files[0]), Path(args.files[1])
        if out.suffix != ".msh":
            raise InputError("the output must end in .msh", out)
        cli = {k: getattr(args, k) for k in OPTIONS}
        opts = resolve_options(kind, params, cli)
        # problems of the scene (catheter position, sizes) blame the parameter file if any
        blame = args.what if args.what not in ("slice", "hemisphere") else str(labels_path)
        vol = mk.read_labels(labels_path)
        t0 = time.perf_counter()
        rep = (build_slice if kind == "slice" else build_hemisphere)(vol, out, opts)
        rep["seconds"] = round(time.perf_counter() - t0, 2)
    except InputError as exc:
        print(f"error: {exc.path or blame}: {exc.message}", file=sys.stderr)
        return 2
    print(f"{out}: {kind} mesh\n{meshcheck.format_report(rep)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
