"""Solver performance (make bench): cost per Newton iteration and per step on the
consolidation benchmark, the brain slice and the hemisphere at several sizes, with a bare
FreeFEM script and a FEniCSx script of the consolidation problem as the yardsticks (the FEniCSx
rows need make fenicsx-venv): FEniCSx refactorizing every step, and FEniCSx with the matrix
assembled and factorized once (the like-for-like of the project's held factorization). Not a
test: it prints figures.

python -m studies.bench --out results/bench [--quick] [--long] [--only TEXT[,TEXT...]]
prints a table and writes bench.csv and report.md: every row, where each project row's wall
time goes (the split of its summary.txt), the ratios per step against the yardsticks and the
performance targets (studies/bench_targets.py) with the figures measured. Per step = the wall
time between the first and the last accepted step divided by their number (set-up excluded);
medians of 3 runs for short cases. The full plan includes the default slice for 3 days (the
make slice target); --long adds the default hemisphere for 3 days.
Measured rows are kept in OUT/cache/ so that an interrupted benchmark resumes; delete that
folder to measure again.
"""
import argparse
import csv
import json
import os
import re
import statistics
import subprocess
import sys

from postprocess.report import markdown_table
from postprocess.results import accepted_steps, read_summary, run_costs
from preprocess.atomic import atomic_path, write_text
from studies.bench_targets import SPLIT_COLUMNS, ratio_lines, target_lines, time_split
from tools.ffrun import ROOT, freefem_env, run_scene

CONSOLIDATION = "scenarios/bench/consolidation-2d.edp"
BARE = "tools/bench/bare-biot.edp"
SLICE = "scenarios/brain-slice-2d.edp"
HEMISPHERE = "scenarios/hemisphere-3d.edp"
SHORT_S = 30.0     # runs shorter than this are repeated (median of 3)


def per_step(run):
    """Wall seconds per accepted step after the first one (set-up and first step excluded)."""
    wall = accepted_steps(run.out)["wall"][1:]   # [0] is the state at t = 0
    if len(wall) < 3:
        return float("nan")
    return (wall[-1] - wall[0]) / (len(wall) - 1)


def project_case(name, scene, args, defines=None, repeat=True):
    samples = []
    for k in range(3 if repeat else 1):
        run = run_scene(scene, *[str(a) for a in args], defines=defines or {}, timeout=4 * 3600)
        c = run_costs(run.out)
        c.update(time_split(read_summary(run.out)))
        c["per_step"] = per_step(run)
        samples.append(c)
        if c["wall"] > SHORT_S:
            break
    walls = [c["wall"] for c in samples]
    c = dict(samples[walls.index(statistics.median_low(walls))], case=name, runs=len(samples))
    its = max(c["newton"], 1)
    c["assembly_per_it"] = c["assembly"] / its
    c["solve_per_it"] = c["solve"] / its
    c["its_per_step"] = c["newton"] / max(c["steps"], 1)
    return c


def tagged_values(stdout, tag):
    """The key-value pairs of the line "TAG k1 v1 k2 v2 ..." of a script's output (None if absent)."""
    line = [l for l in stdout.splitlines() if l.startswith(tag + " ")]
    if not line:
        return None
    w = line[0].split()
    return dict(zip(w[1::2], w[2::2]))


def script_case(case, cmd, tag, env, wall_tag=None):
    """A yardstick script that prints "TAG n .. dofs .. assembly .. solve .." (seconds per
    step, CPU time) and, under wall_tag, the same in wall-clock time: the median of 3 runs
    (1 when a run takes longer than SHORT_S). Its steps are assembly and solve only."""
    samples = []
    for _ in range(3):
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=3600)
        r = tagged_values(proc.stdout, tag)
        assert r, proc.stdout[-2000:] + proc.stderr[-2000:]
        wall = tagged_values(proc.stdout, wall_tag) if wall_tag else None
        per_step_wall = float(wall["assembly"]) + float(wall["solve"]) if wall else float("nan")
        samples.append((float(r["assembly"]) + float(r["solve"]), float(r["assembly"]), float(r["solve"]), int(r["dofs"]),
                        per_step_wall, float(r.get("setup", "nan"))))
        if samples[-1][0] * 20 > SHORT_S:
            break
    total, assembly, solve, dofs, total_wall, setup = sorted(samples)[len(samples) // 2]
    return {"case": case, "dofs": dofs, "per_step": total, "per_step_wall": total_wall, "assembly_per_it": assembly,
            "solve_per_it": solve, "its_per_step": 1, "steps": 20, "runs": len(samples), "setup_once": setup}


def bare_case(n, solver="umfpack"):
    return script_case(f"bare FreeFEM script, n={n} ({solver})",
                       ["FreeFem++", "-nw", "-ns", "-v", "0", BARE, "-n", str(n), "-solver", solver],
                       "bare-result", freefem_env())


FENICSX_PYTHON = os.path.join(ROOT, ".venv-fenicsx", "bin", "python")
FENICSX = "tools/bench/fenicsx-biot.py"


def fenicsx_case(n, reuse=False):
    """The consolidation benchmark in FEniCSx (tools/bench/fenicsx-biot.py, MUMPS through PETSc),
    when its environment exists (make fenicsx-venv); CPU time, as the bare script's clock(),
    and wall time (per_step_wall). reuse: A assembled and factorized once (--reuse)."""
    if not os.path.exists(FENICSX_PYTHON):
        raise AssertionError("FEniCSx is not installed (make fenicsx-venv; it needs Python >= 3.12)")
    name = f"FEniCSx 0.11, factors reused, n={n} (mumps)" if reuse else f"FEniCSx 0.11, n={n} (mumps)"
    return script_case(name, [FENICSX_PYTHON, FENICSX, "-n", str(n)] + (["--reuse"] if reuse else []),
                       "fenicsx-result", dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1"),
                       wall_tag="fenicsx-wall")


def fenicsx_reuse_case(n):
    return fenicsx_case(n, reuse=True)


YARDSTICKS = {"bare": bare_case, "fenicsx": fenicsx_case, "fenicsx-reuse": fenicsx_reuse_case}
YARDSTICK_LABELS = {"bare": "bare FreeFEM script, n={}", "fenicsx": "FEniCSx, n={}",
                    "fenicsx-reuse": "FEniCSx, factors reused, n={}"}


def plan(quick, long=False):
    sizes = [32] if quick else [32, 64, 128]
    cases = []
    for n in sizes:
        cases.append(("bare", n))
        cases.append(("fenicsx", n))
        cases.append(("fenicsx-reuse", n))
        for reuse in (0, 1):
            cases.append(("project", f"consolidation n={n}, jacobianReuse {reuse}", CONSOLIDATION,
                          ("-n", n, "-jacobianReuse", reuse), {}))
    # a few steps past the start are enough for per-iteration costs (the finest slice's steps
    # are the dearest, hence its shorter run)
    slices = [("brain-slice-coarse", 900)] if quick else [("brain-slice-coarse", 900), ("brain-slice", 900),
                                                          ("brain-slice-fine", 300)]
    for geometry, t_end in slices:
        cases.append(("project", f"slice {geometry}, {t_end // 60} min", SLICE,
                      ("-geometry", geometry, "-tEnd", t_end, "-snapshots", t_end // 2, "-vtk", 0), {}))
    # fixed 10-minute steps for an hour: per-step figures from six steps of one size
    hemi_args = ("-tEnd", 3600, "-snapshots", 1800, "-dtControl", "fixed", "-dt0", 600, "-dtMax", 600, "-vtk", 0)
    for geometry in ([] if quick else ["hemisphere-coarse", "hemisphere", "hemisphere-fine"]):
        cases.append(("project", f"hemisphere {geometry}, 1 h", HEMISPHERE, ("-geometry", geometry) + hemi_args, {}))
    # the targets: the scenes as make slice and make hemisphere run them (default mesh, 3 days)
    if not quick:
        cases.append(("project", "slice brain-slice, 3 days (make slice)", SLICE, ("-geometry", "brain-slice"), {}))
    if long:
        cases.append(("project", "hemisphere hemisphere, 3 days (make hemisphere)", HEMISPHERE,
                      ("-geometry", "hemisphere"), {}))
    return cases


COLUMNS = ("case", "dofs", "assembly_per_it", "solve_per_it", "its_per_step", "steps", "per_step_wall", "per_step",
           "wall", "peak_mb", "runs")
COLUMN_NAMES = {"case": "case", "dofs": "dofs", "assembly_per_it": "assembly per iteration [s]",
                "solve_per_it": "solve per iteration [s]", "its_per_step": "iterations per step", "steps": "steps",
                "per_step": "per step [s]", "per_step_wall": "per step, wall [s]", "wall": "wall [s]",
                "peak_mb": "peak [MB]", "runs": "runs"}
CSV_COLUMNS = COLUMNS + tuple(k for k, _ in SPLIT_COLUMNS) + ("total", "setup_once")


def cell(value):
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def split_table(rows):
    """Where each project row's wall time goes (seconds; summary.txt's split)."""
    project = [r for r in rows if "total" in r]
    names = ["case", "wall [s]"] + [title for _, title in SPLIT_COLUMNS] + ["other [%]"]
    body = [[r["case"], cell(r["total"])] + [cell(r.get(k, "")) for k, _ in SPLIT_COLUMNS]
            + [f"{100 * r['other'] / r['total']:.1f}" if r["total"] > 0 else ""] for r in project]
    return markdown_table(names, body)


def report(rows):
    """report.md: the targets, every measured row (bench.csv's columns, seconds), the split
    of each project row's wall time and the ratios."""
    lines = ["# Solver cost per iteration and per step", "", "## Targets", ""]
    lines += target_lines(rows)
    lines += ["", "## Every row", "",
              "Per step: wall time between the first and the last accepted step over their number",
              "(set-up excluded); per iteration: the run's assembly and linear-solve time over its",
              "Newton iterations; medians of 3 runs for short cases. The yardstick scripts time",
              "their steps in CPU time (per step [s]) and FEniCSx in wall time too (per step, wall",
              "[s]); their steps are an assembly and a solve and nothing else.", ""]
    lines += markdown_table([COLUMN_NAMES[k] for k in COLUMNS], [[cell(r.get(k, "")) for k in COLUMNS] for r in rows])
    lines += ["", "## Where the time goes", "",
              "Each project run's wall time split as its summary.txt reports it: every part has",
              "its own clock, none runs inside another, so the parts add up to the total; other",
              "is what no clock covers. Factorizations include the first solve with each new",
              "factorization (the direct solver factorizes there).", ""]
    lines += split_table(rows)
    lines += ["", "## Ratios per step", ""] + [f"- {line}" for line in ratio_lines(rows)]
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/bench")
    parser.add_argument("--quick", action="store_true", help="the smallest sizes only (no target runs)")
    parser.add_argument("--long", action="store_true", help="also the default hemisphere for 3 days (a target)")
    parser.add_argument("--only", default="",
                        help="measure only the cases whose name contains this text (or one of these, comma-separated)")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    print("\t".join(COLUMNS), flush=True)
    rows = []
    cache = os.path.join(args.out, "cache")
    os.makedirs(cache, exist_ok=True)
    for case in plan(args.quick, args.long):
        label = YARDSTICK_LABELS[case[0]].format(case[1]) if case[0] in YARDSTICKS else case[1]
        if not any(text in label for text in args.only.split(",")):
            continue
        # rows already measured are kept in the cache (delete results/bench/cache to measure again)
        name = re.sub(r"\W+", "-", str(case[1]))
        path = os.path.join(cache, f"{case[0]}-{name}.json")
        if os.path.exists(path):
            with open(path) as f:
                row = json.load(f)
        else:
            try:
                row = YARDSTICKS[case[0]](case[1]) if case[0] in YARDSTICKS else project_case(*case[1:])
            except AssertionError as exc:
                print(f"# {case[1]}: failed: {str(exc).splitlines()[0]}", flush=True)
                continue
            write_text(path, json.dumps(row))
        rows.append(row)
        print("\t".join(cell(row.get(k, "")) for k in COLUMNS), flush=True)
    with atomic_path(os.path.join(args.out, "bench.csv")) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=CSV_COLUMNS, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
    text = report(rows)
    write_text(os.path.join(args.out, "report.md"), text)
    print(text, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
