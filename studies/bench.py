"""Solver performance (make bench): cost per Newton iteration and per step on the
consolidation benchmark, the brain slice and the hemisphere at several sizes, with a bare
FreeFEM script and a FEniCSx script of the consolidation problem as the yardsticks (the FEniCSx
rows need make fenicsx-venv). Not a test: it prints figures.

python -m studies.bench --out results/bench [--quick] [--only TEXT]
prints a table and writes bench.csv and report.md. Per step = the wall time between the first
and the last accepted step divided by their number (set-up excluded); medians of 3 runs for
short cases.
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
from postprocess.results import accepted_steps, run_costs
from preprocess.atomic import atomic_path, write_text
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
        run = run_scene(scene, *[str(a) for a in args], defines=defines or {})
        c = run_costs(run.out)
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


def script_case(case, cmd, tag, env):
    """A yardstick script that prints "TAG n .. dofs .. assembly .. solve .." (seconds per
    step): the median of 3 runs (1 when a run takes longer than SHORT_S)."""
    samples = []
    for _ in range(3):
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=3600)
        line = [l for l in proc.stdout.splitlines() if l.startswith(tag)]
        assert line, proc.stdout[-2000:] + proc.stderr[-2000:]
        w = line[0].split()
        r = dict(zip(w[1::2], w[2::2]))
        samples.append((float(r["assembly"]) + float(r["solve"]), float(r["assembly"]), float(r["solve"]), int(r["dofs"])))
        if samples[-1][0] * 20 > SHORT_S:
            break
    total, assembly, solve, dofs = sorted(samples)[len(samples) // 2]
    return {"case": case, "dofs": dofs, "per_step": total, "assembly_per_it": assembly, "solve_per_it": solve,
            "its_per_step": 1, "steps": 20, "runs": len(samples)}


def bare_case(n, solver="umfpack"):
    return script_case(f"bare FreeFEM script, n={n} ({solver})",
                       ["FreeFem++", "-nw", "-ns", "-v", "0", BARE, "-n", str(n), "-solver", solver],
                       "bare-result", freefem_env())


FENICSX_PYTHON = os.path.join(ROOT, ".venv-fenicsx", "bin", "python")
FENICSX = "tools/bench/fenicsx-biot.py"


def fenicsx_case(n):
    """The consolidation benchmark in FEniCSx (tools/bench/fenicsx-biot.py, MUMPS through PETSc),
    when its environment exists (make fenicsx-venv); CPU time, as the bare script's clock()."""
    if not os.path.exists(FENICSX_PYTHON):
        raise AssertionError("FEniCSx is not installed (make fenicsx-venv; it needs Python >= 3.12)")
    return script_case(f"FEniCSx 0.11, n={n} (mumps)", [FENICSX_PYTHON, FENICSX, "-n", str(n)], "fenicsx-result",
                       dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1"))


def plan(quick):
    sizes = [32] if quick else [32, 64, 128]
    cases = []
    for n in sizes:
        cases.append(("bare", n))
        cases.append(("fenicsx", n))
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
    return cases


COLUMNS = ("case", "dofs", "assembly_per_it", "solve_per_it", "its_per_step", "steps", "per_step", "wall", "peak_mb", "runs")
COLUMN_NAMES = {"case": "case", "dofs": "dofs", "assembly_per_it": "assembly per iteration [s]",
                "solve_per_it": "solve per iteration [s]", "its_per_step": "iterations per step", "steps": "steps",
                "per_step": "per step [s]", "wall": "wall [s]", "peak_mb": "peak [MB]", "runs": "runs"}


def ratio_lines(rows):
    """The consolidation rows' cost per step against the yardsticks at the same dofs."""
    bare = {r["dofs"]: r["per_step"] for r in rows if r["case"].startswith("bare")}
    fenicsx = {r["dofs"]: r["per_step"] for r in rows if r["case"].startswith("FEniCSx")}
    lines = []
    for r in rows:
        if r["case"].startswith("consolidation"):
            ratios = [f"{r['per_step'] / ref[r['dofs']]:.2f}x {name}" for ref, name in
                      ((bare, "the bare script"), (fenicsx, "FEniCSx")) if r["dofs"] in ref]
            if ratios:
                lines.append(f"{r['case']}: {', '.join(ratios)} per step")
    return lines


def cell(value):
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def report(rows):
    """report.md: every measured row (bench.csv's columns, seconds) and the ratios."""
    lines = ["# Solver cost per iteration and per step", "",
             "Per step: wall time between the first and the last accepted step over their number",
             "(set-up excluded); per iteration: the run's assembly and linear-solve time over its",
             "Newton iterations; medians of 3 runs for short cases.", ""]
    lines += markdown_table([COLUMN_NAMES[k] for k in COLUMNS], [[cell(r.get(k, "")) for k in COLUMNS] for r in rows])
    lines += [""] + [f"- {line}" for line in ratio_lines(rows)]
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/bench")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--only", default="", help="measure only the cases whose name contains this text")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    print("\t".join(COLUMNS), flush=True)
    rows = []
    cache = os.path.join(args.out, "cache")
    os.makedirs(cache, exist_ok=True)
    for case in plan(args.quick):
        label = {"bare": f"bare FreeFEM script, n={case[1]}", "fenicsx": f"FEniCSx, n={case[1]}"}.get(case[0], case[1])
        if args.only not in label:
            continue
        # rows already measured are kept in the cache (delete results/bench/cache to measure again)
        name = re.sub(r"\W+", "-", str(case[1]))
        path = os.path.join(cache, f"{case[0]}-{name}.json")
        if os.path.exists(path):
            with open(path) as f:
                row = json.load(f)
        else:
            try:
                row = {"bare": bare_case, "fenicsx": fenicsx_case}[case[0]](case[1]) if case[0] in ("bare", "fenicsx") \
                    else project_case(*case[1:])
            except AssertionError as exc:
                print(f"# {case[1]}: failed: {str(exc).splitlines()[0]}", flush=True)
                continue
            write_text(path, json.dumps(row))
        rows.append(row)
        print("\t".join(cell(row.get(k, "")) for k in COLUMNS), flush=True)
    with atomic_path(os.path.join(args.out, "bench.csv")) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
    write_text(os.path.join(args.out, "report.md"), report(rows))
    for line in ratio_lines(rows):
        print(f"# {line}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
