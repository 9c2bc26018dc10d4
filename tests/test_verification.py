"""Verification of the FreeFEM solver against closed forms, manufactured solutions and itself.

Each test runs a scene of scenarios/verify/ (coarse where that keeps the check meaningful)
and asserts numbers the physics or the discretization theory predicts. The scenes carry
their own pass/fail checks too (exit status 1); these tests add the cross-run checks
(convergence orders, agreement between runs).
"""
import math
import re

import numpy as np
import pytest

from tools.ffrun import observed_orders, run_scene

TERZAGHI = "scenarios/verify/terzaghi.edp"
LINE_SOURCE = "scenarios/verify/line-source-2d.edp"
MMS = "scenarios/verify/mms.edp"
JACOBIAN = "scenarios/verify/jacobian-check.edp"


def _after(norms, column, t_min):
    return norms[column][norms["t"] >= t_min * (1 - 1e-9)]


# ---- Terzaghi consolidation ----------------------------------------------------------------

def test_terzaghi_2d_matches_series_and_converges_in_time():
    """Pressure profile and settlement against the series solution at Tv = 0.01..1; the error
    is the implicit-Euler error of the adaptive steps, so a 4x looser tolerance gives ~2x the
    error (global error ~ dt ~ sqrt(local tolerance))."""
    fine = run_scene(TERZAGHI, "-newtonLog", 0, "-timeScheme", "euler")
    n = fine.norms
    time_scale = n["t"][-1]
    err_p = _after(n, "errP", 0.05 * time_scale).max()
    err_s = n["errS"][1:].max()
    assert err_p < 5e-3, f"pressure error {err_p:.3g} / pI0"
    assert err_s < 4e-3, f"settlement error {err_s:.3g} / final settlement"
    coarse = run_scene(TERZAGHI, "-newtonLog", 0, "-timeScheme", "euler", "-dtTol", 2e-3, "-tolP", 0.02, "-tolS", 0.02)
    ratio = coarse.norms["errS"][1:].max() / err_s
    assert 1.6 < ratio < 2.6, f"settlement error ratio {ratio:.3g} for a 4x looser time tolerance"


def test_terzaghi_3d_column_agrees_with_the_2d_column():
    """The same 1-D solution on tetrahedra: errors within the tolerances and equal to the
    2-D column's at the same time control (the fields do not depend on x, y)."""
    args = ("-newtonLog", 0, "-nz", 12, "-dtTol", 2e-3, "-tolP", 0.01, "-tolS", 0.01)
    three = run_scene(TERZAGHI, *args, defines={"dimension": 3})
    two = run_scene(TERZAGHI, *args)
    e3, e2 = three.norms["errS"][1:], two.norms["errS"][1:]
    assert e3.max() < 0.01
    np.testing.assert_allclose(e3, e2, rtol=0.05, atol=1e-5)
    np.testing.assert_allclose(three.norms["Tv"], two.norms["Tv"], rtol=1e-5, atol=0)


# ---- Line source: rigid limit, front, mass balance -----------------------------------------

def test_line_source_rigid_pressure_front_and_mass():
    run = run_scene(LINE_SOURCE, "-newtonLog", 0, "-tEnd", 43200, "-tolFront", 0.035)
    n = run.norms
    p_error = abs(n["pICatheter"][-1] - n["pIRigid"][-1]) / n["pIRigid"][-1]
    assert p_error < 0.01, f"pI(rc) {n['pICatheter'][-1]:.4g} Pa vs rigid limit {n['pIRigid'][-1]:.4g} Pa"
    front = np.abs(n["rFront"][1:] - n["rFrontExact"][1:]) / n["rFrontExact"][1:]
    assert front.max() < 0.035, f"front radius errors {front}"
    infused = -n["cOut_catheter"][-1]
    assert infused > 0
    assert abs(n["cBalance"][-1]) < 1e-10 * infused
    # with c = c0 at the catheter the drug enters mostly with the fluid: c0 Q' t
    q_line = 3.33e-7 * 2 * math.pi * 5e-4
    assert infused == pytest.approx(3.7 * q_line * 43200, rel=0.02)
    assert n["cMin"].min() > -1e-2 * 3.7 and n["cMax"].max() < 1.01 * 3.7


def test_drug_mass_balance_with_a_prescribed_influx():
    """With the molar influx prescribed at the catheter the infused mass is known exactly:
    stored + out = c0 |vbar| 2 pi rc t, to the Newton tolerance, over the whole run."""
    c_flux = 3.7 * -3.33e-7
    run = run_scene(LINE_SOURCE, "-newtonLog", 0, "-tEnd", 21600, "-snapshots", "3600,7200,14400",
                    "-cFixed", "", "-cFlux", f"catheter:{c_flux}", "-hFront", 2e-3,
                    "-tolFront", 1, "-tolPressure", 1)
    n = run.norms
    exact_in = 3.7 * 3.33e-7 * 2 * math.pi * 5e-4 * n["t"]
    # the polygonal catheter boundary has a slightly smaller perimeter than the circle
    np.testing.assert_allclose(-n["cOut_catheter"], exact_in, rtol=2e-3, atol=0)
    stored = n["cMass"] - n["cMass"][0]
    # (BDF2: the drug its bounded history could not place, counted in cBounded, is tiny)
    bounded = n["cBounded"] if "cBounded" in n else 0 * stored
    assert np.all(np.abs(bounded[1:]) < 1e-6 * -n["cOut_catheter"][1:]), bounded
    balance = stored + n["cOut_catheter"] + n["cOut_outer"] - bounded
    assert np.all(np.abs(balance[1:]) < 1e-10 * -n["cOut_catheter"][1:])


def test_rigid_limit_of_the_deforming_skeleton():
    """As the solid stiffens, the deforming model approaches the rigid one: pressure at the
    catheter, drug mass and concentration norm converge to the rigid values like 1/stiffness.
    Fixed steps and no instantaneous start step, so that only the model differs between the
    runs (the start step's flow, from which the first step's upwinding is built, depends on
    the consolidation time, which shrinks with the stiffness)."""
    common = ("-newtonLog", 0, "-tEnd", 3600, "-snapshots", 1800, "-hCath", 2e-4, "-hFront", 4e-3, "-hFar", 6e-3,
              "-tolFront", 1, "-tolPressure", 1, "-dtControl", "fixed", "-dt0", 300, "-dtMax", 300, "-dtStart", 0)
    rigid = run_scene(LINE_SOURCE, *common, defines={"withDeformation": 0}).norms
    diffs = []
    for factor in (1, 100, 10000):
        d = run_scene(LINE_SOURCE, *common, "-muS", 1e3 * factor, "-lambdaS", 5e3 * factor,
                      defines={"withDeformation": 1, "withStrainPermeability": 0}).norms
        diffs.append(max(abs(d["pICatheter"][-1] - rigid["pICatheter"][-1]) / rigid["pICatheter"][-1],
                         abs(d["cL2"][-1] - rigid["cL2"][-1]) / rigid["cL2"][-1]))
    assert diffs[0] > diffs[1] > diffs[2]
    assert diffs[2] < 1e-3, f"relative differences {diffs}"
    assert diffs[1] / diffs[2] > 30, f"relative differences {diffs} (expected ~1/stiffness)"


def test_a_first_step_as_long_as_the_first_snapshot_is_error_controlled():
    """Infusion into the deforming ring with its first step set to the first snapshot (1 h,
    about 10 consolidation times): unchecked, that step left pI(rc) 9 %, max |u| 21 %, V_d50
    27 % and the front radius 14 % off at 1 h; the step-doubling estimate cuts it down, and
    both snapshots agree with a run at half the time tolerance. (0.2 mm at the catheter, the
    hard cases' ring: that error is the time step's, unchecked it is as large as with the
    scene's 0.1 mm, and the two runs agree to 0.5 % there.)"""
    common = ("-newtonLog", 0, "-tEnd", 7200, "-snapshots", 3600, "-hCath", 2e-4, "-hFront", 3e-3, "-hFar", 6e-3,
              "-tolFront", 1, "-tolPressure", 1, "-tolMass", 1)
    deforming = {"withDeformation": 1}
    huge = run_scene(LINE_SOURCE, *common, "-dt0", 3600, defines=deforming).norms
    tight = run_scene(LINE_SOURCE, *common, "-dtTol", 5e-3, defines=deforming).norms
    np.testing.assert_array_equal(huge["t"], tight["t"])
    for name in ("pICatheter", "uMax", "Vd50", "rFront"):
        np.testing.assert_allclose(huge[name][1:], tight[name][1:], rtol=0.02, err_msg=name)


# ---- Newton ---------------------------------------------------------------------------------

def _newton_table(run):
    rows = [l.split() for l in run.file("newton.tsv").splitlines()[1:]]
    return np.array([[float(v) for v in r] for r in rows])


def test_newton_converges_quadratically_on_a_strongly_nonlinear_step():
    """kappa = 1.4, KI = 1e-9 m/s, one step of an hour from rest (kPa pressures; fixed, since
    the error control would cut it): the last iterations above round-off show order ~2 in
    every field's scaled residual."""
    run = run_scene(LINE_SOURCE, "-KIbar", 1e-9, "-dtControl", "fixed", "-dt0", 3600, "-tEnd", 3600, "-snapshots", 3600,
                    "-hFront", 3e-3, "-hFar", 5e-3, "-tolFront", 1, "-tolPressure", 1, "-tolMass", 1,
                    "-jacobianReuse", 0, defines={"withDeformation": 1})   # plain Newton
    table = _newton_table(run)
    table = table[table[:, 0] == table[:, 0].max()]   # the hour-long step (after the instantaneous one)
    # its first Newton solve, from rest (an upwinding rebuilt from the new state may start a
    # second one from the converged state)
    starts = list(np.flatnonzero(table[:, 1] == 0)) + [len(table)]
    table = table[starts[0]:starts[1]]
    residual = table[:, 2:6].max(axis=1)      # max over u, pI, pB, c
    assert len(residual) >= 5, "the case should need several Newton iterations"
    assert residual[-1] < 1e-9
    alive = residual > 1e-13
    orders = [math.log(residual[k + 1] / residual[k]) / math.log(residual[k] / residual[k - 1])
              for k in range(1, len(residual) - 1) if alive[k + 1] and residual[k] < 1e-1]
    assert orders, f"no iteration in the quadratic regime: {residual}"
    assert max(orders[-2:]) > 1.8, f"observed orders {orders} for residuals {residual}"
    for column in (2, 3, 5):   # each field on its own
        r = table[:, column]
        r = r[(r > 1e-13) & (r < 1e-1)]
        if len(r) >= 3:
            assert math.log(r[-1] / r[-2]) / math.log(r[-2] / r[-3]) > 1.6, f"field column {column}: {r}"


# ---- Manufactured solutions -----------------------------------------------------------------

def _mms(n, defines=None, *args):
    return run_scene(MMS, "-n", n, "-newtonLog", 0, *args, defines=defines).result("mms-result")


@pytest.mark.parametrize("dimension,meshes", [(2, (8, 16, 32)), (3, (4, 6, 8))])
def test_mms_orders_of_the_coupled_system(dimension, meshes):
    """Steady nonlinear u-pI-c system, every effect but SUPG: pI, c in L2 ~ h^2, u in H1 ~ h^2.
    u in L2 is ~h^2 too, and that is the order of the model's coupling, not a quadrature
    defect (docs/model.md, section 8): the steady problem is drained, its pressure comes
    from its own Darcy problem and loads the momentum balance (-p div v), and the weak error
    (p - p_h, div z) of a P1 diffusion solution is O(h^2), no better. The upper bound on
    uL2's order pins that: h^3 needs the pressure inside P1 (the linp variant) or the
    undrained limit (test_mms_displacement_is_third_order_in_the_undrained_limit)."""
    res = [_mms(n, {"dimension": dimension}) for n in meshes]
    h = [r["h"] for r in res]
    for name, expected in (("pIL2", 2), ("cL2", 2), ("uH1", 2), ("uL2", 2), ("pIH1", 1), ("cH1", 1)):
        orders = observed_orders(h, [r[name] for r in res])
        assert orders[-1] >= expected - 0.2, f"{dimension}-D {name}: orders {orders}"
    orders = observed_orders(h, [r["uL2"] for r in res])
    assert orders[-1] < 2.3, f"{dimension}-D uL2 above the drained order 2: orders {orders}"


@pytest.mark.parametrize("dimension,meshes", [(2, (8, 16, 32)), (3, (4, 6, 8))])
def test_mms_displacement_is_third_order(dimension, meshes):
    """With the pressures inside P1 (p_h = p, no load error in the momentum balance) the P2
    displacement shows its own L2 order h^3, with the same nonlinear mixture pressure
    p(div u, pI), strain permeability, gravity and anisotropy as the default variant."""
    res = [_mms(n, {"dimension": dimension, "mmsTime": "linp"}) for n in meshes]
    orders = observed_orders([r["h"] for r in res], [r["uL2"] for r in res])
    assert orders[-1] >= 2.8, f"{dimension}-D uL2 orders {orders}"


# one implicit step, much shorter than the Darcy time of an element (dt K/h^2 << 1), from the
# exact state of the steady manufactured solution: the undrained limit
UNDRAINED_STEP = ("-tEnd", 1e-6, "-dt0", 1e-6, "-dtMax", 1e-6, "-dtStart", 0)


@pytest.mark.parametrize("dimension,meshes", [(2, (8, 16, 32)), (3, (4, 6, 8))])
def test_mms_displacement_is_third_order_in_the_undrained_limit(dimension, meshes):
    """The default fields (pressure outside P1), one short step: the storage term ties div u
    to the previous state and the pressure acts as in Stokes, a multiplier whose diffusion
    term carries the factor dt K, so the L2 error of u is ~h^3 + dt K h^2 and u reaches h^3
    where the steady (drained) run gives h^2 (test_mms_orders_of_the_coupled_system)."""
    res = [_mms(n, {"dimension": dimension}, *UNDRAINED_STEP) for n in meshes]
    h = [r["h"] for r in res]
    orders = observed_orders(h, [r["uL2"] for r in res])
    assert orders[-1] >= 2.7, f"{dimension}-D undrained uL2 orders {orders}"
    for name in ("uH1", "pIL2", "cL2"):
        orders = observed_orders(h, [r[name] for r in res])
        assert orders[-1] >= 1.8, f"{dimension}-D undrained {name}: orders {orders}"


def test_mms_orders_of_the_mini_element():
    """The cheaper stable pair P1-bubble/P1 for u/pI (2-D): u in H1 ~ h (not P2's h^2), u in
    L2 ~ h^2, and the pressures and c keep their P1 order h^2 in L2."""
    res = [_mms(n, {"uElement": "P1b"}) for n in (8, 16, 32)]
    h = [r["h"] for r in res]
    orders = {name: observed_orders(h, [r[name] for r in res])[-1] for name in ("uH1", "uL2", "pIL2", "cL2")}
    assert 0.85 < orders["uH1"] < 1.2, orders
    assert min(orders["uL2"], orders["pIL2"], orders["cL2"]) > 1.8, orders


def test_the_mini_element_is_refused_in_3d():
    run = run_scene(MMS, "-n", 2, defines={"dimension": 3, "uElement": "P1b"}, check=False)
    assert run.returncode == 1 and "-DuElement=P1b is 2-D only" in run.stdout


@pytest.mark.parametrize("dimension,meshes", [(2, (8, 16, 32)), (3, (4, 6, 8))])
def test_mms_with_the_blood_phase(dimension, meshes):
    res = [_mms(n, {"dimension": dimension, "withBlood": 1}) for n in meshes]
    h = [r["h"] for r in res]
    for name in ("pBL2", "pIL2", "cL2", "uH1"):
        orders = observed_orders(h, [r[name] for r in res])
        assert orders[-1] >= 1.8, f"{dimension}-D blood {name}: orders {orders}"


def test_mms_first_order_in_time():
    """Fields inside the FE spaces, smooth in time: the error is implicit Euler's, O(dt)."""
    res = [_mms(4, {"mmsTime": 1}, "-dt0", dt, "-timeScheme", "euler") for dt in (0.1, 0.05, 0.025)]
    for name in ("uL2", "pIL2", "cL2"):
        orders = observed_orders([r["dt"] for r in res], [r[name] for r in res])
        assert abs(orders[-1] - 1) < 0.2, f"time order of {name}: {orders}"


# ---- Jacobian -------------------------------------------------------------------------------

@pytest.mark.parametrize("dimension,element,stabilization,form,linear", [
    (2, "P2", "fct", "matrix", "held"), (3, "P2", "fct", "matrix", "held"), (2, "P1b", "fct", "matrix", "held"),
    (2, "P2", "fct", "varf", "held"), (3, "P2", "fct", "varf", "folded"),
    (2, "P2", "supg", "matrix", "folded"), (3, "P2", "supg", "matrix", "held"), (3, "P2", "supg", "varf", "held")])
def test_jacobian_matches_finite_differences(dimension, element, stabilization, form, linear):
    """The residual (both assembly forms of its volume terms, weights.idp; the constant linear
    terms held as a matrix or folded into each assembly) against the independently derived
    Jacobian, with the lumped storage of the upwind scheme and SUPG."""
    run = run_scene(JACOBIAN, "-residualForm", form, "-linearOperator", linear,
                    defines={"dimension": dimension, "uElement": element, "stabilization": stabilization})
    assert f"(residual form {form})" in run.stdout
    assert "all blocks agree" in run.stdout
    assert re.search(r"kept Jacobian (\d+) entries, fresh \1, largest difference 0\n", run.stdout)
    lines = [l for l in run.stdout.splitlines() if l.startswith("  ") and "->" in l]
    assert len(lines) == 16 and all(l.rstrip().endswith("ok") for l in lines)
    coupled = [l for l in lines if "zero block" not in l]
    assert len(coupled) >= 10   # u, pI, pB and c couple in most directions


def test_jacobian_reuse_reaches_the_plain_newton_answer_with_one_factorization():
    """-jacobianReuse 1 on the (mildly nonlinear) consolidation benchmark: chord steps with
    the exact residual converge to the plain-Newton state, factorizing once for 20 steps."""
    runs = {reuse: run_scene("scenarios/bench/consolidation-2d.edp", "-n", 8, "-jacobianReuse", reuse)
            for reuse in (0, 1)}
    factorizations = {r: int(re.search(r"\((\d+) Jacobian factorizations\)", run.file("summary.txt")).group(1))
                      for r, run in runs.items()}
    assert factorizations[1] == 1 and factorizations[0] >= 20
    for name in ("uL2", "uMax", "pIL2", "pIMax"):
        np.testing.assert_allclose(runs[1].norms[name], runs[0].norms[name], rtol=1e-7, atol=0)
