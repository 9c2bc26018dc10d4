"""The performance targets of make bench and what its rows say about them.

time_split(summary): the wall-time split of a run's summary.txt (freefem/run/output.idp) as
numbers; ratio_lines(rows): each consolidation row's cost per step against the yardsticks;
target_lines(rows): the targets, the figures they were set against and the figures measured,
PASS or FAIL where a row measures them. Used by studies/bench.py.
"""
import math
import re

from postprocess.report import markdown_table

# (key, column title): the parts of a run's wall time, which add up to its total
SPLIT_COLUMNS = (("residual", "residual"), ("jacobian", "Jacobian"), ("factorizations", "factorizations"),
                 ("solves", "solves"), ("coefficients", "coefficients"), ("limiter", "transport limiter"),
                 ("error_estimate", "error estimate"), ("balance", "drug balance"), ("checks", "Newton checks"),
                 ("output", "output"),
                 ("setup", "set-up"), ("other", "other"))
# summary.txt's names of the parts -> keys
SPLIT_NAMES = {"total": "total", "assembly": "assembly", "linear solve": "solve", "output": "output",
               "coefficients": "coefficients", "transport limiter": "limiter", "error estimate": "error_estimate",
               "drug balance": "balance", "Newton checks": "checks", "setup": "setup", "other": "other", "residual": "residual",
               "Jacobian": "jacobian", "factorizations": "factorizations", "solves": "solves", "VTK": "vtk",
               "norms": "norms", "logs": "logs", "summaries": "summaries", "checkpoints": "checkpoints"}
SPLIT_LINES = ("wall time [s]", "assembly [s]", "linear solve [s]", "output [s]")

OTHER_MAX = 0.05          # "other" may be at most this fraction of a run's wall time
REUSE_RATIO_MAX = 2.0     # the project per step against FEniCSx with its factors reused


def split_parts(text):
    """'total 3 = assembly 1 + linear solve 2 (note)' -> {'total': 3.0, 'assembly': 1.0, 'linear solve': 2.0}"""
    text = re.sub(r"\s*\([^)]*\)\s*$", "", text)
    parts = {}
    for part in re.split(r" = | \+ ", text):
        name, _, value = part.strip().rpartition(" ")
        try:
            parts[name] = float(value)
        except ValueError:
            raise ValueError(f"summary.txt: cannot read the time split part {part!r} of {text!r}") from None
    return parts


def time_split(summary):
    """The split of read_summary()'s dict as {key: seconds}; {} for a summary that predates it."""
    if "assembly [s]" not in summary:
        return {}
    split = {}
    for line in SPLIT_LINES:
        for name, value in split_parts(summary[line]).items():
            if name in SPLIT_NAMES:
                split[SPLIT_NAMES[name]] = value
    return split


def finite(value):
    return isinstance(value, (int, float)) and math.isfinite(value)


def step_cost(row):
    """A yardstick's cost per step: wall time where it reports it, else CPU time."""
    return row["per_step_wall"] if finite(row.get("per_step_wall")) else row["per_step"]


def yardsticks(rows):
    """{name: {dofs: per step}} of the yardstick rows."""
    kinds = (("the bare script", lambda c: c.startswith("bare")),
             ("FEniCSx refactorizing", lambda c: c.startswith("FEniCSx") and "reused" not in c),
             ("FEniCSx with reuse", lambda c: c.startswith("FEniCSx") and "reused" in c))
    return {name: {r["dofs"]: step_cost(r) for r in rows if test(r["case"])} for name, test in kinds}


def ratio_lines(rows):
    """The consolidation rows' cost per step against the yardsticks at the same dofs."""
    refs = yardsticks(rows)
    lines = []
    for r in rows:
        if r["case"].startswith("consolidation"):
            ratios = [f"{r['per_step'] / ref[r['dofs']]:.2f}x {name}" for name, ref in refs.items() if r["dofs"] in ref]
            if ratios:
                lines.append(f"{r['case']}: {', '.join(ratios)} per step")
    return lines


def verdict(ok):
    return "PASS" if ok else "FAIL"


def row_named(rows, start):
    return next((r for r in rows if r["case"].startswith(start)), None)


def wall_target(rows, start, limit_s, target, today, how):
    r = row_named(rows, start)
    if r is None:
        return [target, today, f"not measured ({how})", "-"]
    return [target, today, f"{r['wall']:.1f} s", verdict(r["wall"] <= limit_s)]


def split_target(rows):
    target = f"every row reports the split, other < {OTHER_MAX:.0%} of the wall time"
    today = "other 35.4 s of 168.6 s (21 %), default slice"
    split = [r for r in rows if finite(r.get("total")) and r["total"] > 0]
    unsplit = [r["case"] for r in rows if "newton" in r and r not in split]   # project rows
    if not split:
        return [target, today, f"no split in {', '.join(unsplit)}" if unsplit else "no project row measured",
                "FAIL" if unsplit else "-"]
    worst = max(split, key=lambda r: r["other"] / r["total"])
    share = worst["other"] / worst["total"]
    measured = f"largest: {worst['other']:.3g} s of {worst['total']:.4g} s ({share:.1%}), {worst['case']}"
    if unsplit:
        measured += f"; no split in {', '.join(unsplit)}"
    return [target, today, measured, verdict(share < OTHER_MAX and not unsplit)]


def reuse_targets(rows):
    """The project's default (jacobianReuse 1) per step against FEniCSx with reuse, per size."""
    reuse = yardsticks(rows)["FEniCSx with reuse"]
    today = {37507: "0.186-0.209 s vs 0.016-0.018 s (10-13x)", 148739: "0.738-0.747 s vs 0.073-0.077 s (10x)"}
    out = []
    for r in rows:
        if r["case"].startswith("consolidation") and r["case"].endswith("jacobianReuse 1"):
            target = f"per step at most {REUSE_RATIO_MAX:g}x FEniCSx with reuse, {r['dofs']} dofs"
            if r["dofs"] not in reuse:
                out.append([target, today.get(r["dofs"], "-"), "no FEniCSx row (make fenicsx-venv)", "-"])
                continue
            ratio = r["per_step"] / reuse[r["dofs"]]
            out.append([target, today.get(r["dofs"], "-"),
                        f"{r['per_step']:.4g} s vs {reuse[r['dofs']]:.4g} s ({ratio:.2f}x)",
                        verdict(ratio <= REUSE_RATIO_MAX)])
    return out


def target_lines(rows):
    """The issue's targets, the figures measured before the work on them, and this run's."""
    body = [wall_target(rows, "slice brain-slice, 3 days", 30, "make slice (default mesh, 3 days) <= 30 s",
                        "168.6 s", "make bench without --quick"),
            wall_target(rows, "hemisphere hemisphere, 3 days", 300, "make hemisphere (default mesh, 3 days) <= 5 min",
                        "21 min", "python -m studies.bench --long"),
            ["million-dof hemisphere, 3 days <= 3 h", "10.9 h", "not measured by make bench", "-"],
            split_target(rows)] + reuse_targets(rows)
    lines = ["Targets of the solver-cost work (one run per scene above 30 s, medians of 3 below; the",
             "figures 'before' were measured on the same kind of 2-core machine before that work).", ""]
    return lines + markdown_table(["target", "before", "measured", "verdict"], body)
