"""Time accuracy against cost on the brain slice or the hemisphere (make accuracy-time): Euler, BDF2.

The scene a surgeon runs (brain-slice-2d.edp or hemisphere-3d.edp, 3 days) with each time scheme at a
ladder of local time tolerances, judged against a BDF2 run at a tolerance far below the
ladder. The reference's own error is bounded by its distance to a run at a 4x looser
tolerance (which, converging like the reference, is the further from the truth): the report
states that bound and its ratio to the smallest error it judges (at least 10 for the errors to
be measured, not the reference's).

python -m studies.time_accuracy --geometry brain-slice-coarse --out results/accuracy-time/brain-slice-coarse
writes each run's folder, runs.csv and report.md into --out (the tables: each run's errors and cost, and what 10 / 1 /
0.1 % costs per quantity).
"""
import argparse
import concurrent.futures
import csv
import os
import sys

from postprocess.report import commit_of
from postprocess.results import run_costs
from preprocess.atomic import write_text
from tools.ffrun import read_norms, run_scene

SCENES = {"brain-slice": "scenarios/brain-slice-2d.edp", "hemisphere": "scenarios/hemisphere-3d.edp"}
DAY = 86400.0
# the quantities a surgeon reads: (name, norms column, time [s])
QOIS = [("Vd10 1 d", "Vd10", DAY), ("Vd10 3 d", "Vd10", 3 * DAY), ("Vd50 1 d", "Vd50", DAY),
        ("Vd50 3 d", "Vd50", 3 * DAY), ("pI catheter 3 d", "pIInfusion", 3 * DAY), ("max |u| 3 d", "uMax", 3 * DAY)]
LADDER = {"euler": (4e-2, 1e-2, 2.5e-3), "bdf2": (4e-2, 1e-2, 2.5e-3)}
REFERENCE_TOL = 1e-4   # its check: 4x looser
TARGETS = (0.1, 0.01, 0.001)
STEADY = 1e-9   # relative differences below this: a steady quantity every run has reached


def scene_of(geometry):
    """The scene of a geometry (brain-slice*, hemisphere*)."""
    for prefix, scene in SCENES.items():
        if geometry.startswith(prefix):
            return scene
    raise SystemExit(f"--geometry {geometry}: neither a brain-slice nor a hemisphere mesh")


def plan(ladder=LADDER, reference=REFERENCE_TOL):
    """(label, scheme, dtTol) of every run: the reference and its check at a 4x looser
    tolerance (the longest runs, first), then the ladder."""
    runs = [(f"{s} {tol:g}", s, tol) for s, tols in ladder.items() for tol in tols]
    return [("reference", "bdf2", reference), ("reference check", "bdf2", 4 * reference)] + runs


def parse_ladder(items):
    """['euler:0.04,0.01', 'bdf2:0.01'] -> {'euler': (0.04, 0.01), 'bdf2': (0.01,)}"""
    ladder = {}
    for item in items:
        scheme, _, tols = item.partition(":")
        if scheme not in ("euler", "bdf2") or not tols:
            raise SystemExit(f"--ladder {item}: expected euler:TOL,TOL or bdf2:TOL,TOL")
        ladder[scheme] = tuple(float(t) for t in tols.split(","))
    return ladder


def run_one(geometry, out_dir, label, scheme, tol):
    """One 3-day slice run (kept when it completed before: the study resumes)."""
    out = os.path.join(out_dir, f"{scheme}-{tol:g}")
    if not (os.path.exists(os.path.join(out, "summary.txt")) and run_costs(out)["status"] == "completed"):
        if os.path.exists(out):
            raise SystemExit(f"{out}: an incomplete run of an earlier study; remove it to run it again")
        commit = commit_of()
        run_scene(scene_of(geometry), "-geometry", geometry, "-timeScheme", scheme, "-dtTol", tol, "-newtonLog", 0,
                  "-vtk", 0, out=out, timeout=6 * 3600)
        write_text(os.path.join(out, "commit.txt"), commit + "\n")
    norms = read_norms(os.path.join(out, "norms.tsv"))
    values = {}
    for name, column, t in QOIS:
        at = abs(norms["t"] - t) < 1e-6 * t
        if not at.any():
            raise SystemExit(f"{out}/norms.tsv: no snapshot at t = {t:g} s for {name}")
        values[name] = float(norms[column][at][0])
    costs = run_costs(out)
    commit_file = os.path.join(out, "commit.txt")
    commit = open(commit_file).read().strip() if os.path.exists(commit_file) else "not recorded"
    return {"label": label, "commit": commit, "scheme": scheme, "dtTol": tol, "steps": costs["steps"], "rejected": costs["rejected"],
            "newton": costs["newton"], "wall": costs["wall"], **values}


def errors_of(rows):
    """Each run's relative error per quantity against the reference run."""
    ref = next(r for r in rows if r["label"] == "reference")
    for r in rows:
        for name, _, _ in QOIS:
            r[f"err {name}"] = abs(r[name] - ref[name]) / abs(ref[name])
    return rows


def reference_bound(rows):
    """Per quantity: the reference's error bound (its distance to the check run) and the
    ratio of the smallest ladder error to it."""
    check = next(r for r in rows if r["label"] == "reference check")
    ladder = [r for r in rows if r["label"] not in ("reference", "reference check")]
    out = {}
    for name, _, _ in QOIS:
        bound = check[f"err {name}"]
        smallest = min(r[f"err {name}"] for r in ladder)
        out[name] = (bound, smallest / bound if bound > STEADY else None)
    return out


def cheapest(rows, name, target):
    """The cheapest ladder run within target on quantity name, or None; cheapest by Newton
    iterations (each a residual, most a Jacobian and a factorization), which the load of a
    shared machine does not change, unlike the wall time."""
    ok = [r for r in rows if r["label"] not in ("reference", "reference check") and r[f"err {name}"] <= target]
    return min(ok, key=lambda r: r["newton"]) if ok else None


def table(columns, rows):
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    return lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]


def report(rows, geometry, ladder=LADDER, reference=REFERENCE_TOL):
    names = [n for n, _, _ in QOIS]
    lines = [f"# Time accuracy against cost: {scene_of(geometry)}, -geometry {geometry}, 3 days", "",
             "Relative errors against the BDF2 run at dtTol %g; wall times of each run as measured "
             "(several runs at a time, --jobs, on a machine others may share: the Newton iterations "
             "are the cost that does not depend on the load)." % reference, "",
             "## Runs", ""]
    lines += table(["run", "steps (rejected)", "Newton its", "wall [s]"] + [f"{n} [%]" for n in names],
                   [[r["label"], f"{r['steps']} ({r['rejected']})", r["newton"], f"{r['wall']:.1f}"]
                    + [f"{100 * r[f'err {n}']:.3g}" for n in names] for r in rows])
    lines += ["", "## The reference's own error", "",
              "Bound: the distance of the run at dtTol %g to the reference; ratio: the smallest "
              "error of the ladder over that bound (>= 10: the ladder's errors are its own)." % (4 * reference), ""]
    bound = reference_bound(rows)
    def verdict(q):
        if q is None:
            return "steady: every run has it to round-off"
        return "ok" if q >= 10 else "reference too coarse: errors below %s x the bound are partly its own" % "10"
    lines += table(["quantity", "bound [%]", "ratio", "verdict"],
                   [[n, f"{100 * b:.3g}", "-" if q is None else f"{q:.3g}", verdict(q)] for n, (b, q) in bound.items()])
    lines += ["", "## What an accuracy costs", "",
              "The cheapest run of the ladder within each target, by Newton iterations (scheme dtTol: "
              "Newton iterations, wall time); "
              "'not reached' when no run of the ladder (down to dtTol %g) was." % min(min(v) for v in ladder.values()), ""]
    cells = []
    for n in names:
        row = [n]
        for target in TARGETS:
            best = cheapest(rows, n, target)
            row.append(f"{best['label']}: {best['newton']} its, {best['wall']:.1f} s" if best else "not reached")
        cells.append(row)
    lines += table(["quantity"] + [f"within {100 * t:g} %" for t in TARGETS], cells)
    for scheme in ladder:
        default = next((r for r in rows if r["label"] == f"{scheme} {1e-2:g}"), None)
        if default is None:
            continue
        worst = max(default[f"err {n}"] for n in names)
        lines += ["", f"Default tolerance (dtTol 0.01) with {scheme}: largest error {100 * worst:.3g} % "
                  f"({'within' if worst <= 0.01 else 'NOT within'} 1 %), {default['steps']} steps, "
                  f"{default['newton']} Newton iterations, {default['wall']:.1f} s."]
    lines += ["", commits_line(rows)]
    return "\n".join(lines) + "\n"


def commits_line(rows):
    """The report's last line: the commits the runs were made at."""
    return ("Runs made at commit " + ", ".join(sorted({r["commit"] for r in rows})) + " (a completed run is kept "
            "when the study runs again; remove its folder to measure it anew).")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--geometry", default="brain-slice-coarse")
    parser.add_argument("--out", default="results/accuracy-time/brain-slice-coarse")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--ladder", nargs="+", help="e.g. euler:0.04,0.01 bdf2:0.04,0.01 (default: both at 0.04, 0.01, 0.0025)")
    parser.add_argument("--reference", type=float, default=REFERENCE_TOL, help="dtTol of the BDF2 reference")
    args = parser.parse_args(argv)
    out_dir = args.out
    os.makedirs(out_dir, exist_ok=True)
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        ladder = parse_ladder(args.ladder) if args.ladder else LADDER
        futures = [pool.submit(run_one, args.geometry, out_dir, *p) for p in plan(ladder, args.reference)]
        rows = []
        for future in futures:
            rows.append(future.result())
            print(f"accuracy-time: {rows[-1]['label']} done, {rows[-1]['steps']} steps, {rows[-1]['wall']:.1f} s", flush=True)
    rows = errors_of(rows)
    with open(os.path.join(out_dir, "runs.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    write_text(os.path.join(out_dir, "report.md"), report(rows, args.geometry, ladder, args.reference))
    print(f"accuracy-time: {out_dir}/report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
