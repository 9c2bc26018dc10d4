"""The 2-D scene: a horizontal (axial) slice of the tissue of a label volume, meshed by gmsh.

The tissue indicator (grey + white matter) is sampled on a plane grid at world height z; its
0.5 iso-lines are the cortex (outer loop) and the ventricles (holes). The loops are
Fourier-smoothed with their area kept, resampled, and become gmsh splines. A circular
catheter hole of radius r is cut at the catheter position and the mesh is refined towards
it. Boundary labels: cortex, ventricle, catheter (preprocess/labels.py); region label 1.
Options and CLI: preprocess/geometry.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from preprocess import contours as ct
from preprocess import mask as mk
from preprocess import meshing
from preprocess.labels import BOUNDARY_NAMES, CATHETER, CORTEX, REGION_TISSUE, TISSUE, VENTRICLE
from preprocess.mask import InputError


@dataclass
class Outline:
    """A 2-D tissue outline: outer (N, 2) counter-clockwise, holes [(M, 2)] clockwise [m]."""

    outer: np.ndarray
    holes: list
    dropped: list = field(default_factory=list)   # human-readable notes on dropped pieces
    mask_area: float = 0.0                        # [m^2] tissue area of the sampled slice


# --- 2-D: outline of a slice --------------------------------------------------------------------

def slice_outline(labels: np.ndarray, affine: np.ndarray, z: float, *, pixel: float,
                  tissue=TISSUE, min_area: float = 0.0) -> Outline:
    """Outline of the tissue of labels (X, Y, Z) in the plane z [m].

    The tissue indicator is sampled trilinearly on a world grid of step `pixel` [m]; its
    0.5 iso-lines are split into the largest outer loop and its holes. Outer loops other than
    the largest, holes with area below `min_area` [m^2] and islands inside holes are dropped
    and listed in Outline.dropped. mask_area is the tissue area enclosed by all iso-lines.
    """
    xs, ys = ct.slice_grid(affine, labels.shape, z, pixel)
    F = ct.sample_plane(mk.indicator(labels, tissue), affine, xs, ys, z)
    loops = ct.contour_loops(xs, ys, F, 0.5)
    if not loops:
        raise InputError(f"no tissue (labels {list(tissue)}) in the slice z = {z:g} m")
    depth = ct.nesting_depth(loops)
    area = np.array([abs(ct.polygon_area(lp)) for lp in loops])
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
        inside_outer = ct.points_in_polygon(loops[i][:1], outer)[0]
        if depth[i] == 0:
            note("tissue island", i)
        elif depth[i] == 1 and inside_outer:
            if area[i] < min_area:
                note("hole", i)
            else:
                holes.append(loops[i])
        else:
            note("island in a hole" if depth[i] % 2 == 0 else "hole", i)
    if ct.polygon_area(outer) < 0:
        outer = outer[::-1]
    holes = [h if ct.polygon_area(h) < 0 else h[::-1] for h in holes]
    return Outline(outer, holes, dropped, mask_area)


def smooth_outline(outline: Outline, wavelength: float, spacing: float) -> Outline:
    """Outline with every loop Fourier-smoothed (area kept) and resampled at `spacing` [m].

    Raises InputError if the smoothed loops touch each other.
    """
    outer = ct.smooth_loop(outline.outer, wavelength, spacing)
    holes = [ct.smooth_loop(h, wavelength, spacing) for h in outline.holes]
    for k, h in enumerate(holes):
        if not np.all(ct.points_in_polygon(h, outer)):
            raise InputError(f"ventricle {k + 1} touches the cortex after smoothing; "
                             "lower 'smoothing' or raise 'min_area'")
        for h2 in holes[k + 1:]:
            if np.any(ct.points_in_polygon(h2, h)) or np.any(ct.points_in_polygon(h, h2)):
                raise InputError("two ventricles overlap after smoothing; lower 'smoothing'")
    return Outline(outer, holes, outline.dropped, outline.mask_area)


def check_catheter_2d(outline: Outline, centre, radius: float, clearance: float) -> None:
    """Raise InputError unless the catheter disc (centre (2,), radius [m]) lies in the tissue
    with at least `clearance` [m] between its wall and every other boundary."""
    c = np.asarray(centre, dtype=float).reshape(1, 2)
    where = f"catheter at ({c[0, 0]:.4g}, {c[0, 1]:.4g}) m"
    if not ct.points_in_polygon(c, outline.outer)[0]:
        raise InputError(f"{where} lies outside the tissue (outside the cortex contour)")
    for h in outline.holes:
        if ct.points_in_polygon(c, h)[0]:
            raise InputError(f"{where} lies inside a ventricle")
    named = [(BOUNDARY_NAMES[CORTEX], outline.outer)] + [(BOUNDARY_NAMES[VENTRICLE], h) for h in outline.holes]
    for name, loop in named:
        d = ct.distance_to_polyline(c, loop)[0]
        if d < radius + clearance:
            raise InputError(f"{where} is {d * 1e3:.2f} mm from the {name}; radius + clearance "
                             f"needs {(radius + clearance) * 1e3:.2f} mm")


# --- the gmsh mesh --------------------------------------------------------------------------------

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


def mesh_slice(outline: Outline, out: Path, *, catheter, catheter_radius, h_catheter, h_far,
               grading, min_quality, **_) -> dict:
    """Mesh the smoothed outline with a catheter hole; write out (.msh 2.2); return the report."""
    with meshing.gmsh_session(out.stem) as gmsh:
        geo = gmsh.model.geo
        outer = _spline_loop(geo, outline.outer)
        holes = [_spline_loop(geo, h) for h in outline.holes]
        cath = _circle(geo, catheter, catheter_radius)
        loops = [geo.addCurveLoop(outer)] + [geo.addCurveLoop(h) for h in holes]
        loops.append(geo.addCurveLoop(cath))
        surf = geo.addPlaneSurface(loops)
        geo.synchronize()
        gmsh.model.addPhysicalGroup(1, outer, CORTEX, name=BOUNDARY_NAMES[CORTEX])
        if holes:
            gmsh.model.addPhysicalGroup(1, [c for h in holes for c in h], VENTRICLE,
                                        name=BOUNDARY_NAMES[VENTRICLE])
        gmsh.model.addPhysicalGroup(1, cath, CATHETER, name=BOUNDARY_NAMES[CATHETER])
        gmsh.model.addPhysicalGroup(2, [surf], REGION_TISSUE, name="tissue")
        grow = meshing.size_field(gmsh, tuple(cath), h_catheter, h_far, grading, near_surface=False)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.model.mesh.generate(2)
        gmsh.model.mesh.optimize("Laplace2D")
        rep = meshing.checked_report(gmsh, 2, catheter, catheter_radius, h_catheter, grow, min_quality)
        meshing.write_msh(gmsh, out)
    rep["mask_area_mm2"] = outline.mask_area * 1e6
    covered = rep["measure"] + np.pi * catheter_radius ** 2          # the hole was tissue
    rep["area_error_pct"] = 100 * (covered - outline.mask_area) / outline.mask_area
    return rep


def build_slice(vol: mk.LabelVolume, out: Path, opts: dict) -> dict:
    """The slice scene from a label volume: outline, checks, mesh. Returns the report."""
    if opts["z"] is None:
        raise InputError("a slice needs its height: --z Z [m]")
    cat = meshing.catheter_position(opts, 2)
    pixel = opts["pixel"] or float(mk.voxel_spacing(vol.affine).min())
    outline = slice_outline(vol.labels, vol.affine, opts["z"], pixel=pixel,
                            tissue=opts["tissue_labels"], min_area=opts["min_area"])
    meshing.check_catheter_label(vol, np.array([cat[0], cat[1], opts["z"]]), opts["tissue_labels"])
    outline = smooth_outline(outline, opts["smoothing"], opts["contour_spacing"])
    check_catheter_2d(outline, cat, opts["catheter_radius"], opts["catheter_clearance"])
    rep = mesh_slice(outline, out, **{**opts, "catheter": cat})
    rep["holes"] = len(outline.holes)
    if outline.dropped:
        rep["dropped"] = outline.dropped
    return rep
