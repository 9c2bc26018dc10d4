"""Krylov iterations of the Schwarz-preconditioned solver (make schwarz-study): does the
count stay bounded as the mesh is refined and the number of subdomains grows, without a
coarse space, with the rigid motions, with GenEO and with GenEO plus the drug block
(-coarseDrug 1)? And what do MPI ranks buy on the same solver?

Each run is the hemisphere's first two steps (a step from rest and one of 10 minutes) with
-linearSolver gmres; the table gives the Krylov iterations per Newton correction (mean and
largest) and the linear-solve time. The MPI rows run the default hemisphere on 1 and 2 ranks
with the same subdomains and report the speed-up of the whole run and of the linear solves.
The time-step rows repeat 4 and 32 subdomains (4 and 16 with --quick) with GenEO, the step from rest
then one of 60 s or of 6000 s instead of 10 minutes: the longer the step, the more the Darcy
block (whose pressure no coarse vector holds) weighs against the displacement's.

python -m studies.schwarz --out results/schwarz [--quick] [--jobs 2]
writes iterations.csv, speedup.csv and report.md; runs are cached in OUT/cache/.
"""
import argparse
import concurrent.futures
import csv
import json
import os
import re
import sys
import time

from postprocess.results import krylov_counts, read_summary, run_costs
from preprocess.atomic import atomic_path, write_text
from tools.ffrun import run_scene

HEMISPHERE = "scenarios/hemisphere-3d.edp"
STEP = 600   # [s] the step after the one from rest
STEP_SWEEP = (60, 6000)


def steps(dt):
    """Options for the step from rest and one fixed step of dt seconds."""
    return ("-tEnd", dt, "-snapshots", dt, "-dtControl", "fixed", "-dt0", dt, "-dtMax", dt, "-vtk", 0,
            "-linearSolver", "gmres")


GENEO_MODES = 20
# the coarse spaces compared: their name in the table and their scene options
COARSE = {0: ("one-level", ("-coarseSpace", 0)), 1: ("rigid motions", ("-coarseSpace", 1)),
          2: ("GenEO", ("-coarseSpace", 2)), 3: ("GenEO + drug block", ("-coarseSpace", 2, "-coarseDrug", 1))}


def measure(case, cache):
    """Run one case (or read it from the cache): its costs and Krylov counts."""
    path = os.path.join(cache, re.sub(r"\W+", "-", case["name"]) + ".json")
    if os.path.exists(path):
        with open(path) as f:
            return json.load(f)
    run = run_scene(HEMISPHERE, "-geometry", case["geometry"], *steps(case.get("dt", STEP)),
                    "-subdomains", case["subdomains"],
                    "-overlap", case["overlap"], *COARSE[case["coarse"]][1], "-geneoModes", GENEO_MODES,
                    np=case.get("np", 1))
    its = krylov_counts(run.out)
    costs = run_costs(run.out)
    row = dict(case, dofs=costs["dofs"], solves=int(its.size), krylov_mean=float(its.mean()),
               krylov_max=int(its.max()), wall=costs["wall"], assembly=costs["assembly"],
               solve=costs["solve"], peak_mb=costs["peak_mb"],
               local_dofs=re.search(r"([\d.]+) local dofs per dof", read_summary(run.out)["linear solver"]).group(1),
               measured=time.strftime("%Y-%m-%d %H:%M"))
    write_text(path, json.dumps(row))
    return row


def plan(quick):
    geometries = ["hemisphere-coarse"] if quick else ["hemisphere-coarse", "hemisphere"]
    counts = [4, 16] if quick else [4, 8, 16, 32, 64]
    cases = [dict(name=f"{g} K={k} {COARSE[c][0]}", geometry=g, subdomains=k, overlap=1, coarse=c)
             for g in geometries for k in counts for c in COARSE]
    # two subdomain counts with GenEO at other steps (the main rows give STEP)
    sweep = [dict(name=f"hemisphere-coarse K={k} GenEO dt={dt}", geometry="hemisphere-coarse", subdomains=k,
                  overlap=1, coarse=2, dt=dt) for dt in STEP_SWEEP for k in ((4, 16) if quick else (4, 32))]
    speedup = [] if quick else [dict(name=f"hemisphere K=16 two-level np={n}", geometry="hemisphere",
                                     subdomains=16, overlap=1, coarse=1, np=n) for n in (1, 2)]
    return cases + sweep, speedup


def write_csv(path, rows):
    keys = list(dict.fromkeys(k for r in rows for k in r))   # (only some rows have a dt)
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys, restval="")
            w.writeheader()
            w.writerows(rows)


def report(rows, speed):
    lines = ["# Schwarz-preconditioned GMRES: Krylov iterations per Newton correction", "",
             f"Coarse spaces: none (one-level), each subdomain's rigid motions, its {GENEO_MODES} "
             "lowest GenEO modes, or those and a unit vector per free drug dof (the drug block).", "",
             "| mesh | dofs | subdomains | local dofs per dof | "
             + " | ".join(f"{name} mean / max" for name, _ in COARSE.values())
             + " | linear solves " + " / ".join(name for name, _ in COARSE.values()) + " [s] |",
             "|---|---|---|---|" + "---|"*(len(COARSE) + 1)]
    main = [r for r in rows if r.get("dt", STEP) == STEP]
    by = {(r["geometry"], r["subdomains"], r["coarse"]): r for r in main}
    meshes = {(g, k): r for (g, k, c), r in by.items()}   # (one row per mesh and count, whichever runs it has)
    for (g, k), r in sorted(meshes.items(), key=lambda kv: (kv[1]["dofs"], kv[0][1])):
        runs = [by.get((g, k, level)) for level in COARSE]
        its = [f"{t['krylov_mean']:.1f} / {t['krylov_max']}" if t else "-" for t in runs]
        solves = " / ".join(f"{t['solve']:.1f}" if t else "-" for t in runs)
        lines.append(f"| {g} | {r['dofs']} | {k} | {r['local_dofs']} | {' | '.join(its)} | {solves} |")
    lines += step_table(rows)
    if len(speed) == 2:
        one, two = sorted(speed, key=lambda r: r["np"])
        lines += ["", "# MPI ranks on the same solver (default hemisphere, 16 subdomains, two-level)", "",
                  "| ranks | wall [s] | assembly [s] | linear solves [s] | peak MB per rank |", "|---|---|---|---|---|"]
        for r in (one, two):
            lines.append(f"| {r['np']} | {r['wall']:.1f} | {r['assembly']:.1f} | {r['solve']:.1f} | {r['peak_mb']:.0f} |")
        lines += ["", f"speed-up on 2 ranks: {one['wall'] / two['wall']:.2f} (whole run), "
                      f"{one['solve'] / two['solve']:.2f} (linear solves)",
                  # (rows come from the cache when it holds them: say when they were measured)
                  "measured: " + ", ".join(f"{r['np']} rank(s) {r.get('measured', 'undated (an older cache)')}"
                                           for r in (one, two))]
    return "\n".join(lines) + "\n"


def step_table(rows):
    """GenEO on the coarse mesh, the fewest against the most subdomains of the step sweep, at each step length."""
    geneo = {(r.get("dt", STEP), r["subdomains"]): r for r in rows
             if r["geometry"] == "hemisphere-coarse" and r["coarse"] == 2}
    steps_run = sorted({dt for dt, _ in geneo})
    counts = sorted({k for dt, k in geneo if dt != STEP})
    if len(counts) < 2 or len(steps_run) < 2:
        return []
    few, many = counts[0], counts[-1]
    lines = ["", f"# The step length: GenEO on hemisphere-coarse, {few} against {many} subdomains", "",
             f"| step [s] | {few} subdomains mean / max | {many} subdomains mean / max | ratio of the means |",
             "|---|---|---|---|"]
    for dt in steps_run:
        a, b = geneo.get((dt, few)), geneo.get((dt, many))
        if a and b:
            lines.append(f"| {dt} | {a['krylov_mean']:.1f} / {a['krylov_max']} | {b['krylov_mean']:.1f} / "
                         f"{b['krylov_max']} | {b['krylov_mean'] / a['krylov_mean']:.2f} |")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/schwarz")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    cache = os.path.join(args.out, "cache")
    os.makedirs(cache, exist_ok=True)
    cases, speedup = plan(args.quick)
    with concurrent.futures.ThreadPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(lambda c: measure(c, cache), cases))
    # timings of the speed-up pair alone on the machine, one after the other
    speed = [measure(c, cache) for c in speedup]
    write_csv(os.path.join(args.out, "iterations.csv"), rows)
    if speed:
        write_csv(os.path.join(args.out, "speedup.csv"), speed)
    text = report(rows, speed)
    write_text(os.path.join(args.out, "report.md"), text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
