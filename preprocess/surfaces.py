"""Triangle surfaces of label volumes: marching tetrahedra, Taubin smoothing, components,
clipping by a plane, boundary loops (used by hemisphere_mesh.py).

A surface is (points (P, 3) [m], tris (T, 3) vertex indices); a closed surface is oriented
with its normals pointing out of the tissue, so that its signed volume is positive.
"""

from __future__ import annotations

import numpy as np

from preprocess.mask import InputError


# Kuhn (Freudenthal) split of the unit cube into 6 tetrahedra along the main diagonal; the
# same split in every cube makes the iso-surface watertight and manifold.
_CUBE = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)])


def _kuhn_tets() -> np.ndarray:
    tets = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        v = np.zeros(3, dtype=int)
        path = [v.copy()]
        for ax in perm:
            v[ax] = 1
            path.append(v.copy())
        tets.append([int(np.flatnonzero((_CUBE == p).all(axis=1))[0]) for p in path])
    return np.array(tets)


_TETS = _kuhn_tets()


def _tet_cases() -> list:
    """For each of the 16 inside/outside patterns of a tetrahedron, its triangles as lists of
    3 local edges (a, b) with a inside and b outside."""
    cases = []
    for m in range(16):
        ins = [v for v in range(4) if m >> v & 1]
        out = [v for v in range(4) if not m >> v & 1]
        if len(ins) in (0, 4):
            cases.append([])
        elif len(ins) == 1:
            cases.append([[(ins[0], o) for o in out]])
        elif len(ins) == 3:
            cases.append([[(i, out[0]) for i in ins]])
        else:
            (i1, i2), (o1, o2) = ins, out
            quad = [(i1, o1), (i1, o2), (i2, o2), (i2, o1)]
            cases.append([quad[:3], [quad[0], quad[2], quad[3]]])
    return cases


_CASES = _tet_cases()


def marching_tetrahedra(F: np.ndarray, level: float, origin: np.ndarray, step: float,
                        tmin: float = 0.1):
    """Iso-surface F = level of a grid F (nx, ny, nz) with nodes origin + step * (i, j, k).

    Returns points (P, 3) and triangles (T, 3), oriented with normals pointing from F > level
    to F < level. Edge intersections are kept at least tmin of an edge away from the grid
    nodes, which bounds the triangles away from zero size (shift below tmin * step).
    """
    F = np.asarray(F, dtype=float)
    nx, ny, nz = F.shape
    ins = F > level
    # cubes crossed by the surface
    c = np.zeros((nx - 1, ny - 1, nz - 1), dtype=np.int8)
    anyin = np.zeros_like(c, dtype=bool)
    allin = np.ones_like(c, dtype=bool)
    for a, b, d in _CUBE:
        sub = ins[a:nx - 1 + a, b:ny - 1 + b, d:nz - 1 + d]
        anyin |= sub
        allin &= sub
    cubes = np.argwhere(anyin & ~allin)
    if len(cubes) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=int)
    flat = lambda ijk: (ijk[..., 0] * ny + ijk[..., 1]) * nz + ijk[..., 2]
    corner = flat(cubes[:, None, :] + _CUBE[None, :, :])            # (C, 8) node ids
    tv = corner[:, _TETS].reshape(-1, 4)                              # (6C, 4) node ids
    Ff = F.ravel()
    inside = Ff[tv] > level
    case = (inside * (1 << np.arange(4))).sum(axis=1)
    edges_a, edges_b = [], []
    for m in range(1, 15):
        sel = tv[case == m]
        for tri in _CASES[m]:
            edges_a.append(np.stack([sel[:, e[0]] for e in tri], axis=1))
            edges_b.append(np.stack([sel[:, e[1]] for e in tri], axis=1))
    ea, eb = np.concatenate(edges_a), np.concatenate(edges_b)        # (T, 3) inside / outside
    key = ea.astype(np.int64) * (nx * ny * nz) + eb
    ukey, inv = np.unique(key.ravel(), return_inverse=True)
    a, b = ukey // (nx * ny * nz), ukey % (nx * ny * nz)
    t = np.clip((level - Ff[a]) / (Ff[b] - Ff[a]), tmin, 1.0 - tmin)
    ijk = lambda n: np.column_stack([n // (ny * nz), (n // nz) % ny, n % nz]).astype(float)
    pts = origin + step * (ijk(a) + t[:, None] * (ijk(b) - ijk(a)))
    tris = inv.reshape(-1, 3)
    # orient: normal along (outside node - inside node) of the first edge of each triangle
    nrm = np.cross(pts[tris[:, 1]] - pts[tris[:, 0]], pts[tris[:, 2]] - pts[tris[:, 0]])
    out_dir = ijk(eb[:, 0]) - ijk(ea[:, 0]) + ijk(eb[:, 1]) - ijk(ea[:, 1]) + ijk(eb[:, 2]) - ijk(ea[:, 2])
    flip = np.sum(nrm * out_dir, axis=1) < 0
    tris[flip] = tris[flip][:, ::-1]
    return pts, tris


def edges(tris: np.ndarray) -> np.ndarray:
    """Directed edges (3T, 2) of triangles (T, 3), in the order (0-1, 1-2, 2-0) per triangle."""
    return np.stack([tris, np.roll(tris, -1, axis=1)], axis=2).reshape(-1, 2)


def taubin_smooth(pts: np.ndarray, tris: np.ndarray, iterations: int, fixed=None,
                  lam: float = 0.5, mu: float = -0.53) -> np.ndarray:
    """Taubin (lambda|mu) smoothing of a triangle surface; nearly volume-preserving.

    pts (P, 3), tris (T, 3); vertices flagged in `fixed` (P,) do not move.
    """
    e = edges(tris)
    e = np.unique(np.sort(e, axis=1), axis=0)
    n = len(pts)
    deg = np.bincount(e.ravel(), minlength=n).astype(float)
    deg[deg == 0] = 1.0
    move = np.ones(n, dtype=bool) if fixed is None else ~np.asarray(fixed)
    p = pts.copy()
    for _ in range(iterations):
        for f in (lam, mu):
            acc = np.zeros_like(p)
            np.add.at(acc, e[:, 0], p[e[:, 1]])
            np.add.at(acc, e[:, 1], p[e[:, 0]])
            d = acc / deg[:, None] - p
            p[move] += f * d[move]
    return p


def triangle_components(tris: np.ndarray) -> np.ndarray:
    """Connected component id (T,) of each triangle, triangles joined by shared edges."""
    T = len(tris)
    e = np.sort(edges(tris), axis=1)
    owner = np.repeat(np.arange(T), 3)
    order = np.lexsort((e[:, 1], e[:, 0]))
    es, os_ = e[order], owner[order]
    same = np.all(es[1:] == es[:-1], axis=1)
    a, b = os_[:-1][same], os_[1:][same]
    parent = np.arange(T)
    while True:                                   # label propagation to the minimum id
        m = np.minimum(parent[a], parent[b])
        changed = False
        for side in (a, b):
            upd = m < parent[side]
            if np.any(upd):
                np.minimum.at(parent, side[upd], m[upd])
                changed = True
        parent = parent[parent]
        if not changed:
            break
    _, comp = np.unique(parent, return_inverse=True)
    return comp


def signed_volume(pts: np.ndarray, tris: np.ndarray) -> float:
    """Volume enclosed by the closed, outward-oriented triangle surface [m^3]."""
    p = pts[tris]
    return float(np.sum(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2]))) / 6.0)


def surface_area(pts: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Area (T,) of each triangle [m^2]."""
    p = pts[tris]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def clip_by_plane(pts: np.ndarray, tris: np.ndarray, axis: int, value: float, sign: float,
                  snap: float):
    """Part of a triangle surface where sign * (p[axis] - value) <= 0, cut exactly.

    Vertices within `snap` [m] of the plane are moved onto it first (no slivers); triangles
    crossing the plane are split (Sutherland-Hodgman). Returns (pts (P', 3), tris (T', 3))
    with unused vertices removed and orientation kept.
    """
    pts = pts.copy()
    s = sign * (pts[:, axis] - value)
    on = np.abs(s) < snap
    pts[on, axis] = value
    s[on] = 0.0
    st = s[tris]
    keep = np.all(st <= 0, axis=1) & ~np.all(st == 0, axis=1)
    cut = np.any(st < 0, axis=1) & np.any(st > 0, axis=1)
    new_pts, new_tris, cache = [], [], {}
    n0 = len(pts)

    def crossing(a, b):
        k = (min(a, b), max(a, b))
        if k not in cache:
            t = s[a] / (s[a] - s[b])
            p = pts[a] + t * (pts[b] - pts[a])
            p[axis] = value
            cache[k] = n0 + len(new_pts)
            new_pts.append(p)
        return cache[k]

    for tri in tris[cut]:
        poly = []
        for k in range(3):
            a, b = int(tri[k]), int(tri[(k + 1) % 3])
            if s[a] <= 0:
                poly.append(a)
            if s[a] * s[b] < 0:
                poly.append(crossing(a, b))
        for k in range(1, len(poly) - 1):
            new_tris.append([poly[0], poly[k], poly[k + 1]])
    allp = np.vstack([pts] + ([np.array(new_pts)] if new_pts else []))
    allt = np.vstack([tris[keep]] + ([np.array(new_tris, dtype=int)] if new_tris else []))
    used = np.unique(allt)
    remap = np.full(len(allp), -1)
    remap[used] = np.arange(len(used))
    return allp[used], remap[allt]


def collapse_short_boundary_edges(pts: np.ndarray, tris: np.ndarray, tol: float):
    """Merge the two ends of every boundary edge shorter than tol [m] (to their midpoint).

    Clipping can leave boundary edges of almost zero length, which gmsh cannot mesh a
    face against. Triangles that become degenerate are removed. Returns (pts, tris).
    """
    pts, tris = pts.copy(), tris.copy()
    for _ in range(100):
        e = edges(tris)
        fwd = set(map(tuple, e.tolist()))
        bnd = np.array([(a, b) for a, b in e.tolist() if (b, a) not in fwd], dtype=int).reshape(-1, 2)
        if len(bnd) == 0:
            break
        short = bnd[np.linalg.norm(pts[bnd[:, 0]] - pts[bnd[:, 1]], axis=1) < tol]
        if len(short) == 0:
            break
        target = np.arange(len(pts))
        busy = np.zeros(len(pts), dtype=bool)
        for a, b in short:
            if busy[a] or busy[b]:
                continue
            busy[a] = busy[b] = True
            pts[b] = 0.5 * (pts[a] + pts[b])
            target[a] = b
        tris = target[tris]
        tris = tris[(tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])]
    used = np.unique(tris)
    remap = np.full(len(pts), -1)
    remap[used] = np.arange(len(used))
    return pts[used], remap[tris]


def boundary_loops(tris: np.ndarray) -> list:
    """Closed boundary loops of an oriented triangle surface, as vertex-index arrays that
    follow the triangles' orientation. Raises InputError at a non-manifold boundary vertex."""
    e = edges(tris)
    fwd = {(int(a), int(b)) for a, b in e}
    bnd = [(a, b) for a, b in fwd if (b, a) not in fwd]
    nxt = {}
    for a, b in bnd:
        if a in nxt:
            raise InputError("the clipped surface has a non-manifold boundary vertex at the midline "
                             "plane; move the midline or change surface_spacing")
        nxt[a] = b
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt.get(v)
            if v is None:
                raise InputError("the clipped surface has an open boundary chain")
        loops.append(np.array(loop))
    return loops


def edge_adjacency(tris: np.ndarray):
    """Pairs of triangles sharing an edge: (edges (M, 2) sorted vertex pairs, t0 (M,), t1 (M,))."""
    E = np.sort(edges(tris), axis=1)
    own = np.repeat(np.arange(len(tris)), 3)
    o = np.lexsort((E[:, 1], E[:, 0]))
    Es, Os = E[o], own[o]
    same = np.all(Es[1:] == Es[:-1], axis=1)
    return Es[:-1][same], Os[:-1][same], Os[1:][same]
