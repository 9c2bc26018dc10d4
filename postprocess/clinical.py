"""Clinical summary of a CED run: what a surgeon asks first, per snapshot, as CSV and a plot.

From the run's norms.tsv (freefem/run/output.idp): distribution volumes V_d where c >= 10 % and
>= 50 % of c0, the infused volume and the ratios V_d/V_infused, drug in the tissue and lost
through each boundary, the infusion pressure at the catheter and its peak so far, the largest
displacement and interstitial volume fraction.

Units: a 3-D run reports volumes in mL and drug in umol; a 2-D slice (plane strain) reports
per millimetre of slice thickness: volumes in mm^3/mm, drug in nmol/mm.

Usage: python -m postprocess.clinical RUN_DIR OUT.csv [--plot OUT.png]
"""
import argparse
import os
import sys

import numpy as np

from postprocess.results import ResultError, dimension_of, read_table
from preprocess.atomic import write_text
from preprocess.plots_mesh import save_figure

# SI values of norms.tsv -> the reported units: m^3 -> mL, mol -> umol (3-D);
# m^3/m -> mm^3/mm, mol/m -> nmol/mm (2-D): both are a factor 1e6
SCALE = 1e6
UNITS = {2: ("mm^3/mm", "nmol/mm"), 3: ("mL", "umol")}


def clinical_table(norms, dim):
    """norms.tsv columns -> ordered list of (header, values) in the reported units."""
    vol_unit, mol_unit = UNITS[dim]
    for needed in ("t", "Vd10", "Vd50", "Vinfused", "cMass"):
        if needed not in norms:
            raise ResultError(f"norms.tsv has no column {needed} (a run with drug and an infusion boundary?)")
    t = norms["t"]
    v_inf = norms["Vinfused"]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio10 = np.where(v_inf > 0, norms["Vd10"] / v_inf, np.nan)
        ratio50 = np.where(v_inf > 0, norms["Vd50"] / v_inf, np.nan)
    out_cols = [k for k in norms if k.startswith("cOut_")]
    infused = 0.0 - sum(np.minimum(norms[k], 0.0) for k in out_cols) if out_cols else np.zeros_like(t)
    infused = infused + 0.0     # no "-0" in the table
    cols = [("time_h", t / 3600.0),
            (f"Vd10_{vol_unit}", SCALE * norms["Vd10"]),
            (f"Vd50_{vol_unit}", SCALE * norms["Vd50"]),
            (f"V_infused_{vol_unit}", SCALE * v_inf),
            ("Vd10_over_Vinfused", ratio10),
            ("Vd50_over_Vinfused", ratio50),
            (f"drug_infused_{mol_unit}", SCALE * infused),
            (f"drug_in_tissue_{mol_unit}", SCALE * norms["cMass"])]
    for k in out_cols:
        cols.append((f"drug_lost_{k[len('cOut_'):]}_{mol_unit}", SCALE * np.maximum(norms[k], 0.0)))
    cols.append(("p_catheter_Pa", norms.get("pIInfusion", np.full_like(t, np.nan))))
    cols.append(("p_catheter_peak_Pa", norms.get("pIInfusionPeak", np.full_like(t, np.nan))))
    cols.append(("u_max_mm", 1e3 * norms.get("uMax", np.zeros_like(t))))
    cols.append(("nI_max", norms.get("nIMax", np.full_like(t, np.nan))))
    return cols


def write_csv(path, cols):
    """The table as CSV, written atomically (preprocess/atomic.py)."""
    rows = [",".join(name for name, _ in cols)]
    rows += [",".join(f"{v:.6g}" for v in row) for row in zip(*[values for _, values in cols])]
    write_text(path, "\n".join(rows) + "\n")


def plot(path, cols, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    data = dict(cols)
    t = data["time_h"]
    vol = [k for k in data if k.startswith("Vd10_")][0].split("_", 1)[1]
    mol = [k for k in data if k.startswith("drug_in_tissue_")][0].rsplit("_", 1)[1]
    fig, ax = plt.subplots(2, 2, figsize=(10, 7))
    ax[0, 0].plot(t, data[f"Vd10_{vol}"], "o-", label="V_d (c >= 10 % c0)")
    ax[0, 0].plot(t, data[f"Vd50_{vol}"], "s-", label="V_d (c >= 50 % c0)")
    ax[0, 0].plot(t, data[f"V_infused_{vol}"], "k--", label="infused volume")
    ax[0, 0].set(xlabel="time [h]", ylabel=f"volume [{vol}]", title="distribution volume")
    ax[0, 0].legend()
    ax[0, 1].plot(t, data["Vd10_over_Vinfused"], "o-", label="V_d10 / V_infused")
    ax[0, 1].plot(t, data["Vd50_over_Vinfused"], "s-", label="V_d50 / V_infused")
    ax[0, 1].set(xlabel="time [h]", ylabel="ratio [-]", title="volume ratio")
    ax[0, 1].legend()
    ax[1, 0].plot(t, data[f"drug_infused_{mol}"], "k--", label="infused")
    ax[1, 0].plot(t, data[f"drug_in_tissue_{mol}"], "o-", label="in the tissue")
    for k in data:
        if k.startswith("drug_lost_"):
            ax[1, 0].plot(t, data[k], label="lost through " + k[len("drug_lost_"):-len(mol) - 1])
    ax[1, 0].set(xlabel="time [h]", ylabel=f"drug [{mol}]", title="drug mass")
    ax[1, 0].legend()
    ax[1, 1].plot(t, data["p_catheter_Pa"], "o-", color="C3", label="pI at the catheter")
    ax[1, 1].set(xlabel="time [h]", ylabel="pressure [Pa]", title="infusion pressure and deformation")
    twin = ax[1, 1].twinx()
    twin.plot(t, data["u_max_mm"], "s--", color="C0", label="max |u|")
    twin.set_ylabel("max |u| [mm]")
    ax[1, 1].legend(loc="upper left"); twin.legend(loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", help="output folder of a run (with norms.tsv and summary.txt)")
    parser.add_argument("out_csv", help="CSV file to write")
    parser.add_argument("--plot", help="PNG file to write (default: none)")
    args = parser.parse_args(argv)
    try:
        dim = dimension_of(args.run_dir)
        cols = clinical_table(read_table(os.path.join(args.run_dir, "norms.tsv")), dim)
        write_csv(args.out_csv, cols)
        if args.plot:
            plot(args.plot, cols, f"clinical summary: {os.path.basename(os.path.normpath(args.run_dir))}")
    except (ResultError, KeyError, OSError) as exc:
        print(f"error: {args.run_dir}: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
