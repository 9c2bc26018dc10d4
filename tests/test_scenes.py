"""The paper's CED scenes end to end on the coarse meshes: the brain slice from the
phantom, its physics sanity, the clinical summary and the figures; the hemisphere runs."""
import csv
import os
import re

import numpy as np
import pytest

from postprocess import clinical, figures
from postprocess.results import accepted_steps, boundary_center, read_snapshot, snapshots
from tools.ffrun import run_scene
from tests import regression

SLICE = "scenarios/brain-slice-2d.edp"
HEMISPHERE = "scenarios/hemisphere-3d.edp"
C0 = 3.7
ONE_DAY = ("-geometry", "brain-slice-coarse", "-tEnd", 86400, "-snapshots", "7200,43200")


@pytest.fixture(scope="module")
def slice_day():
    return run_scene(SLICE, *ONE_DAY)


def test_slice_pressure_and_porosity_peak_at_the_catheter(slice_day):
    snap = read_snapshot(snapshots(slice_day.out)[-1][1])
    cath = boundary_center(snap, 3)
    dist = np.linalg.norm(snap.points - cath, axis=1)
    assert dist[np.argmax(snap.fields["pI"])] < 1.5e-3
    assert dist[np.argmax(snap.fields["nI"])] < 2e-3
    assert snap.fields["nI"].max() > 0.2


def test_slice_concentration_bounded_and_mass_conserved(slice_day):
    n = slice_day.norms
    assert n["cMin"].min() > -1e-6 * C0 and n["cMax"].max() < 1.001 * C0
    infused = -n["cOut_catheter"][-1]
    assert infused > 0 and abs(n["cBalance"]).max() < 2e-8 * infused   # (Newton tolerance, test_hard)
    assert np.all(np.diff(n["Vd10"]) > 0) and np.all(np.diff(n["Vd50"]) > 0)
    assert np.all(n["Vd10"] >= n["Vd50"])


def test_slice_pressure_near_the_rigid_limit_estimate(slice_day):
    """Rigid limit: pI(rc) ~ Q' gammaIR/(2 pi KI) ln(R/rc) ~ 75 Pa (rc 0.5 mm, R ~ 5 cm)."""
    p = slice_day.norms["pIInfusion"][-1]
    assert 75 / 2 < p < 75 * 2, f"pI at the catheter {p:.3g} Pa"


@regression.group("brain-slice-coarse")
def test_lower_permeability_raises_pressure_and_displacement():
    # the regression scene: two hours of the coarse slice at the default KIbar, 1e-7 m/s
    scene, short, _ = regression.SCENES["brain-slice-coarse"]
    assert scene == SLICE and "-KIbar" not in short
    high = regression.shared_run("brain-slice-coarse").norms
    low = run_scene(SLICE, *short, "-KIbar", 1e-8).norms
    assert low["pIInfusion"][-1] > 5 * high["pIInfusion"][-1]
    # the displacement grows less within 2 h: consolidation is 10x slower at 10x lower KI
    assert low["uMax"][-1] > 2 * high["uMax"][-1]


def test_rms_time_error_of_the_drug_takes_fewer_steps_for_the_same_answer(slice_day):
    """-timeErrorNorm l2: the drug front crossing a node no longer sets the step size, so the
    same day needs fewer steps, and the quantities a surgeon reads barely move."""
    rms = run_scene(SLICE, *ONE_DAY, "-timeErrorNorm", "l2")
    steps = {name: len(accepted_steps(run.out)["t"]) for name, run in (("max", slice_day), ("l2", rms))}
    assert steps["l2"] < 0.8 * steps["max"], steps
    a, b = slice_day.norms, rms.norms
    np.testing.assert_allclose(b["t"], a["t"])     # the same snapshots
    for name in ("Vd10", "Vd50", "pIInfusion", "uMax"):
        np.testing.assert_allclose(b[name][1:], a[name][1:], rtol=0.03, err_msg=name)


def test_slice_clinical_summary_and_figures(slice_day, tmp_path):
    out_csv, out_png = str(tmp_path / "clinical.csv"), str(tmp_path / "clinical.png")
    assert clinical.main([slice_day.out, out_csv, "--plot", out_png]) == 0
    rows = list(csv.DictReader(open(out_csv)))
    assert len(rows) == 4          # t = 0, 2 h, 12 h, 24 h
    last = rows[-1]
    assert float(last["Vd10_mm^3/mm"]) > float(last["Vd50_mm^3/mm"]) > float(last["V_infused_mm^3/mm"])
    # the drug occupies the interstitial fraction (about 20 %) of the tissue it reaches
    assert 3 < float(last["Vd50_over_Vinfused"]) < 8
    for name, args in (("fig5.png", ["concentration", slice_day.out]), ("fig6.png", ["fields", slice_day.out])):
        path = str(tmp_path / name)
        assert figures.main(args + [path]) == 0 and os.path.getsize(path) > 10000
    assert os.path.getsize(out_png) > 10000


def test_isotropic_tissue_changes_the_shape_of_the_distribution(slice_day, tmp_path):
    iso = run_scene(SLICE, *ONE_DAY, defines={"withAnisotropy": 0})
    a = read_snapshot(snapshots(slice_day.out)[-1][1]).fields["c"]
    b = read_snapshot(snapshots(iso.out)[-1][1]).fields["c"]
    assert np.abs(a - b).max() > 0.1 * C0     # the tracts shape the distribution
    path = str(tmp_path / "compare.png")
    assert figures.main(["compare", slice_day.out, iso.out, path, "--labels", "DTI", "isotropic"]) == 0


@regression.group("hemisphere-coarse")
def test_hemisphere_runs_and_is_sane(tmp_path):
    # the regression scene: two fixed steps of five minutes (the error control would start at
    # 0.01 s: 50 steps of 3-D, 10 min)
    scene, args, defines = regression.SCENES["hemisphere-coarse"]
    assert scene == HEMISPHERE and not defines and args[args.index("-tEnd") + 1] == 300
    run = regression.shared_run("hemisphere-coarse")
    n = run.norms
    assert n["cMin"].min() > -1e-6 * C0 and n["cMax"].max() < 1.001 * C0
    assert abs(n["cBalance"][-1]) < 2e-8 * -n["cOut_catheter"][-1]
    # 2.5 uL/min for five minutes
    assert n["Vinfused"][-1] == pytest.approx(2.5e-9 / 60 * 300, rel=1e-6)
    # the applied infusion as summary.txt reports it: the rate, the cavity's area, the influx
    line = next(l for l in run.file("summary.txt").splitlines() if l.startswith("infusion"))
    rate, area, influx = (float(v) for v in re.findall(r"([-+0-9.e]+) (?:uL/min|mm\^2|m/s)", line))
    assert rate == pytest.approx(2.5, rel=1e-5)
    assert influx == pytest.approx(2.5e-9 / 60 / (area * 1e-6), rel=1e-5)
    assert influx > 10 * 3.33e-7      # the paper's vbarI would need a 40x larger surface
    assert n["pIInfusion"][-1] > 0 and n["uMax"][-1] > 0
    snap = read_snapshot(snapshots(run.out)[-1][1])
    assert snap.dim == 3 and {"u", "pI", "c", "nI", "q", "K"} <= set(snap.fields)
    cath = boundary_center(snap, 3)
    dist = np.linalg.norm(snap.points - cath, axis=1)
    assert dist[np.argmax(snap.fields["pI"])] < 1.5e-3   # the pressure peaks at the catheter
    # the 3-D figures: sections through the catheter
    for name, kind in (("fig5.png", "concentration"), ("fig6.png", "fields")):
        path = str(tmp_path / name)
        assert figures.main([kind, run.out, path]) == 0 and os.path.getsize(path) > 10000
