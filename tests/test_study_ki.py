"""The Fig. 7 study (make study-KI): both mechanical conditions of the ventricle wall, which the
paper does not state, at every permeability; the slice reports |u| at the catheter wall
beside the largest |u|."""
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from postprocess import report
from postprocess.results import read_table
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


SHORT = ("-geometry", "brain-slice-coarse", "-KIbar", 1e-8, "-tEnd", 7200, "-snapshots", 3600)


@pytest.fixture(scope="module")
def ventricle_runs():
    """Coarse slice, 2 h at KI = 1e-8, ventricle wall free and held: {condition: Run}"""
    return {"free": run_scene(SLICE, *SHORT), "held": run_scene(SLICE, *SHORT, "-uFixed", "cortex,ventricle")}


def test_holding_the_ventricle_wall_cuts_the_largest_displacement(ventricle_runs):
    """The tissue between catheter and ventricle is no longer pushed into the ventricle; the
    catheter wall's own displacement is reported as uCatheter."""
    free, held = ventricle_runs["free"].norms, ventricle_runs["held"].norms
    assert held["uMax"][-1] < 0.9 * free["uMax"][-1], (held["uMax"], free["uMax"])
    for n in (free, held):
        assert np.all(n["uCatheter"][1:] > 0) and np.all(n["uCatheter"] <= n["uMax"] * (1 + 1e-9))
    assert held["pIInfusion"][-1] > 0 and free["pIInfusion"][-1] > 0


def markdown_rows(text):
    """The cells of every markdown table row of text (| inside a cell written as \\|)."""
    return [[c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            for line in text.splitlines() if line.startswith("| ") and not line.startswith("|---")]


def make_fig7(runs, out, sensitivity=()):
    args = ["study-ki", out, "--made-by", "make study-KI", "--time-h", "2", "--runs", *runs]
    assert report.main(args + (["--sensitivity", *sensitivity] if sensitivity else [])) == 0
    with open(out) as f:
        return f.read()


def test_fig7_report_tables_each_runs_own_norms_for_both_ventricle_conditions(ventricle_runs, tmp_path):
    runs = {}
    for condition, run in ventricle_runs.items():     # copies: the test edits their norms.tsv
        runs[condition] = str(tmp_path / condition)
        shutil.copytree(run.out, runs[condition])
    out = str(tmp_path / "fig7.md")
    text = make_fig7([runs["held"], runs["free"]], out, sensitivity=[runs["held"]])
    rows = markdown_rows(text)
    columns = rows[0]
    main = {r[1]: dict(zip(columns, r)) for r in rows[1:] if r[0] == "1e-8"}
    assert set(main) == {"free", "held"}
    for condition, run in runs.items():
        norms = read_table(os.path.join(run, "norms.tsv"))
        at = int(np.argmin(abs(norms["t"] - 7200)))
        row = main[condition]
        assert row["status"] == "completed"
        for column, name, scale in (("pI catheter [kPa]", "pIInfusion", 1e-3), ("max |u| [mm]", "uMax", 1e3),
                                    ("|u| catheter wall [mm]", "uCatheter", 1e3)):
            assert float(row[column]) == pytest.approx(scale * norms[name][at], rel=6e-3), (condition, column)
        assert row["paper pI [kPa]"] != "~4"     # the paper's 4 kPa belongs to KI = 1e-9
    # the held run's largest |u| is the smaller one, as in its norms.tsv
    assert float(main["held"]["max |u| [mm]"]) < float(main["free"]["max |u| [mm]"])
    # a figure changed in a run's norms.tsv is the figure of the report
    path = os.path.join(runs["free"], "norms.tsv")
    with open(path) as f:
        lines = f.read().splitlines()
    head = lines[0].split("\t")
    for k, line in enumerate(lines[1:], 1):
        cells = line.split("\t")
        if abs(float(cells[head.index("t")]) - 7200) < 1e-6:
            cells[head.index("pIInfusion")] = "12345.6"
            lines[k] = "\t".join(cells)
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    rows = markdown_rows(make_fig7([runs["held"], runs["free"]], out))
    free = [r for r in rows if r[:2] == ["1e-8", "free"]][0]
    assert free[rows[0].index("pI catheter [kPa]")] == "12.3"
    # the sensitivity table names the run's kappa and the catheter radius of its geometry JSON
    sensitivity = [r for r in markdown_rows(text) if r[0] == "held"][0]
    assert sensitivity[1:3] == ["1.4", "0.5"]


def test_fig7_figure_plots_both_ventricle_conditions_beside_the_papers_points(ventricle_runs, tmp_path):
    from postprocess import figures
    out = str(tmp_path / "fig7.png")
    runs = [ventricle_runs["free"].out, ventricle_runs["held"].out]
    assert figures.main(["study", out, *runs, "--labels", "free", "held", "--paper"]) == 0
    with open(out, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
