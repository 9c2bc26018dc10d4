"""Infusion into a cavity of a linear poroelastic medium (scenarios/verify/cavity.edp): the
steady pressure and radial displacement against the closed forms of a cylindrical (2-D,
plane strain) and a spherical (3-D) cavity, with the wall traction free and with the wall
loaded by the fluid's pressure (-tractionFluid); and that boundary condition's vocabulary.

The closed forms are derived in docs/verification-cavity.md; here they are evaluated
independently of the scene and checked against the radial equations they solve."""
import math
import subprocess
import sys

import numpy as np
import pytest

from tools.ffrun import ROOT, run_scene

CAVITY = "scenarios/verify/cavity.edp"
JACOBIAN = "scenarios/verify/jacobian-check.edp"
TOL = 0.01


def closed_form(dim, a, b, Q, k, mu, lam, fluid_wall, traction=0.0):
    """(p(r), u_r(r)) of the steady infusion Q into the cavity r = a, r = b fixed and drained:
    (lam + 2 mu) div u = p + C1 (Biot coefficient 1), Darcy p' = -Q/(2 pi r k) in 2-D or
    -Q/(4 pi r^2 k) in 3-D, u(b) = 0 and sigma_rr(a) = -Pw with Pw = p(a) (fluid_wall) or
    the given traction."""
    M = lam + 2 * mu
    n = dim - 1                                   # u_r/r terms: 1 (cylinder), 2 (sphere)
    if dim == 2:
        A = Q / (2 * math.pi * k)
        p = lambda r: A * np.log(b / r)
        part = lambda r: A / M * (r / 2 * np.log(b / r) + r / 4)   # particular: div part = p/M
    else:
        B = Q / (4 * math.pi * k)
        p = lambda r: B * (1 / r - 1 / b)
        part = lambda r: B / M * (0.5 - r / (3 * b))
    # u = part(r) + C1 r/(dim M) + C2/r^n; sigma_rr = M div u - 2 n mu u/r - p = C1 - 2 n mu u/r
    wall = p(a) if fluid_wall else traction
    rows = np.array([[b / (dim * M), 1 / b ** n],
                     [1 - 2 * n * mu / (dim * M), -2 * n * mu / a ** (n + 1)]])
    rhs = np.array([-part(b), -wall + 2 * n * mu * part(a) / a])
    C1, C2 = np.linalg.solve(rows, rhs)
    u = lambda r: part(r) + C1 * r / (dim * M) + C2 / r ** n
    return p, u


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("fluid_wall", [0, 1])
def test_closed_form_solves_the_radial_equations(dim, fluid_wall):
    """Momentum M (div u)' = p', Darcy flux Q, u(b) = 0 and the wall's radial stress, by
    finite differences of the closed form."""
    a, b, Q, k, mu, lam = 1e-3, 5e-3, 2e-12, 1e-11, 1e3, 5e3
    p, u = closed_form(dim, a, b, Q, k, mu, lam, fluid_wall)
    M, n, h = lam + 2 * mu, dim - 1, 1e-8
    r = np.linspace(1.2 * a, 0.9 * b, 7)
    div = lambda r: (u(r + h) - u(r - h)) / (2 * h) + n * u(r) / r
    dp = (p(r + h) - p(r - h)) / (2 * h)
    np.testing.assert_allclose(M * (div(r + h) - div(r - h)) / (2 * h), dp, rtol=1e-4)
    area = 2 * math.pi * r if dim == 2 else 4 * math.pi * r ** 2
    np.testing.assert_allclose(-k * dp * area, Q, rtol=1e-6)
    assert abs(u(b)) < 1e-12 * abs(u(a)) and abs(p(b)) < 1e-12 * p(a)
    du = (u(a + h) - u(a - h)) / (2 * h)
    sigma_rr = M * du + n * lam * u(a) / a - p(a)
    assert sigma_rr == pytest.approx(-p(a) if fluid_wall else 0.0, abs=1e-6 * p(a))


def _check_against_closed_form(run):
    res = run.result("cavity-result")
    p, u = closed_form(int(res["dimension"]), res["a"], res["b"], res["Q"], res["k"], res["muS"],
                       res["lambdaS"], bool(res["fluidWall"]))
    # the scene's own closed form is this one
    assert res["pExact"] == pytest.approx(p(res["a"]), rel=1e-9)
    assert res["urExact"] == pytest.approx(u(res["a"]), rel=1e-9)
    # the finite elements within 1 %, at the wall and at every vertex
    assert abs(res["pWall"] - p(res["a"])) < TOL * p(res["a"]), res
    assert abs(res["urWall"] - u(res["a"])) < TOL * abs(u(res["a"])), res
    assert res["errP"] < TOL and res["errU"] < TOL, res
    return res


def test_cylindrical_cavity_both_walls():
    free = _check_against_closed_form(run_scene(CAVITY))
    fluid = _check_against_closed_form(run_scene(CAVITY, "-tractionFluid", "cavity"))
    assert not free["fluidWall"] and fluid["fluidWall"]
    # the same Darcy flow; a free wall is pulled in by the seepage drag, the loaded one pushed out
    assert free["pWall"] == pytest.approx(fluid["pWall"], rel=1e-6)   # steady to ~1e-8
    assert free["urWall"] < 0 < fluid["urWall"]


def _octant_mesh(tmp_path):
    msh, mesh = tmp_path / "octant.msh", tmp_path / "octant.mesh"
    subprocess.run([sys.executable, "scenarios/verify/cavity_mesh.py", str(msh), "--dim", "3", "--b", "3e-3",
                    "--h-cavity", "5e-5", "--h-far", "4e-4", "--grading", "0.12"], cwd=ROOT, check=True)
    subprocess.run([sys.executable, "-m", "preprocess.convert", str(msh), str(mesh),
                    "--require-labels", "1", "3", "4", "5", "6", "--brain-extent", "1e-3", "1"],
                   cwd=ROOT, check=True, capture_output=True)
    return str(mesh)


def test_spherical_cavity_both_walls(tmp_path):
    mesh = _octant_mesh(tmp_path)
    common = ("-mesh", mesh, "-residualForm", "varf", "-linearOperator", "folded")
    free = _check_against_closed_form(run_scene(CAVITY, *common, defines={"dimension": 3}))
    fluid = _check_against_closed_form(run_scene(CAVITY, *common, "-tractionFluid", "cavity",
                                                 defines={"dimension": 3}))
    assert free["urWall"] < 0 < fluid["urWall"]


def test_the_fluid_pressure_wall_enters_the_jacobian_check():
    """The finite-difference check's scene carries -tractionFluid: its pI -> u block changes
    when the condition is taken away (and both versions agree with the differences)."""
    def block(*args):
        run = run_scene(JACOBIAN, *args)
        assert "all blocks agree" in run.stdout
        line = next(l for l in run.stdout.splitlines() if l.strip().startswith("pI -> u"))
        return float(line.split("|J d|")[1].split()[0])
    assert abs(block() - block("-tractionFluid", "")) > 1e-3 * block()


@pytest.mark.parametrize("args,message", [
    (("-tractionFluid", "outer"), "-uFixed and -tractionFluid both name label 1"),
    (("-tractionFluid", "cavity", "-traction", "cavity:5"), "-traction and -tractionFluid both name label 3"),
    (("-tractionFluid", "cavity:5"), "-tractionFluid 'cavity:5': takes labels only"),
    (("-tractionFluid", "wall"), "unknown boundary label 'wall'"),
])
def test_tractionfluid_refuses_bad_lists(args, message):
    run = run_scene(CAVITY, *args, check=False)
    assert run.returncode != 0 and message in run.stdout + run.stderr, run.stdout[-2000:]


def test_tractionfluid_needs_a_deforming_skeleton():
    run = run_scene("scenarios/verify/line-source-2d.edp", "-tractionFluid", "catheter", check=False)
    assert run.returncode != 0
    assert "boundary conditions on u given, but the scene has a rigid skeleton" in run.stdout + run.stderr
