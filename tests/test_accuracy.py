"""The accuracy-versus-cost study's plumbing, on its quick variant: every axis runs,
errors and costs are recorded, the orders come out of the exact solutions, the plots and the
report are written (make accuracy-quick)."""
import csv
import os

import pytest

from studies import accuracy


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("accuracy"))
    assert accuracy.main(["--quick", "--out", out, "--jobs", "1"]) == 0
    with open(os.path.join(out, "runs.csv")) as f:
        rows = list(csv.DictReader(f))
    return out, rows


def test_every_axis_is_recorded_with_its_costs(quick):
    out, rows = quick
    axes = {r["axis"] for r in rows}
    assert set(accuracy.study_plan(True)) | set(accuracy.long_plan(True)) <= axes
    for r in rows:
        assert int(r["dofs"]) > 0 and float(r["wall"]) > 0 and int(r["steps"]) > 0
        assert float(r["assembly"]) + float(r["solve"]) <= float(r["wall"])


def test_mesh_refinement_reduces_the_error(quick):
    _, rows = quick
    mesh = [r for r in rows if r["axis"] == "mesh (uniform)" and r["reference"] == "0"]
    errors = [float(r["axis_err_pI_catheter"]) for r in mesh]   # coarse to fine
    assert errors[0] > errors[-1] > 0, errors


def test_the_rigid_simplification_is_cheaper_and_its_error_is_measured(quick):
    _, rows = quick
    model = {r["level"]: r for r in rows if r["axis"] == "model simplification"}
    rigid, full = model["rigid skeleton"], model["reference"]
    assert float(rigid["wall"]) < float(full["wall"]) and int(rigid["dofs"]) < int(full["dofs"])
    assert float(rigid["err_u_max"]) == pytest.approx(1.0)   # no displacement at all
    assert 0 < float(rigid["err_pI_catheter"]) < 1


def test_the_three_day_study_records_the_surgeons_quantities(quick):
    """pI at 24 h, V_d at 1 and 3 days, max |u| and c at 3 days for every three-day run; the
    l2 time-error norm takes fewer steps than the max norm at the same tolerance (BDF2 both)."""
    _, rows = quick
    days = [r for r in rows if r["study"] == "3 d"]
    assert days
    for r in days:
        assert float(r["Vd10_3d"]) > float(r["Vd10_1d"]) > 0 and float(r["pI_24h"]) > 0
        assert float(r["u_max_3d"]) > 0 and float(r["c_L2_3d"]) > 0
    steps = {}
    for r in days:
        if r["axis"].startswith("3 d: time (BDF2") and r["reference"] == "0":
            steps.setdefault(r["level"], {})["max" if "max" in r["axis"] else "l2"] = int(r["steps"])
    assert steps and all(s["l2"] < s["max"] for s in steps.values()), steps


def test_exact_solution_orders_and_outputs(quick):
    out, rows = quick
    mms = [r for r in rows if r["axis"].startswith("MMS")]
    order = accuracy.observed_order([float(r["level"]) for r in mms], [float(r["true_uH1"]) for r in mms])
    assert 1.7 < order < 2.3
    for qoi in accuracy.QOIS + accuracy.LONG_QOIS:
        assert os.path.getsize(os.path.join(out, f"error-vs-time-{qoi}.png")) > 10000
    with open(os.path.join(out, "report.md")) as f:
        text = f.read()
    assert text.count("| quantity | within 10 % | within 1 % | within 0.1 % |") == 2
    assert not [n for n in os.listdir(out) if ".tmp" in n]
