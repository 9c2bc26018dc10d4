"""Accuracy against cost (make accuracy): what each resolution setting buys and what it costs.

Every axis (mesh, element pair, time steps of implicit Euler or BDF2 with the max or the l2
norm of the time error,
Newton tolerance, stabilization, model simplifications) is swept
over its levels with the other settings held at the study's baseline. Each quantity of
interest gets two errors: against one global reference run, finer than every level of the
study on every axis (the total error a user gets, used for the cost table and the plots),
and against the axis's own reference, one level finer on that axis only (that axis's share,
used for the observed orders). Simplifications are compared with the full model at the same
discretization. The cost is the run's wall time split as the solver reports it. The
verification scenes add true errors against exact solutions.

Two studies share the ring scene: one hour of infusion with every axis (quantities at 30 min
and 1 h), and three days with the mesh and the time-step axes (the quantities a surgeon reads:
pI at the catheter at 24 h, V_d at 1 and 3 days, max |u| and the L2 norm of c at 3 days).

python -m studies.accuracy --out results/accuracy [--quick] [--jobs 2]
writes runs.csv, one error-versus-time plot per quantity, and report.md (the tables).
"""
import argparse
import concurrent.futures
import csv
import math
import os
import re
import statistics
import sys

import numpy as np

from postprocess.results import run_costs
from preprocess.atomic import atomic_path, write_text
from tools.ffrun import run_scene

RING = "scenarios/studies/accuracy-ring.edp"
MMS = "scenarios/verify/mms.edp"
TERZAGHI = "scenarios/verify/terzaghi.edp"
REPEAT_BELOW_S = 10.0     # runs shorter than this are repeated (median of 3 wall times)


def mesh(scale, catheter_cap=math.inf):
    """The ring's sizes scaled from the baseline (0.2 mm at the catheter, 3 mm in the drug
    region); catheter_cap bounds the catheter size (the quick study's coarse rings would
    otherwise cut the 0.5 mm hole into a triangle, which the mesher refuses)."""
    return {"-hCath": min(2e-4 * scale, catheter_cap), "-hFront": 3e-3 * scale, "-hFar": 6e-3 * scale}


DAY = 86400.0


def make_axis(base, x, levels, reference):
    """An axis: levels [(value, args, defines)] and reference (args, defines), args on top of base."""
    return {"x": x, "levels": [(v, dict(base, **a), d) for v, a, d in levels],
            "reference": (dict(base, **reference[0]), reference[1])}


def study_plan(quick):
    """The one-hour study. Axes: name -> dict(x=what the levels vary, levels=[(value, args,
    defines)], reference=(args, defines))."""
    cap = 4e-4 if quick else math.inf
    base = dict(mesh(1.0), **{"-dtTol": 1e-2, "-newtonTol": 1e-9, "-jacobianReuse": 1})
    if quick:
        base = dict(mesh(4.0, cap), **{"-dtTol": 2e-2, "-newtonTol": 1e-9, "-jacobianReuse": 1, "-tEnd": 900,
                                       "-snapshots": 450})

    def axis(x, levels, reference):
        return make_axis(base, x, levels, reference)

    s0 = 4.0 if quick else 1.0
    scales = [2 * s0, 1.4 * s0] if quick else [2.8, 2.0, 1.4, 1.0]
    plan = {
        "mesh (uniform)": axis("h/h_base", [(s, mesh(s, cap), {}) for s in scales], (mesh(scales[-1] / 1.4, cap), {})),
        "element pair (MINI P1b/P1)": axis("h/h_base", [(s, mesh(s, cap), {"uElement": "P1b"}) for s in (scales[:1] if quick else scales)],
                                           (mesh(scales[-1] / 1.4, cap), {"uElement": "P1b"})),
        "time (implicit Euler, adaptive dtTol)": axis("dtTol", [(tol, {"-dtTol": tol, "-timeScheme": "euler"}, {}) for tol in
                                                ([8e-2] if quick else [8e-2, 4e-2, 2e-2, 1e-2])],
                                      ({"-dtControl": "fixed", "-dt0": 30 if not quick else 60, "-dtMax": 60}, {})),
        "stabilization": axis("scheme", [(name, {}, d) for name, d in
                                         [("fct", {}), ("upwind", {"stabilization": "upwind"}),
                                          ("supg", {"stabilization": "supg"}), ("none", {"withStabilization": 0})]
                                         [:2 if quick else 4]],
                              (mesh(s0 / 1.4, cap), {})),   # (replaced by the global reference)
        "model simplification": axis("model", [(name, {}, d) for name, d in
                                               [("rigid skeleton", {"withDeformation": 0}),
                                                ("isotropic", {"withAnisotropy": 0}),
                                                ("constant permeability", {"withStrainPermeability": 0}),
                                                ("blood phase on", {"withBlood": 1})][:1 if quick else 4]],
                                     ({}, {})),
    }
    if not quick:
        plan["time (BDF2, adaptive dtTol)"] = axis(
            "dtTol", [(tol, {"-dtTol": tol, "-timeScheme": "bdf2"}, {}) for tol in [8e-2, 4e-2, 2e-2, 1e-2]],
            ({"-dtControl": "fixed", "-dt0": 30, "-dtMax": 60, "-timeScheme": "bdf2"}, {}))
        plan["time (BDF2, adaptive dtTol, l2 norm of c)"] = axis(
            "dtTol", [(tol, {"-dtTol": tol, "-timeErrorNorm": "l2", "-timeScheme": "bdf2"}, {}) for tol in [8e-2, 4e-2, 2e-2, 1e-2]],
            ({"-dtControl": "fixed", "-dt0": 30, "-dtMax": 60, "-timeScheme": "bdf2"}, {}))
        plan["mesh (catheter only)"] = axis("hCath [m]", [(h, {"-hCath": h}, {}) for h in [8e-4, 4e-4, 2e-4, 1e-4]],
                                            ({"-hCath": 5e-5}, {}))
        plan["time (fixed dt)"] = axis("dt [s]", [(dt, {"-dtControl": "fixed", "-dt0": dt, "-dtMax": dt}, {})
                                                  for dt in [480, 240, 120, 60]],
                                       ({"-dtControl": "fixed", "-dt0": 30, "-dtMax": 60}, {}))
        plan["Newton tolerance"] = axis("newtonTol", [(tol, {"-newtonTol": tol}, {}) for tol in [1e-2, 1e-4, 1e-6, 1e-8]],
                                        ({"-newtonTol": 1e-10}, {}))
    # finer than every level: the finest mesh of the study refined once more, fixed steps
    # below the finest time level, a tight Newton tolerance
    # (BDF2 in the full study: its fixed steps are far more accurate than any level)
    plan["global reference"] = {"x": None, "levels": [], "reference": (
        dict(base, **mesh(scales[-1] / 1.4, cap), **{"-dtControl": "fixed", "-dt0": 30 if not quick else 60,
                                               "-dtMax": 60, "-newtonTol": 1e-10},
             **({} if quick else {"-timeScheme": "bdf2"})), {})}
    plan["stabilization"]["reference"] = plan["global reference"]["reference"]
    return plan


def long_plan(quick):
    """The three-day study: mesh and time-step axes around a baseline with the l2 time-error
    norm (the max norm is one of the time axes) and the scenes' largest step, 6 h. The time
    reference is a 10x tighter tolerance in the max norm, which bounds the l2 norm (fixed
    steps of the one-hour study's size would take 4,000+ steps)."""
    cap = 4e-4 if quick else math.inf
    s0 = 4.0 if quick else 1.0
    days = {"-tEnd": 3 * DAY, "-snapshots": f"{DAY:.0f},{2 * DAY:.0f}", "-dtMax": 21600, "-newtonTol": 1e-9,
            "-jacobianReuse": 1, "-timeErrorNorm": "l2"}
    base = dict(mesh(s0, cap), **days, **{"-dtTol": 2e-2 if quick else 1e-2})
    # quick: one level per axis (the plumbing; the 1 h mesh axis is the one whose error falls)
    scales = [1.4 * s0] if quick else [2.8, 2.0, 1.4, 1.0]
    tols = [8e-2] if quick else [8e-2, 4e-2, 2e-2, 1e-2]
    fine_time = {"-dtTol": min(tols) / 10, "-timeErrorNorm": "max"}   # the max norm bounds the l2 norm
    if not quick:   # BDF2: 10x below the BDF2 levels' errors too
        fine_time["-timeScheme"] = "bdf2"

    def axis(x, levels, reference_args):
        return make_axis(base, x, levels, (reference_args, {}))

    plan = {
        "3 d: mesh (uniform)": axis("h/h_base", [(s, mesh(s, cap), {}) for s in scales], mesh(scales[-1] / 1.4, cap)),
        "3 d: time (implicit Euler, adaptive dtTol, l2 norm of c)": axis(
            "dtTol", [(t, {"-dtTol": t, "-timeScheme": "euler"}, {}) for t in tols], fine_time),
        "3 d: time (BDF2, adaptive dtTol, l2 norm of c)": axis(
            "dtTol", [(t, {"-dtTol": t, "-timeScheme": "bdf2"}, {}) for t in tols], fine_time),
        "3 d: time (BDF2, adaptive dtTol, max norm)": axis("dtTol", [(t, {"-dtTol": t, "-timeErrorNorm": "max", "-timeScheme": "bdf2"}, {})
                                                            for t in tols], fine_time),
        "global reference": {"x": None, "levels": [], "reference": (dict(base, **mesh(scales[-1] / 1.4, cap),
                                                                          **fine_time), {})},
    }
    return plan


# ---- running and measuring ------------------------------------------------------------------

def _key(args, defines):
    return (tuple(sorted((k, str(v)) for k, v in args.items())), tuple(sorted(defines.items())))


def ring_qois(norms):
    """The quantities of interest of a ring run: those of the one-hour study, or of the
    three-day study when the run reached 3 days."""
    t = norms["t"]

    def at(name, time):
        return float(norms[name][int(np.argmin(abs(t - time)))]) if name in norms else 0.0
    if t[-1] >= 3 * DAY * (1 - 1e-9):
        return {"pI_24h": at("pIInfusion", DAY), "Vd10_1d": at("Vd10", DAY), "Vd10_3d": at("Vd10", t[-1]),
                "u_max_3d": at("uMax", t[-1]), "c_L2_3d": at("cL2", t[-1])}
    return {"pI_catheter": at("pIInfusion", t[-1]), "Vd10_half": at("Vd10", t[-1] / 2), "Vd10_end": at("Vd10", t[-1]),
            "u_max": at("uMax", t[-1]), "c_L2": at("cL2", t[-1])}


QUICK = False   # set by main: no repeated runs
QOIS = ("pI_catheter", "Vd10_half", "Vd10_end", "u_max", "c_L2")
LONG_QOIS = ("pI_24h", "Vd10_1d", "Vd10_3d", "u_max_3d", "c_L2_3d")
QOI_LABEL = {"pI_catheter": "pI at the catheter, end", "Vd10_half": "V_d (c >= 10 % c0), half time",
             "Vd10_end": "V_d (c >= 10 % c0), end", "u_max": "max |u|, end", "c_L2": "L2 norm of c, end",
             "pI_24h": "pI at the catheter, 24 h", "Vd10_1d": "V_d (c >= 10 % c0), 1 day",
             "Vd10_3d": "V_d (c >= 10 % c0), 3 days", "u_max_3d": "max |u|, 3 days", "c_L2_3d": "L2 norm of c, 3 days"}


def measure(scene, args, defines, repeat=True):
    repeat = repeat and not QUICK
    """Run once (three times when short); costs from the median-wall run."""
    flat = [str(x) for kv in args.items() for x in kv]
    runs = [run_scene(scene, *flat, defines=defines)]
    costs = [run_costs(runs[0].out)]
    if repeat and costs[0]["wall"] < REPEAT_BELOW_S:
        for _ in range(2):
            runs.append(run_scene(scene, *flat, defines=defines))
            costs.append(run_costs(runs[-1].out))
    walls = [c["wall"] for c in costs]
    k = walls.index(statistics.median_low(walls))
    return runs[k], dict(costs[k], repeats=len(runs))


def cached_measure(cache_dir, args, defines):
    """measure() of the ring scene, kept in cache_dir (a rerun of the study after a failure
    or with more axes repeats nothing); a failed run gives None."""
    import hashlib
    import json
    key = hashlib.sha1(repr(_key(args, defines)).encode()).hexdigest()[:16]
    path = os.path.join(cache_dir, key + ".json")
    if os.path.exists(path):
        with open(path) as f:
            saved = json.load(f)
        return saved["qoi"], saved["costs"]
    try:
        run, costs = measure(RING, args, defines)
    except AssertionError as exc:
        print(f"  failed: {' '.join(f'{k} {v}' for k, v in args.items())} {defines}: {str(exc).splitlines()[0]}",
              flush=True)
        return None
    result = {"qoi": {k: float(v) for k, v in ring_qois(run.norms).items()}, "costs": costs}
    write_text(path, json.dumps(result))
    return result["qoi"], result["costs"]


def run_plan(plans, jobs, cache_dir):
    """Every distinct run of the plans, in parallel; {key: (quantities, costs) or None}."""
    todo = {}
    for ax in (ax for plan in plans for ax in plan.values()):
        for _, args, defines in ax["levels"]:
            todo[_key(args, defines)] = (args, defines)
        args, defines = ax["reference"]
        todo[_key(args, defines)] = (args, defines)
    os.makedirs(cache_dir, exist_ok=True)
    done = {}
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(cached_measure, cache_dir, a, d): k for k, (a, d) in todo.items()}
        for n, future in enumerate(concurrent.futures.as_completed(futures), 1):
            done[futures[future]] = future.result()
            if done[futures[future]]:
                costs = done[futures[future]][1]
                print(f"  run {n}/{len(todo)}: {costs['dofs']} dofs, {costs['wall']:.1f} s", flush=True)
    return done


def relative_error(value, reference):
    return abs(value - reference) / max(abs(reference), 1e-300)


def observed_order(xs, errors):
    """Least-squares slope of log(error) against log(x) (None when undefined)."""
    pts = [(math.log(x), math.log(e)) for x, e in zip(xs, errors) if x > 0 and e > 0]
    if len(pts) < 2:
        return None
    x, y = np.array(pts).T
    return float(np.polyfit(x, y, 1)[0])


def tabulate(plan, done, qois=QOIS):
    """One row per run of each axis: costs, quantities, total errors err_* (against the
    global reference; simplifications: against the full model) and the axis's own errors
    axis_err_* (against its reference)."""
    rows = []
    if done[_key(*plan["global reference"]["reference"])] is None:
        raise RuntimeError("the global reference run failed: no errors can be measured")
    glob_q, _ = done[_key(*plan["global reference"]["reference"])]
    for name, ax in plan.items():
        if done[_key(*ax["reference"])] is None:
            print(f"  axis {name}: its reference run failed, left out", flush=True)
            continue
        ref_q, ref_c = done[_key(*ax["reference"])]
        total_ref = ref_q if name == "model simplification" else glob_q
        for value, args, defines in ax["levels"]:
            if done[_key(args, defines)] is None:
                rows.append({"axis": name, "level": value, "reference": 0, "failed": 1})
                continue
            q, c = done[_key(args, defines)]
            row = {"axis": name, "level": value, "reference": 0, **c, **q}
            row.update({f"err_{k}": relative_error(q[k], total_ref[k]) for k in qois})
            row.update({f"axis_err_{k}": relative_error(q[k], ref_q[k]) for k in qois})
            rows.append(row)
        rows.append({"axis": name, "level": "reference", "reference": 1, **ref_c, **ref_q,
                     **{f"err_{k}": relative_error(ref_q[k], total_ref[k]) for k in qois},
                     **{f"axis_err_{k}": 0.0 for k in qois}})
    return rows


# ---- exact solutions ---------------------------------------------------------------------------

def verification_rows(quick):
    rows = []
    for n in ([8, 16] if quick else [8, 16, 32, 64]):
        run, costs = measure(MMS, {"-n": n, "-newtonLog": 0}, {})
        r = run.result("mms-result")
        rows.append({"axis": "MMS mesh (2-D, exact solution)", "level": 1.0 / n, **costs,
                     **{f"true_{k}": r[k] for k in ("uL2", "uH1", "pIL2", "pIH1", "cL2", "cH1")}})
    for tol in ([4e-3, 2e-3] if quick else [8e-3, 4e-3, 2e-3, 1e-3]):
        run, costs = measure(TERZAGHI, {"-nz": 20, "-dtTol": tol, "-tolP": 1, "-tolS": 1}, {})
        line = [l for l in run.stdout.splitlines() if l.startswith("terzaghi-2d:")][-1]
        p = float(re.search(r"max pressure error/pI0 ([-+\d.eE]+)", line).group(1))
        s = float(re.search(r"max settlement error ([-+\d.eE]+)", line).group(1))
        rows.append({"axis": "Terzaghi dtTol (exact solution)", "level": tol, **costs,
                     "true_pressure_max": p, "true_settlement_max": s})
    return rows


# ---- outputs ---------------------------------------------------------------------------------

def write_csv(path, rows):
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            w.writerows(rows)


def pareto(points):
    """The non-dominated (cost, error) points, by increasing cost."""
    front, best = [], math.inf
    for c, e in sorted(points):
        if e < best:
            front.append((c, e))
            best = e
    return front


def plot_qoi(path, rows, qoi):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 5))
    floor = 1e-7
    pts = []
    for name in dict.fromkeys(r["axis"] for r in rows):
        sel = [r for r in rows if r["axis"] == name and not r["reference"]]
        if not sel:
            continue
        x = [r["wall"] for r in sel]
        y = [max(r[f"err_{qoi}"], floor) for r in sel]
        style = "o" if name == "model simplification" else "o-"
        ax.loglog(x, y, style, label=name)
        if name != "model simplification":
            pts += list(zip(x, y))
    front = pareto(pts)
    ax.loglog(*zip(*front), "k--", lw=1, label="Pareto front (discretization)")
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel(f"relative error of {QOI_LABEL[qoi]}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def settings_of(row):
    return f"{row['axis']} = {row['level']}"


def cost_table(rows, qois):
    """The cheapest run within 10 %, 1 %, 0.1 % of the global reference, per quantity."""
    lines = ["| quantity | within 10 % | within 1 % | within 0.1 % |", "|---|---|---|---|"]
    disc = [r for r in rows if r["axis"] != "model simplification" and not r["reference"]]
    for qoi in qois:
        cells = []
        for bound in (0.1, 0.01, 0.001):
            ok = sorted((r for r in disc if r[f"err_{qoi}"] <= bound), key=lambda r: r["wall"])
            cells.append(f"{ok[0]['wall']:.0f} s ({settings_of(ok[0])})" if ok else "not reached")
        lines.append(f"| {QOI_LABEL[qoi]} | " + " | ".join(cells) + " |")
    return lines


def order_table(rows, plan, qois):
    lines = ["| axis | " + " | ".join(qois) + " |", "|---|" + "---|" * len(qois)]
    for name, ax in plan.items():
        if not ax["levels"] or not isinstance(ax["levels"][0][0], (int, float)):
            continue
        sel = [r for r in rows if r["axis"] == name and not r["reference"]]
        orders = [observed_order([r["level"] for r in sel], [r[f"axis_err_{q}"] for r in sel]) for q in qois]
        lines.append(f"| {name} | " + " | ".join("-" if o is None else f"{o:.2f}" for o in orders) + " |")
    return lines


def level_table(rows, qois):
    """Every run of the three-day study: its errors against the global reference and its cost."""
    lines = ["| axis | level | dofs | steps | wall | " + " | ".join(qois) + " |", "|---|---|---|---|---|" + "---|" * len(qois)]
    for r in rows:
        lines.append(f"| {r['axis']} | {r['level']} | {r['dofs']} | {r['steps']} | {r['wall']:.1f} s | "
                     + " | ".join(f"{r[f'err_{q}']:.2%}" for q in qois) + " |")
    return lines


def report(rows, ver_rows, plan, long_rows=(), long=None):
    lines = ["# Accuracy against cost", "", "## One hour (every axis)", "",
             "Total error against the global reference run (finer than every level on every axis);",
             "the cheapest run of the study that reaches each bound, with the setting that differs",
             "from the baseline:", ""]
    lines += cost_table(rows, QOIS)
    lines += ["", "Observed orders: slope of log(error against the axis's own reference) over log(level):", ""]
    lines += order_table(rows, plan, QOIS)
    lines += ["", "Model simplifications against the full model (same discretization):", "",
              "| simplification | error pI | error V_d end | error max u | time | time saved |", "|---|---|---|---|---|---|"]
    full = [r for r in rows if r["axis"] == "model simplification" and r["reference"]][0]
    simp = sorted((r for r in rows if r["axis"] == "model simplification" and not r["reference"]),
                  key=lambda r: r["err_Vd10_end"])
    for r in simp:
        lines.append(f"| {r['level']} | {r['err_pI_catheter']:.2%} | {r['err_Vd10_end']:.2%} | {r['err_u_max']:.2%} | "
                     f"{r['wall']:.1f} s | {1 - r['wall'] / full['wall']:.0%} |")
    lines += ["", "Stabilization (total error, against the global reference):", ""]
    lines += ["| scheme | error V_d end | error c L2 | time |", "|---|---|---|---|"]
    for r in (r for r in rows if r["axis"] == "stabilization" and not r["reference"]):
        lines.append(f"| {r['level']} | {r['err_Vd10_end']:.2%} | {r['err_c_L2']:.2%} | {r['wall']:.1f} s |")
    lines += ["", "True errors against exact solutions:", "", "| case | level | dofs | wall | errors |", "|---|---|---|---|---|"]
    for r in ver_rows:
        errs = ", ".join(f"{k[5:]} {v:.3g}" for k, v in r.items() if k.startswith("true_"))
        lines.append(f"| {r['axis']} | {r['level']:.4g} | {r['dofs']} | {r['wall']:.2f} s | {errs} |")
    for name in dict.fromkeys(r["axis"] for r in ver_rows):
        sel = [r for r in ver_rows if r["axis"] == name]
        keys = [k for k in sel[0] if k.startswith("true_")]
        orders = ", ".join(f"{k[5:]} {observed_order([r['level'] for r in sel], [r[k] for r in sel]):.2f}" for k in keys)
        lines.append(f"\nObserved orders, {name}: {orders}")
    if long:
        lines += ["", "## Three days (mesh and time steps)", "",
                  "Total error against the three-day global reference; the cheapest run within each bound:", ""]
        lines += cost_table(long_rows, LONG_QOIS)
        lines += ["", "Observed orders (against each axis's own reference):", ""]
        lines += order_table(long_rows, long, LONG_QOIS)
        lines += ["", "Every run (total errors):", ""]
        lines += level_table(long_rows, LONG_QOIS)
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/accuracy")
    parser.add_argument("--quick", action="store_true", help="one or two levels per axis on a coarse ring (plumbing)")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    global QUICK
    QUICK = args.quick
    plan, long = study_plan(args.quick), long_plan(args.quick)
    print(f"accuracy study ({'quick' if args.quick else 'full'}): {len(plan)} + {len(long)} axes", flush=True)
    done = run_plan([plan, long], args.jobs, os.path.join(args.out, "cache"))
    all_rows = [dict(r, study="1 h") for r in tabulate(plan, done)]
    all_rows += [dict(r, study="3 d") for r in tabulate(long, done, LONG_QOIS)]
    failed = [r for r in all_rows if r.get("failed")]
    rows = [r for r in all_rows if not r.get("failed") and r["study"] == "1 h"]
    long_rows = [r for r in all_rows if not r.get("failed") and r["study"] == "3 d"]
    ver = verification_rows(args.quick)
    write_csv(os.path.join(args.out, "runs.csv"), rows + long_rows + ver)
    for qoi, sel in [(q, rows) for q in QOIS] + [(q, long_rows) for q in LONG_QOIS]:
        plot_qoi(os.path.join(args.out, f"error-vs-time-{qoi}.png"), sel, qoi)
    text = report(rows, ver, plan, long_rows, long)
    if failed:
        text += "\nRuns that failed (left out above): " + ", ".join(f"{r['axis']} = {r['level']}" for r in failed) + "\n"
    write_text(os.path.join(args.out, "report.md"), text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
