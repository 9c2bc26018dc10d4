"""Hard corners of the parameter space stay numerically stable: every scene of
scenarios/hard/ converges (directly or after logged rejections), keeps every value finite,
the volume fractions in (0, 1), the concentration within the bounds of the flux-corrected
transport, closes the drug balance, and changes its answer little under mesh refinement.
Plain Galerkin transport fails the high-Peclet case, which shows the stabilization is needed."""
import functools

import pytest

from studies.hard_cases import CASES, measures, relative_change, run_case

# the flux-corrected transport is bounded by construction: [0, c0] up to round-off and the
# Newton tolerance (tighter than the issue's [-1e-2 c0, 1.01 c0])
C_BOUNDS = (-1e-6, 1.0 + 1e-4)


def check_bounds(m):
    assert m["status"] == "completed"
    assert m["finite"], "a norm is NaN or infinite"
    assert C_BOUNDS[0] <= m["cMin"] and m["cMax"] <= C_BOUNDS[1], (m["cMin"], m["cMax"])
    # (to the Newton tolerance: BDF2 books each step's outflow through the previous step's,
    # which carries the converged residuals of both; measured up to 5e-9)
    assert m["balance"] < 2e-8, f"drug balance error {m['balance']:.2e} of the infused amount"
    if "nSMin" in m:
        assert 0 < m["nSMin"] and m["nSMax"] < 1 and 0 < m["nIMin"] and m["nIMax"] < 1, m
    # the drained rim holds pI = 0, the source is positive: no significant negative pressure
    # (1 % of the catheter pressure: P1 Darcy flow with a strongly anisotropic tensor is not
    # monotone, see the strong-anisotropy case)
    assert m["pIMin"] > -1e-2 * m["pI"], (m["pIMin"], m["pI"])


@functools.lru_cache(maxsize=None)
def case_measures(case, level):
    """measures(run_case(case, level)), once per process (the Galerkin test reads the
    stabilized coarse high-Peclet run of the case's test: the same xdist group)."""
    return measures(run_case(case, level))


HIGH_PECLET = pytest.mark.xdist_group("hard-high-peclet")


@pytest.mark.parametrize("case", [pytest.param(c, marks=HIGH_PECLET) if c == "high-peclet" else c for c in CASES])
def test_hard_case_is_stable_bounded_and_mesh_converging(case):
    _, tol_p, tol_v = CASES[case]
    coarse, fine = (case_measures(case, level) for level in ("coarse", "fine"))
    for m in (coarse, fine):
        check_bounds(m)
    assert relative_change(coarse["pI"], fine["pI"]) < tol_p, (coarse["pI"], fine["pI"])
    assert relative_change(coarse["Vd10"], fine["Vd10"]) < tol_v, (coarse["Vd10"], fine["Vd10"])


@HIGH_PECLET
def test_plain_galerkin_oscillates_at_high_peclet_and_fct_does_not():
    plain = measures(run_case("high-peclet", "coarse", defines={"withStabilization": 0}))
    assert plain["cMin"] < -1e-2 or plain["cMax"] > 1.01, (plain["cMin"], plain["cMax"])
    stabilized = case_measures("high-peclet", "coarse")
    assert C_BOUNDS[0] <= stabilized["cMin"] and stabilized["cMax"] <= C_BOUNDS[1]
