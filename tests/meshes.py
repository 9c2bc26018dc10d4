"""Tiny meshes and field files written by the tests themselves (FreeFEM's formats)."""
import numpy as np


def square_mesh(n=4, size=0.01):
    """Vertices (nv, 2) [m], triangles (nt, 3) 0-based, boundary edges (ne, 2) with labels
    bottom=1, right=2, top=3, left=4 (as FreeFEM's square())."""
    xs = np.linspace(0, size, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="xy")
    verts = np.column_stack([X.ravel(), Y.ravel()])
    idx = lambda i, j: j * (n + 1) + i
    tris = []
    for j in range(n):
        for i in range(n):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            tris += [(a, b, c), (a, c, d)]
    edges = []
    for i in range(n):
        edges += [(idx(i, 0), idx(i + 1, 0), 1), (idx(n, i), idx(n, i + 1), 2),
                  (idx(i + 1, n), idx(i, n), 3), (idx(0, i + 1), idx(0, i), 4)]
    return verts, np.array(tris), np.array(edges)


def write_medit_2d(path, verts, tris, edges, region=1):
    with open(path, "w") as f:
        f.write("MeshVersionFormatted 2\nDimension 2\n")
        f.write(f"Vertices\n{len(verts)}\n")
        for x, y in verts:
            f.write(f"{float(x)!r} {float(y)!r} 0\n")
        f.write(f"Triangles\n{len(tris)}\n")
        for t in tris:
            f.write(f"{t[0] + 1} {t[1] + 1} {t[2] + 1} {region}\n")
        f.write(f"Edges\n{len(edges)}\n")
        for e in edges:
            f.write(f"{e[0] + 1} {e[1] + 1} {e[2]}\n")
        f.write("End\n")


def write_freefem_array(path, values):
    """A per-vertex field file as FreeFEM's `file << f[]` writes it: count, then values."""
    values = np.asarray(values, float).ravel()
    with open(path, "w") as f:
        f.write(f"{len(values)}\n")
        f.write("\n".join(repr(float(v)) for v in values))
        f.write("\n")


def square_mesh_file(tmp_path_factory, n):
    """A medit file of square_mesh(n) in a fresh temporary folder (for module fixtures)."""
    path = tmp_path_factory.mktemp("mesh") / f"square-{n}.mesh"
    write_medit_2d(str(path), *square_mesh(n))
    return str(path)
