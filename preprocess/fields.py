"""Per-vertex tissue fields for the solver: DTI tensors and the vascular marker on the mesh.

For every vertex of a medit .mesh (preprocess/convert.py) this module evaluates

- A = D / (trace D / 3), the normalized DTI tensor of preprocess/calibrate.py (dimensionless,
  trace 3, identity in grey matter, CSF and masked voxels). The solver forms DD = Dbar A and
  KI0 = Kbar A itself, so parameter studies do not rerun this step;
- the vascular marker in [0, 1], trilinear in the vessel mask (0/1);
- FA of A (for figures and output).

The tensors are interpolated log-Euclidean: L = log A per voxel (eigen-decomposition), L
trilinear at the vertex, A = exp L. Unlike component-wise interpolation this keeps every
tensor symmetric positive definite, reproduces a constant field and a voxel-centre value
exactly, and never swells the determinant between voxels. The interpolated tensor is then
scaled to trace 3 (the log-Euclidean mean of trace-3 tensors has trace <= 3), so A stays the
normalized tensor of calibrate.py at every vertex. Vertex positions go to voxel
indices through the inverse of the image affine (world metres, RAS, as preprocess/nrrd.py and
nifti.py define it). A 2-D mesh lies in the axial plane z = slice z.

File format (what FreeFEM's ``file << u[]`` writes and ``file >> u[]`` reads): the integer
count N on the first line, then N numbers written with ``%.17g``, whitespace separated
(five per line). Values follow the vertex order of the .mesh, which FreeFEM keeps, so
``{ ifstream f(name); f >> u[]; }`` fills a P1 field (a [P1, P1, P1] field for the
interleaved tensor) directly.

==========================  =========  ================================================
file                        N          values per vertex, in order
==========================  =========  ================================================
``<prefix>-A.txt``   2-D    3 nv       A_xx, A_xy, A_yy (in-plane block of world A)
``<prefix>-A.txt``   3-D    6 nv       A_xx, A_xy, A_xz, A_yy, A_yz, A_zz
``<prefix>-vascular.txt``   nv         vascular marker in [0, 1]
``<prefix>-fa.txt``         nv         fractional anisotropy of the full 3x3 A
==========================  =========  ================================================

A vertex outside the image, or farther than ``--outside-tolerance`` voxels (default 1) from
the brain (labels > 0), is an error naming how many and where, unless ``--outside
grey-matter`` gives it A = I and vascular 0. (A smoothed mesh boundary may leave the voxel
mask by a fraction of a voxel; those vertices are fine and interpolate as the others.)

CLI:
    python -m preprocess.fields DTI.nhdr MESH.mesh OUT_PREFIX --slice-z Z
        [--labels LABELS.nrrd] [--vessels VESSELS.nrrd] [--outside error|grey-matter]
        [--diffusivity-unit auto|m2/s|mm2/s|um2/ms|um2/s]   (see preprocess/dti.py)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from preprocess import mask as mk
from preprocess.atomic import write_text
from preprocess.labels import BACKGROUND
from preprocess.mask import InputError

COMPONENTS_2D = ((0, 0), (0, 1), (1, 1))
COMPONENTS_3D = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


# --- layer 1: pure functions ----------------------------------------------------------------------

def spd_log(A: np.ndarray) -> np.ndarray:
    """Matrix logarithm of SPD tensors (..., 3, 3) -> symmetric (..., 3, 3)."""
    w, V = np.linalg.eigh(A)
    if np.any(w <= 0):
        raise InputError(f"{int(np.count_nonzero(np.any(w <= 0, axis=-1)))} tensors are not "
                         "positive definite (log-Euclidean interpolation needs SPD)")
    return np.einsum("...ik,...k,...jk->...ij", V, np.log(w), V)


def spd_exp(L: np.ndarray) -> np.ndarray:
    """Matrix exponential of symmetric tensors (..., 3, 3) -> SPD (..., 3, 3)."""
    w, V = np.linalg.eigh(0.5 * (L + np.swapaxes(L, -1, -2)))
    return np.einsum("...ik,...k,...jk->...ij", V, np.exp(w), V)


def sym_to_vec6(M: np.ndarray) -> np.ndarray:
    """Symmetric (..., 3, 3) -> (..., 6) as (xx, xy, xz, yy, yz, zz)."""
    return np.stack([M[..., i, j] for i, j in COMPONENTS_3D], axis=-1)


def vec6_to_sym(v: np.ndarray) -> np.ndarray:
    """(..., 6) as (xx, xy, xz, yy, yz, zz) -> symmetric (..., 3, 3)."""
    M = np.empty(v.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(COMPONENTS_3D):
        M[..., i, j] = M[..., j, i] = v[..., k]
    return M


def log_euclidean_at(logA6: np.ndarray, ijk: np.ndarray) -> np.ndarray:
    """Log-Euclidean trilinear interpolation.

    logA6 (X, Y, Z, 6): per-voxel log A as (xx, xy, xz, yy, yz, zz); ijk (N, 3) continuous
    voxel indices (clamped to the grid) -> A (N, 3, 3) SPD.
    """
    idx, w, _ = mk.trilinear_stencil(logA6.shape[:3], ijk)
    vals = logA6[idx[..., 0], idx[..., 1], idx[..., 2]]          # (N, 8, 6)
    return spd_exp(vec6_to_sym(np.einsum("nc,ncq->nq", w, vals)))


def fractional_anisotropy(A: np.ndarray) -> np.ndarray:
    """FA (...) of symmetric tensors (..., 3, 3), in [0, 1]."""
    w = np.linalg.eigvalsh(A)
    m = w.mean(axis=-1, keepdims=True)
    num = np.sqrt(1.5 * np.sum((w - m) ** 2, axis=-1))
    den = np.sqrt(np.sum(w ** 2, axis=-1))
    return np.where(den > 0, num / np.maximum(den, 1e-300), 0.0)


def vertex_fields(A: np.ndarray, affine: np.ndarray, xyz: np.ndarray, *, brain=None,
                  brain_affine=None, vessels=None, vessels_affine=None, outside: str = "error"):
    """Fields at mesh vertices.

    A (X, Y, Z, 3, 3) normalized tensors on the DTI grid with affine (4, 4) [m]; xyz (N, 3)
    vertex positions [m]; brain (optional, 0/1 volume with brain_affine): a vertex whose
    trilinear brain weight is 0 is outside the brain; vessels (optional, 0/1 with
    vessels_affine): the vascular marker. outside: "error" raises InputError naming the
    outside vertices, "grey-matter" gives them A = I and vascular 0.

    Returns dict A (N, 3, 3), vascular (N,), fa (N,), outside (N,) bool.
    """
    if outside not in ("error", "grey-matter"):
        raise InputError(f"outside must be 'error' or 'grey-matter', not {outside!r}")
    xyz = np.asarray(xyz, dtype=float)
    ijk = mk.world_to_voxel(affine, xyz)
    _, _, in_image = mk.trilinear_stencil(A.shape[:3], ijk)
    out = ~in_image
    if brain is not None:
        bw = mk.sample_linear(np.asarray(brain, dtype=float),
                              mk.world_to_voxel(brain_affine if brain_affine is not None else affine, xyz))
        out |= bw <= 0
    if np.any(out) and outside == "error":
        first = "; ".join("(" + ", ".join(f"{v:.4g}" for v in p) + ")" for p in xyz[out][:3])
        n_img = int(np.count_nonzero(~in_image))
        raise InputError(f"{int(np.count_nonzero(out))} of {len(xyz)} mesh vertices lie outside "
                         f"the {'image' if n_img == np.count_nonzero(out) else 'image or the brain mask'}"
                         f", e.g. at {first} m; '--outside grey-matter' gives them A = I")
    logA6 = sym_to_vec6(spd_log(A))
    At = log_euclidean_at(logA6, ijk)
    At *= 3.0 / np.trace(At, axis1=1, axis2=2)[:, None, None]     # trace 3, as calibrate.py's A
    if vessels is not None:
        vas = np.clip(mk.sample_linear(np.asarray(vessels, dtype=float),
                                       mk.world_to_voxel(vessels_affine if vessels_affine is not None
                                                         else affine, xyz)), 0.0, 1.0)
    else:
        vas = np.zeros(len(xyz))
    At[out] = np.eye(3)
    vas[out] = 0.0
    return {"A": At, "vascular": vas, "fa": fractional_anisotropy(At), "outside": out}


def interleave(A: np.ndarray, dim: int) -> np.ndarray:
    """A (N, 3, 3) -> (N * 3,) (xx, xy, yy) for dim 2, or (N * 6,) (xx, xy, xz, yy, yz, zz)."""
    comps = COMPONENTS_2D if dim == 2 else COMPONENTS_3D
    return np.stack([A[:, i, j] for i, j in comps], axis=1).ravel()


def format_freefem_array(values: np.ndarray) -> str:
    """Text of a FreeFEM array file: N, then the N values (%.17g, five per line)."""
    v = np.asarray(values, dtype=float).ravel()
    lines = [str(len(v))]
    for k in range(0, len(v), 5):
        lines.append("\t" + "\t".join("%.17g" % x for x in v[k:k + 5]))
    return "\n".join(lines) + "\n"


def parse_freefem_array(text: str) -> np.ndarray:
    """Inverse of format_freefem_array (any whitespace): -> (N,) float. Checks the count."""
    tok = text.split()
    if not tok:
        raise ValueError("empty array file")
    n = int(tok[0])
    if len(tok) - 1 != n:
        raise ValueError(f"array file announces {n} values, holds {len(tok) - 1}")
    return np.array([float(t) for t in tok[1:]])


# --- layer 2: files ----------------------------------------------------------------------------------

def write_freefem_array(path: Path, values: np.ndarray) -> None:
    """Write values in FreeFEM's array format through a temporary file renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, format_freefem_array(values))


def read_freefem_array(path: Path) -> np.ndarray:
    """Read a FreeFEM array file -> (N,) float."""
    try:
        return parse_freefem_array(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise InputError(str(exc), path) from None


def mesh_vertices(path: Path, slice_z: float | None):
    """Vertices of a medit .mesh as world points (N, 3) [m] and the mesh dimension.

    A 2-D mesh (Dimension 2) is placed at z = slice_z, which it then needs.
    """
    from preprocess.convert import read_medit

    pts, cells = read_medit(path)
    dim = 3 if "tetra" in cells else 2
    if dim == 2:
        if pts.shape[1] == 3:
            pts = pts[:, :2]
        if slice_z is None:
            raise InputError("a 2-D mesh needs the slice height: --slice-z Z or --geometry G.json", path)
        pts = np.column_stack([pts, np.full(len(pts), float(slice_z))])
    return pts, dim


def output_paths(prefix: str) -> dict:
    return {k: Path(f"{prefix}-{k}.txt") for k in ("A", "vascular", "fa")}


# --- layer 3: command line ---------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m preprocess.fields",
                                 description="Per-vertex normalized DTI tensor A, vascular marker and "
                                             "FA for a medit mesh, in FreeFEM's array format.")
    ap.add_argument("dti", help="DTI tensor volume (.nhdr/.nrrd/.nii/.nii.gz)")
    ap.add_argument("mesh", help="medit mesh from preprocess.convert (.mesh), world metres")
    ap.add_argument("prefix", help="output prefix: writes PREFIX-A.txt, PREFIX-vascular.txt, PREFIX-fa.txt")
    ap.add_argument("--slice-z", type=float, help="[m] height of a 2-D slice mesh (no default; "
                                                  "needed for 2-D unless --geometry gives it)")
    ap.add_argument("--geometry", help="the mesh's JSON parameter file (scenarios/geometry/*.json): "
                                       "its \"z\" is the slice height (default: none)")
    ap.add_argument("--labels", help="label volume (0 = background): brain mask for the DTI "
                                     "calibration and the outside check (default: none, confidence only)")
    ap.add_argument("--vessels", help="vessel mask 0/1 (default: none, vascular marker 0)")
    ap.add_argument("--outside", choices=("error", "grey-matter"), default="error",
                    help="vertices outside the image or brain: error (default) or A = I")
    ap.add_argument("--outside-tolerance", type=int, default=1,
                    help="[voxels] how far outside the brain mask a vertex may lie (default 1)")
    ap.add_argument("--fa-isotropic-below", type=float, default=None,
                    help="FA below which a voxel is isotropic, A = I (default: calibrate.py's, 0.2)")
    from preprocess import calibrate, dti

    dti.add_unit_option(ap)
    args = ap.parse_args(argv)

    blame = args.mesh
    outs = output_paths(args.prefix)
    try:
        z = args.slice_z
        if z is None and args.geometry:
            blame = args.geometry
            gp = Path(args.geometry)
            if not gp.is_file():
                raise InputError("no such file", gp)
            z = json.loads(gp.read_text()).get("z")
        blame = args.mesh
        xyz, dim = mesh_vertices(Path(args.mesh), z)
        blame = args.dti
        try:
            vol = dti.load_dti(args.dti, diffusivity_unit=args.diffusivity_unit)
        except dti.INPUT_ERRORS as exc:
            raise InputError(exc.message, exc.path) from None
        brain = brain_aff = None
        mask = None
        if args.labels:
            lab = mk.read_labels(args.labels)
            brain = mk.dilate(lab.labels != BACKGROUND, args.outside_tolerance).astype(float)
            brain_aff = lab.affine
            # the brain mask on the tensor grid (nearest label) for the calibration
            ijk = np.argwhere(np.ones(vol.shape, dtype=bool))
            mask = (mk.sample_nearest(lab.labels, mk.world_to_voxel(
                lab.affine, mk.voxel_to_world(vol.affine, ijk)), outside=BACKGROUND) != BACKGROUND).reshape(vol.shape)
        kw = {} if args.fa_isotropic_below is None else {"fa_isotropic_below": args.fa_isotropic_below}
        try:
            A = calibrate.tissue_tensor_field(vol, mask, **kw)
        except dti.DtiError as exc:
            raise InputError(exc.message, exc.path) from None
        ves = ves_aff = None
        if args.vessels:
            v = mk.read_labels(args.vessels)
            ves, ves_aff = (v.labels > 0).astype(float), v.affine
        blame = args.mesh
        f = vertex_fields(A, vol.affine, xyz, brain=brain, brain_affine=brain_aff, vessels=ves,
                          vessels_affine=ves_aff, outside=args.outside)
        written = []
        try:
            for key, values in (("A", interleave(f["A"], dim)), ("vascular", f["vascular"]), ("fa", f["fa"])):
                write_freefem_array(outs[key], values)
                written.append(outs[key])
        except OSError as exc:
            for p in written:
                p.unlink(missing_ok=True)
            raise InputError(exc.strerror or str(exc), outs[key]) from None
    except InputError as exc:
        print(f"error: {exc.path or blame}: {exc.message}", file=sys.stderr)
        return 2
    n = len(xyz)
    tr = np.trace(f["A"], axis1=1, axis2=2)
    nvas = int(np.count_nonzero(f["vascular"] > 0.5))
    print(f"{args.prefix}-{{A,vascular,fa}}.txt: {dim}-D, {n} vertices; "
          f"FA {f['fa'].min():.3f}..{f['fa'].max():.3f}, "
          f"trace A {tr.min():.6f}..{tr.max():.6f}, vascular > 0.5 at {nvas} "
          f"vertices, {int(np.count_nonzero(f['outside']))} outside (A = I)")
    print(f"{args.dti}: {vol.unit_decision}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
