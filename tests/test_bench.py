"""make bench's figures: a run's wall-time split (summary.txt) accounts for its whole wall time,
with every part on its own clock and little left unaccounted; the bench reads that split and
judges the targets from its rows; FEniCSx with its factors reused solves the same problem as
FEniCSx refactorizing."""
import os
import subprocess

import pytest

from postprocess.results import read_summary
from studies import bench
from studies.bench_targets import reuse_targets, split_target, time_split
from tools.ffrun import ROOT, run_scene

SLICE = "scenarios/brain-slice-2d.edp"
PARTS = ("assembly", "solve", "output", "coefficients", "limiter", "error_estimate", "balance", "checks", "setup",
         "other")


def test_time_split_reads_every_part_of_the_summary():
    summary = {"wall time [s]": "total 10 = assembly 3 + linear solve 2.5 + output 0.5 + coefficients 1"
                                " + transport limiter 1.5 + error estimate 0.25 + drug balance 0.5 + Newton checks 0"
                                " + setup 0.5 + other 0.25",
               "assembly [s]": "residual 1 + Jacobian 2",
               "linear solve [s]": "factorizations 2 + solves 0.5 (factorizations with their first back-substitution"
                                   " + the other back-substitutions)",
               "output [s]": "VTK 0.25 + norms 0.125 + logs 0.0625 + summaries 0.0625 + checkpoints 0"}
    split = time_split(summary)
    assert split["total"] == 10 and split["limiter"] == 1.5 and split["balance"] == 0.5
    assert (split["residual"], split["jacobian"], split["factorizations"], split["solves"]) == (1, 2, 2, 0.5)
    assert split["vtk"] == 0.25 and split["checkpoints"] == 0
    assert time_split({"wall time [s]": "total 1 = assembly 1 + linear solve 0 + output 0 + other 0"}) == {}
    with pytest.raises(ValueError, match="time split part"):
        time_split(dict(summary, **{"assembly [s]": "residual x + Jacobian 2"}))


def test_targets_are_judged_from_the_measured_rows():
    rows = [{"case": "FEniCSx 0.11, factors reused, n=64 (mumps)", "dofs": 37507, "per_step": 0.02,
             "per_step_wall": 0.1},
            {"case": "consolidation n=64, jacobianReuse 1", "dofs": 37507, "per_step": 0.19, "newton": 40}]
    # wall time against wall time: 0.19 s against FEniCSx's 0.1 s
    assert reuse_targets(rows)[0][-2:] == ["0.19 s vs 0.1 s (1.90x)", "PASS"]
    rows[0]["per_step_wall"] = 0.05
    assert reuse_targets(rows)[0][-1] == "FAIL"
    # a project row without the split fails the split target, as does one whose other is 5 %
    assert split_target(rows)[-1] == "FAIL"
    rows[1].update(total=100.0, other=4.9)
    assert split_target(rows)[-1] == "PASS"
    rows[1]["other"] = 5.0
    assert split_target(rows)[-1] == "FAIL"
    text = bench.report(rows)
    assert "| per step at most 2x FEniCSx with reuse, 37507 dofs |" in text


@pytest.fixture(scope="module")
def slice_run():
    """The coarse slice's first 10 minutes: upwinding, FCT, the drug balance, snapshots."""
    run = run_scene(SLICE, "-geometry", "brain-slice-coarse", "-tEnd", 600, "-snapshots", 300)
    return time_split(read_summary(run.out))


def test_the_parts_of_a_runs_wall_time_add_up_and_leave_little_unaccounted(slice_run):
    s = slice_run
    rounding = 1e-5 * s["total"] * len(PARTS)   # (summary.txt prints 6 digits)
    assert all(s[k] >= 0 for k in PARTS if k != "other"), s
    assert abs(sum(s[k] for k in PARTS) - s["total"]) <= rounding, s
    # no clock runs inside another: then other would come out negative
    assert -rounding <= s["other"] < 0.05 * s["total"], s
    assert abs(s["residual"] + s["jacobian"] - s["assembly"]) <= rounding, s
    assert abs(s["factorizations"] + s["solves"] - s["solve"]) <= rounding, s
    assert abs(s["vtk"] + s["norms"] + s["logs"] + s["summaries"] + s["checkpoints"] - s["output"]) <= rounding, s
    assert s["limiter"] > 0 and s["balance"] > 0 and s["factorizations"] > 0 and s["vtk"] > 0, s


FENICSX_PYTHON = os.path.join(ROOT, ".venv-fenicsx", "bin", "python")


@pytest.mark.skipif(not os.path.exists(FENICSX_PYTHON), reason="no FEniCSx environment (make fenicsx-venv)")
def test_fenicsx_with_factors_reused_solves_the_same_problem():
    def run(*extra):
        proc = subprocess.run([FENICSX_PYTHON, "tools/bench/fenicsx-biot.py", "-n", "8", *extra], cwd=ROOT,
                              capture_output=True, text=True, timeout=600, check=True)
        return bench.tagged_values(proc.stdout, "fenicsx-result")
    fresh, reused = run(), run("--reuse")
    assert "setup" in reused and "setup" not in fresh
    assert float(reused["settlement"]) == pytest.approx(float(fresh["settlement"]), rel=1e-9)
    assert float(reused["settlement"]) < 0
