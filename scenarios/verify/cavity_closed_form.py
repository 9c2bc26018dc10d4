"""Reference solutions of a fluid infused at a constant rate into a cavity of a linear
poroelastic medium (docs/verification-cavity.md derives them), for scenarios/verify/cavity.edp.

Cavity r = a, outer boundary r = b fixed (u = 0) and drained (p = 0), Biot coefficient 1,
incompressible constituents, drained moduli mu, lam (M = lam + 2 mu), Darcy conductivity k;
volume rate Q switched on at t = 0 (per metre of cylinder in 2-D, for the whole sphere in
3-D); the wall traction free or loaded by the fluid's pressure (fluid_wall).

  steady(...)        the closed form of the steady state (the radial functions p, u_r)
  wall_transient(...) p(a, t) and u_r(a, t) by numerical inversion (Talbot, mpmath) of the
                     Laplace-domain solution
  wall_fd(...)       the same from an independent finite-difference solve of the coupled
                     radial equations (u and p, BDF2 in time), for checking the inversion

CLI:  python scenarios/verify/cavity_closed_form.py --dim 2 --a 5e-4 --b 1e-2 --Q 1e-12
          --k 1.03e-11 --mu 1e3 --lam 5e3 [--fluid-wall] --times 14,139,1391 [--fd]
prints one line per time: t, t/tau (tau = b^2/(k M)), p(a), u_r(a) (and the FD values).
"""
import argparse
import math

import mpmath as mp
import numpy as np


def _influx(dim, a, Q):
    """Influx per unit wall area."""
    return Q / (2 * math.pi * a) if dim == 2 else Q / (4 * math.pi * a * a)


def steady(dim, a, b, Q, k, mu, lam, fluid_wall, traction=0.0):
    """(p(r), u_r(r)) of the steady state: p from Darcy, then M div u = p + C1 integrated
    with u(b) = 0 and sigma_rr(a) = -Pw (Pw = p(a) with the fluid wall, else the traction)."""
    M, n = lam + 2 * mu, dim - 1
    if dim == 2:
        A = Q / (2 * math.pi * k)
        p = lambda r: A * np.log(b / r)
        part = lambda r: A / M * (r / 2 * np.log(b / r) + r / 4)   # particular: div part = p/M
    else:
        B = Q / (4 * math.pi * k)
        p = lambda r: B * (1 / r - 1 / b)
        part = lambda r: B / M * (0.5 - r / (3 * b))
    # u = part(r) + C1 r/(dim M) + C2/r^n; sigma_rr = M div u - 2 n mu u/r - p = C1 - 2 n mu u/r
    wall = p(a) if fluid_wall else traction
    rows = np.array([[b / (dim * M), 1 / b ** n],
                     [1 - 2 * n * mu / (dim * M), -2 * n * mu / a ** (n + 1)]])
    rhs = np.array([-part(b), -wall + 2 * n * mu * part(a) / a])
    C1, C2 = np.linalg.solve(rows, rhs)
    return p, (lambda r: part(r) + C1 * r / (dim * M) + C2 / r ** n)


def _basis(dim, a, b, nu):
    """Two solutions g of nu^2 g = (1/r^n)(r^n g')', scaled to be O(1) on [a, b]: for each,
    (g(a), g(b), g'(a), G = int_a^b r^n g dr)."""
    if dim == 2:
        i0b, k0a = mp.besseli(0, nu * b), mp.besselk(0, nu * a)
        g1 = (mp.besseli(0, nu * a) / i0b, 1, nu * mp.besseli(1, nu * a) / i0b,
              (b * mp.besseli(1, nu * b) - a * mp.besseli(1, nu * a)) / (nu * i0b))
        g2 = (1, mp.besselk(0, nu * b) / k0a, -nu * mp.besselk(1, nu * a) / k0a,
              -(b * mp.besselk(1, nu * b) - a * mp.besselk(1, nu * a)) / (nu * k0a))
        return g1, g2
    # e^(+-nu r)/r, scaled by their values at b and a; int r^2 g = int r e^(+-nu r) (scaled)
    e1 = lambda r: mp.exp(nu * (r - b)) * b / r
    e2 = lambda r: mp.exp(-nu * (r - a)) * a / r
    G1 = b * (mp.exp(0) * (b / nu - 1 / nu ** 2) - mp.exp(nu * (a - b)) * (a / nu - 1 / nu ** 2))
    G2 = a * (mp.exp(-nu * (b - a)) * (-b / nu - 1 / nu ** 2) - (-a / nu - 1 / nu ** 2))
    g1 = (e1(a), 1, (nu - 1 / a) * e1(a), G1)
    g2 = (1, e2(b), (-nu - 1 / a), G2)
    return g1, g2


def wall_laplace(dim, a, b, Q, k, mu, lam, fluid_wall, s):
    """Laplace transforms (p^(a, s), u^_r(a, s)). psi = M div u = p + C(t) obeys
    s psi = c Lap psi (c = k M); p(b) = 0 gives psi(b) = C, the influx -k psi'(a) = q/s,
    and the wall: sigma_rr(a) = C + beta int_a^b r^n psi dr = -Pw, beta = 2 n mu/(M a^(n+1))."""
    M, n = lam + 2 * mu, dim - 1
    nu = mp.sqrt(s / (k * M))
    beta = 2 * n * mu / (M * a ** (n + 1))
    (a1, b1, d1, G1), (a2, b2, d2, G2) = _basis(dim, a, b, nu)
    if fluid_wall:   # Pw = p(a) = psi(a) - C: psi(a) + beta int = 0
        wall = [a1 + beta * G1, a2 + beta * G2, 0]
    else:            # Pw = 0: C + beta int = 0
        wall = [beta * G1, beta * G2, 1]
    A = mp.matrix([[b1, b2, -1], [-k * d1, -k * d2, 0], wall])
    rhs = mp.matrix([0, _influx(dim, a, Q) / s, 0])
    c1, c2, C = mp.lu_solve(A, rhs)
    p_wall = c1 * a1 + c2 * a2 - C
    u_wall = -(c1 * G1 + c2 * G2) / (M * a ** n)   # u(a) = D/a^n, D = -int r^n psi/M
    return p_wall, u_wall


def wall_transient(dim, a, b, Q, k, mu, lam, fluid_wall, times, dps=15):
    """[(p(a, t), u_r(a, t))] at the given times, Talbot inversion of wall_laplace (both
    transforms from one evaluation per abscissa)."""
    out = []
    with mp.workdps(dps):
        for t in times:
            cache = {}

            def wall(s, j):
                if s not in cache:
                    cache[s] = wall_laplace(dim, a, b, Q, k, mu, lam, fluid_wall, s)
                return cache[s][j]
            out.append(tuple(float(mp.invertlaplace(lambda s, j=j: wall(s, j), t, method="talbot"))
                             for j in (0, 1)))
    return out


def _d1(r):
    """Second-order first-derivative matrix on the nonuniform grid r (one-sided at the ends)."""
    N = len(r)
    D = np.zeros((N, N))
    for i in range(N):
        j = min(max(i - 1, 0), N - 3)
        x = r[j:j + 3]
        for m in range(3):   # derivative at r[i] of the Lagrange basis polynomial on x
            others = [x[q] for q in range(3) if q != m]
            D[i, j + m] = ((r[i] - others[0]) + (r[i] - others[1])) / ((x[m] - others[0]) * (x[m] - others[1]))
    return D


def _step_sizes(t_end, dt_first, per_stage, dt_cap):
    """Steps from 0 to t_end: per_stage steps of each size, the size doubling from dt_first
    up to dt_cap (few distinct sizes: each system is factorized once)."""
    steps, t, dt = [], 0.0, dt_first
    while t < t_end * (1 - 1e-12):
        for _ in range(per_stage):
            h = min(dt, t_end - t)
            steps.append(h)
            t += h
            if t >= t_end * (1 - 1e-12):
                break
        dt = min(2 * dt, dt_cap)
    return steps


def wall_fd(dim, a, b, Q, k, mu, lam, fluid_wall, times, nodes=161, grading=1.03, dt_first=1e-7, per_stage=40,
            dt_cap=5e-3, be=False, end_times=None):
    """[(p(a, t), u_r(a, t))] from finite differences of the coupled radial equations:
    momentum (r^n sigma_rr)' = n r^(n-1) sigma_tt, storage d(div u)/dt = k (1/r^n)(r^n p')',
    u(b) = 0, sigma_rr(a) = -Pw, p(b) = 0, -k p'(a) = q; a grid graded toward the wall,
    variable-step BDF2 (implicit Euler for the first step; be=True: implicit Euler
    throughout, to measure that scheme's time error); dt_first, dt_cap in units of
    tau = b^2/(k M); end_times (in s, increasing) replaces the doubling steps by steps from
    one of those times to the next."""
    M, n = lam + 2 * mu, dim - 1
    tau = b * b / (k * M)
    h = np.cumsum(grading ** np.arange(nodes - 1))
    r = a + (b - a) * np.concatenate([[0.0], h / h[-1]])
    N, D, I = nodes, _d1(r), np.eye(nodes)
    Rinv, Rn, Rn1 = np.diag(1 / r), np.diag(r ** n), np.diag(r ** (n - 1))
    div = D + n * Rinv
    srr_u, stt_u = M * D + n * lam * Rinv, lam * div + 2 * mu * Rinv   # the solid's parts; both have -p
    # unknowns y = [u, p]; rows: momentum (u rows), storage (p rows): E dy/dt = A y + f
    A = np.block([[D @ Rn @ srr_u - n * Rn1 @ stt_u, -D @ Rn + n * Rn1],
                  [np.zeros((N, N)), k * np.diag(r ** -n) @ D @ Rn @ D]])
    E = np.block([[np.zeros((N, N)), np.zeros((N, N))], [div, np.zeros((N, N))]])
    f = np.zeros(2 * N)
    for row, coeffs in ((0, np.concatenate([srr_u[0], -I[0] + (I[0] if fluid_wall else 0)])),   # sigma_rr + Pw = 0
                        (N - 1, np.concatenate([I[N - 1], np.zeros(N)])),                          # u(b) = 0
                        (N, np.concatenate([np.zeros(N), -k * D[0]])),                             # -k p'(a) - q = 0
                        (2 * N - 1, np.concatenate([np.zeros(N), I[N - 1]]))):                     # p(b) = 0
        A[row], E[row] = coeffs, 0
    f[N] = -_influx(dim, a, Q)
    inverses = {}
    y_prev, y, t, dt_old, out = None, np.zeros(2 * N), 0.0, None, {}
    for target in sorted(times):
        if end_times is None:
            steps = _step_sizes(target - t, dt_first * tau, per_stage, dt_cap * tau)
        else:
            ends = [e for e in end_times if t * (1 + 1e-12) < e < target * (1 - 1e-12)] + [target]
            steps = list(np.diff([t] + ends))
        for step in steps:
            if y_prev is None or be:     # implicit Euler: E (y1 - y0)/dt = A y1 + f
                c0, rhs = 1.0, E @ y / step
            else:                  # BDF2 with step ratio w
                w = step / dt_old
                c0 = (1 + 2 * w) / (1 + w)
                rhs = E @ ((1 + w) * y - w * w / (1 + w) * y_prev) / step
            key = (round(step / tau, 15), round(c0, 12))
            if key not in inverses:
                inverses[key] = np.linalg.inv(c0 * E / step - A)
            y_prev, y = y, inverses[key] @ (rhs + f)
            t, dt_old = t + step, step
        out[target] = (y[N], y[0])
    return [out[t] for t in times]


def geometric_times(tau, first=1e-4, last=1.0, per_decade=8):
    """Snapshot times first*tau ... last*tau, per_decade of them per decade: with fixed control
    and a huge dt0 the scene steps from one to the next (dt = (10^(1/per_decade) - 1) t).
    per_decade may be a sequence, one count per decade from first (then last is ignored):
    a time step's error at t is made in the decade before t, so the counts can follow the
    accuracy each decade needs."""
    if not isinstance(per_decade, int):
        return [first * tau * 10 ** (d + j / n) for d, n in enumerate(per_decade) for j in range(n)] \
            + [first * tau * 10 ** len(per_decade)]
    count = int(round(math.log10(last / first) * per_decade))
    return [first * tau * 10 ** (j / per_decade) for j in range(count + 1)]


def richardson(fine, coarse, order=1):
    """Extrapolation of a value computed with steps h (fine) and 2h (coarse) by a scheme of
    the given order in time."""
    return fine + (fine - coarse) / (2 ** order - 1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dim", type=int, choices=(2, 3), default=2)
    for name, default in (("a", 5e-4), ("b", 1e-2), ("Q", 1e-12), ("k", 1e-7 / (993 * 9.81)), ("mu", 1e3),
                          ("lam", 5e3)):
        ap.add_argument("--" + name, type=float, default=default)
    ap.add_argument("--fluid-wall", action="store_true", help="wall loaded by the fluid's pressure")
    ap.add_argument("--times", default="", help="comma-separated times [s]; default 0.01, 0.1, 1, 10 tau")
    ap.add_argument("--fd", action="store_true", help="also the finite-difference solve")
    args = ap.parse_args(argv)
    M = args.lam + 2 * args.mu
    tau = args.b ** 2 / (args.k * M)
    times = [float(v) for v in args.times.split(",")] if args.times else [f * tau for f in (0.01, 0.1, 1, 10)]
    if any(not t > 0 for t in times):
        ap.error("--times must be positive")
    common = (args.dim, args.a, args.b, args.Q, args.k, args.mu, args.lam, args.fluid_wall)
    lap = wall_transient(*common, times)
    fd = wall_fd(*common, times) if args.fd else None
    p_s, u_s = steady(*common)
    print(f"tau {tau:.6g} s  steady pWall {p_s(args.a):.9g} urWall {u_s(args.a):.9g}")
    for j, t in enumerate(times):
        line = f"t {t:.6g} t/tau {t / tau:.6g} pWall {lap[j][0]:.9g} urWall {lap[j][1]:.9g}"
        if fd:
            line += f" fdP {fd[j][0]:.9g} fdU {fd[j][1]:.9g}"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
