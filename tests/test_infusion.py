"""The paper scenes' infusion as a volume rate (-infusionRate) or a surface influx (-vbarI),
one derived from the other through the catheter wall the mesh has (scenarios/infusion.idp),
and summary.txt's report of what was applied."""
import os
import re
from pathlib import Path

import numpy as np
import pytest

from preprocess.convert import read_medit
from tools.ffrun import ROOT, run_scene

SLICE = "scenarios/brain-slice-2d.edp"
SHORT = ("-geometry", "brain-slice-coarse", "-tEnd", 60, "-snapshots", 60)


def catheter_perimeter(mesh="build/mesh/brain-slice-coarse.mesh", label=3):
    """Length [m] of the catheter edges of a 2-D medit mesh."""
    points, cells = read_medit(Path(ROOT) / mesh)
    edges, labels = cells["line"]
    e = edges[labels == label]
    return float(np.linalg.norm(points[e[:, 0], :2] - points[e[:, 1], :2], axis=1).sum())


def applied(run):
    """(rate, area, influx) of summary.txt's infusion line, in its units."""
    line = next(l for l in run.file("summary.txt").splitlines() if l.startswith("infusion"))
    rate, area, influx = (float(v) for v in re.findall(r"([-+0-9.e]+) (?:uL/min|mm\^2|m/s)", line))
    return rate, area, influx


def test_the_slice_honours_the_papers_influx_and_reports_the_rate():
    run = run_scene(SLICE, *SHORT)
    rate, area, influx = applied(run)
    perimeter = catheter_perimeter()
    assert influx == pytest.approx(3.33e-7, rel=1e-5)
    assert area == pytest.approx(perimeter * 1e3, rel=1e-5)                   # mm^2 per mm of slice
    assert rate == pytest.approx(3.33e-7 * perimeter * 1e-3 * 6e10, rel=1e-5)  # uL/min per mm
    assert 0.05 < rate < 0.07                                                  # the paper's 0.062


def test_the_slice_takes_a_volume_rate_instead():
    run = run_scene(SLICE, *SHORT, "-infusionRate", 0.5)
    rate, area, influx = applied(run)
    assert rate == pytest.approx(0.5, rel=1e-5)
    assert influx == pytest.approx(0.5e-9 / 60 / (catheter_perimeter() * 1e-3), rel=1e-5)
    # the infused volume per metre of slice: 0.5 uL/min per mm for a minute
    assert run.norms["Vinfused"][-1] == pytest.approx(0.5e-9 / 60 / 1e-3 * 60, rel=1e-6)
    assert re.search(r"^infusionRate\b.*\b0\.5\b", run.file("params.txt"), re.M)


@pytest.mark.parametrize("args,message", [
    (("-infusionRate", 1, "-vbarI", -1e-7), "-infusionRate and -vbarI both given"),
    (("-infusionRate", -1), "-infusionRate must be positive"),
    (("-vbarI", 1e-7), "-vbarI must be negative (an influx)"),
])
def test_contradictory_or_wrong_infusions_are_refused(args, message):
    run = run_scene(SLICE, *SHORT, *args, check=False)
    assert run.returncode == 2 and message in run.stdout + run.stderr
    assert not os.path.exists(run.out)
