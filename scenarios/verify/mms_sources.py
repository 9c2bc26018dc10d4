"""Manufactured solutions for the coupled u-pI-pB-c system, as FreeFEM macros.

The solver's strong form, with volume sources f on the right-hand side (freefem/physics/):

    -div(TSE(u) - p I) - rho g          = f_u     TSE = 2 muS eps(u) + lambdaS div(u) I
    d/dt(J nI) + div qI                 = f_pI    qI = -(KIbar permI/gammaIR)(A grad pI - rhoIR A g)
    nB0 d/dt(div u) + div qB            = f_pB    qB = -(KB0 permB/gammaBR)(grad pB - rhoBR g)
    d/dt(J nI c) + div(c qI - drugD A grad c) = f_c

with nS = nS0 (1 - div u), nI = nI0 + nS0 div u, J = 1 + div u,
p = (nB0 pB + nI pI)/(nI + nB0), rho = nS rhoSR + nI rhoIR + nB0 rhoBR,
permI = (nI nS0/(nS nI0))^kappa, permB = (nS0/nS)^kappa.

For chosen exact fields this script computes the sources with sympy and writes an .idp that a
verification scene includes: macros uxExact.. cExact (also their gradients for H1 errors),
sceneSource(V) and the Dirichlet/initial-value macros, all as expressions of x, y, z and tNew
(the end of the time step). Parameter names are those of freefem/run/params.idp, so the FreeFEM
run and the sources use the same values.

Usage: python -m scenarios.verify.mms_sources OUT.idp --dim 2 [--blood] [--time]
  --time: fields polynomial in space (inside the P2/P1 spaces) and smooth in time, so the
          error of a run is the time-discretization error alone (first-order check).
  --linear-pressure: pI, pB inside P1 (u, c stay non-polynomial). With a pressure outside P1
          the steady (drained) problem has u in L2 at O(h^2), not O(h^3): the pressure is
          fixed by its own Darcy problem and loads the momentum balance, and the weak error
          (p - p_h, phi) of a P1 diffusion solution is O(h^2), no better (docs/model.md,
          section 8). Exact in P1, the pressure loads nothing wrong and u shows its O(h^3).
"""
import argparse
import os
import sys

import sympy as sp

from preprocess.atomic import write_text

X, Y, Z, T = sp.symbols("x y z tNew")
PARAMS = ("nS0 nI0 nB0 muS lambdaS rhoSR rhoIR rhoBR gravity KIbar drugD kappa "
          "KBnonvascular gravx gravy gravz pBconst")
P = {name: sp.Symbol(name) for name in PARAMS.split()}

# a constant, rotated anisotropic tensor A (positive definite), exact in both codes
A2 = sp.Matrix([[sp.Rational(7, 4), sp.Rational(3, 8)], [sp.Rational(3, 8), sp.Rational(3, 4)]])
A3 = sp.Matrix([[sp.Rational(7, 4), sp.Rational(3, 8), sp.Rational(1, 8)],
                [sp.Rational(3, 8), sp.Rational(3, 4), sp.Rational(1, 10)],
                [sp.Rational(1, 8), sp.Rational(1, 10), 1]])


def exact_fields(dim, time_dependent, linear_pressure=False):
    """Exact u (list), pI, pB, c as sympy expressions of x, y, z, tNew."""
    x, y, z, t = X, Y, Z, T
    if time_dependent:   # quadratic u, linear pressures and c: inside the FE spaces
        g = 1 + sp.sin(t) / 2
        u = [sp.Rational(1, 50) * g * (x * (1 - x) + x * y / 2),
             sp.Rational(1, 50) * g * (y * (1 - y) / 2 - x * x / 4)]
        if dim == 3:
            u = [u[0] + sp.Rational(1, 100) * g * x * z, u[1], sp.Rational(1, 50) * g * (z * (1 - z) / 2 + y * z / 4)]
        p_i = (1 + x / 2 - y / 4 + (z / 5 if dim == 3 else 0)) * (1 + sp.Rational(3, 10) * sp.sin(2 * t))
        p_b = (sp.Rational(1, 2) + x / 4 + y / 5) * (1 + sp.cos(t) / 4)
        c = (sp.Rational(1, 2) + x / 4 + y / 8 - (z / 10 if dim == 3 else 0)) * (1 + t / 2)
        return u, p_i, p_b, c
    pi = sp.pi
    u = [sp.Rational(1, 50) * (sp.sin(pi * x) * sp.sin(pi * y) + x * y / 2),
         sp.Rational(1, 50) * (sp.cos(pi * x) * sp.sin(pi * y / 2) + 3 * x * x / 10)]
    if dim == 3:
        u = [u[0] * sp.cos(pi * z / 3), u[1] + sp.Rational(1, 100) * sp.sin(pi * z),
             sp.Rational(1, 50) * (sp.sin(pi * x / 2) * sp.cos(pi * y) * sp.sin(pi * z) + y * z / 4)]
    p_i = sp.Rational(1, 2) * (1 + sp.sin(pi * x) * sp.cos(pi * y) / 2 + x * y)
    p_b = sp.Rational(1, 2) * (sp.Rational(1, 2) + sp.cos(pi * x * y))
    c = sp.Rational(1, 2) + 2 * sp.sin(pi * x) * sp.cos(pi * y) / 5
    if dim == 3:
        p_i = p_i * (1 + z / 3)
        p_b = p_b + sp.sin(pi * z) / 10
        c = c + sp.cos(pi * z) / 10
    if linear_pressure:   # pressures inside the P1 space: u's own O(h^3) becomes visible
        p_i = sp.Rational(1, 2) + x / 4 - y / 5 + (z / 6 if dim == 3 else 0)
        p_b = sp.Rational(1, 4) + x / 5 + y / 6
    return u, p_i, p_b, c


def sources(dim, u, p_i, p_b, c, blood):
    """Volume sources (f_u list, f_pI, f_pB, f_c) of the strong form in the docstring."""
    xs = [X, Y, Z][:dim]
    grad = lambda f: sp.Matrix([sp.diff(f, v) for v in xs])
    div_u = sum(sp.diff(u[i], xs[i]) for i in range(dim))
    n_s = P["nS0"] * (1 - div_u)
    n_i = P["nI0"] + P["nS0"] * div_u
    jac = 1 + div_u
    p_b_eff = p_b if blood else P["pBconst"]
    pore = (P["nB0"] * p_b_eff + n_i * p_i) / (n_i + P["nB0"])
    g = sp.Matrix([P["gravx"], P["gravy"], P["gravz"]][:dim])
    rho = n_s * P["rhoSR"] + n_i * P["rhoIR"] + P["nB0"] * P["rhoBR"]
    A = A2 if dim == 2 else A3
    eps = sp.Matrix(dim, dim, lambda i, j: (sp.diff(u[i], xs[j]) + sp.diff(u[j], xs[i])) / 2)
    stress = 2 * P["muS"] * eps + (P["lambdaS"] * div_u - pore) * sp.eye(dim)
    f_u = [-sum(sp.diff(stress[i, j], xs[j]) for j in range(dim)) - rho * g[i] for i in range(dim)]
    perm_i = (n_i * P["nS0"] / (n_s * P["nI0"])) ** P["kappa"]
    gamma_i = P["rhoIR"] * P["gravity"]
    q_i = -(P["KIbar"] * perm_i / gamma_i) * (A * grad(p_i) - P["rhoIR"] * A * g)
    div = lambda w: sum(sp.diff(w[i], xs[i]) for i in range(dim))
    f_pi = sp.diff(jac * n_i, T) + div(q_i)
    f_pb = 0
    if blood:
        perm_b = (P["nS0"] / n_s) ** P["kappa"]
        gamma_b = P["rhoBR"] * P["gravity"]
        q_b = -(P["KBnonvascular"] * perm_b / gamma_b) * (grad(p_b) - P["rhoBR"] * g)
        f_pb = P["nB0"] * sp.diff(div_u, T) + div(q_b)
    flux_c = c * q_i - P["drugD"] * A * grad(c)
    f_c = sp.diff(jac * n_i * c, T) + div(flux_c)
    return f_u, f_pi, f_pb, f_c


def freefem(expr):
    """A sympy expression as FreeFEM code (C syntax; pi is FreeFEM's constant)."""
    code = sp.ccode(sp.sympify(expr))
    return code.replace("M_PI", "pi")


def write_idp(path, dim, blood, time_dependent, linear_pressure=False):
    u, p_i, p_b, c = exact_fields(dim, time_dependent, linear_pressure)
    f_u, f_pi, f_pb, f_c = sources(dim, u, p_i, p_b, c, blood)
    xs = [X, Y, Z][:dim]
    comps = "xyz"[:dim]
    lines = [f"// generated by scenarios/verify/mms_sources.py --dim {dim}{' --blood' if blood else ''}"
             f"{' --time' if time_dependent else ''}{' --linear-pressure' if linear_pressure else ''}; do not edit",
             "// exact fields, their gradients, the sources and the boundary/initial data"]
    macro = lambda name, expr: lines.append(f"macro {name}()({freefem(expr)})// EOM")
    for k, comp in enumerate(comps):
        macro(f"u{comp}Exact", u[k])
        for j, d in enumerate(comps):
            macro(f"du{comp}d{d}Exact", sp.diff(u[k], xs[j]))
    for name, f in (("pIExact", p_i), ("pBExact", p_b), ("cExact", c)):
        macro(name, f)
        for j, d in enumerate(comps):
            macro(f"d{name[:-5]}d{d}Exact", sp.diff(f, xs[j]))
    for k, comp in enumerate(comps):
        macro(f"fu{comp}", f_u[k])
    macro("fpI", f_pi)
    if blood:
        macro("fpB", f_pb)
    macro("fc", f_c)
    source = " + ".join([f"fu{comp}*V#{comp}" for comp in comps] + ["fpI*V#pi"]
                        + (["fpB*V#pb"] if blood else []) + ["fc*V#c"])
    lines.append(f"macro sceneSource(V)({source})// EOM")
    for comp in comps:
        lines.append(f"macro u{comp}FixedValue()u{comp}Exact// EOM")
        lines.append(f"macro u{comp}InitValue()u{comp}Exact// EOM")
    for name in ("pI", "pB", "c"):
        lines.append(f"macro {name}FixedValue(){name}Exact// EOM")
        lines.append(f"macro {name}InitValue(){name}Exact// EOM")
    A = A2 if dim == 2 else A3
    entries = [A[0, 0], A[0, 1], A[1, 1]] if dim == 2 else \
        [A[0, 0], A[0, 1], A[0, 2], A[1, 1], A[1, 2], A[2, 2]]
    lines.append("macro sceneTensor()[" + ", ".join(freefem(sp.Float(e, 17)) for e in entries) + "]// EOM")
    write_text(path, "\n".join(lines) + "\n")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", help="output .idp file")
    parser.add_argument("--dim", type=int, choices=(2, 3), default=2, help="dimension (default 2)")
    parser.add_argument("--blood", action="store_true", help="include the blood phase pB (default off)")
    parser.add_argument("--time", action="store_true",
                        help="space-polynomial, time-dependent fields for the time-order check")
    parser.add_argument("--linear-pressure", action="store_true",
                        help="pI and pB linear (inside P1), to expose the O(h^3) L2 error of u")
    args = parser.parse_args(argv)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    write_idp(args.out, args.dim, args.blood, args.time, args.linear_pressure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
