"""What the two mesh builders (slice_mesh.py, hemisphere_mesh.py) share: a gmsh session, the
size field graded from the catheter, the checked report of a generated mesh and its .msh
output, and the catheter's position in the label volume."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from preprocess import labels, meshcheck
from preprocess import mask as mk
from preprocess.atomic import atomic_path
from preprocess.mask import InputError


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


def size_field(gmsh, catheter_entities: tuple, h_cath: float, h_far: float, grading: float,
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


def write_msh(gmsh, out: Path) -> None:
    """Write the current gmsh mesh as ASCII .msh 2.2 (only elements of physical groups),
    atomically (preprocess/atomic.py)."""
    gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
    gmsh.option.setNumber("Mesh.Binary", 0)
    gmsh.option.setNumber("Mesh.SaveAll", 0)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        gmsh.write(str(tmp))


def gmsh_cells(gmsh, dim: int):
    """The generated mesh as arrays: (points (N, dim), {type: (connectivity 0-based, labels)})
    with the region elements (label 1) and the boundary facets of every physical group."""
    region, boundary = meshcheck.CELL_TYPES[dim]
    ntags, coords, _ = gmsh.model.mesh.getNodes()
    index = np.full(int(ntags.max()) + 1, -1)
    index[ntags] = np.arange(len(ntags))
    points = coords.reshape(-1, 3)[:, :dim]
    _, nodes = gmsh.model.mesh.getElementsByType(2 if dim == 2 else 4)
    conn = index[nodes.reshape(-1, dim + 1)]
    facets, facet_labels = [], []
    ftype = 1 if dim == 2 else 2
    for _, lab in gmsh.model.getPhysicalGroups(dim - 1):
        for ent in gmsh.model.getEntitiesForPhysicalGroup(dim - 1, lab):
            _, fnodes = gmsh.model.mesh.getElementsByType(ftype, ent)
            facets.append(index[fnodes.reshape(-1, dim)])
            facet_labels.append(np.full(len(facets[-1]), lab))
    cells = {region: (conn, np.full(len(conn), labels.REGION_TISSUE))}
    if facets:
        cells[boundary] = (np.vstack(facets), np.concatenate(facet_labels))
    return points, cells


def size_statistics(points, cells, centre, radius, near: float, far: float) -> dict:
    """Element sizes (mean edge length) [m]: min, mean, max of the elements whose centroid
    is nearer than `near` to the catheter wall, and of those farther than `far`."""
    h = meshcheck.element_sizes(points, cells)
    d = np.linalg.norm(points[cells].mean(axis=1) - np.asarray(centre)[: points.shape[1]], axis=1) - radius
    out = {}
    for key, sel in (("near", d < near), ("far", d > far)):
        if np.any(sel):
            out[f"h_{key}_min"] = float(h[sel].min())
            out[f"h_{key}_mean"] = float(h[sel].mean())
            out[f"h_{key}_max"] = float(h[sel].max())
    return out


def checked_report(gmsh, dim: int, centre, radius: float, h_cath: float, grow: float,
                   min_quality: float, required=labels.REQUIRED_BOUNDARIES) -> dict:
    """The checks of meshcheck.check_mesh on the generated mesh (InputError if one fails) and
    its report: counts, quality (minSICN, and gmsh's gamma), sizes near and far from the
    catheter, area or volume, facets per boundary label."""
    points, cells = gmsh_cells(gmsh, dim)
    rep = meshcheck.check_mesh(points, cells, dim, required, min_quality)
    tags, _ = gmsh.model.mesh.getElementsByType(2 if dim == 2 else 4)
    gamma = np.asarray(gmsh.model.mesh.getElementQualities(tags, "gamma"))
    rep["min_gamma"], rep["mean_gamma"] = float(gamma.min()), float(gamma.mean())
    conn = cells[meshcheck.CELL_TYPES[dim][0]][0]
    rep.update(size_statistics(points, conn, centre, radius, near=2 * h_cath, far=grow))
    return rep


def catheter_position(opts: dict, n: int) -> np.ndarray:
    """The catheter centre of the options, (n,) [m]; InputError unless it has n coordinates."""
    c = opts["catheter"]
    if c is None or len(c) != n:
        raise InputError(f"the catheter position needs {n} coordinates [m]: --catheter "
                         + " ".join("XYZ"[:n]))
    return np.asarray(c, dtype=float)


def check_catheter_label(vol: mk.LabelVolume, xyz: np.ndarray, tissue) -> None:
    """InputError unless the voxel at the catheter centre xyz (3,) [m] is tissue."""
    lab = mk.sample_nearest(vol.labels, mk.world_to_voxel(vol.affine, xyz[None]), outside=-1)[0]
    if lab not in tissue:
        where = ", ".join(f"{v:.4g}" for v in xyz)
        what = "outside the image" if lab == -1 else f"in label {lab}, not tissue {list(tissue)}"
        raise InputError(f"catheter at ({where}) m lies {what}")
