"""The hard cases of scenarios/hard/: each on the ring at two resolutions, with the
bounds a trustworthy answer must satisfy. tests/test_hard.py asserts them; run as a module
it prints their table (make hard):

python -m studies.hard_cases [case ...]
"""
import argparse
import math
import sys

import numpy as np

from postprocess.results import run_costs
from tools.ffrun import run_scene

C0 = 3.7
# the case's default ring (0.2 mm at the catheter, 3 mm in the drug region) and one
# coarsening of it by 2 (the coarsening keeps make test short; both must agree)
LEVELS = {"coarse": ("-hCath", 4e-4, "-hFront", 6e-3, "-hFar", 1.2e-2), "fine": ()}
# case -> (defines, accepted relative change coarse -> fine of pI at the catheter, of Vd10).
# Heterogeneity and anisotropy move pI most under refinement; Vd10 moves more than pI in every
# case: after half an hour the drug fills a disc of ~2 mm radius, a few coarse elements.
CASES = {
    "high-peclet": ({}, 0.05, 0.25),
    "low-permeability-1e-10": ({}, 0.05, 0.25),
    "low-permeability-1e-11": ({}, 0.05, 0.25),
    "near-incompressible": ({}, 0.05, 0.25),
    "tiny-first-step": ({}, 0.05, 0.25),
    "huge-steps": ({}, 0.05, 0.25),
    "strong-anisotropy": ({}, 0.20, 0.25),
    "heterogeneity": ({}, 0.12, 0.25),
    "high-dose": ({}, 0.05, 0.25),
    "strong-deformation-dependence": ({}, 0.05, 0.25),
    "blood-phase": ({}, 0.05, 0.25),
}


def scene(case):
    return f"scenarios/hard/{case}.edp"


def run_case(case, level, *extra, **kwargs):
    defines = dict(CASES[case][0], **kwargs.pop("defines", {}))
    return run_scene(scene(case), *LEVELS[level], *extra, defines=defines, **kwargs)


def measures(run):
    """What the bounds are about, over all snapshots."""
    n = run.norms
    infused = -n["cOut_catheter"][-1]
    m = {"finite": all(np.all(np.isfinite(v)) for v in n.values()),
         "cMin": n["cMin"].min() / C0, "cMax": n["cMax"].max() / C0,
         "balance": abs(n["cBalance"]).max() / infused,
         "pI": n["pIInfusion"][-1], "pIMin": n["pIMin"].min(), "Vd10": n["Vd10"][-1]}
    if "nSMin" in n:
        m.update(nSMin=n["nSMin"].min(), nSMax=n["nSMax"].max(), nIMin=n["nIMin"].min(), nIMax=n["nIMax"].max())
    m.update(run_costs(run.out))
    return m


def relative_change(a, b):
    return abs(a - b) / abs(b)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("cases", nargs="*", default=list(CASES))
    args = parser.parse_args(argv)
    cols = "case level steps rejected newton wall[s] c/c0_min c/c0_max nS_min nS_max nI_min nI_max balance pI[Pa] Vd10[mm^2]"
    print("\t".join(cols.split()))
    for case in args.cases:
        rows = {}
        for level in LEVELS:
            m = measures(run_case(case, level))
            rows[level] = m
            print("\t".join([case, level] + [str(m[k]) for k in ("steps", "rejected", "newton")] +
                            [f"{m['wall']:.1f}", f"{m['cMin']:.2e}", f"{m['cMax']:.6f}"] +
                            [f"{m.get(k, math.nan):.4f}" for k in ("nSMin", "nSMax", "nIMin", "nIMax")] +
                            [f"{m['balance']:.1e}", f"{m['pI']:.5g}", f"{m['Vd10'] * 1e6:.4g}"]), flush=True)
        print(f"# {case}: change coarse -> fine: pI {relative_change(rows['coarse']['pI'], rows['fine']['pI']):.2%},"
              f" Vd10 {relative_change(rows['coarse']['Vd10'], rows['fine']['Vd10']):.2%}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
