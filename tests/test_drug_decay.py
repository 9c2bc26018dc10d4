"""First-order drug decay (withDrugDecay, -drugDecay k), the example effect added through
effects.idp: its Jacobian against finite differences, and a uniform concentration in a
closed rigid domain decaying as exp(-k t) at the order of the time scheme."""
import math

import pytest

from tools.ffrun import run_scene
from tests.meshes import square_mesh_file

JACOBIAN = "scenarios/verify/jacobian-check.edp"
READABLE = "scenarios/verify/readable-check.edp"
SCENE = "tests/scenes/square.edp"
RATE = 1e-3     # [1/s]
T_END = 1800.   # [s]: exp(-1.8)


def block_norm(stdout, block):
    line = [l for l in stdout.splitlines() if l.strip().startswith(block + "  |J d|")][0]
    return float(line.split("|J d|")[1].split()[0])


@pytest.mark.parametrize("stabilization", ["fct", "supg"])
def test_decay_jacobian_matches_finite_differences(stabilization):
    """Lumped (upwind scheme) and consistent (SUPG) sink; the rate is large enough that the
    term dominates the c -> c block, so a wrong derivative could not hide."""
    runs = {k: run_scene(JACOBIAN, "-drugDecay", k,
                         defines={"stabilization": stabilization, "withDrugDecay": 1})
            for k in (0, 100)}
    assert "all blocks agree" in runs[100].stdout
    assert block_norm(runs[100].stdout, "c -> c") > 1.05 * block_norm(runs[0].stdout, "c -> c")
    # (the sink's d(J nI)/du part: small beside the transport's)
    assert block_norm(runs[100].stdout, "u -> c") > block_norm(runs[0].stdout, "u -> c")


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    return square_mesh_file(tmp_path_factory, 4)


def closed_decay(mesh_file, scheme, dt, stabilization):
    """c at T_END of a uniform c = 1 in the closed rigid square: no fluid or drug crosses
    the boundary (pI fixed on top keeps the pressure defined, and the fluid at rest)."""
    defines = {"withDrugDecay": 1}
    defines.update({"withStabilization": 0} if stabilization == "none" else {"stabilization": stabilization})
    run = run_scene(SCENE, "-mesh", mesh_file, "-pIFlux", "", "-cFixed", "", "-cOutflow", "",
                    "-cInit", 1, "-drugDecay", RATE, "-timeScheme", scheme, "-dtControl", "fixed",
                    "-dt0", dt, "-dtMax", dt, "-tEnd", T_END, "-snapshots", T_END,
                    defines=defines)
    last = {name: column[-1] for name, column in run.norms.items()}
    assert abs(last["t"] - T_END) < 1e-6 * T_END
    assert abs(last["cMax"] - last["cMin"]) <= 1e-9 * last["cMax"], "c did not stay uniform"
    return last["cMax"]


# BDF2 with the upwind scheme bounds its extrapolated history [m c]* by the range of c over
# the two last states, which a decaying c leaves: the floor of that range is lowered by the
# decay over the step (else the clipped history spoils the step: errors 0.75, 0.78)
@pytest.mark.parametrize("scheme,order,stabilization", [
    ("euler", 1, "fct"), ("euler", 1, "none"), ("bdf2", 2, "none"), ("bdf2", 2, "supg"), ("bdf2", 2, "fct")])
def test_uniform_concentration_decays_exponentially(mesh_file, scheme, order, stabilization):
    exact = math.exp(-RATE * T_END)
    err = [abs(closed_decay(mesh_file, scheme, dt, stabilization) - exact) / exact for dt in (180., 90.)]
    observed = math.log(err[0] / err[1], 2)
    assert err[1] < (0.1 if order == 1 else 0.01), err
    assert abs(observed - order) < 0.25, f"{scheme}: errors {err}, order {observed}"


@pytest.mark.parametrize("deformation", [1, 0])
def test_optimized_decay_agrees_with_its_readable_form(deformation):
    """The weight of the sink (weights.idp) and its Jacobian against the readable form
    drugDecay J nI c w (a BDF2 step where the skeleton deforms)."""
    scheme = "bdf2" if deformation else "euler"
    run = run_scene(READABLE, "-residualForm", "matrix", "-timeScheme", scheme, "-drugDecay", 100,
                    defines={"withDrugDecay": 1, "withDeformation": deformation})
    assert "the optimized forms (matrix) agree with the readable ones" in run.stdout, run.stdout
