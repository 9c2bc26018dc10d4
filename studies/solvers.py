"""The solver study (make schwarz-study): Krylov iterations per Newton correction and wall
time of the project's GenEO Schwarz preconditioner (FGMRES, krylov.idp and schwarz.idp)
against PETSc's preconditioners through freefem/solvers/ced_petsc.cpp (-linearSolver petsc):
the default Schur field split (GAMG on u with the rigid motions, the pressure-and-drug
Schur approximation factorized), the same split with hypre's BoomerAMG on u, additive
Schwarz with MUMPS subdomain factors, and MUMPS's distributed LU; the project's own direct
solver is the serial reference.

Each run is the hemisphere's first two steps (a step from rest and one of 10 minutes), on
the coarse and the default mesh, on 1 and 2 MPI ranks. Runs are one after the other (their
timings would disturb each other); a run that fails or exceeds --timeout is a row with its
status. The report includes the Schwarz study's own report (studies/schwarz.py) when its
folder holds one.

python -m studies.solvers --out results/solvers [--geometries hemisphere-coarse,hemisphere]
    [--ranks 1,2] [--only GenEO,default] [--schwarz results/schwarz] [--timeout 1800]
writes runs.csv and report.md; runs are cached in OUT/cache/.
"""
import argparse
import csv
import json
import os
import re
import sys
import time

from postprocess.results import krylov_counts, run_costs
from preprocess.atomic import atomic_path, write_text
from tools.ffrun import run_scene

HEMISPHERE = "scenarios/hemisphere-3d.edp"
STEPS = ("-tEnd", 600, "-snapshots", 600, "-dtControl", "fixed", "-dt0", 600, "-dtMax", 600, "-vtk", 0)
SUBDOMAINS = 16
MUMPS_LU = "-ksp_type preonly -pc_type lu -pc_factor_mat_solver_type mumps"
# name -> (scene options, ranks it runs on: None = every rank count of the study)
SOLVERS = {
    "direct (project's MUMPS)": (("-linearSolver", "mumps"), (1,)),
    "GenEO Schwarz (project)": (("-linearSolver", "gmres", "-subdomains", SUBDOMAINS, "-coarseSpace", 2,
                                 "-geneoModes", 20), None),
    "PETSc Schur split, GAMG (default)": (("-linearSolver", "petsc"), None),
    "PETSc Schur split, hypre": (("-linearSolver", "petsc", "-petscOptions", "-fieldsplit_u_pc_type hypre"), None),
    "PETSc ASM + MUMPS": (("-linearSolver", "petsc", "-petscOptions",
                           f"-pc_type asm -pc_asm_blocks {SUBDOMAINS} -pc_asm_overlap 1 -sub_pc_type lu "
                           "-sub_pc_factor_mat_solver_type mumps"), None),
    "PETSc MUMPS LU": (("-linearSolver", "petsc", "-petscOptions", MUMPS_LU), None),
}


def plan(geometries, ranks, only=()):
    """The cases: every solver (or those whose name holds one of the words in only) on every
    mesh and rank count it runs on."""
    chosen = [s for s in SOLVERS if not only or any(w in s for w in only)]
    return [dict(name=f"{g} {s} np={n}", geometry=g, solver=s, np=n)
            for g in geometries for s in chosen for n in ranks if SOLVERS[s][1] is None or n in SOLVERS[s][1]]


def read_json(path):
    with open(path) as f:
        return json.load(f)


def measure(case, cache, timeout):
    """Run one case (or read it from the cache): iterations, times, memory, status."""
    path = os.path.join(cache, re.sub(r"\W+", "-", case["name"]) + ".json")
    if os.path.exists(path):
        return read_json(path)
    row = dict(case, measured=time.strftime("%Y-%m-%d %H:%M"))
    try:
        run = run_scene(HEMISPHERE, "-geometry", case["geometry"], *STEPS, *SOLVERS[case["solver"]][0],
                        np=case["np"], check=False, timeout=timeout)
    except Exception as e:   # (subprocess.TimeoutExpired: the row says so)
        row["status"] = f"stopped: {type(e).__name__}"
        write_text(path, json.dumps(row))
        return row
    if run.returncode != 0:
        row["status"] = f"failed (exit {run.returncode})"
    else:
        costs = run_costs(run.out)
        its = krylov_counts(run.out)
        row.update(status="done", dofs=costs["dofs"], newton=costs["newton"], solves=int(its.size),
                   krylov_mean=float(its.mean()) if its.size else 0.0, krylov_max=int(its.max()) if its.size else 0,
                   wall=costs["wall"], solve=costs["solve"], assembly=costs["assembly"], peak_mb=costs["peak_mb"])
    write_text(path, json.dumps(row))
    return row


def write_csv(path, rows):
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys, restval="")
            w.writeheader()
            w.writerows(rows)


def report(rows, schwarz_text=""):
    """The comparison table, the 2-rank speed-ups and the Schwarz study's report below."""
    lines = ["# Linear solvers: the project's Schwarz against PETSc", "",
             "The hemisphere's step from rest and one step of 600 s; Krylov iterations per Newton correction "
             "(PETSc's direct solves count 1), the linear-solve time (factorizations, preconditioner set-up and "
             "iterations) and the whole run's wall time.", "",
             "| mesh | dofs | ranks | solver | Krylov mean / max | Newton | linear solves [s] | wall [s] | peak MB | status |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    order = list(SOLVERS)
    done = lambda r: r.get("status") == "done"
    for r in sorted(rows, key=lambda r: (r["geometry"] != "hemisphere-coarse", r["geometry"], r["np"], order.index(r["solver"]))):
        if done(r):
            its = f"{r['krylov_mean']:.1f} / {r['krylov_max']}" if r["solves"] else "direct"
            lines.append(f"| {r['geometry']} | {r['dofs']} | {r['np']} | {r['solver']} | {its} | {r['newton']} | {r['solve']:.1f} | {r['wall']:.1f} | {r['peak_mb']:.0f} | done |")
        else:
            lines.append(f"| {r['geometry']} | - | {r['np']} | {r['solver']} | - | - | - | - | - | {r['status']} |")
    pairs = []
    by = {(r["geometry"], r["solver"], r["np"]): r for r in rows if done(r)}
    for (g, s, n), r in sorted(by.items()):
        one = by.get((g, s, 1))
        if n == 2 and one:
            pairs.append(f"| {g} | {s} | {one['wall'] / r['wall']:.2f} | {one['solve'] / r['solve']:.2f} |")
    if pairs:
        lines += ["", "# Speed-up on 2 ranks", "", "| mesh | solver | whole run | linear solves |", "|---|---|---|---|"] + pairs
    lines += ["", "measured: " + ", ".join(sorted({r["measured"] for r in rows}))]
    if schwarz_text:
        lines += ["", schwarz_text.rstrip()]
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/solvers")
    parser.add_argument("--geometries", default="hemisphere-coarse,hemisphere")
    parser.add_argument("--ranks", default="1,2")
    parser.add_argument("--schwarz", default="results/schwarz", help="the Schwarz study's folder (its report.md is included)")
    parser.add_argument("--timeout", type=float, default=1800, help="seconds per run")
    parser.add_argument("--only", default="", help="comma-separated words: only the solvers whose name holds one "
                        "(e.g. 'GenEO,default'); the report keeps every cached row")
    args = parser.parse_args(argv)
    try:
        ranks = [int(n) for n in args.ranks.split(",")]
    except ValueError:
        print(f"error: --ranks: expected a comma-separated list of rank counts, got '{args.ranks}'", file=sys.stderr)
        return 2
    if not ranks or min(ranks) < 1:
        print(f"error: --ranks: rank counts must be >= 1, got '{args.ranks}'", file=sys.stderr)
        return 2
    cache = os.path.join(args.out, "cache")
    os.makedirs(cache, exist_ok=True)
    only = [w for w in args.only.split(",") if w]
    cases = plan(args.geometries.split(","), ranks, only)
    if not cases:
        print(f"error: --only {args.only}: no solver's name holds these words ({', '.join(SOLVERS)})", file=sys.stderr)
        return 2
    for case in cases:
        measure(case, cache, args.timeout)
    # every run in the cache, so that a study made in parts reports them all
    rows = [read_json(os.path.join(cache, f)) for f in sorted(os.listdir(cache)) if f.endswith(".json")]
    write_csv(os.path.join(args.out, "runs.csv"), rows)
    schwarz = os.path.join(args.schwarz, "report.md")
    schwarz_text = open(schwarz).read() if os.path.exists(schwarz) else ""
    text = report(rows, schwarz_text)
    write_text(os.path.join(args.out, "report.md"), text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
