"""Compare a run's norms.tsv with a stored reference, column by column, with tolerances.

A column passes when |a - b| <= atol + rtol |b| on every row; Newton iteration counts may
differ by one. On failure the worst rows are printed and the exit status is 1.

Usage: python -m tests.compare_norms RUN/norms.tsv tests/ref/<scene>.tsv [--rtol 1e-6]
To update a reference on purpose: make ref (then review the diff of tests/ref/ in the commit).
"""
import argparse
import sys

import numpy as np

# per-column tolerances (rtol, atol); atol is scaled by the largest magnitude of the column's
# field (the columns sharing its prefix: pIMin is measured against pIMax, cBalance against
# cMax), so that values at round-off level (a minimum of 1e-51 Pa) compare as zeros
DEFAULT = (1e-6, 1e-10)
TOLERANCES = {"newtonIts": (0.0, 1.0), "step": (0.0, 0.5)}
FIELDS = ("uL2", "uMax", "nI", "nS", "pI", "pB", "c", "Vd", "Vinfused", "t", "dt")


def field_scale(name, header, data):
    """Largest magnitude among the columns of the same field as name."""
    prefix = next((p for p in FIELDS if name.startswith(p)), name)
    if prefix in ("uL2", "uMax"):
        prefix = "u"
    cols = [k for k, n in enumerate(header) if n.startswith(prefix)] or [header.index(name)]
    return np.abs(data[:, cols]).max()


def read(path):
    with open(path) as f:
        header = f.readline().split()
        rows = [list(map(float, line.split())) for line in f if line.strip()]
    return header, np.array(rows).reshape(len(rows), len(header))


def compare(run_path, ref_path, rtol=None, ignore=()):
    """List of failure messages (empty when the run matches the reference); columns named in
    ignore are not compared."""
    header_a, a = read(run_path)
    header_b, b = read(ref_path)
    failures = []
    if a.shape[0] != b.shape[0]:
        failures.append(f"{run_path}: {a.shape[0]} snapshots, the reference has {b.shape[0]}")
        return failures
    for k, name in enumerate(header_b):
        if name in ignore:
            continue
        if name not in header_a:
            failures.append(f"column {name} is missing from {run_path}")
            continue
        col_a, col_b = a[:, header_a.index(name)], b[:, k]
        r, atol = TOLERANCES.get(name, DEFAULT)
        if rtol is not None and name not in TOLERANCES:
            r = rtol
        scale = field_scale(name, header_b, b) if name not in TOLERANCES else 1.0
        bound = atol * (scale if name not in TOLERANCES else 1.0) + r * np.abs(col_b)
        excess = np.abs(col_a - col_b) - bound
        if np.any(excess > 0):
            worst = int(np.argmax(excess))
            failures.append(f"{name}: row {worst} (t = {a[worst, 0]:.6g}): {col_a[worst]:.10g} vs "
                            f"reference {col_b[worst]:.10g} (allowed {bound[worst]:.3g})")
    extra = [n for n in header_a if n not in header_b]
    if extra:
        failures.append(f"columns not in the reference: {', '.join(extra)} (make ref to add them)")
    return failures


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="norms.tsv of the run")
    parser.add_argument("ref", help="reference norms.tsv")
    parser.add_argument("--rtol", type=float, help=f"relative tolerance of the value columns (default {DEFAULT[0]})")
    args = parser.parse_args(argv)
    try:
        failures = compare(args.run, args.ref, args.rtol)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for line in failures:
        print(line)
    print(f"{args.run}: {'matches' if not failures else 'DIFFERS FROM'} {args.ref}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
