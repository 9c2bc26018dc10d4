"""The 3-D scene: the tissue of a label volume on one side of the midline plane x = x_mid,
meshed by gmsh with tetrahedra.

The 0.5 iso-surface of the blurred tissue indicator (marching tetrahedra, Taubin smoothing,
preprocess/surfaces.py) is clipped at the plane and capped by a flat face; gmsh
reparametrises and remeshes the surfaces and fills the volume with tetrahedra, refined
towards a spherical catheter-tip cavity. Boundary labels: cortex, ventricle, catheter,
midline (preprocess/labels.py); region label 1. Options and CLI: preprocess/geometry.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from preprocess import contours as ct
from preprocess import mask as mk
from preprocess import meshing
from preprocess import surfaces as su
from preprocess.labels import (BOUNDARY_NAMES, CATHETER, CORTEX, MIDLINE, REGION_TISSUE, TISSUE,
                               VENTRICLE, VENTRICLES)
from preprocess.mask import InputError


def cap_triangulation(pts: np.ndarray, loops: list, axis: int, step: float):
    """Flat triangulation of the plane region bounded by the loops (vertex indices into
    pts (P, 3), all on the plane normal to `axis`). Boundary vertices are kept exactly.

    Returns (new_pts (Q, 3), tris (C, 3)) with indices >= P for the Q new interior vertices;
    the orientation of tris is arbitrary.
    """
    others = [a for a in range(3) if a != axis]
    uv = [pts[lp][:, others] for lp in loops]
    depth = ct.nesting_depth(uv)
    plane_value = pts[loops[0][0], axis]
    with meshing.gmsh_session("cap") as gmsh:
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
                     if ct.points_in_polygon(uv[j][:1], uv[i])[0]]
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
                       spacing: float, blur: float, iterations: int, tissue=TISSUE,
                       ventricle=VENTRICLES, min_volume: float = 0.0):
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
    pts, tris = su.marching_tetrahedra(F, 0.5, lo, spacing)
    if len(tris) == 0:
        raise InputError("the tissue has no 0.5 iso-surface (too thin for surface_blur?)")
    fixed = np.zeros(len(pts), dtype=bool)
    e = su.edges(tris)
    fwd = set(map(tuple, e.tolist()))
    for a, b in e.tolist():            # open rim of the grid beyond the plane stays put
        if (b, a) not in fwd:
            fixed[a] = fixed[b] = True
    pts = su.taubin_smooth(pts, tris, iterations, fixed=fixed)
    pts, tris = su.clip_by_plane(pts, tris, 0, midline_x, sign, snap=0.3 * spacing)
    pts, tris = su.collapse_short_boundary_edges(pts, tris, 0.2 * spacing)

    # components of the curved surface: keep the largest and the real cavities
    comp = su.triangle_components(tris)
    area = np.bincount(comp, weights=su.surface_area(pts, tris))
    main = int(np.argmax(area))
    open_comp = set()
    for lp in su.boundary_loops(tris):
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
            keep[k], comp_label[k] = True, CORTEX
            continue
        if k in open_comp:
            if vent:
                keep[k], comp_label[k] = True, VENTRICLE
            else:
                notes.append(f"tissue piece cut by the midline {where} dropped")
            continue
        vol = su.signed_volume(pts, tris[sel])
        if vol > 0:
            notes.append(f"tissue island of {vol * 1e9:.1f} mm^3 {where} dropped")
        elif -vol < min_volume:
            notes.append(f"cavity of {-vol * 1e9:.1f} mm^3 {where} filled")
        else:
            keep[k], comp_label[k] = True, VENTRICLE if vent else CORTEX
            if not vent:
                notes.append(f"cavity of {-vol * 1e9:.1f} mm^3 {where} is not ventricle: labelled cortex")
    sel = keep[comp]
    tris, tri_labels = tris[sel], comp_label[comp[sel]]
    used = np.unique(tris)
    remap = np.full(len(pts), -1)
    remap[used] = np.arange(len(used))
    pts, tris = pts[used], remap[tris]

    # flat cap on the midline plane
    loops = su.boundary_loops(tris)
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
    tri_labels = np.concatenate([tri_labels, np.full(len(cap), MIDLINE)])
    shell = su.triangle_components(tris)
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
    with meshing.gmsh_session(out.stem) as gmsh:
        tags = np.arange(1, len(pts) + 1)
        first = gmsh.model.addDiscreteEntity(2)
        gmsh.model.mesh.addNodes(2, first, tags, pts.ravel())
        gmsh.model.mesh.addElementsByType(first, 2, [], (tris + 1).ravel())
        # label boundaries become curves, so that no remeshed patch mixes two labels
        ed, t0, t1 = su.edge_adjacency(tris)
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
        outer = surf_shell[next(s for s, lab in surf_label.items() if lab == CORTEX)]
        shells = [outer] + sorted(set(surf_shell.values()) - {outer})
        loops = [geo.addSurfaceLoop([s for s in surf_shell if surf_shell[s] == k]) for k in shells]
        vol = geo.addVolume(loops + [geo.addSurfaceLoop(sphere)])
        geo.synchronize()
        for lab in (CORTEX, VENTRICLE, MIDLINE):
            ss = [s for s in surf_label if surf_label[s] == lab]
            if ss:
                gmsh.model.addPhysicalGroup(2, ss, lab, name=BOUNDARY_NAMES[lab])
        gmsh.model.addPhysicalGroup(2, sphere, CATHETER, name=BOUNDARY_NAMES[CATHETER])
        gmsh.model.addPhysicalGroup(3, [vol], REGION_TISSUE, name="tissue")
        grow = meshing.size_field(gmsh, tuple(sphere), h_catheter, h_far, grading, near_surface=True)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        gmsh.option.setNumber("Mesh.OptimizeNetgen", 1)
        gmsh.model.mesh.generate(3)
        rep = meshing.checked_report(gmsh, 3, catheter, catheter_radius, h_catheter, grow, min_quality)
        meshing.write_msh(gmsh, out)
    return rep


def build_hemisphere(vol: mk.LabelVolume, out: Path, opts: dict) -> dict:
    """The hemisphere scene from a label volume: surface, checks, mesh. Returns the report."""
    cat = meshing.catheter_position(opts, 3)
    tissue = opts["tissue_labels"]
    xm = opts["midline_x"]
    if xm is None:
        ijk = np.argwhere(np.isin(vol.labels, tissue))
        xm = float(mk.voxel_to_world(vol.affine, ijk)[:, 0].mean()) if len(ijk) else 0.0
    sign = 1.0 if opts["side"] == "left" else -1.0
    if sign * (cat[0] - xm) > -(opts["catheter_radius"] + opts["catheter_clearance"]):
        raise InputError(f"catheter x = {cat[0]:.4g} m is not on the {opts['side']} side of the "
                         f"midline x = {xm:.4g} m (with radius + clearance to spare)")
    meshing.check_catheter_label(vol, cat, tissue)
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
