"""tools/bench/fenicsx-biot.py: the consolidation benchmark of tools/bench/bare-biot.edp in FEniCSx.

Same problem, mesh, boundary conditions, constants and 20 implicit Euler steps as the bare
FreeFEM yardstick, so the two can be timed side by side. Each step builds a new matrix and
right-hand side and factorises it afresh with MUMPS (PETSc KSP preonly + PC lu), as the
FreeFEM script does with `matrix A = biot(Xh, Xh)` and `A^-1*b`.
--reuse: the best practice for this linear problem, as the project does with its constant
operator and held factorization: A is assembled and factorised once (MUMPS through KSP
preonly/LU, operators set once), each step re-assembles only the right-hand side and
back-substitutes.
Prints "fenicsx-result n .. dofs .. assembly .. solve .. settlement .." (seconds per step,
medians taken as FreeFEM's sorted[10] of 20; with --reuse also "setup ..", the one-time
assembly and factorisation), then the same medians in wall-clock time.

Run it in .venv-fenicsx (tools/bench/requirements-fenicsx.txt), on one process:
    OMP_NUM_THREADS=1 .venv-fenicsx/bin/python tools/bench/fenicsx-biot.py -n 64
"""

import argparse
import os

# One BLAS/OpenMP thread, like the single-thread FreeFEM runs; set before the libraries load.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time

import dolfinx_solver  # noqa: F401  (the wheel needs mpi4py's libmpi loaded before dolfinx)
import basix.ufl
import numpy as np
import ufl
from dolfinx import fem, mesh
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

STEPS = 20
SIDE = 0.01  # m, square(n, n, [0.01*x, 0.01*y])
MU, LAMBDA = 1e3, 5e3
NS0, NI0, NB0 = 0.75, 0.2, 0.05
K, GAMMA_IR = 1e-7, 993.0 * 9.81
ALPHA, BETA = NI0 / (NI0 + NB0), NS0 + NI0
DT, TOP_LOAD = 0.5, 1.0
# FreeFEM's labels of square(): 1 bottom, 2 right, 3 top, 4 left.
BOTTOM, RIGHT, TOP, LEFT = 1, 2, 3, 4


def build_mesh(n):
    # DiagonalType.right cuts each square along (0,0)-(1,1), the diagonal FreeFEM's square uses,
    # so both codes have the same 2 n^2 triangles.
    msh = mesh.create_rectangle(MPI.COMM_WORLD, [[0.0, 0.0], [SIDE, SIDE]], [n, n],
                                mesh.CellType.triangle, diagonal=mesh.DiagonalType.right)
    fdim = msh.topology.dim - 1
    tol = 1e-10 * SIDE
    sides = {BOTTOM: lambda x: np.isclose(x[1], 0.0, atol=tol),
             RIGHT: lambda x: np.isclose(x[0], SIDE, atol=tol),
             TOP: lambda x: np.isclose(x[1], SIDE, atol=tol),
             LEFT: lambda x: np.isclose(x[0], 0.0, atol=tol)}
    facets, labels = [], []
    for label, where in sides.items():
        found = mesh.locate_entities_boundary(msh, fdim, where)
        facets.append(found)
        labels.append(np.full_like(found, label))
    facets, labels = np.concatenate(facets), np.concatenate(labels)
    # Corner vertices are not facets, so each boundary facet has exactly one label.
    order = np.argsort(facets)
    tags = mesh.meshtags(msh, fdim, facets[order], labels[order])
    return msh, tags


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=32, help="square(n, n): n cells per side")
    parser.add_argument("--reuse", action="store_true",
                        help="assemble and factorise A once, re-assemble only the right-hand side each step")
    args = parser.parse_args()

    msh, tags = build_mesh(args.n)
    cell = msh.basix_cell()
    # Taylor-Hood: P2 displacement, P1 pressure, one monolithic space like FreeFEM's [P2, P2, P1].
    taylor_hood = basix.ufl.mixed_element([basix.ufl.element("Lagrange", cell, 2, shape=(2,)),
                                           basix.ufl.element("Lagrange", cell, 1)])
    W = fem.functionspace(msh, taylor_hood)
    ndofs = W.dofmap.index_map.size_global * W.dofmap.index_map_bs

    fdim = msh.topology.dim - 1
    msh.topology.create_connectivity(fdim, msh.topology.dim)

    def zero_on(sub, *labels):
        facets = np.concatenate([tags.find(label) for label in labels])
        dofs = fem.locate_dofs_topological(sub, fdim, facets)
        return fem.dirichletbc(PETSc.ScalarType(0.0), dofs, sub)

    ux_space, uy_space, p_space = W.sub(0).sub(0), W.sub(0).sub(1), W.sub(1)
    # on(1, ux=0, uy=0) + on(2, 4, ux=0) + on(3, p=0)
    bcs = [zero_on(ux_space, BOTTOM, RIGHT, LEFT), zero_on(uy_space, BOTTOM),
           zero_on(p_space, TOP)]

    u, p = ufl.TrialFunctions(W)
    v, q = ufl.TestFunctions(W)
    w_old = fem.Function(W)  # [uxo, uyo, po]
    u_old, _ = ufl.split(w_old)
    dx = ufl.Measure("dx", domain=msh)
    ds = ufl.Measure("ds", domain=msh, subdomain_data=tags)

    def eps(w):
        return ufl.sym(ufl.grad(w))

    # The varf of bare-biot.edp term by term; FreeFEM's eps'*eps with the sqrt(2) shear
    # component is the full symmetric-gradient contraction eps(u):eps(v).
    a = (2.0 * MU * ufl.inner(eps(u), eps(v)) + LAMBDA * ufl.div(u) * ufl.div(v)
         - ALPHA * p * ufl.div(v) + BETA * ufl.div(u) * q / DT
         + K / GAMMA_IR * ufl.inner(ufl.grad(p), ufl.grad(q))) * dx
    # The top load pushes down: FreeFEM's "- int1d(Th, 3)(topLoad*vy)" in the varf.
    L = BETA * ufl.div(u_old) * q / DT * dx - TOP_LOAD * v[1] * ds(TOP)
    # Compiled once, outside the timed loop (FreeFEM parses its varf before the loop too).
    a_form, L_form = fem.form(a), fem.form(L)

    wh = fem.Function(W)
    if args.reuse:
        times = steps_reused(msh, a_form, L_form, bcs, wh, w_old)
    else:
        times = steps_refactorized(msh, a_form, L_form, bcs, wh, w_old)

    # settlement = min of the uy dofs, FreeFEM's uy[].min
    _, uy_dofs = uy_space.collapse()
    settlement = msh.comm.allreduce(wh.x.array[uy_dofs].min(), op=MPI.MIN)
    report(args.n, ndofs, settlement, *times)


def lu_solver(comm, A):
    """KSP preonly + PC lu with MUMPS on A (factorised at the first solve or setUp)."""
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    ksp.setType(PETSc.KSP.Type.PREONLY)
    pc = ksp.getPC()
    pc.setType(PETSc.PC.Type.LU)
    pc.setFactorSolverType("mumps")
    return ksp


def checked_solve(ksp, b, wh):
    ksp.solve(b, wh.x.petsc_vec)
    if ksp.getConvergedReason() < 0:
        raise RuntimeError(f"KSP failed: reason {ksp.getConvergedReason()}")
    wh.x.scatter_forward()


def rhs(L_form, a_form, bcs, b=None):
    """The right-hand side with the Dirichlet rows (into b when given)."""
    if b is None:
        b = fem_petsc.assemble_vector(L_form)
    else:
        with b.localForm() as local:
            local.set(0.0)
        fem_petsc.assemble_vector(b, L_form)
    fem_petsc.apply_lifting(b, [a_form], bcs=[bcs])
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    fem_petsc.set_bc(b, bcs)
    return b


def steps_reused(msh, a_form, L_form, bcs, wh, w_old):
    """A assembled and factorised once; per step the right-hand side and a back-substitution."""
    c0, w0 = time.process_time(), time.perf_counter()
    A = fem_petsc.assemble_matrix(a_form, bcs=bcs)
    A.assemble()
    ksp = lu_solver(msh.comm, A)
    ksp.setUp()   # the symbolic and numeric factorisation, once
    setup = {"cpu": time.process_time() - c0, "wall": time.perf_counter() - w0}
    b = fem_petsc.create_vector(fem.extract_function_spaces(L_form))
    t_assembly = {"cpu": [], "wall": []}
    t_solve = {"cpu": [], "wall": []}
    for _ in range(STEPS):
        c0, w0 = time.process_time(), time.perf_counter()
        rhs(L_form, a_form, bcs, b)
        c1, w1 = time.process_time(), time.perf_counter()
        checked_solve(ksp, b, wh)
        c2, w2 = time.process_time(), time.perf_counter()
        w_old.x.array[:] = wh.x.array
        t_assembly["cpu"].append(c1 - c0); t_solve["cpu"].append(c2 - c1)
        t_assembly["wall"].append(w1 - w0); t_solve["wall"].append(w2 - w1)
    ksp.destroy(); A.destroy(); b.destroy()
    return t_assembly, t_solve, setup


def steps_refactorized(msh, a_form, L_form, bcs, wh, w_old):
    """Each step a new matrix, right-hand side and factorisation."""
    t_assembly = {"cpu": [], "wall": []}
    t_solve = {"cpu": [], "wall": []}
    for _ in range(STEPS):
        c0, w0 = time.process_time(), time.perf_counter()
        # A fresh matrix (sparsity included) each step, as FreeFEM's `matrix A = biot(Xh, Xh)`.
        A = fem_petsc.assemble_matrix(a_form, bcs=bcs)
        A.assemble()
        b = rhs(L_form, a_form, bcs)
        c1, w1 = time.process_time(), time.perf_counter()
        # A new KSP on the new matrix: symbolic + numeric factorisation every step, like A^-1*b.
        ksp = lu_solver(msh.comm, A)
        checked_solve(ksp, b, wh)
        c2, w2 = time.process_time(), time.perf_counter()
        w_old.x.array[:] = wh.x.array  # uxo[] = ux[]
        t_assembly["cpu"].append(c1 - c0); t_solve["cpu"].append(c2 - c1)
        t_assembly["wall"].append(w1 - w0); t_solve["wall"].append(w2 - w1)
        ksp.destroy(); A.destroy(); b.destroy()
    return t_assembly, t_solve, None


def report(n, ndofs, settlement, t_assembly, t_solve, setup):
    def median(values):
        return sorted(values)[STEPS // 2]  # FreeFEM's tAssembly.sort; tAssembly[10]

    # CPU time first, to match FreeFEM's clock(); wall time on a second line.
    for tag, clock in (("fenicsx-result", "cpu"), ("fenicsx-wall", "wall")):
        line = (f"{tag} n {n} dofs {ndofs} assembly {median(t_assembly[clock]):.6g}"
                f" solve {median(t_solve[clock]):.6g}")
        if setup is not None:
            line += f" setup {setup[clock]:.6g}"
        if tag == "fenicsx-result":
            line += f" settlement {settlement:.10g}"
        print(line)


if __name__ == "__main__":
    main()
