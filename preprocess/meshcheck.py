"""Checks of a finished simplex mesh before the solver reads it, on numpy arrays.

The meshes geometry.py writes and the user meshes of ``python -m preprocess.geometry check``
and ``python -m preprocess.convert`` pass the same checks (check_mesh), in this order:

1. every vertex coordinate is finite (FreeFEM's readers stop with "Mesh IO Error" on a NaN);
2. every element is positively oriented: counter-clockwise triangles in 2-D, tetrahedra of
   positive volume in 3-D (FreeFEM's 2-D reader stops with a Bamg error on a clockwise one);
3. the required boundary labels are present (preprocess/labels.py);
4. the mesh has the size of a human brain slice or hemisphere, in metres (BRAIN_EXTENT_M):
   a mesh in millimetres is a thousand times too large and would only show up as a failing
   Newton solve much later;
5. no element has a quality (minSICN) below min_quality.

A refused mesh raises InputError that names the first offending element as the file numbers
it: the element's position among the elements of its type and its vertices, from 1 in file
order (a medit file's own numbering; a gmsh file's node tags when they run 1..N).

Cells are given as {type: (connectivity (E, k) 0-based, labels (E,))} with the meshio type
names: "triangle" and "line" in 2-D, "tetra" and "triangle" in 3-D (convert.py reads them).
"""

from __future__ import annotations

import numpy as np

from preprocess import labels
from preprocess.mask import InputError

# largest extent [m] of a human brain slice or hemisphere: a few cm to about 20 cm; the
# bounds leave room for a small region of interest and for a whole brain with margin
BRAIN_EXTENT_M = (0.02, 0.25)
MIN_QUALITY = 0.1                   # least minSICN of an element (gmsh's quality measure)
CELL_TYPES = {2: ("triangle", "line"), 3: ("tetra", "triangle")}     # region first
_UNITS = {1e-3: "millimetres", 1e-2: "centimetres", 1e-6: "micrometres", 1e3: "kilometres"}
_NAMES = {"triangle": ("triangle", "triangles"), "tetra": ("tetrahedron", "tetrahedra")}


# --- measures of simplices ------------------------------------------------------------------

def simplex_measure(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Signed area (triangles, 2-D points) or volume (tetrahedra, 3-D points) (E,) [m^2|m^3];
    positive for counter-clockwise triangles and right-handed tetrahedra."""
    p = points[cells]
    e = p[:, 1:, :] - p[:, :1, :]
    fact = 2.0 if cells.shape[1] == 3 else 6.0
    return np.linalg.det(e) / fact


def element_sizes(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Mean edge length (E,) [m] of simplices cells (E, 3 or 4) over points (N, dim)."""
    k = cells.shape[1]
    pairs = [(a, b) for a in range(k) for b in range(a + 1, k)]
    lengths = [np.linalg.norm(points[cells[:, a]] - points[cells[:, b]], axis=1) for a, b in pairs]
    return np.mean(lengths, axis=0)


# edge matrices of the equilateral triangle and the regular tetrahedron of unit edge
_EQUILATERAL = {2: np.array([[1.0, 0.5], [0.0, np.sqrt(3) / 2]]),
                3: np.array([[1.0, 0.5, 0.5], [0.0, np.sqrt(3) / 2, np.sqrt(3) / 6],
                             [0.0, 0.0, np.sqrt(2.0 / 3.0)]])}


def signed_inverse_condition_number(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """gmsh's minSICN of linear simplices (E,): d / (|S| |S^-1|) (Frobenius norms) of the
    Jacobian S relative to the regular simplex, signed by its orientation; 1 for a regular
    element, 0 for a flat one, negative for an inverted one."""
    d = cells.shape[1] - 1
    J = np.transpose(points[cells[:, 1:]] - points[cells[:, :1]], (0, 2, 1))    # edges as columns
    S = J @ np.linalg.inv(_EQUILATERAL[d])
    det = np.linalg.det(S)
    out = np.zeros(len(cells))
    ok = np.abs(det) > 1e-300
    if np.any(ok):
        norms = np.linalg.norm(S[ok], axis=(1, 2)) * np.linalg.norm(np.linalg.inv(S[ok]), axis=(1, 2))
        out[ok] = np.sign(det[ok]) * d / norms
    return out


# --- the checks -----------------------------------------------------------------------------

def _element(kind: str, k: int, conn: np.ndarray) -> str:
    vertices = " ".join(str(int(v) + 1) for v in conn[k])
    return f"{_NAMES.get(kind, (kind,))[0]} {k + 1} (vertices {vertices})"


def check_finite(points: np.ndarray, region: str, conn: np.ndarray) -> None:
    """Raise InputError naming the first element with a non-finite vertex coordinate."""
    bad = ~np.all(np.isfinite(points), axis=1)
    if not np.any(bad):
        return
    v = int(np.flatnonzero(bad)[0])
    at = ", ".join(f"{c:g}" for c in points[v])
    count = f"non-finite vertex coordinates ({int(bad.sum())} of {len(points)} vertices)"
    elems = np.flatnonzero(np.any(bad[conn], axis=1))
    if len(elems) == 0:
        raise InputError(f"{count}: vertex {v + 1} at ({at})")
    first = int(elems[np.argmax(np.any(conn[elems] == v, axis=1))])
    raise InputError(f"{count}: {_element(region, first, conn)} has vertex {v + 1} at ({at})")


def check_orientation(points: np.ndarray, region: str, conn: np.ndarray) -> None:
    """Raise InputError naming the first element that is inverted (clockwise triangle,
    tetrahedron of negative volume) or flat."""
    measure = simplex_measure(points, conn)
    bad = measure <= 0
    if not np.any(bad):
        return
    k = int(np.flatnonzero(bad)[0])
    dim = conn.shape[1] - 1
    what = ("area", "mm^2", 1e6) if dim == 2 else ("volume", "mm^3", 1e9)
    state = ("flat" if measure[k] == 0 else
             "clockwise (inverted)" if dim == 2 else "inverted (negative volume)")
    fix = ("list its vertices counter-clockwise" if dim == 2
           else "swap two of its vertices")
    raise InputError(f"{int(bad.sum())} of {len(conn)} {_NAMES.get(region, (region, region + 's'))[1]} "
                     "are inverted or flat: the first, "
                     f"{_element(region, k, conn)}, is {state}, signed {what[0]} "
                     f"{measure[k] * what[2]:.3g} {what[1]}; {fix}")


def check_labels(facet_labels: np.ndarray, required) -> None:
    """Raise InputError unless every required boundary label is present."""
    present = sorted(set(np.unique(facet_labels).tolist()))
    missing = [f"{labels.boundary_name(k)} = {k}" for k in required if k not in present]
    if missing:
        raise InputError(f"the mesh lacks the boundary label(s) {', '.join(missing)} "
                         f"(it has {present or 'none'})")


def scale_suggestion(extent: float, bounds=BRAIN_EXTENT_M) -> float:
    """The power of ten that brings `extent` [m] nearest the middle of bounds (log scale)."""
    middle = 0.5 * (np.log10(bounds[0]) + np.log10(bounds[1]))
    return float(10.0 ** np.round(middle - np.log10(extent)))


def check_extent(points: np.ndarray, measure: float, bounds=BRAIN_EXTENT_M) -> None:
    """Raise InputError unless the largest extent of the points (N, dim) [m] lies in bounds:
    the size of a human brain slice or hemisphere in metres. measure: the mesh's area or
    volume [m^2|m^3], for the message."""
    span = points.max(axis=0) - points.min(axis=0)
    largest = float(span.max())
    if bounds[0] <= largest <= bounds[1]:
        return
    spans = " x ".join(f"{s:.4g}" for s in span)
    what = "area" if points.shape[1] == 2 else "volume"
    text = (f"the mesh spans {spans} m ({what} {measure:.3g} m^{points.shape[1]}): not the size of "
            "a human brain slice or hemisphere "
            f"(largest extent {bounds[0] * 100:g} to {bounds[1] * 100:g} cm; coordinates are metres)")
    if largest > 0:
        factor = scale_suggestion(largest, bounds)
        unit = _UNITS.get(factor)
        text += (f"; {'are the coordinates in ' + unit + '? ' if unit else ''}"
                 f"scaled by {factor:g} it would span {largest * factor * 100:.3g} cm")
    raise InputError(text)


def check_quality(min_sicn: float, min_quality: float) -> None:
    """Raise InputError for degenerate elements (least minSICN below min_quality)."""
    if min_sicn <= 0:
        raise InputError(f"the mesh has inverted elements (minSICN {min_sicn:.3g})")
    if min_sicn < min_quality:
        raise InputError(f"degenerate elements: least minSICN {min_sicn:.3g} < {min_quality:g} "
                         "(min_quality); smooth the boundary more or change the sizes")


def check_mesh(points: np.ndarray, cells: dict, dim: int, required=labels.REQUIRED_BOUNDARIES,
               min_quality: float = MIN_QUALITY, bounds=BRAIN_EXTENT_M) -> dict:
    """Every check of the module docstring on a mesh; returns its report (counts, quality,
    extent, area or volume, boundary facets per label). Raises InputError at the first
    failure."""
    region, boundary = CELL_TYPES[dim]
    if region not in cells or len(cells[region][0]) == 0:
        raise InputError(f"no {region} cells in the mesh")
    points = np.asarray(points, dtype=float)[:, :dim]
    conn = np.asarray(cells[region][0])
    check_finite(points, region, conn)
    check_orientation(points, region, conn)
    facet_labels = cells[boundary][1] if boundary in cells else np.zeros(0, dtype=int)
    check_labels(facet_labels, required)
    used = points[np.unique(conn)]
    measure = float(simplex_measure(points, conn).sum())
    check_extent(used, measure, bounds)
    sicn = signed_inverse_condition_number(points, conn)
    rep = {"dimension": dim, "vertices": len(used), "elements": len(conn),
           "min_sicn": float(sicn.min()), "mean_sicn": float(sicn.mean()),
           "extent": " x ".join(f"{s * 1e3:.4g}" for s in used.max(axis=0) - used.min(axis=0)) + " mm",
           "measure": measure}
    for lab in sorted(set(np.unique(facet_labels).tolist())):
        rep[f"{labels.boundary_name(lab)}_facets" if lab in labels.BOUNDARY_NAMES
            else f"label_{lab}_facets"] = int(np.count_nonzero(facet_labels == lab))
    check_quality(rep["min_sicn"], min_quality)
    return rep


def add_extent_option(parser) -> None:
    """The --brain-extent MIN MAX option of the CLIs that check meshes."""
    lo, hi = BRAIN_EXTENT_M
    parser.add_argument("--brain-extent", type=float, nargs=2, metavar=("MIN", "MAX"), default=[lo, hi],
                        help=f"[m] plausible largest extent of the mesh (default {lo:g} {hi:g}: a human "
                             "brain slice or hemisphere in metres)")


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
