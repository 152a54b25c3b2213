"""The joint calibration before and after the quadratic pressure root (issue 23), row by row.

Reads docs/joint_calibration/results_two_point_root.csv (the two-point root) and
results.csv (the rows rerun with the quadratic root) and writes compare.md: for each
rerun row the calibration's final n_sim/n_t and the NPT check of the calibrated model,
before and after, and their difference in combined standard errors.

    python benchmarks/joint_calibration_compare.py --dir docs/joint_calibration
"""

from __future__ import annotations

import csv
import json
import math

from openmm_kernelbd.scripting import script_parser
from pathlib import Path


def read(path):
    rows = {}
    with open(path) as handle:
        for row in csv.DictReader(handle):
            rows[row["run"]] = {k: (json.loads(v) if v.startswith("[") else v) for k, v in row.items()}
    return rows


def gap(row):
    (a, da), (b, db) = row["density"], row["npt_density"]
    return (a - b) / math.hypot(da, db)


def fmt(pair, digits=4):
    return f"{pair[0]:.{digits}f} ± {pair[1]:.{digits}f}"


def main(argv=None):
    parser = script_parser(__doc__, quick=None)
    parser.add_argument("--dir", type=Path, default=Path("docs/joint_calibration"))
    args = parser.parse_args(argv)
    before, after = read(args.dir / "results_two_point_root.csv"), read(args.dir / "results.csv")
    lines = ["# Joint calibration: two-point root (before) against the quadratic root (after), issue 23", "",
             "Command: `python benchmarks/joint_calibration_compare.py --dir docs/joint_calibration`; the runs' own commands and machine "
             "are in results.md and results_two_point_root.md.", "",
             "n/n_t final: the calibration's last NVT measurement; NPT: the NPT run of the calibrated model; gap: (final - NPT) in combined "
             "standard errors. kappa/kappa_t final: before, at the centre of the slope runs; after, at the quadratic's root.", "",
             "| run | converged before | converged after | Cw before | Cw after | n/n_t final before | NPT before | gap before | "
             "n/n_t final after | NPT after | gap after | kappa/kappa_t before | kappa/kappa_t after |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for run, new in after.items():
        old = before.get(run)
        if old is None:
            continue
        lines.append(f"| {run} | {old['converged']} | {new['converged']} | {float(old['cw']):.4f} | {float(new['cw']):.4f} | "
                     f"{fmt(old['density'])} | {fmt(old['npt_density'])} | {gap(old):+.1f} | {fmt(new['density'])} | "
                     f"{fmt(new['npt_density'])} | {gap(new):+.1f} | {fmt(old['kappa'], 3)} | {fmt(new['kappa'], 3)} |")
    not_rerun = [run for run in before if run not in after]
    lines += ["", "Not rerun (their two routes agreed within about 1.5 errors, or time ran out): " + (", ".join(not_rerun) or "none") + "."]
    (args.dir / "compare.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
