"""Run scenarios/mesh.edp on a mesh of your own: the dimension and the label names come from
the file, the rest of the command line goes to the scene.

  python scenarios/mesh.py [--brain-extent MIN MAX] my.msh -pIFlux catheter:vbarI -out results/my
  make run-mesh MESH=my.msh ARGS="-pIFlux catheter:vbarI -pIFixed cortex:0 -out results/my"

- a gmsh .msh is converted the project's way (preprocess/convert.py, which refuses inverted,
  NaN and millimetre meshes: --brain-extent MIN MAX [m] sets the plausible largest extent)
  to the .mesh beside it, unless that one is newer;
- dimension: 3 if the mesh has tetrahedra, else 2 (passed as -Ddimension=3; a -Ddimension
  of your own wins);
- labels: a gmsh .msh's physical names of the boundary entities (curves in 2-D, surfaces in
  3-D) become -labelNames name=tag,... unless you give -labelNames (a medit .mesh has no
  names: give them, or use the numbers).
Exits with the scene's status; 2 with one line "error: <file>: <problem>" when the mesh
cannot be read.
"""
import os
import subprocess
import sys
import warnings

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from tools.ffrun import freefem_env  # noqa: E402

SCENE = "scenarios/mesh.edp"


class MeshError(Exception):
    pass


def read_mesh_info(path):
    """(dimension, {boundary label name: number}) of a .msh or .mesh file."""
    import meshio

    if not os.path.isfile(path):
        raise MeshError("mesh file not found")
    if path.endswith(".msh"):
        reader = meshio.gmsh.read
    elif path.endswith(".mesh"):
        reader = meshio.medit.read
    else:
        raise MeshError("unknown mesh format (expected gmsh .msh or medit .mesh)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mesh = reader(path)
    except Exception as exc:        # meshio raises ReadError, ValueError, KeyError, ...
        raise MeshError(f"cannot be read ({' '.join(str(exc).split())})") from None
    types = {block.type for block in mesh.cells}
    if "tetra" in types:
        dim = 3
    elif "triangle" in types:
        dim = 2
    else:
        raise MeshError("the mesh has neither triangles nor tetrahedra")
    names = {name: int(tag) for name, (tag, entity_dim) in
             ((n, v[:2]) for n, v in mesh.field_data.items()) if int(entity_dim) == dim - 1}
    return dim, names


def scene_command(path, dim, names, args):
    """The FreeFem++ command line of the scene for the mesh at path and the user's args."""
    cmd = [os.environ.get("FREEFEM", "FreeFem++"), "-nw", "-ns", "-v", "0", SCENE]
    if dim == 3 and not any(a.startswith("-Ddimension=") for a in args):
        cmd.append("-Ddimension=3")
    cmd += ["-mesh", path]
    if names and "-labelNames" not in args:
        cmd += ["-labelNames", ",".join(f"{n}={t}" for n, t in sorted(names.items(), key=lambda kv: kv[1]))]
    return cmd + list(args)


def converted(msh, extent):
    """The medit .mesh beside msh, made by preprocess/convert.py unless newer than msh."""
    target = msh[:-len(".msh")] + ".mesh"
    if os.path.exists(target) and os.path.getmtime(target) >= os.path.getmtime(msh):
        return target
    cmd = [sys.executable, "-m", "preprocess.convert", msh, target, "--require-labels"]
    if extent:
        cmd += ["--brain-extent", *extent]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise MeshError(proc.stderr.strip().split(": ", 2)[-1] or "preprocess/convert.py failed")
    return target


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    extent = None
    if argv[:1] == ["--brain-extent"]:
        extent, argv = argv[1:3], argv[3:]
    if not argv or argv[0].startswith("-"):
        print("usage: python scenarios/mesh.py [--brain-extent MIN MAX] MESH.msh|MESH.mesh [scene arguments ...]",
              file=sys.stderr)
        return 2
    path = os.path.abspath(argv[0])
    try:
        dim, names = read_mesh_info(path)
        if path.endswith(".msh"):
            path = converted(path, extent)
        cmd = scene_command(path, dim, names, argv[1:])
    except MeshError as exc:
        print(f"error: {argv[0]}: {exc}", file=sys.stderr)
        return 2
    print(" ".join(cmd), flush=True)
    return subprocess.run(cmd, cwd=ROOT, env=freefem_env()).returncode


if __name__ == "__main__":
    sys.exit(main())
