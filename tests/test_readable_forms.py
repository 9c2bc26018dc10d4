"""The readable weak forms as the reference of the optimized assembly.

Each physics file ends with its residual and Jacobian written in the model's terms (the
"readable form" block of freefem/physics/*.idp); freefem/readable.idp sums those of the
active effects into plain varfs (-residualForm readable). These tests check that
- the optimized residual and Jacobian (the weight algebra of freefem/weights.idp, the
  constant linear operator) agree with them to round-off, for the effect combinations the
  scenes use (scenarios/verify/readable-check.edp);
- the finite-difference Jacobian check differentiates the readable residual and finds both
  Jacobians, readable and optimized, exact (scenarios/verify/jacobian-check.edp);
- a manufactured-solution run gives the same errors with either form (scenarios/verify/mms.edp).
The readable forms are the plain Galerkin residual: every run here has the transport
stabilization off (-DwithStabilization=0), and a run with it refuses -residualForm readable.
"""
import re

import numpy as np
import pytest

from tools.ffrun import run_scene

READABLE = "scenarios/verify/readable-check.edp"
JACOBIAN = "scenarios/verify/jacobian-check.edp"
MMS = "scenarios/verify/mms.edp"
SLICE = "scenarios/brain-slice-2d.edp"

# round-off of two assemblies of the same integrands at the same quadrature points, relative
# to each block's norm (observed: below 1e-15)
TOLERANCE = 1e-10

NO_BLOOD = {"withBlood": 0, "withGravity": 0}
COMBINATIONS = {
    # every effect: deformation, strain-dependent permeability, a varying anisotropic
    # tensor, drug, blood, gravity (jacobian-check, mms with -DwithBlood=1)
    "all-2d": ({}, "matrix"),
    "all-3d": ({"dimension": 3}, "varf"),
    # brain-slice-2d and hemisphere-3d: deformation, anisotropy, drug, no blood, no gravity
    "slice-2d": (NO_BLOOD, "matrix"),
    "slice-2d-varf": (NO_BLOOD, "varf"),
    "hemisphere-3d": ({"dimension": 3, **NO_BLOOD}, "matrix"),
    # line-source-2d: a rigid skeleton; and the rigid skeleton with the blood phase
    "rigid": ({"withDeformation": 0, **NO_BLOOD}, "matrix"),
    "rigid-blood": ({"withDeformation": 0}, "matrix"),
    # terzaghi, cavity, consolidation bench: poroelasticity alone
    "consolidation": ({"withDrug": 0, "withStrainPermeability": 0, "withAnisotropy": 0, **NO_BLOOD}, "varf"),
    # the MINI element (mms with -DuElement=P1b)
    "mini-element": ({"uElement": "P1b"}, "matrix"),
}
LINE = re.compile(r"^  (R|J) (.+?)  \|optimized\| (\S+)  \|readable\| (\S+)  relative difference (\S+)  (ok|FAILED)$")


def _comparisons(stdout):
    return [m.groups() for m in map(LINE.match, stdout.splitlines()) if m]


@pytest.mark.parametrize("name", list(COMBINATIONS))
def test_optimized_forms_agree_with_the_readable_ones_to_round_off(name):
    defines, form = COMBINATIONS[name]
    # a BDF2 step (the storage history of three states) where the skeleton deforms
    scheme = "euler" if defines.get("withDeformation") == 0 else "bdf2"
    run = run_scene(READABLE, "-residualForm", form, "-timeScheme", scheme, defines=defines)
    rows = _comparisons(run.stdout)
    fields = len([r for r in rows if r[0] == "R" and r[1] != "Dirichlet rows"])
    # each field's residual rows, the Dirichlet rows, and J d per column field: its rows and
    # the Dirichlet rows
    assert len(rows) == fields + 1 + fields * (fields + 1), run.stdout
    worst = max(float(r[4]) for r in rows)
    assert worst <= TOLERANCE, f"{name}: relative difference {worst:.3g}\n{run.stdout}"
    assert all(r[5] == "ok" for r in rows)
    # a meaningful state: every residual block and every diagonal Jacobian block is nonzero
    assert all(float(r[2]) > 0 for r in rows if r[0] == "R")
    diagonal = [r for r in rows if r[0] == "J" and r[1].split(" -> ")[0] == r[1].split(" -> ")[-1]]
    assert len(diagonal) == fields and all(float(r[2]) > 0 for r in diagonal)
    assert f"the optimized forms ({form}) agree with the readable ones" in run.stdout


@pytest.mark.parametrize("dimension", [2, 3])
def test_the_jacobian_check_takes_the_readable_residual_as_reference(dimension):
    """Central differences of the readable residual against the readable and the optimized
    Jacobian, every block (jacobian-check.edp: relative error below 1e-7 and second order)."""
    run = run_scene(JACOBIAN, "-residualForm", "readable",
                    defines={"dimension": dimension, "withStabilization": 0})
    assert "all blocks agree (residual form readable)" in run.stdout
    lines = [l for l in run.stdout.splitlines() if l.startswith("  ") and "->" in l]
    optimized = [l for l in lines if l.startswith("  [optimized] ")]
    assert len(lines) == 32 and len(optimized) == 16
    assert all(l.rstrip().endswith("ok") for l in lines)
    assert len([l for l in optimized if "zero block" not in l]) >= 10


def _mms_errors(defines, *args):
    line = run_scene(MMS, "-newtonLog", 0, *args, defines=defines).result("mms-result")
    return {k: v for k, v in line.items() if k.endswith(("L2", "H1"))}


@pytest.mark.parametrize("defines, args", [
    ({"withBlood": 1}, ("-n", 8)),                     # steady, every effect
    ({"mmsTime": 1}, ("-n", 4, "-dt0", 0.1)),          # ten steps: the storage terms matter
])
def test_mms_gives_the_same_errors_with_the_readable_residual(defines, args):
    """Both forms converge Newton to -newtonTol 1e-11: the errors agree far below the
    discretization error (observed: all printed digits equal)."""
    optimized = _mms_errors(defines, *args)
    readable = _mms_errors(defines, *args, "-residualForm", "readable")
    assert optimized.keys() == readable.keys() and len(optimized) >= 8
    for name, value in optimized.items():
        np.testing.assert_allclose(readable[name], value, rtol=1e-7, atol=1e-14, err_msg=name)
    assert optimized["pIL2"] > 0 and optimized["cL2"] > 0


def test_the_readable_form_refuses_a_stabilized_transport():
    run = run_scene(SLICE, "-residualForm", "readable", check=False)
    assert run.returncode != 0
    assert "-residualForm readable is the plain Galerkin residual" in run.stdout + run.stderr
