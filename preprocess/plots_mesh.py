"""Pictures of the solver meshes and of the per-vertex fields on them (matplotlib, Agg).

    python -m preprocess.plots_mesh MESH.mesh OUT.png
        mesh with its labelled boundaries (colour per label, legend) and a zoom on the
        catheter; for a 3-D mesh: boundary faces seen from the midline side and from above,
        and the tetrahedra cut by the axial plane through the catheter (full and zoom).
    python -m preprocess.plots_mesh MESH.mesh OUT.png --fields PREFIX
        FA, A_xx, A_xy and the vascular marker of PREFIX-{fa,A,vascular}.txt (fields.py) on
        the mesh (2-D), or on the axial cut through the catheter (3-D).

The catheter is found from the mesh itself (its catheter boundary, preprocess/labels.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from preprocess.atomic import atomic_path
from preprocess.labels import BOUNDARY_NAMES, CATHETER, CORTEX, MIDLINE, VENTRICLE
from preprocess.mask import InputError

COLOURS = {CORTEX: "tab:blue", VENTRICLE: "tab:orange", CATHETER: "tab:red", MIDLINE: "tab:green"}


# --- layer 1: geometry for pictures ----------------------------------------------------------------

def catheter_of(points: np.ndarray, bcells: np.ndarray, blabels: np.ndarray):
    """Centre (dim,) and mean radius [m] of the catheter's boundary facets."""
    v = np.unique(bcells[blabels == CATHETER])
    if len(v) == 0:
        raise InputError(f"the mesh has no catheter boundary (label {CATHETER})")
    c = points[v].mean(axis=0)
    return c, float(np.linalg.norm(points[v] - c, axis=1).mean())


def plane_section(points: np.ndarray, tets: np.ndarray, z: float, values=None):
    """Cut tetrahedra by the plane z: -> (polygons [(k, 2) x-y], per-polygon mean value or None).

    values (N,) per vertex are interpolated linearly along the cut edges.
    """
    s = points[tets, 2] - z                                           # (T, 4)
    cut = np.any(s < 0, axis=1) & np.any(s >= 0, axis=1)
    polys, vals = [], []
    pairs = [(a, b) for a in range(4) for b in range(a + 1, 4)]
    for t, st in zip(tets[cut], s[cut]):
        pts, vv = [], []
        for a, b in pairs:
            if (st[a] < 0) != (st[b] < 0):
                w = st[a] / (st[a] - st[b])
                pts.append(points[t[a], :2] + w * (points[t[b], :2] - points[t[a], :2]))
                if values is not None:
                    vv.append(values[t[a]] + w * (values[t[b]] - values[t[a]]))
        p = np.array(pts)
        c = p.mean(axis=0)
        order = np.argsort(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))
        polys.append(p[order])
        vals.append(np.mean(vv) if values is not None else 0.0)
    return polys, (np.array(vals) if values is not None else None)


# --- layer 2: pictures ---------------------------------------------------------------------------

def _boundary_lines(ax, points, bcells, blabels, lw=1.6, legend=True):
    from matplotlib.collections import LineCollection

    for lab, colour in COLOURS.items():
        name = BOUNDARY_NAMES[lab]
        sel = blabels == lab
        if np.any(sel):
            seg = points[bcells[sel]][:, :, :2] * 1e3
            ax.add_collection(LineCollection(seg, colors=colour, linewidths=lw,
                                             label=f"{name} = {lab} ({int(sel.sum())} edges)"))
    if legend:
        ax.legend(loc="lower left", fontsize=7, framealpha=0.9)


def _zoom(ax, c, half):
    ax.set_xlim((c[0] - half) * 1e3, (c[0] + half) * 1e3)
    ax.set_ylim((c[1] - half) * 1e3, (c[1] + half) * 1e3)


def figure_mesh_2d(points, tris, edges, elabels, title):
    import matplotlib.pyplot as plt

    c, r = catheter_of(points, edges, elabels)
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.2))
    for k, ax in enumerate(axes):
        ax.triplot(points[:, 0] * 1e3, points[:, 1] * 1e3, tris, color="0.55", lw=0.25)
        _boundary_lines(ax, points, edges, elabels, lw=1.6 if k == 0 else 2.5, legend=k == 0)
        ax.set_aspect("equal")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
    axes[0].set_title(f"{title}: {len(points)} vertices, {len(tris)} triangles")
    _zoom(axes[1], c, 12 * r)
    axes[1].set_title(f"near the catheter (r = {r * 1e3:.2f} mm at ({c[0] * 1e3:.1f}, {c[1] * 1e3:.1f}) mm)")
    fig.tight_layout()
    return fig


def figure_mesh_3d(points, tets, tris, tlabels, title):
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    c, r = catheter_of(points, tris, tlabels)
    fig, axes = plt.subplots(2, 2, figsize=(13, 12))
    cen = points[tris].mean(axis=1)
    # boundary faces projected, painter's order along the view direction
    mid = tlabels == MIDLINE
    # the viewer of the first panel stands on the midline side (or at -x without a midline)
    toward = 1.0 if not np.any(mid) or cen[mid, 0].mean() < cen[:, 0].mean() else -1.0
    views = ((1, 2, -toward * cen[:, 0], "seen along x from the midline side"),
             (0, 1, cen[:, 2], "seen from above (+z)"))
    for ax, (u, v, depth, name) in zip(axes[0], views):
        order = np.argsort(depth)
        cols = [COLOURS.get(int(l), "0.5") for l in tlabels[order]]
        polys = points[tris[order]][:, :, [u, v]] * 1e3
        ax.add_collection(PolyCollection(polys, facecolors=cols, edgecolors="k", linewidths=0.1, alpha=0.9))
        ax.autoscale()
        ax.set_aspect("equal")
        ax.set_xlabel("xyz"[u] + " [mm]")
        ax.set_ylabel("xyz"[v] + " [mm]")
        ax.set_title(f"boundary faces {name}")
    from matplotlib.patches import Patch
    handles = [Patch(color=col, label=f"{BOUNDARY_NAMES[lab]} = {lab} ({int(np.sum(tlabels == lab))} faces)")
               for lab, col in COLOURS.items() if np.any(tlabels == lab)]
    axes[0, 0].legend(handles=handles, loc="lower left", fontsize=8)
    polys, _ = plane_section(points, tets, c[2])
    for k, ax in enumerate(axes[1]):
        ax.add_collection(PolyCollection([p * 1e3 for p in polys], facecolors="0.92", edgecolors="0.3",
                                         linewidths=0.2))
        ax.autoscale()
        ax.set_aspect("equal")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
    axes[1, 0].set_title(f"tetrahedra cut by z = {c[2] * 1e3:.1f} mm (catheter height)")
    _zoom(axes[1, 1], c, 12 * r)
    axes[1, 1].set_title(f"cut near the catheter (sphere r = {r * 1e3:.2f} mm)")
    fig.suptitle(f"{title}: {len(points)} vertices, {len(tets)} tetrahedra, {len(tris)} boundary triangles")
    fig.tight_layout()
    return fig


def figure_fields(points, dim, cells, bcells, blabels, fields: dict, title):
    """2x2 panels of the per-vertex fields (name -> (N,) values)."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    c, r = catheter_of(points, bcells, blabels)
    fig, axes = plt.subplots(2, 2, figsize=(13, 11) if dim == 2 else (10, 11))
    for ax, (name, vals) in zip(axes.ravel(), fields.items()):
        cmap = "RdBu_r" if "xy" in name else "viridis"
        lim = float(np.abs(vals).max()) if "xy" in name else None
        if dim == 2:
            im = ax.tripcolor(points[:, 0] * 1e3, points[:, 1] * 1e3, cells, vals, shading="gouraud",
                              cmap=cmap, vmin=-lim if lim else None, vmax=lim)
            _boundary_lines(ax, points, bcells, blabels, lw=0.8, legend=False)
            ax.set_title(name)
        else:
            polys, pv = plane_section(points, cells, c[2], vals)
            pc = PolyCollection([p * 1e3 for p in polys], array=pv, cmap=cmap, edgecolors="none")
            if lim:
                pc.set_clim(-lim, lim)
            im = ax.add_collection(pc)
            ax.autoscale()
            ax.set_title(f"{name} on the cut z = {c[2] * 1e3:.1f} mm")
        ax.plot(c[0] * 1e3, c[1] * 1e3, "r+", ms=12, mew=2)
        ax.set_aspect("equal")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle(f"{title}: per-vertex fields (red +: catheter)")
    fig.tight_layout()
    return fig


def save_figure(fig, out, dpi: int = 110) -> None:
    """Save a matplotlib figure atomically (preprocess/atomic.py), the format by out's suffix,
    and close it; a failed write (a full disk) leaves the previous file. Used by every
    picture of preprocess/ and postprocess/."""
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)


# --- layer 3: command line ---------------------------------------------------------------------------

def main(argv=None) -> int:
    import matplotlib
    matplotlib.use("Agg")
    from preprocess.convert import read_medit
    from preprocess.fields import read_freefem_array

    ap = argparse.ArgumentParser(prog="python -m preprocess.plots_mesh",
                                 description="Pictures of a solver mesh (.mesh) and of its per-vertex fields.")
    ap.add_argument("mesh", help="medit mesh (.mesh) from preprocess.convert")
    ap.add_argument("out", help="output picture (.png)")
    ap.add_argument("--fields", help="prefix of the field files of preprocess.fields "
                                     "(default: none, draw the mesh)")
    args = ap.parse_args(argv)
    mpath, out = Path(args.mesh), Path(args.out)
    blame = mpath
    try:
        pts, cells = read_medit(mpath)
        dim = 3 if "tetra" in cells else 2
        region, boundary = ("tetra", "triangle") if dim == 3 else ("triangle", "line")
        if region not in cells or boundary not in cells:
            raise InputError(f"needs {region} and {boundary} cells", mpath)
        if dim == 2:
            pts = pts[:, :2]
        (rc, _), (bc, bl) = cells[region], cells[boundary]
        title = mpath.stem
        if args.fields is None:
            fig = (figure_mesh_2d(pts, rc, bc, bl, title) if dim == 2
                   else figure_mesh_3d(pts, rc, bc, bl, title))
        else:
            n = len(pts)
            ncomp = 3 if dim == 2 else 6
            blame = f"{args.fields}-A.txt"
            A = read_freefem_array(Path(blame))
            fa = read_freefem_array(Path(f"{args.fields}-fa.txt"))
            vas = read_freefem_array(Path(f"{args.fields}-vascular.txt"))
            if len(A) != ncomp * n or len(fa) != n or len(vas) != n:
                raise InputError(f"field sizes {len(A)}, {len(fa)}, {len(vas)} do not fit {n} "
                                 f"vertices ({ncomp} tensor components)", args.fields)
            A = A.reshape(n, ncomp)
            fields = {"FA": fa, "A_xx": A[:, 0], "A_xy": A[:, 1], "vascular marker": vas}
            fig = figure_fields(pts, dim, rc, bc, bl, fields, title)
        save_figure(fig, out)
    except InputError as exc:
        print(f"error: {exc.path or blame}: {exc.message}", file=sys.stderr)
        return 2
    except OSError as exc:              # the picture could not be written (a full disk)
        print(f"error: {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
