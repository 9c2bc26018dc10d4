"""Spatial accuracy against cost on the 3-D hemisphere (make accuracy-space).

The 3-day hemisphere run (hemisphere-3d.edp, its default time scheme and tolerance) on a mesh
family that keeps the surface and scales the default mesh's size field (catheter size, far
size and grading: hemisphere-x2, -x1.7, -x1.4, 2, 1.7 and 1.4 times it), and on a cavity axis
that refines only the catheter wall of the coarsest level (hemisphere-x2-hc0.25mm, -hc0.125mm).
Each quantity a surgeon reads is extrapolated from the family's three levels (Richardson, with
the mean element size h = N^(-1/3) of each mesh's N tetrahedra and the order the three levels
show, as in Celik et al. 2008, J. Fluids Eng. 130:078001); a quantity whose three values do
not converge monotonically gets no extrapolation, and its errors are distances to the finest
run. The default mesh (hemisphere) is not run (its 3-day run takes hours on two cores): its
error is predicted from the same fit, C h^p at its own h.

python -m studies.space_accuracy --out results/accuracy-space
writes each run's folder, runs.csv and report.md into --out.
"""
import argparse
import concurrent.futures
import csv
import os
import sys

from postprocess.results import run_costs
from preprocess.atomic import write_text
from studies.time_accuracy import QOIS, TARGETS, commits_line, run_one, table

FAMILY = ("hemisphere-x2", "hemisphere-x1.7", "hemisphere-x1.4")     # coarse to fine
DEFAULT = "hemisphere"   # the mesh make hemisphere runs: its error is predicted, not measured
CAVITY = ("hemisphere-x2", "hemisphere-x2-hc0.25mm", "hemisphere-x2-hc0.125mm")
SCHEME, TOL = "bdf2", 1e-2   # the scene's defaults


def tetrahedra(geometry):
    """The number of tetrahedra of build/mesh/<geometry>.mesh (medit format)."""
    path = os.path.join("build", "mesh", geometry + ".mesh")
    if not os.path.exists(path):
        raise SystemExit(f"{path}: missing (make accuracy-space builds the study's meshes)")
    with open(path) as f:
        for line in f:
            if line.strip() == "Tetrahedra":
                return int(next(f).split()[0])
    raise SystemExit(f"{path}: no Tetrahedra section")


def order_of(h, q):
    """The order p of q(h) = q* + C h^p through three points (h coarse to fine), or None when
    the differences change sign or do not shrink (no asymptotic convergence to extrapolate)."""
    d1, d2 = q[0] - q[1], q[1] - q[2]
    if d1 == 0 or d2 == 0 or d1 * d2 < 0 or abs(d2) >= abs(d1):
        return None
    ratio = abs(d1 / d2)
    f = lambda p: (h[0] ** p - h[1] ** p) / (h[1] ** p - h[2] ** p) - ratio
    lo, hi = 1e-3, 12.0
    if f(lo) * f(hi) > 0:
        return None
    for _ in range(200):   # bisection: f grows with p for h coarse to fine
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(lo) * f(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def fit(h, q):
    """(q*, p, C) of q(h) = q* + C h^p through the three points, or (finest value, None, 0)."""
    p = order_of(h, q)
    if p is None:
        return q[-1], None, 0.0
    c = (q[1] - q[2]) / (h[1] ** p - h[2] ** p)
    return q[2] - c * h[2] ** p, p, c


def extrapolate(h, q):
    """(q*, p): the extrapolated value and the observed order, or (finest value, None)."""
    return fit(h, q)[:2]


def measure(out_dir, geometry):
    row = run_one(geometry, os.path.join(out_dir, geometry), geometry, SCHEME, TOL)
    costs = run_costs(os.path.join(out_dir, geometry, f"{SCHEME}-{TOL:g}"))
    tets = tetrahedra(geometry)
    return dict(row, geometry=geometry, tetrahedra=tets, h=tets ** (-1 / 3), dofs=costs["dofs"])


def judged(rows, h_default=None):
    """Per quantity the reference (q*, p, predicted error of a mesh of size h_default) from
    the family, and each row's error against q*."""
    family = [next(r for r in rows if r["geometry"] == g) for g in FAMILY]
    h = [r["h"] for r in family]
    reference = {}
    for name, _, _ in QOIS:
        q, p, c = fit(h, [r[name] for r in family])
        predicted = abs(c * h_default ** p / q) if p and h_default else None
        reference[name] = (q, p, predicted)
        for r in rows:
            r[f"err {name}"] = abs(r[name] - q) / abs(q)
    return reference


def report(rows, reference):
    names = [n for n, _, _ in QOIS]
    lines = ["# Spatial accuracy against cost: scenarios/hemisphere-3d.edp, 3 days", "",
             f"Every run: -timeScheme {SCHEME} -dtTol {TOL:g} (the defaults). Relative errors against the "
             "Richardson extrapolation of the mesh family (hemisphere-x2, -x1.7, -x1.4); where the family's "
             "three values do not converge monotonically, against the finest run (marked). Wall times as "
             "measured (with --jobs 2, two runs shared the machine's two cores).", "", "## Runs", ""]
    converged = {n for n in names if reference[n][1]}
    # (a quantity without an extrapolation: distances to the finest run, marked *)
    cell = lambda r, n: f"{100 * r[f'err {n}']:.3g}" + ("" if n in converged else "*")
    lines += table(["mesh", "tetrahedra", "dofs", "steps", "Newton its", "wall [s]"] + [f"{n} [%]" for n in names],
                   [[r["geometry"], r["tetrahedra"], r["dofs"], r["steps"], r["newton"], f"{r['wall']:.1f}"]
                    + [cell(r, n) for n in names] for r in rows])
    lines += ["", "*: the family's three values of this quantity do not converge monotonically; the number is the "
              "distance to the finest run, not an error."]
    lines += ["", "## The reference", "",
              f"Observed order p of each quantity in the mean element size, the extrapolated value, the finest "
              f"run's distance to it, and the error the fit predicts for the default mesh ({DEFAULT}, not run).", ""]
    finest = next(r for r in rows if r["geometry"] == FAMILY[-1])
    lines += table(["quantity", "order p", "reference", f"{FAMILY[-1]} error [%]", f"{DEFAULT} error, predicted [%]"],
                   [[n, f"{p:.2f}" if p else "no monotone convergence (reference: the finest run)",
                     f"{q:.6g}", f"{100 * finest[f'err {n}']:.3g}" if p else "unknown",
                     "-" if pred is None else f"{100 * pred:.3g}"]
                    for n, (q, p, pred) in reference.items()])
    lines += ["", "## The cavity axis", "",
              "The coarsest level with a finer catheter wall only: what the cavity's resolution does to each "
              "quantity (errors against the same reference).", ""]
    cavity = [next(r for r in rows if r["geometry"] == g) for g in CAVITY]
    lines += table(["mesh", "dofs", "wall [s]"] + [f"{n} [%]" for n in names],
                   [[r["geometry"], r["dofs"], f"{r['wall']:.1f}"] + [cell(r, n) for n in names] for r in cavity])
    lines += ["", "## What an accuracy costs in 3-D", "",
              "The cheapest run within each target by wall time (mesh: wall time); 'not reached' when no run "
              "was. The finest level's own error is the extrapolation's estimate: marked 'estimated'.", ""]
    cells = []
    for n in names:
        row = [n]
        if n not in converged:
            cells.append(row + ["not determined: no monotone convergence"] * len(TARGETS))
            continue
        for target in TARGETS:
            ok = [r for r in rows if r[f"err {n}"] <= target]
            best = min(ok, key=lambda r: r["wall"]) if ok else None
            mark = " (estimated)" if best and best["geometry"] == FAMILY[-1] else ""
            row.append(f"{best['geometry']}: {best['wall']:.0f} s{mark}" if best else "not reached")
        cells.append(row)
    lines += table(["quantity"] + [f"within {100 * t:g} %" for t in TARGETS], cells)
    lines += ["", commits_line(rows)]
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/accuracy-space")
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time (their wall times then share the machine)")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    meshes = sorted(dict.fromkeys(FAMILY + CAVITY), key=tetrahedra, reverse=True)   # the longest runs first
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        rows = []
        for row in pool.map(lambda g: measure(args.out, g), meshes):
            rows.append(row)
            print(f"accuracy-space: {row['geometry']} done, {row['dofs']} dofs, {row['steps']} steps, "
                  f"{row['wall']:.1f} s", flush=True)
    reference = judged(rows, tetrahedra(DEFAULT) ** (-1 / 3))
    with open(os.path.join(args.out, "runs.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    write_text(os.path.join(args.out, "report.md"), report(rows, reference))
    print(f"accuracy-space: {args.out}/report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
