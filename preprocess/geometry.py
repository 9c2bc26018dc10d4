"""Brain meshes for the CED solver, built with gmsh from a label volume.

Two scenes (see /work/shared/MODEL.md):

- ``slice``: a horizontal (axial) slice at world height z. The tissue of the label volume
  (grey + white matter) is sampled on a plane grid, its 0.5 iso-lines are the cortex (outer
  loop) and the ventricles (holes). The loops are Fourier-smoothed with their area kept,
  resampled, and become gmsh splines. A circular catheter hole of radius r is cut at the
  catheter position and the mesh is refined towards it.
- ``hemisphere``: the tissue on one side of the midline plane x = x_mid. Its 0.5 iso-surface
  (marching tetrahedra on a blurred indicator, Taubin smoothing) is clipped at the plane and
  capped by a flat face; gmsh reparametrises and remeshes the surfaces and fills the volume
  with tetrahedra, refined towards a spherical catheter-tip cavity.

Physical groups (the solver's boundary labels; the region label is 1):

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
the medit .mesh the solver loads. Every mesh is checked before it is written: labels present,
no element with a scaled-Jacobian quality (gmsh's minSICN) below ``min_quality``.

CLI (inputs first, output last; the first word is the scene or a JSON parameter file):

    python -m preprocess.geometry slice LABELS.nrrd OUT.msh --z 0.0 --catheter X Y
    python -m preprocess.geometry hemisphere LABELS.nrrd OUT.msh --midline-x 0 --side right --catheter X Y Z
    python -m preprocess.geometry scenarios/geometry/brain-slice.json LABELS.nrrd OUT.msh
    python -m preprocess.geometry check USER.msh [--dim 2|3]

A JSON parameter file holds ``"kind": "slice" | "hemisphere"`` and any of the options below
under their underscore names (``"h_catheter": 2e-4``); flags given on the command line win.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from preprocess import mask as mk
from preprocess.mask import InputError

LABEL_CORTEX, LABEL_VENTRICLE, LABEL_CATHETER, LABEL_MIDLINE = 1, 2, 3, 4
LABEL_TISSUE = 1
BOUNDARY_NAMES = {LABEL_CORTEX: "cortex", LABEL_VENTRICLE: "ventricle",
                  LABEL_CATHETER: "catheter", LABEL_MIDLINE: "midline"}

# Options of the two scenes: name -> (default, unit/meaning). Defaults suit a human-size brain.
OPTIONS = {
    # both scenes
    "catheter": (None, "catheter centre [m]: X Y (slice) or X Y Z (hemisphere); required"),
    "catheter_radius": (5e-4, "[m] catheter radius"),
    "catheter_clearance": (1e-3, "[m] least distance from the catheter wall to another boundary"),
    "h_catheter": (2e-4, "[m] element size at the catheter wall"),
    "h_far": (3e-3, "[m] element size far from the catheter"),
    "grading": (0.3, "[-] growth of the element size per unit distance from the catheter"),
    "tissue_labels": ([1, 2], "label values that are tissue (grey, white matter)"),
    "min_quality": (0.1, "[-] refuse a mesh whose least element minSICN quality is below this"),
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
    "ventricle_labels": ([3], "label values of the ventricles (CSF), the cavities labelled 2"),
    "min_volume": (2e-8, "[m^3] drop tissue islands and cavities of smaller volume (reported)"),
    "feature_angle": (40.0, "[deg] surface angle that gmsh keeps as an edge when remeshing"),
}
SLICE_ONLY = {"z", "pixel", "contour_spacing", "smoothing", "min_area"}
HEMI_ONLY = {"midline_x", "side", "ventricle_labels", "surface_spacing", "surface_blur", "surface_smoothing",
             "min_volume", "feature_angle"}


@dataclass
class Outline:
    """A 2-D tissue outline: outer (N, 2) counter-clockwise, holes [(M, 2)] clockwise [m]."""

    outer: np.ndarray
    holes: list
    dropped: list = field(default_factory=list)   # human-readable notes on dropped pieces
    mask_area: float = 0.0                        # [m^2] tissue area of the sampled slice


# --- 2-D: outline of a slice --------------------------------------------------------------------

def slice_outline(labels: np.ndarray, affine: np.ndarray, z: float, *, pixel: float,
                  tissue=(1, 2), min_area: float = 0.0) -> Outline:
    """Outline of the tissue of labels (X, Y, Z) in the plane z [m].

    The tissue indicator is sampled trilinearly on a world grid of step `pixel` [m]; its
    0.5 iso-lines are split into the largest outer loop and its holes. Outer loops other than
    the largest, holes with area below `min_area` [m^2] and islands inside holes are dropped
    and listed in Outline.dropped. mask_area is the tissue area enclosed by all iso-lines.
    """
    xs, ys = mk.slice_grid(affine, labels.shape, z, pixel)
    F = mk.sample_plane(mk.indicator(labels, tissue), affine, xs, ys, z)
    loops = mk.contour_loops(xs, ys, F, 0.5)
    if not loops:
        raise InputError(f"no tissue (labels {list(tissue)}) in the slice z = {z:g} m")
    depth = mk.nesting_depth(loops)
    area = np.array([abs(mk.polygon_area(lp)) for lp in loops])
    mask_area = float(np.sum(np.where(depth % 2 == 0, area, -area)))
    outer_ids = np.flatnonzero(depth == 0)
    keep = outer_ids[np.argmax(area[outer_ids])]
    outer = loops[keep]
    dropped, holes = [], []

    def note(kind, i):
        c = loops[i].mean(axis=0)
        dropped.append(f"{kind} of {area[i] * 1e6:.2f} mm^2 near ({c[0]:.4g}, {c[1]:.4g}) m")

    for i in range(len(loops)):
        if i == keep:
            continue
        inside_outer = mk.points_in_polygon(loops[i][:1], outer)[0]
        if depth[i] == 0:
            note("tissue island", i)
        elif depth[i] == 1 and inside_outer:
            if area[i] < min_area:
                note("hole", i)
            else:
                holes.append(loops[i])
        else:
            note("island in a hole" if depth[i] % 2 == 0 else "hole", i)
    if mk.polygon_area(outer) < 0:
        outer = outer[::-1]
    holes = [h if mk.polygon_area(h) < 0 else h[::-1] for h in holes]
    return Outline(outer, holes, dropped, mask_area)


def smooth_outline(outline: Outline, wavelength: float, spacing: float) -> Outline:
    """Outline with every loop Fourier-smoothed (area kept) and resampled at `spacing` [m].

    Raises InputError if the smoothed loops touch each other.
    """
    outer = mk.smooth_loop(outline.outer, wavelength, spacing)
    holes = [mk.smooth_loop(h, wavelength, spacing) for h in outline.holes]
    for k, h in enumerate(holes):
        if not np.all(mk.points_in_polygon(h, outer)):
            raise InputError(f"ventricle {k + 1} touches the cortex after smoothing; "
                             "lower 'smoothing' or raise 'min_area'")
        for h2 in holes[k + 1:]:
            if np.any(mk.points_in_polygon(h2, h)) or np.any(mk.points_in_polygon(h, h2)):
                raise InputError("two ventricles overlap after smoothing; lower 'smoothing'")
    return Outline(outer, holes, outline.dropped, outline.mask_area)


def check_catheter_2d(outline: Outline, centre, radius: float, clearance: float) -> None:
    """Raise InputError unless the catheter disc (centre (2,), radius [m]) lies in the tissue
    with at least `clearance` [m] between its wall and every other boundary."""
    c = np.asarray(centre, dtype=float).reshape(1, 2)
    where = f"catheter at ({c[0, 0]:.4g}, {c[0, 1]:.4g}) m"
    if not mk.points_in_polygon(c, outline.outer)[0]:
        raise InputError(f"{where} lies outside the tissue (outside the cortex contour)")
    for h in outline.holes:
        if mk.points_in_polygon(c, h)[0]:
            raise InputError(f"{where} lies inside a ventricle")
    named = [("cortex", outline.outer)] + [("ventricle", h) for h in outline.holes]
    for name, loop in named:
        d = mk.distance_to_polyline(c, loop)[0]
        if d < radius + clearance:
            raise InputError(f"{where} is {d * 1e3:.2f} mm from the {name}; radius + clearance "
                             f"needs {(radius + clearance) * 1e3:.2f} mm")


# --- gmsh helpers -------------------------------------------------------------------------------

@contextlib.contextmanager
def gmsh_session(name: str):
    """gmsh initialised with a fresh model, quiet, and always finalised."""
    import gmsh

    gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.model.add(name)
        yield gmsh
    finally:
        gmsh.finalize()


def _spline_loop(geo, loop: np.ndarray, pieces: int = 6) -> list:
    """gmsh geo splines through the closed loop (N, 2) at z = 0, in `pieces` parts."""
    n = len(loop)
    pieces = max(1, min(pieces, n // 4))
    pts = [geo.addPoint(float(x), float(y), 0.0) for x, y in loop]
    cuts = np.linspace(0, n, pieces + 1).round().astype(int)
    return [geo.addSpline([pts[i % n] for i in range(a, b + 1)]) for a, b in zip(cuts[:-1], cuts[1:])]


def _circle(geo, centre, radius: float) -> list:
    """Four geo circle arcs (counter-clockwise) of the circle (centre (2,), radius) at z = 0."""
    c = geo.addPoint(float(centre[0]), float(centre[1]), 0.0)
    p = [geo.addPoint(float(centre[0] + radius * np.cos(t)), float(centre[1] + radius * np.sin(t)), 0.0)
         for t in np.arange(4) * np.pi / 2]
    return [geo.addCircleArc(p[i], c, p[(i + 1) % 4]) for i in range(4)]


def _size_field(gmsh, catheter_entities: tuple, h_cath: float, h_far: float, grading: float,
                near_surface: bool) -> float:
    """Background field: h_cath at the catheter wall growing by `grading` per metre of
    distance up to h_far. Returns the distance [m] at which h_far is reached."""
    fld = gmsh.model.mesh.field
    dist = fld.add("Distance")
    key = "SurfacesList" if near_surface else "CurvesList"
    fld.setNumbers(dist, key, list(catheter_entities))
    fld.setNumber(dist, "Sampling", 60 if near_surface else 200)
    grow = max(h_far - h_cath, 0.0) / grading
    thr = fld.add("Threshold")
    fld.setNumber(thr, "InField", dist)
    fld.setNumber(thr, "SizeMin", h_cath)
    fld.setNumber(thr, "SizeMax", h_far)
    fld.setNumber(thr, "DistMin", 0.0)
    fld.setNumber(thr, "DistMax", grow)
    fld.setAsBackgroundMesh(thr)
    for opt in ("MeshSizeExtendFromBoundary", "MeshSizeFromPoints", "MeshSizeFromCurvature"):
        gmsh.option.setNumber(f"Mesh.{opt}", 0)
    gmsh.option.setNumber("Mesh.MeshSizeMin", 0.5 * h_cath)
    gmsh.option.setNumber("Mesh.MeshSizeMax", h_far)
    return grow


def _write_msh(gmsh, out: Path) -> None:
    """Write the current gmsh mesh as ASCII .msh 2.2 (only elements of physical groups),
    through a temporary file renamed into place."""
    gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
    gmsh.option.setNumber("Mesh.Binary", 0)
    gmsh.option.setNumber("Mesh.SaveAll", 0)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp.msh")
    try:
        gmsh.write(str(tmp))
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)


# --- mesh report and checks ---------------------------------------------------------------------

def element_sizes(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Mean edge length (E,) [m] of simplices cells (E, 3 or 4) over points (N, dim)."""
    k = cells.shape[1]
    pairs = [(a, b) for a in range(k) for b in range(a + 1, k)]
    lengths = [np.linalg.norm(points[cells[:, a]] - points[cells[:, b]], axis=1) for a, b in pairs]
    return np.mean(lengths, axis=0)


def simplex_measure(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Signed area (triangles, 2-D points) or volume (tetrahedra, 3-D points) (E,) [m^2|m^3]."""
    p = points[cells]
    e = p[:, 1:, :] - p[:, :1, :]
    fact = 2.0 if cells.shape[1] == 3 else 6.0
    return np.linalg.det(e) / fact


def size_statistics(points, cells, centre, radius, near: float, far: float) -> dict:
    """Element sizes (mean edge length) [m]: min, mean, max of the elements whose centroid
    is nearer than `near` to the catheter wall, and of those farther than `far`."""
    h = element_sizes(points, cells)
    d = np.linalg.norm(points[cells].mean(axis=1) - np.asarray(centre)[: points.shape[1]], axis=1) - radius
    out = {}
    for key, sel in (("near", d < near), ("far", d > far)):
        if np.any(sel):
            out[f"h_{key}_min"] = float(h[sel].min())
            out[f"h_{key}_mean"] = float(h[sel].mean())
            out[f"h_{key}_max"] = float(h[sel].max())
    return out


def gmsh_report(gmsh, dim: int, centre, radius: float, h_cath: float, grow: float) -> dict:
    """Counts, quality (minSICN, gamma: min and mean), sizes and measure of the gmsh mesh."""
    etype = 2 if dim == 2 else 4
    tags, nodes = gmsh.model.mesh.getElementsByType(etype)
    ntags, coords, _ = gmsh.model.mesh.getNodes()
    index = np.full(int(ntags.max()) + 1, -1)
    index[ntags] = np.arange(len(ntags))
    pts = coords.reshape(-1, 3)[:, :dim]
    cells = index[nodes.reshape(len(tags), -1)]
    sicn = np.asarray(gmsh.model.mesh.getElementQualities(tags, "minSICN"))
    gamma = np.asarray(gmsh.model.mesh.getElementQualities(tags, "gamma"))
    rep = {"dimension": dim, "vertices": int(len(np.unique(cells))), "elements": int(len(tags)),
           "min_sicn": float(sicn.min()), "mean_sicn": float(sicn.mean()),
           "min_gamma": float(gamma.min()), "mean_gamma": float(gamma.mean()),
           "measure": float(np.abs(simplex_measure(pts, cells)).sum())}
    groups = gmsh.model.getPhysicalGroups(dim - 1)
    for lab in (LABEL_CORTEX, LABEL_VENTRICLE, LABEL_CATHETER, LABEL_MIDLINE):
        if (dim - 1, lab) in groups:
            n = sum(len(t) for ent in gmsh.model.getEntitiesForPhysicalGroup(dim - 1, lab)
                    for t in gmsh.model.mesh.getElements(dim - 1, ent)[1])
            rep[f"{BOUNDARY_NAMES[lab]}_facets"] = n
    rep.update(size_statistics(pts, cells, centre, radius, near=2 * h_cath, far=grow))
    return rep


def check_quality(rep: dict, min_quality: float) -> None:
    """Raise InputError for an inverted or degenerate mesh (minSICN below min_quality)."""
    if rep["min_sicn"] <= 0:
        raise InputError(f"the mesh has inverted elements (minSICN {rep['min_sicn']:.3g})")
    if rep["min_sicn"] < min_quality:
        raise InputError(f"degenerate elements: least minSICN {rep['min_sicn']:.3g} < {min_quality:g} "
                         "(min_quality); smooth the boundary more or change the sizes")


def format_report(rep: dict) -> str:
    """One line per figure of a mesh report (sizes in mm)."""
    lines = []
    for k, v in rep.items():
        if k.startswith("h_"):
            lines.append(f"  {k:<16s} {v * 1e3:10.4g} mm")
        elif k == "measure":
            unit = "mm^2" if rep["dimension"] == 2 else "mm^3"
            lines.append(f"  {'area' if rep['dimension'] == 2 else 'volume':<16s} "
                         f"{v * (1e6 if rep['dimension'] == 2 else 1e9):10.6g} {unit}")
        elif isinstance(v, float):
            lines.append(f"  {k:<16s} {v:10.4g}")
        elif isinstance(v, list):
            lines.append(f"  {k:<16s} " + "; ".join(map(str, v)))
        else:
            lines.append(f"  {k:<16s} {v}")
    return "\n".join(lines)


# --- 2-D: the slice mesh ------------------------------------------------------------------------

def mesh_slice(outline: Outline, out: Path, *, catheter, catheter_radius, h_catheter, h_far,
               grading, min_quality, **_) -> dict:
    """Mesh the smoothed outline with a catheter hole; write out (.msh 2.2); return the report."""
    with gmsh_session(out.stem) as gmsh:
        geo = gmsh.model.geo
        outer = _spline_loop(geo, outline.outer)
        holes = [_spline_loop(geo, h) for h in outline.holes]
        cath = _circle(geo, catheter, catheter_radius)
        loops = [geo.addCurveLoop(outer)] + [geo.addCurveLoop(h) for h in holes]
        loops.append(geo.addCurveLoop(cath))
        surf = geo.addPlaneSurface(loops)
        geo.synchronize()
        gmsh.model.addPhysicalGroup(1, outer, LABEL_CORTEX, name="cortex")
        if holes:
            gmsh.model.addPhysicalGroup(1, [c for h in holes for c in h], LABEL_VENTRICLE, name="ventricle")
        gmsh.model.addPhysicalGroup(1, cath, LABEL_CATHETER, name="catheter")
        gmsh.model.addPhysicalGroup(2, [surf], LABEL_TISSUE, name="tissue")
        grow = _size_field(gmsh, tuple(cath), h_catheter, h_far, grading, near_surface=False)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.model.mesh.generate(2)
        gmsh.model.mesh.optimize("Laplace2D")
        rep = gmsh_report(gmsh, 2, catheter, catheter_radius, h_catheter, grow)
        check_quality(rep, min_quality)
        _write_msh(gmsh, out)
    rep["mask_area_mm2"] = outline.mask_area * 1e6
    covered = rep["measure"] + np.pi * catheter_radius ** 2          # the hole was tissue
    rep["area_error_pct"] = 100 * (covered - outline.mask_area) / outline.mask_area
    return rep


def build_slice(vol: mk.LabelVolume, out: Path, opts: dict) -> dict:
    """The slice scene from a label volume: outline, checks, mesh. Returns the report."""
    if opts["z"] is None:
        raise InputError("a slice needs its height: --z Z [m]")
    cat = _catheter(opts, 2)
    pixel = opts["pixel"] or float(mk.voxel_spacing(vol.affine).min())
    outline = slice_outline(vol.labels, vol.affine, opts["z"], pixel=pixel,
                            tissue=opts["tissue_labels"], min_area=opts["min_area"])
    _check_catheter_label(vol, np.array([cat[0], cat[1], opts["z"]]), opts["tissue_labels"])
    outline = smooth_outline(outline, opts["smoothing"], opts["contour_spacing"])
    check_catheter_2d(outline, cat, opts["catheter_radius"], opts["catheter_clearance"])
    rep = mesh_slice(outline, out, **{**opts, "catheter": cat})
    rep["holes"] = len(outline.holes)
    if outline.dropped:
        rep["dropped"] = outline.dropped
    return rep


def _catheter(opts: dict, n: int) -> np.ndarray:
    c = opts["catheter"]
    if c is None or len(c) != n:
        raise InputError(f"the catheter position needs {n} coordinates [m]: --catheter "
                         + " ".join("XYZ"[:n]))
    return np.asarray(c, dtype=float)


def _check_catheter_label(vol: mk.LabelVolume, xyz: np.ndarray, tissue) -> None:
    lab = mk.sample_nearest(vol.labels, mk.world_to_voxel(vol.affine, xyz[None]), outside=-1)[0]
    if lab not in tissue:
        where = ", ".join(f"{v:.4g}" for v in xyz)
        what = "outside the image" if lab == -1 else f"in label {lab}, not tissue {list(tissue)}"
        raise InputError(f"catheter at ({where}) m lies {what}")


# --- 3-D: the hemisphere surface ----------------------------------------------------------

def cap_triangulation(pts: np.ndarray, loops: list, axis: int, step: float):
    """Flat triangulation of the plane region bounded by the loops (vertex indices into
    pts (P, 3), all on the plane normal to `axis`). Boundary vertices are kept exactly.

    Returns (new_pts (Q, 3), tris (C, 3)) with indices >= P for the Q new interior vertices;
    the orientation of tris is arbitrary.
    """
    others = [a for a in range(3) if a != axis]
    uv = [pts[lp][:, others] for lp in loops]
    depth = mk.nesting_depth(uv)
    plane_value = pts[loops[0][0], axis]
    with gmsh_session("cap") as gmsh:
        geo = gmsh.model.geo
        gtags = []
        point_of = {}
        for lp in loops:
            tags = []
            for v in lp:
                q = np.zeros(3)
                q[others] = pts[v, others]
                q[axis] = plane_value
                t = geo.addPoint(*q, step)
                point_of[t] = int(v)
                tags.append(t)
            lines = [geo.addLine(tags[i], tags[(i + 1) % len(tags)]) for i in range(len(tags))]
            gtags.append((lines, geo.addCurveLoop(lines)))
        for i in np.flatnonzero(depth % 2 == 0):
            holes = [gtags[j][1] for j in np.flatnonzero(depth == depth[i] + 1)
                     if mk.points_in_polygon(uv[j][:1], uv[i])[0]]
            geo.addPlaneSurface([gtags[i][1]] + holes)
        geo.synchronize()
        for lines, _ in gtags:
            for ln in lines:
                gmsh.model.mesh.setTransfiniteCurve(ln, 2)
        for opt in ("MeshSizeExtendFromBoundary", "MeshSizeFromPoints", "MeshSizeFromCurvature"):
            gmsh.option.setNumber(f"Mesh.{opt}", 0)
        gmsh.option.setNumber("Mesh.MeshSizeMin", step)
        gmsh.option.setNumber("Mesh.MeshSizeMax", step)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.model.mesh.generate(2)
        ntags, coords, _ = gmsh.model.mesh.getNodes()
        coords = coords.reshape(-1, 3)
        index = {}
        for t in point_of:
            nt, _, _ = gmsh.model.mesh.getNodes(0, t)
            index[int(nt[0])] = point_of[t]
        new = [int(t) for t in ntags if int(t) not in index]
        pos = {int(t): k for k, t in enumerate(ntags)}
        for k, t in enumerate(new):
            index[t] = len(pts) + k
        new_pts = coords[[pos[t] for t in new]] if new else np.zeros((0, 3))
        if len(new_pts):
            new_pts[:, axis] = plane_value
        _, enodes = gmsh.model.mesh.getElementsByType(2)
        tris = np.array([index[int(t)] for t in enodes], dtype=int).reshape(-1, 3)
    return new_pts, tris


def hemisphere_surface(labels: np.ndarray, affine: np.ndarray, *, midline_x: float, side: str,
                       spacing: float, blur: float, iterations: int, tissue=(1, 2),
                       ventricle=(3,), min_volume: float = 0.0):
    """Closed, outward-oriented triangle surface of the hemisphere tissue [m].

    labels (X, Y, Z) with affine (4, 4). The tissue indicator is blurred (Gaussian sigma
    `blur` [m]), sampled on a world grid of step `spacing` [m], its 0.5 iso-surface
    extracted (marching tetrahedra), Taubin-smoothed (`iterations`), clipped at the plane
    x = midline_x (keeping x < midline_x for side "left", x > midline_x for "right"; the
    world frame is RAS) and capped by a flat face.
    Tissue islands and cavities smaller than `min_volume` [m^3] are dropped.

    Returns (pts (P, 3), tris (T, 3), tri_labels (T,) in {1 cortex, 2 ventricle, 4 midline},
    shell (T,) closed-shell id, notes [str]).
    """
    if side not in ("left", "right"):
        raise InputError(f"side must be 'left' or 'right', not {side!r}")
    sign = 1.0 if side == "left" else -1.0
    vox = mk.voxel_spacing(affine)
    T = mk.indicator(labels, tissue)
    ijk = np.argwhere(T > 0)
    if len(ijk) == 0:
        raise InputError(f"no tissue (labels {list(tissue)}) in the volume")
    w = mk.voxel_to_world(affine, ijk)
    w = w[sign * (w[:, 0] - midline_x) < 0]
    if len(w) == 0:
        raise InputError(f"no tissue on the {side} side of the midline x = {midline_x:g} m")
    pad = 3 * spacing + 3 * blur + vox.max()
    lo, hi = w.min(axis=0) - pad, w.max(axis=0) + pad
    if sign > 0:
        hi[0] = midline_x + 3 * spacing
    else:
        lo[0] = midline_x - 3 * spacing
    n = np.ceil((hi - lo) / spacing).astype(int) + 1
    Tb = mk.gaussian_blur(T, blur / vox) if blur > 0 else T
    axes = [lo[a] + spacing * np.arange(n[a]) for a in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    F = mk.sample_linear(Tb, mk.world_to_voxel(affine, G)).reshape(tuple(n))
    pts, tris = mk.marching_tetrahedra(F, 0.5, lo, spacing)
    if len(tris) == 0:
        raise InputError("the tissue has no 0.5 iso-surface (too thin for surface_blur?)")
    fixed = np.zeros(len(pts), dtype=bool)
    e = mk.edges(tris)
    fwd = set(map(tuple, e.tolist()))
    for a, b in e.tolist():            # open rim of the grid beyond the plane stays put
        if (b, a) not in fwd:
            fixed[a] = fixed[b] = True
    pts = mk.taubin_smooth(pts, tris, iterations, fixed=fixed)
    pts, tris = mk.clip_by_plane(pts, tris, 0, midline_x, sign, snap=0.3 * spacing)
    pts, tris = mk.collapse_short_boundary_edges(pts, tris, 0.2 * spacing)

    # components of the curved surface: keep the largest and the real cavities
    comp = mk.triangle_components(tris)
    area = np.bincount(comp, weights=mk.surface_area(pts, tris))
    main = int(np.argmax(area))
    open_comp = set()
    for lp in mk.boundary_loops(tris):
        open_comp.add(int(comp[np.flatnonzero(np.any(np.isin(tris, lp[:2]), axis=1))[0]]))
    cen = pts[tris].mean(axis=1)
    nrm = np.cross(pts[tris[:, 1]] - pts[tris[:, 0]], pts[tris[:, 2]] - pts[tris[:, 0]])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    probe = mk.sample_nearest(labels, mk.world_to_voxel(affine, cen + vox.max() * nrm), outside=0)
    is_vent = np.isin(probe, np.asarray(ventricle))
    comp_label = np.zeros(len(area), dtype=int)
    keep = np.zeros(len(area), dtype=bool)
    notes = []
    for k in range(len(area)):
        sel = comp == k
        vent = bool(np.mean(is_vent[sel]) > 0.5)
        c = cen[sel].mean(axis=0)
        where = f"near ({c[0]:.4g}, {c[1]:.4g}, {c[2]:.4g}) m"
        if k == main:
            keep[k], comp_label[k] = True, LABEL_CORTEX
            continue
        if k in open_comp:
            if vent:
                keep[k], comp_label[k] = True, LABEL_VENTRICLE
            else:
                notes.append(f"tissue piece cut by the midline {where} dropped")
            continue
        vol = mk.signed_volume(pts, tris[sel])
        if vol > 0:
            notes.append(f"tissue island of {vol * 1e9:.1f} mm^3 {where} dropped")
        elif -vol < min_volume:
            notes.append(f"cavity of {-vol * 1e9:.1f} mm^3 {where} filled")
        else:
            keep[k], comp_label[k] = True, LABEL_VENTRICLE if vent else LABEL_CORTEX
            if not vent:
                notes.append(f"cavity of {-vol * 1e9:.1f} mm^3 {where} is not ventricle: labelled cortex")
    sel = keep[comp]
    tris, tri_labels = tris[sel], comp_label[comp[sel]]
    used = np.unique(tris)
    remap = np.full(len(pts), -1)
    remap[used] = np.arange(len(used))
    pts, tris = pts[used], remap[tris]

    # flat cap on the midline plane
    loops = mk.boundary_loops(tris)
    if not loops:
        raise InputError(f"the tissue does not reach the midline x = {midline_x:g} m")
    if any(np.abs(pts[lp, 0] - midline_x).max() > 1e-12 for lp in loops):
        raise InputError("the iso-surface is open away from the midline (tissue at the image border?)")
    cap_pts, cap = cap_triangulation(pts, loops, 0, spacing)
    pts = np.vstack([pts, cap_pts])
    c = pts[cap]
    flip = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])[:, 0] * sign < 0
    cap[flip] = cap[flip][:, ::-1]
    tris = np.vstack([tris, cap])
    tri_labels = np.concatenate([tri_labels, np.full(len(cap), LABEL_MIDLINE)])
    shell = mk.triangle_components(tris)
    return pts, tris, tri_labels, shell, notes


def _sphere(geo, centre, radius: float) -> list:
    """Eight geo surface patches of the sphere (centre (3,), radius [m])."""
    cx, cy, cz = map(float, centre)
    c = geo.addPoint(cx, cy, cz)
    p = [geo.addPoint(cx + radius, cy, cz), geo.addPoint(cx, cy + radius, cz),
         geo.addPoint(cx - radius, cy, cz), geo.addPoint(cx, cy - radius, cz),
         geo.addPoint(cx, cy, cz + radius), geo.addPoint(cx, cy, cz - radius)]
    eq = [geo.addCircleArc(p[i], c, p[(i + 1) % 4]) for i in range(4)]
    up = [geo.addCircleArc(p[i], c, p[4]) for i in range(4)]
    dn = [geo.addCircleArc(p[i], c, p[5]) for i in range(4)]
    patches = []
    for i in range(4):
        j = (i + 1) % 4
        patches.append(geo.addSurfaceFilling([geo.addCurveLoop([eq[i], up[j], -up[i]])], sphereCenterTag=c))
        patches.append(geo.addSurfaceFilling([geo.addCurveLoop([-eq[i], dn[i], -dn[j]])], sphereCenterTag=c))
    return patches


def check_catheter_3d(pts: np.ndarray, centre, radius: float, clearance: float) -> None:
    """Raise InputError unless the catheter sphere keeps `clearance` [m] from the surface pts."""
    c = np.asarray(centre, dtype=float)
    d = float(np.min(np.linalg.norm(pts - c, axis=1)))
    if d < radius + clearance:
        where = ", ".join(f"{v:.4g}" for v in c)
        raise InputError(f"catheter at ({where}) m is {d * 1e3:.2f} mm from the tissue boundary; "
                         f"radius + clearance needs {(radius + clearance) * 1e3:.2f} mm")


def mesh_hemisphere(pts, tris, tri_labels, shell, out: Path, *, catheter, catheter_radius,
                    h_catheter, h_far, grading, min_quality, **_) -> dict:
    """Remesh the labelled surface with gmsh, add the catheter cavity, fill with tetrahedra,
    check and write out (.msh 2.2). Returns the report."""
    with gmsh_session(out.stem) as gmsh:
        tags = np.arange(1, len(pts) + 1)
        first = gmsh.model.addDiscreteEntity(2)
        gmsh.model.mesh.addNodes(2, first, tags, pts.ravel())
        gmsh.model.mesh.addElementsByType(first, 2, [], (tris + 1).ravel())
        # label boundaries become curves, so that no remeshed patch mixes two labels
        ed, t0, t1 = mk.edge_adjacency(tris)
        cut = ed[tri_labels[t0] != tri_labels[t1]]
        if len(cut):
            cv = gmsh.model.addDiscreteEntity(1)
            gmsh.model.mesh.addElementsByType(cv, 1, [], (cut + 1).ravel())
        gmsh.model.mesh.classifySurfaces(np.pi, True, True, np.pi)
        gmsh.model.mesh.createGeometry()
        N = len(pts) + 1
        key = lambda t: (t[:, 0] * N + t[:, 1]) * N + t[:, 2]
        st = np.sort(tris + 1, axis=1).astype(np.int64)
        k0 = key(st)
        order = np.argsort(k0)
        surf_label, surf_shell = {}, {}
        for _, s in gmsh.model.getEntities(2):
            _, _, en = gmsh.model.mesh.getElements(2, s)
            tri = np.sort(np.asarray(en[0], dtype=np.int64).reshape(-1, 3), axis=1)
            idx = order[np.searchsorted(k0, key(tri), sorter=order)]
            surf_label[s] = int(np.bincount(tri_labels[idx]).argmax())
            surf_shell[s] = int(np.bincount(shell[idx]).argmax())
        geo = gmsh.model.geo
        sphere = _sphere(geo, catheter, catheter_radius)
        outer = surf_shell[next(s for s, lab in surf_label.items() if lab == LABEL_CORTEX)]
        shells = [outer] + sorted(set(surf_shell.values()) - {outer})
        loops = [geo.addSurfaceLoop([s for s in surf_shell if surf_shell[s] == k]) for k in shells]
        vol = geo.addVolume(loops + [geo.addSurfaceLoop(sphere)])
        geo.synchronize()
        for lab in (LABEL_CORTEX, LABEL_VENTRICLE, LABEL_MIDLINE):
            ss = [s for s in surf_label if surf_label[s] == lab]
            if ss:
                gmsh.model.addPhysicalGroup(2, ss, lab, name=BOUNDARY_NAMES[lab])
        gmsh.model.addPhysicalGroup(2, sphere, LABEL_CATHETER, name="catheter")
        gmsh.model.addPhysicalGroup(3, [vol], LABEL_TISSUE, name="tissue")
        grow = _size_field(gmsh, tuple(sphere), h_catheter, h_far, grading, near_surface=True)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        gmsh.option.setNumber("Mesh.OptimizeNetgen", 1)
        gmsh.model.mesh.generate(3)
        rep = gmsh_report(gmsh, 3, catheter, catheter_radius, h_catheter, grow)
        check_quality(rep, min_quality)
        _write_msh(gmsh, out)
    return rep


def build_hemisphere(vol: mk.LabelVolume, out: Path, opts: dict) -> dict:
    """The hemisphere scene from a label volume: surface, checks, mesh. Returns the report."""
    cat = _catheter(opts, 3)
    tissue = opts["tissue_labels"]
    xm = opts["midline_x"]
    if xm is None:
        ijk = np.argwhere(np.isin(vol.labels, tissue))
        xm = float(mk.voxel_to_world(vol.affine, ijk)[:, 0].mean()) if len(ijk) else 0.0
    sign = 1.0 if opts["side"] == "left" else -1.0
    if sign * (cat[0] - xm) > -(opts["catheter_radius"] + opts["catheter_clearance"]):
        raise InputError(f"catheter x = {cat[0]:.4g} m is not on the {opts['side']} side of the "
                         f"midline x = {xm:.4g} m (with radius + clearance to spare)")
    _check_catheter_label(vol, cat, tissue)
    pts, tris, tl, shell, notes = hemisphere_surface(
        vol.labels, vol.affine, midline_x=xm, side=opts["side"], spacing=opts["surface_spacing"],
        blur=opts["surface_blur"], iterations=int(opts["surface_smoothing"]), tissue=tissue,
        ventricle=opts["ventricle_labels"], min_volume=opts["min_volume"])
    check_catheter_3d(pts, cat, opts["catheter_radius"], opts["catheter_clearance"])
    rep = mesh_hemisphere(pts, tris, tl, shell, out, **{**opts, "catheter": cat})
    # tissue volume of the mask on the kept side (voxel centres), for comparison
    ijk = np.argwhere(np.isin(vol.labels, tissue))
    x = mk.voxel_to_world(vol.affine, ijk)[:, 0]
    hx = abs(vol.affine[0, :3]).sum()        # voxel extent along x (axis-aligned grids)
    frac = np.clip(0.5 - sign * (x - xm) / hx, 0.0, 1.0)
    vmask = frac.sum() * abs(np.linalg.det(vol.affine[:3, :3]))
    rep["midline_x"] = xm
    rep["mask_volume_mm3"] = vmask * 1e9
    covered = rep["measure"] + 4 / 3 * np.pi * opts["catheter_radius"] ** 3
    rep["volume_error_pct"] = 100 * (covered - vmask) / vmask
    if notes:
        rep["dropped"] = notes
    return rep


# --- user meshes --------------------------------------------------------------------------------

def check_msh(path: Path, dim: int | None = None, required=(LABEL_CORTEX, LABEL_CATHETER),
              min_quality: float = 0.1) -> dict:
    """Check a user-made gmsh .msh for the solver: simplices of one dimension, the required
    boundary labels, no inverted or degenerate element. Returns the report."""
    if not path.is_file():
        raise InputError("no such file", path)
    with gmsh_session("check") as gmsh:
        try:
            gmsh.open(str(path))
        except Exception as exc:            # gmsh raises a bare Exception with its last error
            raise InputError(f"gmsh cannot read it ({exc})", path) from None
        d = gmsh.model.getDimension() if dim is None else dim
        if d not in (2, 3):
            raise InputError(f"expected a 2-D or 3-D mesh, got dimension {d}", path)
        etype = 2 if d == 2 else 4
        tags, _ = gmsh.model.mesh.getElementsByType(etype)
        if len(tags) == 0:
            raise InputError(f"no {'triangles' if d == 2 else 'tetrahedra'} in the mesh", path)
        present = {t for dd, t in gmsh.model.getPhysicalGroups(d - 1)}
        missing = [f"{BOUNDARY_NAMES[k]} = {k}" for k in required if k not in present]
        if missing:
            raise InputError(f"the mesh lacks the boundary label(s) {', '.join(missing)} "
                             f"(it has {sorted(present) or 'none'})", path)
        cat_nodes = []
        for ent in gmsh.model.getEntitiesForPhysicalGroup(d - 1, LABEL_CATHETER):
            _, c, _ = gmsh.model.mesh.getNodes(d - 1, ent, includeBoundary=True)
            cat_nodes.append(c.reshape(-1, 3))
        cat = np.vstack(cat_nodes)
        centre = cat.mean(axis=0)
        radius = float(np.linalg.norm(cat - centre, axis=1).mean())
        rep = gmsh_report(gmsh, d, centre, radius, radius, 10 * radius)
    try:
        check_quality(rep, min_quality)
    except InputError as exc:
        raise InputError(exc.message, path) from None
    return rep


# --- command line -------------------------------------------------------------------------------

def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m preprocess.geometry",
        description="Brain meshes for the CED solver (gmsh .msh 2.2, coordinates in metres).",
        epilog="Examples: 'slice LABELS.nrrd OUT.msh --z 0.016 --catheter 0.032 -0.004'; "
               "'scenarios/geometry/hemisphere.json LABELS.nrrd OUT.msh'; 'check USER.msh'.")
    ap.add_argument("what", help="'slice', 'hemisphere', a JSON parameter file (with \"kind\"), "
                                 "or 'check' (validate a user .msh)")
    ap.add_argument("files", nargs="+", help="LABELS OUT.msh (label volume .nrrd/.nhdr/.nii[.gz], "
                                             "output mesh), or MESH.msh for 'check'")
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
    ap.add_argument("--require-labels", type=int, nargs="+", default=[1, 3],
                    help="check: boundary labels that must be present (default 1 3)")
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
            rep = check_msh(Path(args.files[0]), args.dim, tuple(args.require_labels),
                            args.min_quality if args.min_quality is not None else OPTIONS["min_quality"][0])
            print(f"{args.files[0]}: usable\n{format_report(rep)}")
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
    print(f"{out}: {kind} mesh\n{format_report(rep)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
