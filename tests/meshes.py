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


def cube_mesh(n=3, size=0.06):
    """Vertices (nv, 3) [m], tetrahedra (nt, 4) 0-based of positive volume (six per cube,
    Kuhn split), boundary triangles (nf, 4): three vertices and a label, the face x = 0
    labelled 3 (catheter), the other faces 1 (cortex)."""
    xs = np.linspace(0, size, n + 1)
    verts = np.stack(np.meshgrid(xs, xs, xs, indexing="ij"), axis=-1).reshape(-1, 3)
    idx = lambda i, j, k: (i * (n + 1) + j) * (n + 1) + k
    corner = [(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    paths = [(0, 1, 3, 7), (0, 1, 5, 7), (0, 2, 3, 7), (0, 2, 6, 7), (0, 4, 5, 7), (0, 4, 6, 7)]
    tets = []
    for i in range(n):
        for j in range(n):
            for k in range(n):
                ids = [idx(i + a, j + b, k + c) for a, b, c in corner]
                tets += [[ids[p] for p in path] for path in paths]
    tets = np.array(tets)
    e = verts[tets[:, 1:]] - verts[tets[:, :1]]
    neg = np.linalg.det(e) < 0
    tets[neg] = tets[neg][:, [1, 0, 2, 3]]
    faces = {}
    for t in tets:
        for f in (t[[0, 1, 2]], t[[0, 1, 3]], t[[0, 2, 3]], t[[1, 2, 3]]):
            key = tuple(sorted(f))
            faces[key] = faces.get(key, 0) + 1
    bnd = np.array([f for f, count in faces.items() if count == 1])
    on_x0 = np.all(verts[bnd, 0] == 0, axis=1)
    return verts, tets, np.column_stack([bnd, np.where(on_x0, 3, 1)])


def write_medit_3d(path, verts, tets, faces, region=1):
    """A medit 3-D .mesh written by hand, as a mesher exports it (1-based, refs last)."""
    with open(path, "w") as f:
        f.write("MeshVersionFormatted 2\n\nDimension\n3\n\n")
        f.write(f"Vertices\n{len(verts)}\n")
        for x, y, z in verts:
            f.write(f"{float(x)!r} {float(y)!r} {float(z)!r} 0\n")
        f.write(f"\nTetrahedra\n{len(tets)}\n")
        for t in tets:
            f.write(" ".join(str(int(v) + 1) for v in t) + f" {region}\n")
        f.write(f"\nTriangles\n{len(faces)}\n")
        for t in faces:
            f.write(" ".join(str(int(v) + 1) for v in t[:3]) + f" {int(t[3])}\n")
        f.write("\nEnd\n")


def write_gmsh22(path, verts, cells, region=1):
    """A gmsh ASCII 2.2 .msh written as text: verts (nv, 2 or 3); cells [(gmsh type, conn
    (E, k) 0-based, physical labels (E,))] (1 line, 2 triangle, 4 tetrahedron)."""
    verts = np.column_stack([verts, np.zeros((len(verts), 3 - verts.shape[1]))])
    with open(path, "w") as f:
        f.write("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n" + f"{len(verts)}\n")
        for k, (x, y, z) in enumerate(verts):
            f.write(f"{k + 1} {float(x)!r} {float(y)!r} {float(z)!r}\n")
        rows = [(t, c, lab) for t, conn, labs in cells for c, lab in zip(conn, labs)]
        f.write(f"$EndNodes\n$Elements\n{len(rows)}\n")
        for k, (t, c, lab) in enumerate(rows):
            f.write(f"{k + 1} {t} 2 {int(lab)} {int(lab)} " + " ".join(str(int(v) + 1) for v in c) + "\n")
        f.write("$EndElements\n")
