"""Meshes of a cavity in tissue made with gmsh, for scenarios/verify/cavity.edp and for
trying scenarios/mesh.edp on a mesh with named labels.

  3-D: an octant of the spherical shell a <= r <= b (x, y, z >= 0), tetrahedra of size
       min(h_far, h_cavity + grading (distance to the cavity)); physical surfaces outer (1), cavity (3),
       symx (4, the plane x = 0), symy (5), symz (6); physical volume tissue (1).
  2-D: the annulus a <= r <= b; physical curves outer (1), cavity (3); surface tissue (1).

Written in gmsh's format 2.2 with $PhysicalNames; convert with preprocess/convert.py.

CLI:  python scenarios/verify/cavity_mesh.py OUT.msh [--dim 3] [--a 1e-3] [--b 5e-3]
          [--h-cavity 2e-4] [--h-far 1e-3] [--grading 0.3]
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
from preprocess.atomic import atomic_path  # noqa: E402

LABELS_3D = {"outer": 1, "cavity": 3, "symx": 4, "symy": 5, "symz": 6}
LABELS_2D = {"outer": 1, "cavity": 3}


def _classify_3d(gmsh, a, b):
    """{name: [surface tags]} of the octant shell, by the centre of mass of each surface."""
    groups = {name: [] for name in LABELS_3D}
    for _, tag in gmsh.model.getEntities(2):
        x, y, z = gmsh.model.occ.getCenterOfMass(2, tag)
        tol = 1e-6 * b
        if abs(x) < tol:
            groups["symx"].append(tag)
        elif abs(y) < tol:
            groups["symy"].append(tag)
        elif abs(z) < tol:
            groups["symz"].append(tag)
        elif (x * x + y * y + z * z) ** 0.5 < 0.5 * (a + b):
            groups["cavity"].append(tag)
        else:
            groups["outer"].append(tag)
    return groups


def _classify_2d(gmsh, a, b):
    groups = {name: [] for name in LABELS_2D}
    for _, tag in gmsh.model.getEntities(1):
        x0, y0, _, x1, y1, _ = gmsh.model.getBoundingBox(1, tag)
        groups["cavity" if max(x1 - x0, y1 - y0) < a + b else "outer"].append(tag)
    return groups


def build(path, dim=3, a=1e-3, b=5e-3, h_cavity=2e-4, h_far=1e-3, grading=0.3):
    """Mesh the shell (3-D octant) or annulus (2-D) and write it to path (.msh 2.2)."""
    if not 0 < a < b:
        raise ValueError(f"need 0 < a < b, got a = {a}, b = {b}")
    import gmsh
    gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.model.add("cavity")
        occ = gmsh.model.occ
        if dim == 3:
            shell, _ = occ.cut([(3, occ.addSphere(0, 0, 0, b))], [(3, occ.addSphere(0, 0, 0, a))])
            octant, _ = occ.intersect(shell, [(3, occ.addBox(0, 0, 0, b, b, b))])
            occ.synchronize()
            groups, labels = _classify_3d(gmsh, a, b), LABELS_3D
            gmsh.model.addPhysicalGroup(3, [t for _, t in octant], 1, name="tissue")
        else:
            annulus, _ = occ.cut([(2, occ.addDisk(0, 0, 0, b, b))], [(2, occ.addDisk(0, 0, 0, a, a))])
            occ.synchronize()
            groups, labels = _classify_2d(gmsh, a, b), LABELS_2D
            gmsh.model.addPhysicalGroup(2, [t for _, t in annulus], 1, name="tissue")
        for name, tags in groups.items():
            if not tags:
                raise RuntimeError(f"gmsh: no {name} boundary found")
            gmsh.model.addPhysicalGroup(dim - 1, tags, labels[name], name=name)
        field = gmsh.model.mesh.field
        dist = field.add("Distance")
        field.setNumbers(dist, "SurfacesList" if dim == 3 else "CurvesList", groups["cavity"])
        grade = field.add("MathEval")
        field.setString(grade, "F", f"Min({h_far}, {h_cavity} + {grading}*F{dist})")
        field.setAsBackgroundMesh(grade)
        for opt in ("MeshSizeExtendFromBoundary", "MeshSizeFromPoints", "MeshSizeFromCurvature"):
            gmsh.option.setNumber(f"Mesh.{opt}", 0)
        gmsh.model.mesh.generate(dim)
        gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
        gmsh.option.setNumber("Mesh.SaveAll", 0)
        with atomic_path(path) as tmp:
            gmsh.write(str(tmp))
    finally:
        gmsh.finalize()
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="output mesh (.msh)")
    ap.add_argument("--dim", type=int, choices=(2, 3), default=3)
    ap.add_argument("--a", type=float, default=1e-3, help="cavity radius [m]")
    ap.add_argument("--b", type=float, default=5e-3, help="outer radius [m]")
    ap.add_argument("--h-cavity", type=float, default=2e-4, help="element size at the cavity [m]")
    ap.add_argument("--h-far", type=float, default=1e-3, help="largest element size [m]")
    ap.add_argument("--grading", type=float, default=0.3, help="growth of the element size per metre from the cavity")
    args = ap.parse_args(argv)
    if not args.out.endswith(".msh"):
        print(f"error: {args.out}: the output must be a .msh file", file=sys.stderr)
        return 2
    try:
        build(args.out, args.dim, args.a, args.b, args.h_cavity, args.h_far, args.grading)
    except (ValueError, RuntimeError) as e:
        print(f"error: {args.out}: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
