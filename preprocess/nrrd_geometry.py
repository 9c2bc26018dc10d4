"""NRRD geometry and tensors (pure): spatial axes, the voxel -> world affine [m, RAS],
tensor components <-> matrices, and which axis of a tensor volume holds the components
(with a kind, or guessed for early teem volumes that have none).
"""

from __future__ import annotations

import numpy as np

from preprocess.nrrd_header import NrrdHeader
from preprocess.nrrd_vocabulary import (_SPATIAL_KINDS, _TO_RAS, _UNIT_TO_M, SYM6, TENSOR_KINDS,
                                        _err, _space_dimension)

__all__ = ["spatial_axes", "affine_from_header", "components_to_matrices",
           "matrices_to_components", "tensor_axis"]


def spatial_axes(header: NrrdHeader) -> list:
    """Indices of the axes that sample space (space direction given, or spatial kind, or,
    in headers with neither, a finite spacing: teem writes NaN for non-spatial axes)."""
    f = header.fields
    if "space directions" in f:
        return [i for i, v in enumerate(f["space directions"]) if v is not None]
    kinds = f.get("kinds")
    if kinds:
        ax = [i for i, k in enumerate(kinds) if k in _SPATIAL_KINDS]
        if ax:
            return ax
    spacings = f.get("spacings")
    if spacings is not None:
        ax = [i for i, s in enumerate(spacings) if np.isfinite(s)]
        if ax:
            return ax
    return list(range(f["dimension"]))


def affine_from_header(header: NrrdHeader, path="<nrrd>", to_ras: bool = True, axes=None):
    """NrrdHeader -> (affine (4,4) voxel index of the spatial axes -> world [m], notes).

    The columns of affine[:3,:3] belong to the spatial axes in file order (``axes``, default
    spatial_axes(header)). World is RAS when to_ras and the space is anatomical. Volumes
    with fewer than 3 spatial axes get unit columns for the missing ones; more than 3 is an
    error. notes: list[str] of the assumptions made (units assumed, spacings used, ...).
    """
    f = header.fields
    notes = []
    axes = spatial_axes(header) if axes is None else list(axes)
    if len(axes) > 3:
        raise _err(path, "space directions" if "space directions" in f else "sizes",
                   f"{len(axes)} spatial axes; only 3-D volumes have an affine here")
    A = np.eye(4)
    sdim = _space_dimension(f)
    if "space directions" in f:
        if sdim < 3 and len(axes) == 3:
            raise _err(path, "space dimension", f"space dimension {sdim} for a 3-D volume")
        for col, ax in enumerate(axes):
            A[:3, col] = _pad3(f["space directions"][ax])
        if len(axes) == 2:
            # a slice in 3-D space: a unit-length third axis normal to it
            n = np.cross(A[:3, 0], A[:3, 1])
            A[:3, 2] = n / (np.linalg.norm(n) or 1.0)
        A[:3, 3] = _pad3(f.get("space origin", (0.0,)))
        if "space origin" not in f:
            notes.append("no space origin: (0,0,0) assumed")
        units = f.get("space units")
        if units is None:
            scale = np.full(3, 1e-3)
            notes.append("no space units: mm assumed")
        else:
            scale = np.ones(3)
            for i, u in enumerate(units[:3]):
                key = u.strip().lower()
                if key not in _UNIT_TO_M:
                    raise _err(path, "space units", f"unknown length unit {u!r}")
                scale[i] = _UNIT_TO_M[key]
        A[:3, :] *= scale[:, None]
    else:
        spacings = f.get("spacings")
        mins = f.get("axis mins")
        units = f.get("units")
        assumed, unit_axes = False, []
        for col, ax in enumerate(axes):
            s = spacings[ax] if spacings is not None else float("nan")
            m = mins[ax] if mins is not None else float("nan")
            u = units[ax].strip().lower() if units is not None else ""
            if u not in _UNIT_TO_M:
                u, assumed = "mm", True
            if not np.isfinite(s):
                unit_axes.append(ax)
            A[col, col] = (1.0 if not np.isfinite(s) else s) * _UNIT_TO_M[u]
            A[col, 3] = (0.0 if not np.isfinite(m) else m) * _UNIT_TO_M[u]
        listed = ", ".join(map(str, axes))
        if len(unit_axes) == len(axes):
            notes.append(f"no space directions and no spacings of axes {listed}: unit spacing "
                         "(1 mm voxels) assumed, origin 0")
        else:
            notes.append(f"no space directions: diagonal affine from the spacings of axes "
                         f"{listed}" + (" (mm assumed)" if assumed else "")
                         + (f"; axes {', '.join(map(str, unit_axes))} have none: 1 mm assumed"
                            if unit_axes else ""))
    if not np.all(np.isfinite(A)):
        raise _err(path, "space directions" if "space directions" in f else "spacings",
                   "non-finite numbers in the geometry")
    if np.linalg.matrix_rank(A[:3, :3]) < 3:
        raise _err(path, "space directions", "the direction vectors are linearly dependent")
    space = f.get("space")
    if to_ras and space in _TO_RAS and _TO_RAS[space] != (1, 1, 1):
        A[:3, :] *= np.asarray(_TO_RAS[space], dtype=float)[:, None]
        notes.append(f"space {space} converted to right-anterior-superior")
    elif space is not None and space not in _TO_RAS:
        notes.append(f"space {space} is not anatomical: world axes kept as they are")
    return A, notes


def _pad3(v) -> np.ndarray:
    a = np.asarray(v, dtype=float)[:3]
    return np.pad(a, (0, 3 - a.size))


def components_to_matrices(comp: np.ndarray, kind: str):
    """(..., K) components -> (matrices (..., 3, 3), confidence (...) or None).

    kind: one of TENSOR_KINDS. Symmetric kinds use the order xx xy xz yy yz zz; full
    matrices are row-major. The masked kinds carry the confidence first.
    """
    comp = np.asarray(comp)
    conf = None
    if kind in ("3D-masked-symmetric-matrix", "3D-masked-matrix"):
        conf, comp = comp[..., 0], comp[..., 1:]
    T = np.empty(comp.shape[:-1] + (3, 3), dtype=np.float64)
    if kind in ("3D-symmetric-matrix", "3D-masked-symmetric-matrix"):
        for c, (i, j) in enumerate(SYM6):
            T[..., i, j] = comp[..., c]
            T[..., j, i] = comp[..., c]
    else:
        T[...] = comp.reshape(comp.shape[:-1] + (3, 3))
    return T, conf


def matrices_to_components(T: np.ndarray, confidence=None) -> np.ndarray:
    """(..., 3, 3) symmetric -> (..., 6) xx xy xz yy yz zz, or (..., 7) with confidence first."""
    T = np.asarray(T)
    comps = [T[..., i, j] for i, j in SYM6]
    if confidence is not None:
        comps.insert(0, np.broadcast_to(confidence, T.shape[:-2]))
    return np.stack(comps, axis=-1)


_GUESSED_KIND = {6: "3D-symmetric-matrix", 7: "3D-masked-symmetric-matrix", 9: "3D-matrix",
                 10: "3D-masked-matrix"}
_GUESSED_LAYOUT = {7: "teem's masked DT layout (confidence + 6 components)",
                   6: "6 symmetric components", 9: "9 matrix components",
                   10: "confidence + 9 matrix components"}


def tensor_axis(header: NrrdHeader, path):
    """(component axis, kind) of a tensor volume, or raise NrrdError.

    Without a matrix kind (early NRRD0001 volumes have no kinds at all) the non-spatial
    axis, or else axis 0 of a 4-D volume, is the tensor axis when it has 6, 7, 9 or 10
    components.
    """
    f = header.fields
    kinds = f.get("kinds") or [None] * f["dimension"]
    for ax, k in enumerate(kinds):
        if k in TENSOR_KINDS:
            return ax, k
    for ax, k in enumerate(kinds):
        if k is not None and k.startswith("2D-"):
            raise _err(path, "kinds", f"axis {ax} holds {k}; 3-D tensors are needed")
    candidates = []
    if "space directions" in f:
        candidates = [i for i, v in enumerate(f["space directions"]) if v is None]
    if not candidates:
        candidates = [i for i, k in enumerate(kinds) if k not in _SPATIAL_KINDS]
    if not candidates and f["dimension"] == 4:
        candidates = [0]
    for ax in candidates:
        if f["sizes"][ax] in _GUESSED_KIND:
            return ax, _GUESSED_KIND[f["sizes"][ax]]
    raise _err(path, "kinds", f"no tensor axis found (kinds {kinds}, sizes {list(f['sizes'])}); "
                              "expected one axis of 6, 7 or 9 components")
