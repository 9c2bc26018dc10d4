"""Growth rates of the radial modes of a cavity wall loaded by a fluid pressure, linearised
about rest (docs/verification-cavity.md, "Which pressure loads the wall").

With a blood fraction nB0 the momentum balance carries the mixture pressure alpha pI
(alpha = nI0/(nI0 + nB0)) and the storage is beta div u (beta = 1 - nB0). Loaded by the
interstitial pressure pI, the wall's skeleton carries (1 - alpha) pI: an exponentially
growing mode exists. Loaded by the mixture pressure alpha pI (effective traction zero), or
with alpha = 1, every mode decays. Finite differences of the radial u-p equations
(cavity_closed_form's grid and derivative) of the reduced pressure equation.

CLI:  python scenarios/verify/wall_stability.py [--dim 2] [--a 5e-4] [--b 1e-2] [--nB0 0.05]
prints the largest real part of lambda [1/s] for each wall load (pI, mixture, none).
"""
import argparse
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cavity_closed_form import _d1  # noqa: E402


def largest_growth_rate(dim, a, b, k, mu, lam, alpha, beta, wall, nodes=161, grading=1.03):
    """Largest Re(lambda) of the radial modes; wall: 'pI' (T n = -pI n), 'mixture'
    (T n = -alpha pI n) or 'free' (T n = 0); outer boundary fixed and drained, no influx.
    As in the closed forms, M div u = alpha p + C(t), and the wall condition gives
    C = -l(p) = -(L p(a) + bw alpha int_a^b r^n p dr)/(1 + bw V), L the wall's load factor,
    bw = 2 n mu/(M a^(n+1)), V = (b^(n+1) - a^(n+1))/(n+1); the storage
    beta d(div u)/dt = k Lap p then reads alpha dp/dt - l(dp/dt) = c' Lap p, c' = k M/beta:
    lambda (alpha - 1 l^T) phi = c' Lap phi for the nodal pressure phi (the Neumann wall node
    and the drained rim node eliminated)."""
    M, n = lam + 2 * mu, dim - 1
    h = np.cumsum(grading ** np.arange(nodes - 1))
    r = a + (b - a) * np.concatenate([[0.0], h / h[-1]])
    D = _d1(r)
    lap = np.diag(r ** -n) @ D @ np.diag(r ** n) @ D
    # the free nodes 1..N-2; phi_0 from D[0] phi = 0 (no flux), phi_(N-1) = 0
    P = np.zeros((nodes, nodes - 2))
    P[1:-1] = np.eye(nodes - 2)
    P[0] = -D[0, 1:-1] / D[0, 0]
    load = {"pI": 1.0, "mixture": alpha, "free": 0.0}[wall]
    bw, V = 2 * n * mu / (M * a ** (n + 1)), (b ** (n + 1) - a ** (n + 1)) / (n + 1)
    weights = np.zeros(nodes)                      # trapezoid rule of int r^n phi dr
    weights[:-1] += 0.5 * np.diff(r) * r[:-1] ** n
    weights[1:] += 0.5 * np.diff(r) * r[1:] ** n
    ell = (load * np.eye(nodes)[0] + bw * alpha * weights) / (1 + bw * V)
    B = alpha * P[1:-1] - np.outer(np.ones(nodes - 2), ell @ P)
    K = k * M / beta * (lap @ P)[1:-1]
    rates = np.linalg.eigvals(np.linalg.solve(B, K))
    return float(max(rates.real))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dim", type=int, choices=(2, 3), default=2)
    ap.add_argument("--a", type=float, default=5e-4)
    ap.add_argument("--b", type=float, default=1e-2)
    ap.add_argument("--k", type=float, default=1e-7 / (993 * 9.81))
    ap.add_argument("--mu", type=float, default=1e3)
    ap.add_argument("--lam", type=float, default=5e3)
    ap.add_argument("--nI0", type=float, default=0.2)
    ap.add_argument("--nB0", type=float, default=0.05)
    args = ap.parse_args(argv)
    if not (0 <= args.nB0 < 1 and 0 < args.nI0 < 1):
        ap.error("--nI0 must be in (0, 1) and --nB0 in [0, 1)")
    alpha, beta = args.nI0 / (args.nI0 + args.nB0), 1 - args.nB0
    cprime = args.k * (args.lam + 2 * args.mu) / beta
    print(f"alpha {alpha:.6g} beta {beta:.6g}  planar estimate c' acosh(1/(1-alpha))^2/(b-a)^2 = "
          + (f"{cprime * math.acosh(1 / (1 - alpha)) ** 2 / (args.b - args.a) ** 2:.6g} 1/s" if alpha < 1 else "none"))
    for wall in ("pI", "mixture", "free"):
        rate = largest_growth_rate(args.dim, args.a, args.b, args.k, args.mu, args.lam, alpha, beta, wall)
        print(f"wall {wall:8s} largest Re(lambda) {rate:.6g} 1/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
