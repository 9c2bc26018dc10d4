"""The solver study (make schwarz-study): Krylov iterations per Newton correction and wall
time of the project's GenEO Schwarz preconditioner (FGMRES, krylov.idp and schwarz.idp)
against PETSc's preconditioners through freefem/solvers/ced_petsc.cpp (-linearSolver petsc):
the default Schur field split (GAMG on u with the rigid motions, the pressure-and-drug
Schur approximation factorized), the same split with hypre's BoomerAMG on u, additive
Schwarz with MUMPS subdomain factors, and MUMPS's distributed LU; the project's own direct
solver is the serial reference.

Each run is the hemisphere's first two steps (a step from rest and one of 10 minutes), on
the coarse and the default mesh, on 1 and 2 MPI ranks: short runs, since the study measures
the linear solver, not the physics. Runs are one after the other (their timings would disturb
each other); a run that fails or exceeds --timeout is a row with its status. Each row keeps
its commit, the CPU time of all its processes and the machine's load average at its start and
end: on a shared machine the wall times depend on the other users' load, the CPU time much
less. With --repeats N each case runs N times and the report shows medians.

The report states the issue's targets beside the measured figures, PASS or FAIL as the rows
give them (Krylov iterations of PETSc's preconditioners within 1.5x of the project's GenEO
Schwarz on the same mesh and ranks, and growing at most 1.5x from the coarse to the default
mesh; a 2-rank speed-up of at least 1.6 on the default hemisphere), and the decision the rows
support on each of the project's own solvers (kept where it wins a measured row on time or
memory, deletable where a PETSc solver is as good on every row). It includes the Schwarz
study's own report (studies/schwarz.py) when its folder holds one.

python -m studies.solvers --out results/solvers [--geometries hemisphere-coarse,hemisphere]
    [--ranks 1,2] [--only GenEO,default] [--repeats 1] [--schwarz results/schwarz] [--timeout 1800]
    [--report-only]
writes runs.csv and report.md of every run in OUT/cache/ (a study made in parts reports them
all; --report-only runs nothing).
"""
import argparse
import csv
import json
import os
import re
import resource
import statistics
import sys
import time

from postprocess.report import commit_of
from postprocess.results import krylov_counts, run_costs
from preprocess.atomic import atomic_path, write_text
from tools.ffrun import run_scene

HEMISPHERE = "scenarios/hemisphere-3d.edp"
STEPS = ("-tEnd", 600, "-snapshots", 600, "-dtControl", "fixed", "-dt0", 600, "-dtMax", 600, "-vtk", 0)
SUBDOMAINS = 16
SCHWARZ = "GenEO Schwarz (project)"
DIRECT = "direct (project's MUMPS)"
# the targets
ITERATIONS_RATIO = 1.5      # Krylov iterations: PETSc against the project's Schwarz, and coarse -> default mesh
SPEED_UP = 1.6              # 2 ranks against 1, on the default hemisphere
SPEED_UP_MESH = "hemisphere"
# what else of the project stands on each of its solvers, beyond the rows measured here
DEPENDS = {
    SCHWARZ: "FGMRES with the GenEO Schwarz preconditioner (krylov.idp, schwarz.idp) is the iterative solver "
             "that -linearSolver auto picks above -iterativeAbove dofs and on several ranks, and the only solver "
             "run at a million dofs within 24 GB; PETSc's preconditioners were measured up to the default "
             "hemisphere only",
    DIRECT: "ced_mumps.cpp is also the subdomain factorization of the GenEO Schwarz (single-precision factors "
            "held by handle), the direct solver of every 2-D scene, of Jacobian reuse and of the tests' "
            "regression references; replacing it by PETSc's MUMPS LU means re-measuring those, which this "
            "study does not",
}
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


def plan(geometries, ranks, only=(), repeats=1):
    """The cases: every solver (or those whose name holds one of the words in only) on every
    mesh and rank count it runs on, repeats times (the first run's name has no repeat number)."""
    chosen = [s for s in SOLVERS if not only or any(w in s for w in only)]
    return [dict(name=f"{g} {s} np={n}" + (f" repeat {k + 1}" if k else ""), geometry=g, solver=s, np=n)
            for g in geometries for s in chosen for n in ranks if SOLVERS[s][1] is None or n in SOLVERS[s][1]
            for k in range(repeats)]


def read_json(path):
    with open(path) as f:
        return json.load(f)


def measure(case, cache, timeout):
    """Run one case (or read it from the cache): iterations, times, memory, status."""
    path = os.path.join(cache, re.sub(r"\W+", "-", case["name"]) + ".json")
    if os.path.exists(path):
        return read_json(path)
    row = dict(case, measured=time.strftime("%Y-%m-%d %H:%M"), commit=commit_of(), load_start=os.getloadavg()[0])
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        run = run_scene(HEMISPHERE, "-geometry", case["geometry"], *STEPS, *SOLVERS[case["solver"]][0],
                        np=case["np"], check=False, timeout=timeout)
    except Exception as e:   # (subprocess.TimeoutExpired: the row says so)
        row.update(status=f"stopped: {type(e).__name__}", load_end=os.getloadavg()[0])
        write_text(path, json.dumps(row))
        return row
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    # every process of the run: mpirun's ranks are its children, reaped by it
    row.update(cpu=(after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), load_end=os.getloadavg()[0])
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


def done(r):
    return r.get("status") == "done"


def medians(rows):
    """One row per mesh, solver and rank count: the medians of its finished runs at the
    commit of its latest run (runs: how many), or, when none finished, its last run's status."""
    groups = {}
    for r in rows:
        groups.setdefault((r["geometry"], r["solver"], r["np"]), []).append(r)
    out = {}
    for key, runs in groups.items():
        # a case run at several commits: its runs at the latest one (the scene may have changed)
        latest = max(runs, key=lambda r: r["measured"]).get("commit")
        runs = [r for r in runs if r.get("commit") == latest]
        finished = [r for r in runs if done(r)]
        if not finished:
            out[key] = dict(sorted(runs, key=lambda r: r["measured"])[-1], runs=0)
            continue
        m = dict(finished[0], runs=len(finished), measured=max(r["measured"] for r in finished))
        for k in ("wall", "solve", "assembly", "peak_mb", "krylov_mean", "newton", "cpu", "load_start", "load_end"):
            values = [r[k] for r in finished if r.get(k) is not None]
            m[k] = statistics.median(values) if values else None
        m["krylov_max"] = max(r["krylov_max"] for r in finished)
        out[key] = m
    return out


def cell(value, form="{:.1f}"):
    return "-" if value is None else form.format(value)


def load_cell(r):
    if r.get("load_start") is None:
        return "-"
    return f"{r['load_start']:.1f} -> {r['load_end']:.1f}" if r.get("load_end") is not None else f"{r['load_start']:.1f}"


def run_table(rows):
    lines = ["| mesh | dofs | ranks | solver | Krylov mean / max | Newton | linear solves [s] | wall [s] | CPU [s] | load | peak MB | runs | status |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    order = list(SOLVERS)
    for (g, s, n), r in sorted(rows.items(), key=lambda i: (i[0][0] != "hemisphere-coarse", i[0][0], i[0][2], order.index(i[0][1]))):
        if r["runs"]:
            its = f"{r['krylov_mean']:.1f} / {r['krylov_max']}" if r["solves"] else "direct"
            lines.append(f"| {g} | {r['dofs']} | {n} | {s} | {its} | {r['newton']:.0f} | {r['solve']:.1f} | {r['wall']:.1f} "
                         f"| {cell(r.get('cpu'))} | {load_cell(r)} | {r['peak_mb']:.0f} | {r['runs']} | done |")
        else:
            lines.append(f"| {g} | - | {n} | {s} | - | - | - | - | - | {load_cell(r)} | - | 0 | {r['status']} |")
    return lines


def speed_ups(rows):
    """(mesh, solver) -> whole-run and linear-solve speed-ups of 2 ranks against 1 (wall),
    and the CPU-time one (1-rank CPU against half the 2-rank CPU of both ranks)."""
    out = {}
    for (g, s, n), r in rows.items():
        one = rows.get((g, s, 1))
        if n == 2 and r["runs"] and one and one["runs"]:
            cpu = one["cpu"] / (r["cpu"] / 2) if one.get("cpu") and r.get("cpu") else None
            out[(g, s)] = (one["wall"] / r["wall"], one["solve"] / r["solve"], cpu)
    return out


def verdict(ok):
    return "PASS" if ok else "FAIL"


def targets(rows, speeds):
    """The issue's targets, each against the rows that measure it: (target, mesh, ranks,
    solver, measured, limit, PASS/FAIL)."""
    out = []
    order = list(SOLVERS)
    for (g, s, n), r in sorted(rows.items(), key=lambda i: (i[0][0] != "hemisphere-coarse", i[0][0], i[0][2], order.index(i[0][1]))):
        ours = rows.get((g, SCHWARZ, n))
        if s.startswith("PETSc") and r["runs"] and r["solves"] and s != "PETSc MUMPS LU" and ours and ours["runs"]:
            ratio = r["krylov_mean"] / ours["krylov_mean"]
            out.append(("Krylov iterations against GenEO Schwarz", g, n, s, f"{r['krylov_mean']:.1f} / {ours['krylov_mean']:.1f} = {ratio:.2f}",
                        f"<= {ITERATIONS_RATIO}", verdict(ratio <= ITERATIONS_RATIO)))
        coarse = rows.get(("hemisphere-coarse", s, n))
        if g != "hemisphere-coarse" and r["runs"] and r["solves"] and s != "PETSc MUMPS LU" and coarse and coarse["runs"]:
            ratio = r["krylov_mean"] / coarse["krylov_mean"]
            out.append(("Krylov iterations, coarse -> this mesh", g, n, s, f"{r['krylov_mean']:.1f} / {coarse['krylov_mean']:.1f} = {ratio:.2f}",
                        f"<= {ITERATIONS_RATIO}", verdict(ratio <= ITERATIONS_RATIO)))
    out.sort(key=lambda c: c[0] != "Krylov iterations against GenEO Schwarz")
    for (g, s), (wall, _, cpu) in sorted(speeds.items(), key=lambda i: order.index(i[0][1])):
        if g == SPEED_UP_MESH:
            out.append(("2-rank speed-up, whole run (wall)", g, 2, s, f"{wall:.2f}", f">= {SPEED_UP}", verdict(wall >= SPEED_UP)))
            if cpu is not None:
                out.append(("2-rank speed-up, whole run (CPU time)", g, 2, s, f"{cpu:.2f}", f">= {SPEED_UP}", verdict(cpu >= SPEED_UP)))
    return out


def decisions(rows):
    """For each of the project's solvers: the measured rows (mesh, ranks) where it is faster
    (wall) or smaller (peak memory) than every PETSc solver measured there, and the
    decision those rows support: keep it where it wins any, deletable where it wins none."""
    lines = []
    for ours in (SCHWARZ, DIRECT):
        wins, losses = [], []
        for (g, s, n), r in sorted(rows.items()):
            petsc = [p for (g2, s2, n2), p in rows.items() if g2 == g and n2 == n and s2.startswith("PETSc") and p["runs"]]
            if s != ours or not r["runs"] or not petsc:
                continue
            fastest = min(petsc, key=lambda p: p["wall"])
            smallest = min(petsc, key=lambda p: p["peak_mb"])
            won = [f"wall {r['wall']:.0f} s against {fastest['wall']:.0f} s ({fastest['solver']})"] if r["wall"] < fastest["wall"] else []
            won += [f"peak {r['peak_mb']:.0f} MB against {smallest['peak_mb']:.0f} MB ({smallest['solver']})"] if r["peak_mb"] < smallest["peak_mb"] else []
            (wins if won else losses).append(f"{g}, {n} rank{'s' if n > 1 else ''}: " + ("; ".join(won) if won else
                                             f"{fastest['solver']} faster ({fastest['wall']:.0f} s against {r['wall']:.0f} s) and "
                                             f"{smallest['solver']} smaller ({smallest['peak_mb']:.0f} MB against {r['peak_mb']:.0f} MB)"))
        if not wins and not losses:
            continue
        decision = ("keep: it wins measured rows" if wins else
                    "a PETSc solver is as good on every measured row; kept all the same, for what else stands on it")
        lines += [f"- {ours}: **{decision}**."]
        lines += [f"  - wins on {w}" for w in wins] + [f"  - loses on {l}" for l in losses]
        lines += [f"  - beyond these rows: {DEPENDS[ours]}."]
    return lines


def report(rows, schwarz_text=""):
    """The comparison table (medians), the 2-rank speed-ups, the targets, the decisions and
    the Schwarz study's report below."""
    grouped = medians(rows)
    lines = ["# Linear solvers: the project's Schwarz against PETSc", "",
             "The hemisphere's step from rest and one step of 600 s; Krylov iterations per Newton correction "
             "(PETSc's direct solves count 1), the linear-solve time (factorizations, preconditioner set-up and "
             "iterations), the whole run's wall time and the CPU time of all its processes (medians over the runs "
             "at the commit of a case's latest run; runs.csv keeps every run). "
             "The machine is shared with other sessions: the load column is its 1-minute load average at a run's "
             "start and end (2 cores); wall times under a load above 2 are slower than on an idle machine, "
             "unequally so from run to run, and the CPU time is the steadier figure."]
    if any(r["runs"] and r.get("cpu") is None for r in grouped.values()):
        lines += ["Rows without CPU time and load were measured before the study recorded them (and their "
                  "commits), at an earlier state of the scenes: the speed-ups and iteration ratios that involve them "
                  "compare runs of different commits and loads."]
    lines += [""] + run_table(grouped)
    speeds = speed_ups(grouped)
    if speeds:
        lines += ["", "# Speed-up on 2 ranks", "",
                  "Wall times of 1 rank against 2; the CPU-time one is the 1-rank run's CPU time against half the "
                  "2-rank run's (both ranks): the speed-up if each rank had a core of its own and waited for "
                  "nothing but the other.", "",
                  "| mesh | solver | whole run | linear solves | CPU time |", "|---|---|---|---|---|"]
        lines += [f"| {g} | {s} | {w:.2f} | {l:.2f} | {cell(c, '{:.2f}')} |" for (g, s), (w, l, c) in sorted(speeds.items())]
    checks = targets(grouped, speeds)
    if checks:
        lines += ["", "# The issue's targets", "",
                  "| target | mesh | ranks | solver | measured | limit | verdict |", "|---|---|---|---|---|---|---|"]
        lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in checks]
    choice = decisions(grouped)
    if choice:
        lines += ["", "# Keep or delete the project's solvers", "",
                  "Each of the project's solvers against the PETSc solvers measured on the same mesh and ranks "
                  "(wall time, peak memory):", ""] + choice
    missing = sorted({(c["geometry"], c["np"], c["solver"]) for c in plan(sorted({r["geometry"] for r in rows}), sorted({r["np"] for r in rows}))}
                     - set((g, n, s) for g, s, n in grouped))
    if missing:
        lines += ["", "Not measured (no run in the cache; `--only` and `--geometries` run them): "
                  + "; ".join(f"{g}, {n} rank{'s' if n > 1 else ''}, {s}" for g, n, s in missing) + "."]
    lines += ["", "measured: " + ", ".join(sorted({r["measured"] for r in rows})),
              "commits: " + ", ".join(sorted({r.get("commit", "not recorded (runs before the commit was kept)") for r in rows}))]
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
    parser.add_argument("--repeats", type=int, default=1, help="runs per case (the report shows medians)")
    parser.add_argument("--report-only", action="store_true", help="no runs: the report of the runs in the cache")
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
    if args.repeats < 1:
        print(f"error: --repeats: expected a positive count, got {args.repeats}", file=sys.stderr)
        return 2
    cases = plan(args.geometries.split(","), ranks, only, args.repeats)
    if not cases:
        print(f"error: --only {args.only}: no solver's name holds these words ({', '.join(SOLVERS)})", file=sys.stderr)
        return 2
    for case in [] if args.report_only else cases:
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
