"""Infusion into a cavity of a linear poroelastic medium (scenarios/verify/cavity.edp): the
steady pressure and radial displacement against the closed forms of a cylindrical (2-D,
plane strain) and a spherical (3-D) cavity, with the wall traction free and with the wall
loaded by the fluid's pressure (-tractionFluid); the transient at the wall against the
inverted Laplace transform (scenarios/verify/cavity_closed_form.py), itself checked against
the steady state and an independent finite-difference solve; and the boundary condition's
vocabulary.

The closed forms are derived in docs/verification-cavity.md; here they are evaluated
independently of the scene and checked against the radial equations they solve."""
import math
import sys

import numpy as np
import pytest

from tools.ffrun import ROOT, run_scene

sys.path.insert(0, f"{ROOT}/scenarios/verify")
import cavity_closed_form as ccf  # noqa: E402
import cavity_transient as ct  # noqa: E402

CAVITY = "scenarios/verify/cavity.edp"
JACOBIAN = "scenarios/verify/jacobian-check.edp"
TOL = 0.01


# the steady closed form (scenarios/verify/cavity_closed_form.py): (p(r), u_r(r)) of the
# infusion Q into the cavity r = a, r = b fixed and drained, the wall loaded by p(a) or a traction
closed_form = ccf.steady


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


def test_spherical_cavity_both_walls(tmp_path):
    mesh = ct.octant_mesh(str(tmp_path), h_cavity=5e-5, h_far=4e-4, grading=0.12)
    common = ("-mesh", mesh) + ct.OCTANT_ARGS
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


# ---- the transient ----------------------------------------------------------------------
K_DARCY, MU, LAM = ct.K_DARCY, ct.MU, ct.LAM
SPHERE_TRANSIENT_TOL = 0.03
TAU_FRACTIONS = ct.FRACTIONS           # early, mid, late: t/tau, tau = b^2/(k M)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("fluid_wall", [0, 1])
def test_transient_tends_to_the_steady_state(dim, fluid_wall):
    a, b, Q = 5e-4, 1e-2, 1e-12
    tau = b * b / (K_DARCY * (LAM + 2 * MU))
    (p, u), = ccf.wall_transient(dim, a, b, Q, K_DARCY, MU, LAM, fluid_wall, [30 * tau])
    ps, us = ccf.steady(dim, a, b, Q, K_DARCY, MU, LAM, fluid_wall)
    assert p == pytest.approx(ps(a), rel=1e-7) and u == pytest.approx(us(a), rel=1e-7)
    if fluid_wall:
        return
    # from rest, a traction-free wall: at 1e-6 tau the wall pressure is that of planar
    # diffusion from the wall, p = 2 q sqrt(c t/pi)/k (the loaded wall is not: its load,
    # carried at once through the incompressible medium, is the uniform part C(t))
    t = 1e-6 * tau
    (p0, _), = ccf.wall_transient(dim, a, b, Q, K_DARCY, MU, LAM, fluid_wall, [t])
    q = Q / (2 * math.pi * a) if dim == 2 else Q / (4 * math.pi * a * a)
    assert p0 == pytest.approx(2 * q * math.sqrt(K_DARCY * (LAM + 2 * MU) * t / math.pi) / K_DARCY, rel=0.05)


@pytest.mark.parametrize("dim,fluid_wall", [(2, 0), (2, 1), (3, 0), (3, 1)])
def test_transient_agrees_with_finite_differences(dim, fluid_wall):
    """The inverted transform against the coupled radial u-p equations solved by finite
    differences (BDF2): a check of the reduction M div u = p + C(t) and of the inversion."""
    a, b, Q = 5e-4, 1e-2, 1e-12
    tau = b * b / (K_DARCY * (LAM + 2 * MU))
    times = [f * tau for f in TAU_FRACTIONS]
    exact = ccf.wall_transient(dim, a, b, Q, K_DARCY, MU, LAM, fluid_wall, times)
    fd = ccf.wall_fd(dim, a, b, Q, K_DARCY, MU, LAM, fluid_wall, times)
    np.testing.assert_allclose(np.array(fd), np.array(exact), rtol=5e-3)


def _transient_runs(scene_args, tau, per_decade, first, fractions, defines=None, scheme="euler"):
    """The scene's wall series at the fractions of tau: with implicit Euler from per_decade and
    per_decade/2 steps per decade, extrapolated (Richardson, order 1); with BDF2 from
    per_decade steps per decade as they are."""
    series = {}
    for n in ((per_decade,) if scheme == "bdf2" else (per_decade, per_decade // 2)):
        times = ccf.geometric_times(tau, first=first, per_decade=n)
        series[n] = ct.wall_series(scene_args, tau, times, fractions, scheme, defines)
    if scheme == "bdf2":
        pf, uf, res = series[per_decade]
        return pf, uf, pf, uf, res
    (pf, uf, res), (pc, uc, _) = series[per_decade], series[per_decade // 2]
    return ccf.richardson(pf, pc), ccf.richardson(uf, uc), pf, uf, res


def _check_transient(scene_args, tau, per_decade, first, tol, fractions=TAU_FRACTIONS, defines=None, scheme="euler"):
    p, u, p_raw, u_raw, res = _transient_runs(scene_args, tau, per_decade, first, fractions, defines, scheme)
    exact = ct.exact_at(res, [f * tau for f in fractions])
    err_p, err_u = abs(p / exact[:, 0] - 1), abs(u / exact[:, 1] - 1)
    print("cavity-transient", int(res["dimension"]), int(res["fluidWall"]), "t/tau", fractions,
          "errP", err_p, "errU", err_u, "raw errP", abs(p_raw / exact[:, 0] - 1), "raw errU",
          abs(u_raw / exact[:, 1] - 1))
    assert (err_p < tol).all() and (err_u < tol).all(), (err_p, err_u)
    return res


@pytest.mark.parametrize("fluid_wall", [0, 1])
def test_cylindrical_cavity_transient(fluid_wall):
    case = ct.CASES[2]    # make verify's, the whole check
    wall = ("-tractionFluid", "cavity") if fluid_wall else ()
    _check_transient(case["args"] + wall, ct.tau_of(case["b"]), per_decade=case["per_decade"], first=case["first"],
                     tol=TOL, scheme="bdf2")


def test_the_interstitial_pressure_wall_grows_a_mode_with_blood():
    """With a blood fraction (alpha = nI/(nI + nB0) < 1) a wall loaded by pI makes the
    skeleton carry (1 - alpha) pI: a radial mode grows when the drained rim is close; loaded
    by the mixture pressure, or without blood, or traction free, every mode decays."""
    import wall_stability as ws
    a, b = 5e-4, 2e-3
    rate = lambda wall, alpha=0.8, beta=0.95: ws.largest_growth_rate(2, a, b, K_DARCY, MU, LAM, alpha, beta, wall)
    assert rate("pI") > 1.0
    assert rate("mixture") < 0 and rate("free") < 0 and rate("pI", 1.0, 1.0) < 0


@pytest.mark.parametrize("fluid_wall", [0, 1])
def test_spherical_cavity_transient(fluid_wall, tmp_path):
    """A coarser check than the cylinder's (3-D steps are dear): a mesh of h = 0.1 mm at the
    cavity, 4 and 2 steps per decade from 0.01 tau, compared at 0.1 and 1 tau within 3 %: the
    error is this mesh's (its steady error is 1.3-2.1 %) and, at 0.1 tau, the extrapolated
    steps' too (wall_fd on the same steps: up to 1.4 % in pI and 2.6 % in u_r). The 1 % check
    is make verify's (scenarios/verify/cavity_transient.py)."""
    mesh = ct.octant_mesh(str(tmp_path), h_cavity=1e-4, h_far=5e-4, grading=0.2)
    args = ("-mesh", mesh) + ct.OCTANT_ARGS
    wall = ("-tractionFluid", "cavity") if fluid_wall else ()
    tau = ct.tau_of(ct.OCTANT_B)
    _check_transient(args + wall, tau, per_decade=4, first=1e-2, tol=SPHERE_TRANSIENT_TOL, fractions=(0.1, 1.0),
                     defines={"dimension": 3})


def test_geometric_times_per_decade_counts():
    t = ccf.geometric_times(2.0, first=1e-3, per_decade=(2, 3))
    assert t[0] == 2e-3 and t[-1] == pytest.approx(0.2, rel=1e-12) and t[2] == pytest.approx(0.02, rel=1e-12)
    np.testing.assert_allclose(np.diff(np.log10(t)), [1 / 2] * 2 + [1 / 3] * 3, rtol=1e-9)


@pytest.mark.parametrize("fluid_wall", [0, 1])
def test_the_3d_verify_schedule_leaves_the_mesh_most_of_the_tolerance(fluid_wall):
    """make verify's 3-D time steps (cavity_transient.CASES), taken by the finite-difference
    solve: their time error alone, at the compared times, within 0.2 % of the same solve with
    tiny steps, so that 0.8 % of the 1 % is the mesh's."""
    case = ct.CASES[3]
    a, b, Q, tau = 1e-3, case["b"], 1e-12, ct.tau_of(case["b"])
    times = [f * tau for f in case["fractions"]]
    steps = ccf.geometric_times(tau, first=case["first"], per_decade=case["per_decade"])
    common = (3, a, b, Q, K_DARCY, MU, LAM, fluid_wall, times)
    fine = np.array(ccf.wall_fd(*common, nodes=241))
    np.testing.assert_allclose(np.array(ccf.wall_fd(*common, nodes=241, end_times=steps)), fine, rtol=2e-3)
