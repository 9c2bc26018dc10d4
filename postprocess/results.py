"""Reading what a run leaves in its output folder (freefem/run/output.idp).

Pure readers, no plotting: tables (norms.tsv, steps.tsv), the summary, the snapshot list of
fields.pvd and the snapshots themselves (.vtu, through meshio).
"""
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import meshio
import numpy as np


class ResultError(Exception):
    """A run folder or one of its files is missing or unreadable."""


def read_table(path):
    """A tab-separated table with a header row -> {column: array}; numeric columns as float
    arrays, others (the status of steps.tsv) as arrays of str."""
    if not os.path.exists(path):
        raise ResultError(f"{path}: no such file (did the run finish its first snapshot?)")
    with open(path) as f:
        header = f.readline().rstrip("\n").split("\t")
        rows = [line.rstrip("\n").split("\t") for line in f if line.strip()]
    table = {}
    for k, name in enumerate(header):
        column = [r[k] if k < len(r) else "" for r in rows]
        try:
            table[name] = np.array([float(v) for v in column])
        except ValueError:
            table[name] = np.array(column)
    return table


def accepted_steps(run_dir):
    """steps.tsv restricted to accepted steps, plus the state at t = 0."""
    steps = read_table(os.path.join(run_dir, "steps.tsv"))
    ok = steps["status"] == "accepted"
    out = {k: v[ok] for k, v in steps.items() if k != "status"}
    for k in out:
        out[k] = np.concatenate([[0.0], out[k]])
    return out


def krylov_counts(run_dir):
    """Krylov iterations of each Newton correction of an iterative-solver run (newton.tsv;
    the rows that start a step, and direct solves, hold 0 and are left out)."""
    counts = read_table(os.path.join(run_dir, "newton.tsv"))["krylovIts"].astype(int)
    return counts[counts > 0]


def read_summary(run_dir):
    """summary.txt -> {key: rest of the line}"""
    path = os.path.join(run_dir, "summary.txt")
    if not os.path.exists(path):
        raise ResultError(f"{path}: no such file")
    summary = {}
    with open(path) as f:
        for line in f:
            key, _, rest = line.partition("  ")
            summary[key.strip()] = rest.strip()
    return summary


def run_costs(run_dir):
    """The numbers of summary.txt: status, dofs, steps, rejected, newton (iterations),
    factorizations, wall, assembly, solve, output [s], peak_mb."""
    s = read_summary(run_dir)
    num = r"([-+\d.eE]+)"
    wall = re.match(rf"total {num} = assembly {num} \+ linear solve {num} \+ output {num}", s["wall time [s]"])
    steps = re.match(r"(\d+) accepted, (\d+) rejected", s["steps"])
    newton = re.match(r"(\d+)(?: \((\d+) Jacobian factorizations\))?", s["newton iterations"])
    if not (wall and steps and newton):
        raise ResultError(f"{run_dir}/summary.txt: unexpected layout")
    return {"status": s["status"], "dofs": int(s["dofs"].split()[1]),
            "steps": int(steps.group(1)), "rejected": int(steps.group(2)),
            "newton": int(newton.group(1)), "factorizations": int(newton.group(2) or 0),
            "wall": float(wall.group(1)), "assembly": float(wall.group(2)), "solve": float(wall.group(3)),
            "output": float(wall.group(4)), "peak_mb": float(s["peak memory [MB]"])}


def dimension_of(run_dir):
    return int(read_summary(run_dir)["dimension"])


def snapshots(run_dir):
    """[(time [s], path of the .vtu)] from fields.pvd, in time order."""
    pvd = os.path.join(run_dir, "fields.pvd")
    if not os.path.exists(pvd):
        raise ResultError(f"{pvd}: no such file (run with -vtk 1)")
    root = ET.parse(pvd).getroot()
    out = [(float(d.get("timestep")), os.path.join(run_dir, d.get("file"))) for d in root.iter("DataSet")]
    return sorted(out)


def snapshot_at(run_dir, time):
    """The snapshot closest to time [s]: (its time, its path)."""
    snaps = snapshots(run_dir)
    k = int(np.argmin([abs(t - time) for t, _ in snaps]))
    return snaps[k]


@dataclass
class Snapshot:
    points: np.ndarray        # (N, dim) [m]
    cells: np.ndarray         # (M, dim+1) triangles or tetrahedra, 0-based
    facets: np.ndarray        # boundary facets (lines or triangles)
    facet_labels: np.ndarray  # their boundary labels
    fields: dict              # point fields by name (u is (N, dim))

    @property
    def dim(self):
        return self.cells.shape[1] - 1


def read_snapshot(path):
    """A .vtu written by savevtk -> Snapshot (coordinates trimmed to the mesh dimension)."""
    if not os.path.exists(path):
        raise ResultError(f"{path}: no such file")
    mesh = meshio.read(path)
    volume = {"triangle": 2, "tetra": 3}
    cells = facets = labels = None
    for block, lab in zip(mesh.cells, mesh.cell_data.get("Label", [None] * len(mesh.cells))):
        if block.type in volume and cells is None:
            cells = block.data
    dim = volume["tetra"] if cells is not None and cells.shape[1] == 4 else 2
    facet_type = "triangle" if dim == 3 else "line"
    for block, lab in zip(mesh.cells, mesh.cell_data.get("Label", [None] * len(mesh.cells))):
        if block.type == facet_type and block.data is not cells:
            facets, labels = block.data, np.asarray(lab).ravel()
    if cells is None:
        raise ResultError(f"{path}: no triangles or tetrahedra")
    fields = {}
    for name, values in mesh.point_data.items():
        values = np.asarray(values)
        fields[name] = values[:, :dim] if values.ndim == 2 and values.shape[1] >= dim else values.ravel()
    if facets is None:
        facets, labels = np.zeros((0, dim), int), np.zeros(0, int)
    return Snapshot(mesh.points[:, :dim].copy(), cells, facets, labels, fields)


def boundary_center(snap, label):
    """Centre [m] of the boundary facets with a label (e.g. the catheter, preprocess/labels.py)."""
    sel = snap.facet_labels == label
    if not sel.any():
        raise ResultError(f"no boundary facet with label {label}")
    return snap.points[np.unique(snap.facets[sel])].mean(axis=0)


def parameter(run_dir, name):
    """A parameter's value as recorded in params.txt (numbers as float, else the text)."""
    path = os.path.join(run_dir, "params.txt")
    if not os.path.exists(path):
        raise ResultError(f"{path}: no such file")
    with open(path) as f:
        for line in f:
            m = re.match(r"(\S+) \.+ (.*?)  \[", line)
            if m and m.group(1) == name:
                value = m.group(2)
                return value.strip("'") if value.startswith("'") else float(value)
    raise ResultError(f"{path}: no parameter {name}")
