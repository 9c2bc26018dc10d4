"""The Fig. 7 study (make study-KI): both mechanical conditions of the ventricle wall, which the
paper does not state, at every permeability; the slice reports |u| at the catheter wall
beside the largest |u|."""
import os
import re
import subprocess

import numpy as np

from tools.ffrun import ROOT, run_scene

SLICE = "scenarios/brain-slice-2d.edp"
KI_VALUES = ("1e-7", "1e-8", "1e-9")


def test_study_ki_runs_both_ventricle_conditions_and_plots_them_together():
    folder = "results/test/study-ki-dry"
    dry = subprocess.run(["make", "-n", "-W", "scenarios/brain-slice-2d.edp", f"STUDY_KI={folder}",
                          f"{folder}/fig7-permeability.png"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert dry.returncode == 0, dry.stderr
    runs = [l for l in dry.stdout.splitlines() if "brain-slice-2d.edp" in l and "FreeFem++" in l]
    for ki in KI_VALUES:
        free = [l for l in runs if f"-out {folder}/{ki} " in l + " "]
        held = [l for l in runs if f"-out {folder}/held-{ki} " in l + " "]
        assert len(free) == 1 and len(held) == 1, runs
        assert f"-KIbar {ki} " in free[0] and "-uFixed" not in free[0]
        assert f"-KIbar {ki} " in held[0] and "-uFixed cortex,ventricle" in held[0]
    command = dry.stdout[dry.stdout.index("postprocess.figures study"):]     # with its continuation line
    assert all(f"{folder}/held-{ki}" in command and f"{folder}/{ki}" in command for ki in KI_VALUES), command
    assert len(re.findall(r"ventricle-(?:free|held)", command)) == 6


def test_holding_the_ventricle_wall_cuts_the_largest_displacement():
    """Coarse slice, 2 h at KI = 1e-8: the tissue between catheter and ventricle is no longer
    pushed into the ventricle; the catheter wall's own displacement is reported as uCatheter."""
    short = ("-geometry", "brain-slice-coarse", "-KIbar", 1e-8, "-tEnd", 7200, "-snapshots", 3600)
    free = run_scene(SLICE, *short).norms
    held = run_scene(SLICE, *short, "-uFixed", "cortex,ventricle").norms
    assert held["uMax"][-1] < 0.9 * free["uMax"][-1], (held["uMax"], free["uMax"])
    for n in (free, held):
        assert np.all(n["uCatheter"][1:] > 0) and np.all(n["uCatheter"] <= n["uMax"] * (1 + 1e-9))
    assert held["pIInfusion"][-1] > 0 and free["pIInfusion"][-1] > 0
