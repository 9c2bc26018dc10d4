"""gmsh .msh -> medit .mesh for FreeFEM's readmesh (2-D) and readmesh3 (3-D), through meshio.

What the solver relies on (the contract of preprocess/geometry.py and freefem/mesh.idp):

- 2-D: ``Dimension 2`` (two coordinates per vertex), ``Triangles`` with the region label,
  ``Edges`` with the boundary label. 3-D: ``Tetrahedra`` with the region label,
  ``Triangles`` with the boundary label. Labels: those of preprocess/labels.py (cortex 1,
  ventricle 2, catheter 3, midline 4); the region label of geometry.py's meshes is 1.
- The mesh passes the checks of preprocess/meshcheck.py before it is written (finite
  coordinates, positively oriented elements, the required labels, the size of a human
  brain in metres, no degenerate element), so that FreeFEM never reads a mesh it would
  stop on, or one in the wrong unit.
- Exactly one integer label array per cell block: gmsh's ``gmsh:physical`` becomes
  ``medit:ref``, ``gmsh:geometrical`` is dropped. Cells of other types (gmsh points, lines of
  a 3-D mesh) are dropped; blocks of one type are merged, in file order.
- Vertices that no kept cell uses are removed; the others keep their order, and the cells
  keep theirs. FreeFEM numbers vertices and elements in file order, so vertex k of the
  .mesh is degree of freedom k of a P1 field read with ``file >> u[]`` (fields.py writes
  in that order) and element k of the .msh block order is element k of the mesh.

CLI:  python -m preprocess.convert IN.msh OUT.mesh [--require-labels 1 3] [--brain-extent MIN MAX]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

from preprocess import labels, meshcheck
from preprocess.atomic import atomic_path
from preprocess.mask import InputError

KEEP = meshcheck.CELL_TYPES                                    # region type first


# --- layer 1: pure functions on arrays -----------------------------------------------------------

def mesh_dimension(cell_types, points: np.ndarray, tol: float = 1e-12) -> int:
    """3 if there are tetrahedra, 2 if triangles only and every z is (near) zero."""
    if "tetra" in cell_types:
        return 3
    if "triangle" in cell_types:
        # a non-finite coordinate is left to meshcheck.check_finite, which names its element
        with np.errstate(invalid="ignore"):
            scale = max(1.0, float(np.nanmax(np.abs(points), initial=0.0)))
            if points.shape[1] == 2 or not np.any(np.abs(points[:, 2]) > tol * scale):
                return 2
        raise InputError("triangles with z != 0 and no tetrahedra: a surface mesh, not a 2-D or 3-D mesh")
    raise InputError("the mesh has neither triangles nor tetrahedra")


def merge_blocks(blocks: list, dim: int):
    """[(type, cells (E, k) int, labels (E,) int)] -> {type: (cells, labels)} for the kept
    types of `dim`, blocks of one type concatenated in their order."""
    out = {}
    for ctype, cells, labels in blocks:
        if ctype not in KEEP[dim]:
            continue
        if ctype in out:
            c0, l0 = out[ctype]
            out[ctype] = (np.vstack([c0, cells]), np.concatenate([l0, labels]))
        else:
            out[ctype] = (np.asarray(cells), np.asarray(labels))
    return out


def drop_unused_vertices(points: np.ndarray, cells: dict):
    """Remove vertices no cell uses, keeping the order of the others.

    points (N, d); cells {type: (conn (E, k), labels)} -> (points (N', d), cells renumbered,
    kept (N',) indices of the kept vertices in the input).
    """
    used = np.zeros(len(points), dtype=bool)
    for conn, _ in cells.values():
        used[conn.ravel()] = True
    kept = np.flatnonzero(used)
    new = np.full(len(points), -1, dtype=np.int64)
    new[kept] = np.arange(len(kept))
    return points[kept], {t: (new[c], lab) for t, (c, lab) in cells.items()}, kept


# --- layer 2: files ----------------------------------------------------------------------------------

def read_msh_blocks(path: Path):
    """Read a gmsh .msh with meshio -> (points (N, 3), [(type, cells, gmsh:physical labels)])."""
    import meshio

    if not path.is_file():
        raise InputError("no such file", path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = meshio.gmsh.read(str(path))       # meshio.read() would print and sys.exit()
    except Exception as exc:                       # meshio raises ReadError, ValueError, ...
        raise InputError(f"meshio cannot read it as gmsh ({' '.join(str(exc).split())})", path) from None
    phys = m.cell_data.get("gmsh:physical")
    if phys is None:
        raise InputError("no physical groups (gmsh:physical): the solver needs labelled cells", path)
    blocks = [(b.type, b.data, np.asarray(p, dtype=np.int64)) for b, p in zip(m.cells, phys)]
    return np.asarray(m.points, dtype=float), blocks


def msh_to_medit(points: np.ndarray, blocks: list, required=labels.REQUIRED_BOUNDARIES,
                 min_quality: float = meshcheck.MIN_QUALITY, bounds=meshcheck.BRAIN_EXTENT_M):
    """Arrays of a gmsh mesh -> (meshio.Mesh for medit, summary dict). See the module docstring."""
    import meshio

    dim = mesh_dimension({b[0] for b in blocks}, points)
    cells = merge_blocks(blocks, dim)
    region, boundary = KEEP[dim]
    if region not in cells:
        raise InputError(f"no {region} cells")
    if boundary not in cells:
        raise InputError(f"no labelled boundary ({boundary} cells)")
    meshcheck.check_mesh(points, cells, dim, required, min_quality, bounds)
    bl = set(np.unique(cells[boundary][1]).tolist())
    pts, cells, kept = drop_unused_vertices(points[:, :dim], cells)
    order = [t for t in KEEP[dim] if t in cells]
    mesh = meshio.Mesh(pts, [(t, cells[t][0]) for t in order],
                       point_data={"medit:ref": np.zeros(len(pts), dtype=np.int64)},
                       cell_data={"medit:ref": [cells[t][1].astype(np.int64) for t in order]})
    summary = {"dimension": dim, "vertices": len(pts), "dropped_vertices": len(points) - len(pts),
               region: len(cells[region][0]), boundary: len(cells[boundary][0]),
               "region_labels": sorted(set(np.unique(cells[region][1]).tolist())),
               "boundary_labels": {int(k): int(np.count_nonzero(cells[boundary][1] == k))
                                   for k in sorted(bl)}}
    return mesh, summary


def write_medit(path: Path, mesh) -> None:
    """Write a medit .mesh (ASCII, 17 significant digits) atomically (preprocess/atomic.py)."""
    import meshio

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="medit")


def read_medit(path: Path):
    """Read a medit .mesh -> (points (N, dim), {type: (cells, labels)}) with meshio."""
    import meshio

    if not path.is_file():
        raise InputError("no such file", path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = meshio.medit.read(str(path))
    except Exception as exc:
        raise InputError(f"meshio cannot read it as medit ({' '.join(str(exc).split())})", path) from None
    refs = m.cell_data.get("medit:ref", [np.zeros(len(b.data), dtype=int) for b in m.cells])
    cells = {}
    for b, r in zip(m.cells, refs):
        if b.type in cells:
            c0, r0 = cells[b.type]
            cells[b.type] = (np.vstack([c0, b.data]), np.concatenate([r0, r]))
        else:
            cells[b.type] = (b.data, np.asarray(r))
    return np.asarray(m.points, dtype=float), cells


def read_mesh(path: Path):
    """A gmsh .msh or medit .mesh -> (points (N, 2 or 3), {type: (cells, labels)} of the kept
    types of its dimension, dim); cells are 0-based, blocks of one type merged in file order."""
    path = Path(path)
    if path.suffix == ".msh":
        points, blocks = read_msh_blocks(path)
    elif path.suffix == ".mesh":
        points, cells = read_medit(path)
        blocks = [(t, c, lab) for t, (c, lab) in cells.items()]
    else:
        raise InputError("unknown mesh format (expected gmsh .msh or medit .mesh)", path)
    try:
        dim = mesh_dimension({b[0] for b in blocks}, points)
    except InputError as exc:
        raise InputError(exc.message, path) from None
    return points, merge_blocks(blocks, dim), dim


# --- layer 3: command line ---------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m preprocess.convert",
                                 description="gmsh .msh -> medit .mesh for FreeFEM (labels as medit refs).")
    ap.add_argument("msh", help="input gmsh mesh (.msh, format 2.2 or 4.1)")
    ap.add_argument("mesh", help="output medit mesh (.mesh)")
    ap.add_argument("--require-labels", type=int, nargs="*", default=[1, 3],
                    help="boundary labels that must be present (default: 1 3, cortex and catheter)")
    meshcheck.add_extent_option(ap)
    args = ap.parse_args(argv)
    src, dst = Path(args.msh), Path(args.mesh)
    try:
        if dst.suffix != ".mesh":
            raise InputError("the output must end in .mesh", dst)
        points, blocks = read_msh_blocks(src)
        mesh, summary = msh_to_medit(points, blocks, tuple(args.require_labels),
                                     bounds=tuple(args.brain_extent))
        write_medit(dst, mesh)
    except InputError as exc:
        print(f"error: {exc.path or src}: {exc.message}", file=sys.stderr)
        return 2
    parts = ", ".join(f"{v} {k}" for k, v in summary.items()
                      if k not in ("dimension", "region_labels", "boundary_labels"))
    counts = ", ".join(f"{labels.BOUNDARY_NAMES.get(k, k)}={k}: {n}"
                       for k, n in summary["boundary_labels"].items())
    print(f"{dst}: {summary['dimension']}-D, {parts}; boundary {counts}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
