"""Figures of CED runs (matplotlib, no GUI), after the paper's Figs. 5-7.

  concentration RUN OUT.png   c/c0 [%] around the catheter at the snapshots (Fig. 5); a 3-D
                              run is cut by the horizontal plane through the catheter
  fields RUN OUT.png          nI and pI maps during the infusion (Fig. 6)
  study OUT.png RUN...        pI at the catheter, max |u| and |u| at the catheter wall over
                              time for several runs (Fig. 7); --paper marks the paper's values
  compare RUN_A RUN_B OUT.png difference of c/c0 between two runs and their V_d over time
                              (isotropic against DTI-anisotropic tissue)

Usage: python -m postprocess.figures concentration results/brain-slice-2d build/fig5.png
"""
import argparse
import os
import sys

import numpy as np

from postprocess.results import (ResultError, accepted_steps, boundary_center, parameter,
                                 read_snapshot, read_table, snapshots)
from preprocess.labels import CATHETER
from preprocess.plots_mesh import save_figure


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plane_section(points, tets, values, axis=2, level=0.0):
    """Cut a tetrahedral P1 field by the plane x[axis] = level.

    points (N, 3), tets (M, 4), values (N,) -> (xy (K, 2) in-plane coordinates, triangles
    (T, 3) into xy, values (K,)): the exact section of the P1 field, as triangles.
    """
    s = points[tets, axis] - level                       # (M, 4) signed distances
    cut = (s.min(axis=1) < 0) & (s.max(axis=1) > 0)
    tets, s = tets[cut], s[cut]
    keep = [i for i in range(3) if i != axis]
    xy, vals, tris = [], [], []
    edges = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    pts_per_tet = [[] for _ in range(len(tets))]
    for a, b in edges:
        crossing = (s[:, a] * s[:, b]) < 0
        idx = np.nonzero(crossing)[0]
        w = s[idx, a] / (s[idx, a] - s[idx, b])
        pa, pb = points[tets[idx, a]], points[tets[idx, b]]
        p = pa + w[:, None] * (pb - pa)
        v = values[tets[idx, a]] + w * (values[tets[idx, b]] - values[tets[idx, a]])
        for k, j in enumerate(idx):
            pts_per_tet[j].append((p[k, keep], v[k]))
    for polygon in pts_per_tet:
        if len(polygon) < 3:
            continue
        p = np.array([q for q, _ in polygon]); v = np.array([w for _, w in polygon])
        order = np.argsort(np.arctan2(*(p - p.mean(axis=0)).T[::-1]))
        base = len(xy)
        xy.extend(p[order]); vals.extend(v[order])
        for k in range(1, len(polygon) - 1):
            tris.append((base, base + k, base + k + 1))
    if not tris:
        raise ResultError(f"the plane x[{axis}] = {level} does not cut the mesh")
    return np.array(xy), np.array(tris), np.array(vals)


def planar_field(snap, name, level=None):
    """(xy, triangles, values) of a point field in the slice plane (2-D) or the horizontal
    plane z = level through a 3-D mesh; vector fields give their magnitude."""
    values = snap.fields[name]
    if values.ndim == 2:
        values = np.linalg.norm(values, axis=1)
    if snap.dim == 2:
        return snap.points, snap.cells, values
    return plane_section(snap.points, snap.cells, values, axis=2, level=level)


def _roi(ax, center, half):
    ax.set_xlim(1e3 * (center[0] - half), 1e3 * (center[0] + half))
    ax.set_ylim(1e3 * (center[1] - half), 1e3 * (center[1] + half))
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]"); ax.set_ylabel("y [mm]")


def auto_roi(xy, values, center, threshold, minimum=0.01, margin=1.25):
    """Half width [m] of a square view around center holding where values >= threshold."""
    inside = values >= threshold
    if not inside.any():
        return minimum
    return max(minimum, margin * np.abs(xy[inside] - center[:2]).max())


def figure_concentration(run_dir, out, roi_mm=None, max_panels=6):
    plt = _pyplot()
    c0 = parameter(run_dir, "c0")
    snaps = [s for s in snapshots(run_dir) if s[0] > 0][-max_panels:]
    if not snaps:
        raise ResultError(f"{run_dir}: no snapshot after t = 0")
    if roi_mm is None:   # the region the drug reached (c >= 5 % c0) at the last snapshot
        last = read_snapshot(snaps[-1][1])
        center = boundary_center(last, CATHETER)
        xy, _, c = planar_field(last, "c", level=center[-1])
        half = auto_roi(xy, c, center, 0.05 * c0)
    else:
        half = roi_mm * 1e-3
    ncol = min(3, len(snaps))
    nrow = (len(snaps) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol + 1.2, 4.0 * nrow), squeeze=False, constrained_layout=True)
    for ax in axes.ravel()[len(snaps):]:
        ax.set_axis_off()
    image = None
    for ax, (t, path) in zip(axes.ravel(), snaps):
        snap = read_snapshot(path)
        center = boundary_center(snap, CATHETER)
        xy, tri, c = planar_field(snap, "c", level=center[-1])
        image = ax.tripcolor(1e3 * xy[:, 0], 1e3 * xy[:, 1], tri, 100 * c / c0, shading="gouraud",
                             vmin=0, vmax=100, cmap="viridis")
        ax.tricontour(1e3 * xy[:, 0], 1e3 * xy[:, 1], tri, 100 * c / c0, levels=[10, 50],
                      colors=["w", "k"], linewidths=0.8)
        _roi(ax, center, half)
        ax.set_title(f"t = {t / 3600:.3g} h")
    fig.colorbar(image, ax=axes.ravel().tolist(), label="c / c0 [%]  (lines: 10 %, 50 %)")
    fig.suptitle(f"drug concentration around the catheter: {os.path.basename(os.path.normpath(run_dir))}")
    save_figure(fig, out)


def figure_fields(run_dir, out, roi_mm=30.0):
    plt = _pyplot()
    snaps = [s for s in snapshots(run_dir) if s[0] > 0]
    picks = [snaps[0], snaps[-1]] if len(snaps) > 1 else snaps
    fig, axes = plt.subplots(len(picks), 2, figsize=(9, 4 * len(picks)), squeeze=False)
    for row, (t, path) in zip(axes, picks):
        snap = read_snapshot(path)
        center = boundary_center(snap, CATHETER)
        for ax, name, label, cmap in ((row[0], "nI", "nI [-]", "magma"), (row[1], "pI", "pI [Pa]", "plasma")):
            if name not in snap.fields:
                ax.set_axis_off(); ax.set_title(f"{name}: not simulated"); continue
            xy, tri, v = planar_field(snap, name, level=center[-1])
            v = np.where(np.abs(v) < 1e-30, 0.0, v)    # print exact zeros, not 1e-49
            im = ax.tripcolor(1e3 * xy[:, 0], 1e3 * xy[:, 1], tri, v, shading="gouraud", cmap=cmap)
            fig.colorbar(im, ax=ax, label=label)
            _roi(ax, center, roi_mm * 1e-3)
            ax.set_title(f"{name} at t = {t / 3600:.3g} h (range {v.min():.4g} .. {v.max():.4g})", fontsize=9)
    fig.tight_layout()
    save_figure(fig, out)


# Ehlers & Wagner 2012, read off their figures by eye (approximate): at 48 h of infusion,
# pI at the catheter [Pa] and |u| [m] per KI [m/s] (Fig. 7; at KI = 1e-7 only the pressure,
# about 80 N/m^2 in Fig. 6); the paper's curves at 1e-8 and 1e-7 lie well below those at 1e-9
PAPER_TIME_H = 48.0
PAPER_FIG7 = {1e-9: {"pI": 4e3, "u": 1e-3, "figure": 7}, 1e-7: {"pI": 80.0, "figure": 6}}
PAPER_LABEL = "paper (read off Fig. 7, approximate)"


def paper_values(ki):
    """The paper's approximate pI [Pa] and |u| [m] at 48 h for KI [m/s] (absent: {})."""
    return next((v for k, v in PAPER_FIG7.items() if abs(ki - k) <= 1e-6 * k), {})


def figure_study(out, run_dirs, labels=None, t_max_h=48.0, paper=False):
    """pI at the catheter, max |u| (steps.tsv, every step) and |u| at the catheter wall
    (norms.tsv, the snapshots) over time; paper=True marks the paper's values at 48 h."""
    plt = _pyplot()
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.4))
    for k, run_dir in enumerate(run_dirs):
        steps = accepted_steps(run_dir)
        t = steps["t"] / 3600.0
        # from the first real step on (the instantaneous start step is a t = 0+ state)
        sel = (t <= t_max_h * (1 + 1e-9)) & (steps["t"] >= 1.0)
        label = labels[k] if labels else os.path.basename(os.path.normpath(run_dir))
        line, = ax[0].plot(t[sel], steps["pIInfusion"][sel], label=label)
        ax[1].plot(t[sel], 1e3 * steps["uMax"][sel], color=line.get_color(), label=label)
        norms = read_table(os.path.join(run_dir, "norms.tsv"))
        if "uCatheter" in norms:
            at = (norms["t"] > 0) & (norms["t"] <= 3600 * t_max_h * (1 + 1e-9))
            ax[2].plot(norms["t"][at] / 3600, 1e3 * norms["uCatheter"][at], "o-", color=line.get_color(), label=label)
    if paper:
        for ki, values in PAPER_FIG7.items():
            for a, key, scale in ((ax[0], "pI", 1.0), (ax[1], "u", 1e3), (ax[2], "u", 1e3)):
                if key in values:
                    a.plot([PAPER_TIME_H], [scale * values[key]], "k*", markersize=12, linestyle="none")
                    a.annotate(f"KI={ki:.0e} (Fig. {values['figure']})".replace("e-0", "e-"), (PAPER_TIME_H, scale * values[key]), textcoords="offset points",
                               xytext=(-52, 4), fontsize=8)
        for a in ax:
            a.plot([], [], "k*", markersize=12, linestyle="none", label=PAPER_LABEL)
    ax[0].set(xlabel="time [h]", ylabel="pI at the catheter [Pa]", yscale="log",
              title="infusion pressure")
    ax[1].set(xlabel="time [h]", ylabel="max |u| [mm]", yscale="log", title="largest displacement")
    ax[2].set(xlabel="time [h]", ylabel="|u| at the catheter wall [mm]", yscale="log",
              title="displacement of the catheter wall (snapshots)")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    # one legend under the panels: inside, it would hide the paper's points at 48 h
    handles, names = ax[0].get_legend_handles_labels()
    rows = 1 + (len(names) - 1) // 4
    fig.legend(handles, names, loc="lower center", ncol=4, fontsize=8,
               title="interstitial permeability" if labels else None, title_fontsize=8)
    fig.tight_layout(rect=(0, 0.06 + 0.05 * rows, 1, 1))
    save_figure(fig, out)


def figure_compare(run_a, run_b, out, time=None, roi_mm=None, labels=("A", "B")):
    """c/c0 of two runs on one mesh at one time, their difference, and V_d of both over time."""
    plt = _pyplot()
    c0 = parameter(run_a, "c0")
    snaps_a, snaps_b = snapshots(run_a), snapshots(run_b)
    t, path_a = snaps_a[-1] if time is None else min(snaps_a, key=lambda s: abs(s[0] - time))
    path_b = min(snaps_b, key=lambda s: abs(s[0] - t))[1]
    a, b = read_snapshot(path_a), read_snapshot(path_b)
    if a.points.shape != b.points.shape or np.abs(a.points - b.points).max() > 1e-12:
        raise ResultError("the two runs are not on the same mesh")
    center = boundary_center(a, CATHETER)
    xy, tri, ca = planar_field(a, "c", level=center[-1])
    _, _, cb = planar_field(b, "c", level=center[-1])
    # the view holds where either run has c >= 5 % c0
    half = roi_mm * 1e-3 if roi_mm else auto_roi(xy, np.maximum(ca, cb), center, 0.05 * c0)
    fig, ax = plt.subplots(1, 4, figsize=(19, 4.6), constrained_layout=True,
                           gridspec_kw={"width_ratios": [1, 1, 1, 0.9]})
    for axis, c, name in ((ax[0], ca, labels[0]), (ax[1], cb, labels[1])):
        im = axis.tripcolor(1e3 * xy[:, 0], 1e3 * xy[:, 1], tri, 100 * c / c0, shading="gouraud",
                            vmin=0, vmax=100, cmap="viridis")
        axis.tricontour(1e3 * xy[:, 0], 1e3 * xy[:, 1], tri, 100 * c / c0, levels=[10, 50], colors=["w", "k"], linewidths=0.8)
        _roi(axis, center, half)
        axis.set_title(f"{name}: c/c0 [%] at t = {t / 3600:.3g} h")
    fig.colorbar(im, ax=ax[:2].tolist(), label="c / c0 [%]  (lines: 10 %, 50 %)")
    diff = 100 * (ca - cb) / c0
    lim = max(abs(diff).max(), 1e-12)
    im = ax[2].tripcolor(1e3 * xy[:, 0], 1e3 * xy[:, 1], tri, diff, shading="gouraud", cmap="RdBu_r", vmin=-lim, vmax=lim)
    fig.colorbar(im, ax=ax[2], label=f"({labels[0]} - {labels[1]}) c/c0 [%]")
    _roi(ax[2], center, half)
    ax[2].set_title("difference")
    for run, name, color in ((run_a, labels[0], "C0"), (run_b, labels[1], "C1")):
        n = read_table(os.path.join(run, "norms.tsv"))
        ax[3].plot(n["t"] / 3600, 1e6 * n["Vd10"], color=color, label=f"{name}: V_d (c >= 10 % c0)")
        ax[3].plot(n["t"] / 3600, 1e6 * n["Vd50"], "--", color=color, label=f"{name}: V_d (c >= 50 % c0)")
    dim = 2 if a.points.shape[1] == 2 or np.ptp(a.points[:, 2]) == 0 else 3
    ax[3].set_xlabel("t [h]")
    ax[3].set_ylabel("distribution volume [mm^2 per mm of slice]" if dim == 2 else "distribution volume [mm^3]")
    ax[3].grid(alpha=0.3)
    ax[3].legend(fontsize=8)
    ax[3].set_title("distribution volumes")
    save_figure(fig, out)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="figure", required=True)
    p = sub.add_parser("concentration", help="c/c0 around the catheter at the snapshots (Fig. 5)")
    p.add_argument("run_dir"); p.add_argument("out")
    p.add_argument("--roi-mm", type=float, help="half width of the view [mm] (default: where c >= 5 %% c0 at the end)")
    p = sub.add_parser("fields", help="nI and pI maps (Fig. 6)")
    p.add_argument("run_dir"); p.add_argument("out")
    p.add_argument("--roi-mm", type=float, default=30.0, help="half width of the view [mm] (default 30)")
    p = sub.add_parser("study", help="pI at the catheter and max |u| over time (Fig. 7)")
    p.add_argument("out"); p.add_argument("run_dirs", nargs="+")
    p.add_argument("--labels", nargs="+", help="legend labels (default: folder names)")
    p.add_argument("--t-max-h", type=float, default=48.0, help="end of the time axis [h] (default 48)")
    p.add_argument("--paper", action="store_true", help="mark the paper's approximate values at 48 h (Figs. 6, 7)")
    p = sub.add_parser("compare", help="difference of c/c0 between two runs on one mesh")
    p.add_argument("run_a"); p.add_argument("run_b"); p.add_argument("out")
    p.add_argument("--time", type=float, help="snapshot time [s] (default: the last)")
    p.add_argument("--labels", nargs=2, default=("A", "B"), help="names of the two runs")
    p.add_argument("--roi-mm", type=float, help="half width of the view [mm] (default: where c >= 5 %% c0)")
    args = parser.parse_args(argv)
    try:
        if args.figure == "concentration":
            figure_concentration(args.run_dir, args.out, args.roi_mm)
        elif args.figure == "fields":
            figure_fields(args.run_dir, args.out, args.roi_mm)
        elif args.figure == "study":
            figure_study(args.out, args.run_dirs, args.labels, args.t_max_h, args.paper)
        else:
            figure_compare(args.run_a, args.run_b, args.out, args.time, args.roi_mm, tuple(args.labels))
    except (ResultError, KeyError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
