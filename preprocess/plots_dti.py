"""Pictures of a DTI volume on an axial slice, like Fig. 3 of Ehlers & Wagner.

    python -m preprocess.plots_dti VOLUME --labels L --vessels V --slice-z Z --out DIR
           [--catheter X Y] [--Dbar 1e-11] [--glyph-step 2]

writes into DIR:
  glyphs.png         tensor glyphs: ellipses of the in-plane 2x2 block (Dxx, Dxy, Dyy) of
                     each voxel's world tensor, coloured by its principal direction
                     (|e1|: red left-right, green anterior-posterior, blue superior-inferior),
                     over the FA map;
  dec-fa.png         direction-encoded colour FA map, RGB = |e1| * FA;
  dd-components.png  the six components of the calibrated drug diffusion tensor
                     DD = Dbar A [m^2/s] (calibrate.py);
  vessels.png        tissue labels, vascular (grey) / non-vascular (black) areas on the slice,
                     and a projection of the vascular mask along z.
The slice is the world plane z = Z [m], sampled from the voxel grid by nearest neighbour
on a grid of the smallest voxel size, so oblique volumes are drawn correctly too. Images
show x (right) to the right and y (anterior) up.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from preprocess import calibrate, dti, nifti, nrrd
from preprocess.labels import BACKGROUND, CSF, GREY_MATTER, TISSUE_NAMES, WHITE_MATTER
from preprocess.plots_mesh import save_figure

LABEL_COLOURS = {BACKGROUND: (1.0, 1.0, 1.0), GREY_MATTER: (0.62, 0.62, 0.62),
                 WHITE_MATTER: (0.93, 0.90, 0.82), CSF: (0.35, 0.60, 0.95)}
FIGURES = ("glyphs.png", "dec-fa.png", "dd-components.png", "vessels.png")


# --- layer 1: pure functions ---------------------------------------------------------------------

def plane_indices(shape, affine, z: float, spacing: float | None = None):
    """Nearest voxel of each point of the world plane z = const.

    shape (3,), affine (4, 4) voxel -> world [m], z [m], spacing [m] (default: smallest
    voxel size). Returns (xs (nx,), ys (ny,) [m], ijk (nx, ny, 3) int, inside (nx, ny) bool).
    """
    A = np.asarray(affine, dtype=float)
    h = spacing or float(dti.voxel_sizes(A).min())
    n = np.asarray(shape)
    corners = np.array([[i, j, k, 1.0] for i in (0, n[0] - 1) for j in (0, n[1] - 1)
                        for k in (0, n[2] - 1)]) @ A.T
    lo, hi = corners[:, :2].min(0), corners[:, :2].max(0)
    xs = np.arange(lo[0], hi[0] + 0.5 * h, h)
    ys = np.arange(lo[1], hi[1] + 0.5 * h, h)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.stack([X, Y, np.full_like(X, z), np.ones_like(X)], -1)
    ijk = np.rint(P @ np.linalg.inv(A).T)[..., :3].astype(int)
    inside = np.all((ijk >= 0) & (ijk < n), axis=-1)
    return xs, ys, np.where(inside[..., None], ijk, 0), inside


def take(volume: np.ndarray, ijk: np.ndarray, inside: np.ndarray, fill=np.nan):
    """volume (X, Y, Z, ...) at plane indices -> (nx, ny, ...), ``fill`` outside the grid."""
    out = volume[ijk[..., 0], ijk[..., 1], ijk[..., 2]]
    if np.issubdtype(out.dtype, np.floating):
        out = out.copy()
        out[~inside] = fill
    return out


def in_plane_ellipses(T: np.ndarray):
    """(N, 3, 3) world tensors -> (widths, heights (N,), angles (N,) [deg]) of the in-plane
    (x, y) block's ellipses, relative to each tensor's largest eigenvalue.

    So a fibre running through the slice draws a small circle, one in the slice a long thin
    ellipse of width 1, as a 3-D ellipsoid seen from above would.
    """
    T = np.asarray(T, dtype=np.float64)
    w, v = np.linalg.eigh(T[:, :2, :2])               # ascending
    w = np.maximum(w, 0.0)
    top = np.maximum(np.linalg.eigvalsh(T)[:, -1], 1e-30)
    ang = np.degrees(np.arctan2(v[:, 1, 1], v[:, 0, 1]))
    return w[:, 1] / top, w[:, 0] / top, ang


def direction_colours(e1: np.ndarray, weight=None) -> np.ndarray:
    """(..., 3) unit vectors -> RGB (..., 3) = |e1| (times weight (...), if given), in [0, 1]."""
    rgb = np.abs(np.nan_to_num(e1))
    if weight is not None:
        rgb = rgb * np.clip(np.nan_to_num(weight), 0, 1)[..., None]
    return np.clip(rgb, 0.0, 1.0)


# --- layer 2: pictures -----------------------------------------------------------------------------

def _load_scalar(path, shape, affine):
    path = Path(path)
    if not path.exists():
        raise dti.DtiError(path, "no such file")
    if path.name.lower().endswith((".nrrd", ".nhdr")):
        img = nrrd.read_nrrd(path)
    else:
        img = nifti.read_nifti(path)
    data = np.asarray(img.data)
    if data.shape != tuple(shape):
        raise dti.DtiError(path, f"shape {data.shape} differs from the tensor volume's {tuple(shape)}")
    if not np.allclose(img.affine, affine, rtol=0, atol=1e-6):
        raise dti.DtiError(path, "grid (affine) differs from the tensor volume's")
    return data


def make_figures(vol, labels, vessels, z: float, outdir, *, catheter=None, Dbar=1e-11,
                 glyph_step: int = 2) -> list:
    """Draw the four figures (see module docstring) into outdir; returns the paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection
    from matplotlib.colors import ListedColormap

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    mask = labels > 0 if labels is not None else None
    tt = calibrate.tissue_tensor_analysis(vol, mask)
    xs, ys, ijk, inside = plane_indices(vol.shape, vol.affine, z)
    mm = 1e3
    h = (xs[1] - xs[0]) * mm if len(xs) > 1 else 1.0
    ext = [xs[0] * mm - h / 2, xs[-1] * mm + h / 2, ys[0] * mm - h / 2, ys[-1] * mm + h / 2]
    valid = take(tt.valid, ijk, inside) & inside
    fa = take(tt.fa, ijk, inside)
    fa_img = np.where(valid, fa, np.nan)
    e1 = take(tt.evecs[..., :, 0], ijk, inside)
    D = take(vol.tensors, ijk, inside)
    lab = take(labels, ijk, inside) if labels is not None else None
    ves = take(vessels, ijk, inside) if vessels is not None else None
    written = []

    def finish(fig, ax_list, name, title):
        for ax in ax_list:
            ax.set_xlabel("x [mm]  (right \u2192)")
            ax.set_ylabel("y [mm]  (anterior \u2192)")
            if catheter is not None:
                ax.plot(catheter[0] * mm, catheter[1] * mm, marker="o", ms=6, mfc="none",
                        mec="magenta", mew=1.8)
        fig.suptitle(title)
        p = outdir / name
        save_figure(fig, p)
        written.append(p)

    zlabel = f"z = {z * mm:.1f} mm"
    # glyphs over FA
    fig, ax = plt.subplots(figsize=(8.5, 9.5), layout="constrained")
    # FA on a dimmed grey scale (black to 60 % grey) so that the coloured glyphs stand out,
    # with the colour bar still reading FA from 0 to 1
    grey = matplotlib.colors.LinearSegmentedColormap.from_list(
        "dimmed-grey", [(0, 0, 0), (0.6, 0.6, 0.6)]).with_extremes(bad="black")
    im = ax.imshow(fa_img.T, origin="lower", extent=ext, cmap=grey, vmin=0, vmax=1,
                   interpolation="nearest")
    sel = np.zeros_like(valid)
    sel[::glyph_step, ::glyph_step] = True
    sel &= valid
    if sel.any():
        wdt, hgt, ang = in_plane_ellipses(D[sel])
        size = 0.95 * glyph_step * h
        X, Y = np.meshgrid(xs * mm, ys * mm, indexing="ij")
        # low-FA glyphs fade to grey: the direction of a nearly isotropic tensor means little
        f = np.clip(fa[sel] / 0.5, 0.0, 1.0)[:, None]
        col = f * direction_colours(e1[sel]) + (1.0 - f) * 0.55
        ec = EllipseCollection(wdt * size, hgt * size, ang, units="xy",
                               offsets=np.column_stack([X[sel], Y[sel]]),
                               offset_transform=ax.transData, facecolors=col,
                               edgecolors="none", alpha=0.95)
        ax.add_collection(ec)
    fig.colorbar(im, ax=ax, shrink=0.6, label="FA (background)")
    finish(fig, [ax], "glyphs.png",
           f"Tensor glyphs: in-plane part / largest eigenvalue, colour |e1| (R=x G=y B=z), "
           f"over FA, {zlabel}")

    # direction-encoded colour FA
    fig, ax = plt.subplots(figsize=(8.5, 9.5), layout="constrained")
    rgb = direction_colours(e1, np.where(valid, fa, 0.0))
    ax.imshow(np.transpose(rgb, (1, 0, 2)), origin="lower", extent=ext, interpolation="nearest")
    finish(fig, [ax], "dec-fa.png",
           f"Direction-encoded FA: RGB = |e1| FA (red L-R, green A-P, blue S-I), {zlabel}")

    # calibrated DD components
    DD = take(calibrate.calibrate(tt.A, Dbar), ijk, inside)
    comps = [((0, 0), "DD11"), ((1, 1), "DD22"), ((2, 2), "DD33"),
             ((0, 1), "DD12"), ((0, 2), "DD13"), ((1, 2), "DD23")]
    fig, axes = plt.subplots(2, 3, figsize=(15, 11), layout="constrained")
    diag_max = float(np.nanmax(np.where(valid[..., None], np.stack([DD[..., i, i] for i in range(3)], -1), np.nan)))
    off = np.stack([DD[..., 0, 1], DD[..., 0, 2], DD[..., 1, 2]], -1)
    off_max = float(np.nanmax(np.abs(np.where(valid[..., None], off, np.nan)))) or Dbar
    for ax, ((i, j), name) in zip(axes.ravel(), comps):
        img = np.where(valid, DD[..., i, j], np.nan)
        if i == j:
            cm = plt.get_cmap("viridis").with_extremes(bad="black")
            kw = dict(vmin=0.0, vmax=diag_max)
        else:
            cm = plt.get_cmap("RdBu_r").with_extremes(bad="black")
            kw = dict(vmin=-off_max, vmax=off_max)
        im = ax.imshow(img.T, origin="lower", extent=ext, cmap=cm, interpolation="nearest", **kw)
        ax.set_title(f"{name} [m$^2$/s]")
        fig.colorbar(im, ax=ax, shrink=0.8, format="%.1e")
    finish(fig, list(axes.ravel()), "dd-components.png",
           f"Calibrated drug diffusion DD = Dbar A, Dbar = {Dbar:g} m$^2$/s "
           f"(grey matter and CSF isotropic), {zlabel}")

    # labels and vessels
    fig, axes = plt.subplots(1, 3, figsize=(19, 8.6), layout="constrained")
    if lab is not None:
        lab_cmap = ListedColormap([LABEL_COLOURS[k] for k in sorted(LABEL_COLOURS)])
        top = max(LABEL_COLOURS)
        axes[0].imshow(np.clip(lab, 0, top).T, origin="lower", extent=ext, cmap=lab_cmap,
                       vmin=-0.5, vmax=top + 0.5, interpolation="nearest")
        for k in sorted(LABEL_COLOURS):
            if k != BACKGROUND:
                axes[0].plot([], [], "s", color=LABEL_COLOURS[k], label=TISSUE_NAMES[k], ms=10)
        axes[0].legend(loc="lower right", fontsize=8)
    axes[0].set_title("tissue labels")
    if ves is not None:
        brain = lab > 0 if lab is not None else valid
        shown = np.where(brain, np.where(ves > 0, 0.55, 0.0), 1.0)
        axes[1].imshow(shown.T, origin="lower", extent=ext, cmap="gray", vmin=0, vmax=1,
                       interpolation="nearest")
        axes[1].set_title("vascular (grey) / non-vascular (black)")
        mip = np.max(vessels > 0, axis=2) if vessels.ndim == 3 else vessels
        gx, gy = [np.asarray(vol.affine)[a, a] * mm for a in (0, 1)]
        ox, oy = [np.asarray(vol.affine)[a, 3] * mm for a in (0, 1)]
        shell = np.max(labels > 0, axis=2) if labels is not None else np.ones_like(mip)
        axes[2].imshow(np.where(mip, 0.0, np.where(shell, 0.85, 1.0)).T, origin="lower",
                       cmap="gray", vmin=0, vmax=1, interpolation="nearest",
                       extent=[ox - gx / 2, ox + gx * (mip.shape[0] - 0.5),
                               oy - gy / 2, oy + gy * (mip.shape[1] - 0.5)])
        axes[2].set_title("vascular mask, projection along z")
    finish(fig, list(axes), "vessels.png", f"Tissue and vessels, {zlabel}")
    return written


# --- layer 3: command line -------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m preprocess.plots_dti",
                                 description="Fig. 3-like pictures of a DTI volume on an "
                                             "axial slice.")
    ap.add_argument("volume", help="tensor volume .nrrd/.nhdr/.nii/.nii.gz (no default)")
    ap.add_argument("--labels", help="label volume on the same grid, 0 = outside the brain "
                                     "(default: none, confidence only)")
    ap.add_argument("--vessels", help="vascular mask on the same grid (default: none)")
    ap.add_argument("--slice-z", type=float, required=True,
                    help="world z of the axial slice (required; m)")
    ap.add_argument("--out", required=True, help="output folder for the PNGs (required)")
    ap.add_argument("--catheter", type=float, nargs=2, metavar=("X", "Y"),
                    help="mark the catheter at world (x, y) (default: none; m)")
    ap.add_argument("--Dbar", type=float, default=1e-11,
                    help="reference drug diffusivity of the DD panels (default 1e-11 m^2/s)")
    ap.add_argument("--glyph-step", type=int, default=2,
                    help="draw a glyph every N voxels (default 2; voxels)")
    dti.add_unit_option(ap)
    args = ap.parse_args(argv)
    try:
        vol = dti.load_dti(args.volume, diffusivity_unit=args.diffusivity_unit)
        labels = _load_scalar(args.labels, vol.shape, vol.affine) if args.labels else None
        vessels = _load_scalar(args.vessels, vol.shape, vol.affine) if args.vessels else None
        files = make_figures(vol, labels, vessels, args.slice_z, args.out,
                             catheter=args.catheter, Dbar=args.Dbar, glyph_step=args.glyph_step)
    except (*dti.INPUT_ERRORS, OSError) as exc:
        print(f"error: {dti._one_line(exc)}", file=sys.stderr)
        return 2
    for f in files:
        print(f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
