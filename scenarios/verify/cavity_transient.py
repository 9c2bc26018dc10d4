"""The transient of the infused cavity (scenarios/verify/cavity.edp) at the wall against the
inverted Laplace transform (cavity_closed_form.py): the runs of make verify (to 1 %) and the
helpers tests/test_cavity.py runs its cheaper checks with.

A case is a mesh, a time-step schedule (snapshot times: with fixed control and a huge dt0 the
scene steps from one to the next) and the fractions of tau = b^2/(k M) compared there. A
step's error at t is made in the decade before t, so the 3-D schedule counts steps per decade:
fine where a comparison follows, coarse elsewhere (BDF2, no extrapolation).

CLI:  python -m scenarios.verify.cavity_transient --dim 3 [--fluid-wall] --out RUN_DIR [--tol 0.01]
prints one line, e.g.
  cavity-transient dim 3 wall free vertices 4655 steps 21 t/tau 0.1,1 errP ... errU ... tol 0.01 result PASS
(errP, errU: the signed relative errors of the wall's mean pI and u_r at those fractions)
and exits 1 when one exceeds tol (as the verification scenes do).
"""
import argparse
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
sys.path.insert(0, ROOT)
import cavity_closed_form as ccf  # noqa: E402
from tools.ffrun import run_scene  # noqa: E402

CAVITY = "scenarios/verify/cavity.edp"
K_DARCY = 1e-7 / (0.993e3 * 9.81)        # the scene's KIbar/(rhoIR gravity)
MU, LAM = 1e3, 5e3                       # its muS, lambdaS
OCTANT_B = 3e-3                          # the octant's outer radius (a = 1 mm)
OCTANT_ARGS = ("-residualForm", "varf", "-linearOperator", "folded")
FRACTIONS = (0.01, 0.1, 1.0)

# make verify's cases. 2-D: the ring (a = 0.5 mm, b = 10 mm) graded to 50 um at the cavity.
# 3-D: the octant (a = 1 mm, b = 3 mm) at 50 um on the cavity, the size growing by 0.12 per
# unit distance (the steady check's mesh; its steady wall pressure is 0.49 % low: the error,
# about 57 (h/a)^2 + 20 grading^2 percent, is as much the graded bulk's as the wall's). The
# comparison is at 0.1 and 1 tau: at 0.01 tau (a diffusion length of 0.3 mm, six wall
# elements) the traction-free wall's u_r is 1.3 % low, the mesh's error. One implicit Euler
# step to 0.01 tau, then 16 and 4 steps in the decades ending at 0.1 and 1 tau: the time error
# of this schedule (wall_fd on the same steps) is at most 0.15 % there.
CASES = {
    2: dict(args=("-hCath", "5e-5", "-hFront", "5e-4", "-hFar", "5e-4"), b=1e-2, first=1e-3, per_decade=8,
            fractions=FRACTIONS),
    3: dict(mesh=dict(h_cavity=5e-5, h_far=4e-4, grading=0.12), b=OCTANT_B, first=1e-2, per_decade=(16, 4),
            fractions=(0.1, 1.0)),
}


def tau_of(b):
    return b * b / (K_DARCY * (LAM + 2 * MU))


def octant_mesh(folder, h_cavity, h_far, grading):
    """The gmsh octant of the spherical shell (cavity_mesh.py), converted to FreeFEM's .mesh."""
    msh, mesh = os.path.join(folder, "octant.msh"), os.path.join(folder, "octant.mesh")
    subprocess.run([sys.executable, os.path.join(HERE, "cavity_mesh.py"), msh, "--dim", "3", "--b", str(OCTANT_B),
                    "--h-cavity", str(h_cavity), "--h-far", str(h_far), "--grading", str(grading)],
                   cwd=ROOT, check=True)
    subprocess.run([sys.executable, "-m", "preprocess.convert", msh, mesh,
                    "--require-labels", "1", "3", "4", "5", "6", "--brain-extent", "1e-3", "1"],
                   cwd=ROOT, check=True, capture_output=True)
    return mesh


def wall_series(scene_args, tau, times, fractions, scheme="bdf2", defines=None, out=None, timeout=1800):
    """Run the scene through the snapshot times (from rest); its wall pI and u_r at the
    fractions of tau, and its cavity-result line."""
    run = run_scene(CAVITY, *scene_args, "-timeScheme", scheme, "-vbarI", "-3.33e-9", "-dtControl", "fixed",
                    "-dt0", "1e9", "-dtMax", "1e9", "-tEnd", f"{times[-1]:.12g}",
                    "-snapshots", ",".join(f"{t:.12g}" for t in times[:-1]), "-vtk", "0",
                    "-checkpointInterval", "-1", defines=defines, out=out, timeout=timeout)
    res = run.result("cavity-result")
    if abs(res["tau"] / tau - 1) > 1e-6:
        raise RuntimeError(f"the scene's tau {res['tau']} is not the case's {tau}")
    t = run.norms["t"]
    rows = [int(np.argmin(abs(t - f * tau))) for f in fractions]
    if not np.allclose(t[rows], [f * tau for f in fractions], rtol=1e-9):
        raise RuntimeError(f"no snapshot at each of {fractions} tau")
    return run.norms["pIWall"][rows], run.norms["urWall"][rows], res


def exact_at(res, times):
    """The inverted transform at the wall, for the a, b, Q and moduli the scene reports."""
    return np.array(ccf.wall_transient(int(res["dimension"]), res["a"], res["b"], res["Q"], res["k"], res["muS"],
                                       res["lambdaS"], bool(res["fluidWall"]), times))


def relative_errors(p, u, res, tau, fractions):
    """Signed relative errors of the wall pI and u_r at the fractions of tau."""
    exact = exact_at(res, [f * tau for f in fractions])
    return p / exact[:, 0] - 1, u / exact[:, 1] - 1


def run_case(dim, fluid_wall, out):
    """make verify's case, run in the folder out (its mesh in out-mesh): the signed errors at
    the case's fractions, the cavity-result fields and the number of steps."""
    case = CASES[dim]
    if dim == 3:
        os.makedirs(out + "-mesh", exist_ok=True)
        args = ("-mesh", os.path.abspath(octant_mesh(out + "-mesh", **case["mesh"]))) + OCTANT_ARGS
    else:
        args = case["args"]
    if fluid_wall:
        args += ("-tractionFluid", "cavity")
    tau = tau_of(case["b"])
    times = ccf.geometric_times(tau, first=case["first"], per_decade=case["per_decade"])
    # a 3-D run outlasts run_scene's default timeout on a loaded machine
    p, u, res = wall_series(args, tau, times, case["fractions"], defines={"dimension": dim} if dim == 3 else None,
                            out=os.path.abspath(out), timeout=6 * 3600)
    err_p, err_u = relative_errors(p, u, res, tau, case["fractions"])
    return err_p, err_u, res, len(times)   # the first step is from rest to times[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dim", type=int, choices=(2, 3), required=True)
    ap.add_argument("--fluid-wall", action="store_true", help="the wall loaded by the fluid's pressure")
    ap.add_argument("--out", required=True, help="the run's folder (a 3-D mesh goes to OUT-mesh)")
    ap.add_argument("--tol", type=float, default=0.01, help="accepted relative error")
    args = ap.parse_args(argv)
    err_p, err_u, res, steps = run_case(args.dim, args.fluid_wall, args.out)
    ok = bool((abs(err_p) <= args.tol).all() and (abs(err_u) <= args.tol).all())
    show = lambda v: ",".join(f"{x:.4g}" for x in v)
    print(f"cavity-transient dim {args.dim} wall {'fluid' if args.fluid_wall else 'free'}"
          f" vertices {int(res['vertices'])} steps {steps} t/tau {show(CASES[args.dim]['fractions'])}"
          f" errP {show(err_p)} errU {show(err_u)} tol {args.tol:g} result {'PASS' if ok else 'FAIL'}", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
