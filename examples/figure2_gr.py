"""The paper's Figure 2: g(r) of water W1t, W10t and W100t, with Cw = 1 and with the calibrated Cw.

Nc = 256 (rc = 12.2, 26.3 and 56.8 Angstrom), NPT at 277 K and 1 atm, Euler at
0.1 of the estimated critical step. For each system two runs: the plain kernel
(Cw = 1) and the calibrated Cw of docs/water/table2.csv (``water_table2.py``).
From each run, g(r) against r/rc over the second half of its frames, and the
mean-field estimate of Cw the paper's Figure 2 caption quotes in parentheses.

The paper's eq 28 was lost from its text. Its wording ("applying eqs 25 and 27
to eq 23 and solving for Cw") reads as: the renormalised mean kernel density,
``Cw (w(0) + n_sim int g(r) w(r) 4 pi r^2 dr)`` (eq 23 with eq 27), equals the
density ``n_sim`` (eq 25), so

    Cw_28 = n_sim / (w(0) + n_sim int g(r) w(r) 4 pi r^2 dr)

from a run at Cw = 1. That reading is used here and stated as a reading, not as
the paper's equation. The integral is computed two ways: from the measured g(r)
(up to rc), and directly as the run's mean kernel density (the reporter's
``mean_kernel_density_nm3`` at Cw = 1 is exactly ``w(0) + n int g w``); they must
agree. Beside it: the one-shot estimate of eq 38, ``n_sim(Cw = 1)/n_eos``, and
the calibrated Cw.

    python examples/figure2_gr.py --out docs/figure2              # committed results
    python examples/figure2_gr.py --quick --out /tmp/figure2      # smoke run (seconds)
"""

from __future__ import annotations

import csv
import math
import sys
import time
from pathlib import Path

import mdtraj
import numpy as np
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel, analysis, scenes
from openmm_kernelbd.workflows.measure import measure_run, read_state
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import command_line, script_parser

HERE = Path(__file__).resolve().parent
CALIBRATED = HERE.parent / "docs" / "water" / "table2.csv"
PAPER_CAPTION = {"W1t": (0.984, 0.982), "W10t": (0.994, 0.993), "W100t": (0.998, 0.997)}  # fitted (eq 28)
FULL = dict(systems=("W1t", "W10t", "W100t"), nc=256, particles=3000, steps=6000, frames=50, bins=60)
QUICK = dict(systems=("W1t",), nc=64, particles=500, steps=600, frames=10, bins=20)


def calibrated_cw() -> dict[str, float]:
    with open(CALIBRATED) as handle:
        return {row["system"]: float(row["cw"]) for row in csv.DictReader(handle)}


def run_point(name, cw, settings, out, seed, progress):
    scene = scenes.water(name)
    model = KernelBDModel(scene.fluid, n_neighbors=settings["nc"], cw=cw)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction, pressure=scene.pressure)
    dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe), friction=scene.friction,
                                pressure=scene.pressure, barostat_interval=10)
    folder = out / "runs" / f"{name}_cw{cw:.4f}"
    measurement = measure_run(model, dynamics, settings["particles"], settings["steps"], folder,
                              report_interval=settings["frames"], frame_interval=settings["frames"],
                              seed=seed, progress=progress, plot=False)
    frames = mdtraj.load(str(folder / "trajectory.dcd"), top=str(folder / "topology.pdb"))
    frames = frames[frames.n_frames // 2:]
    r_max = min(1.6 * model.rc, 0.5 * float(frames.unitcell_lengths.min()) * 0.999)
    r, g = analysis.radial_distribution(frames, r_max, settings["bins"])
    state = read_state(folder / "state.csv")
    second_half = slice(len(state["step"]) // 2, None)
    n_sim = settings["particles"] / float(np.mean(state["volume_nm3"][second_half]))
    mean_kernel = float(np.mean(state["mean_kernel_density_nm3"][second_half])) / cw  # w(0) + n int g w
    inside = r < model.rc
    width = r[1] - r[0]
    integral = n_sim * float(np.sum(g[inside] * model.kernel.value(r[inside], model.rc) * 4 * math.pi * r[inside] ** 2) * width)
    w0 = model.kernel.self_value(model.rc)
    return {
        "system": name, "nm": scene.published["nm"], "cw": cw, "rc_nm": model.rc, "n_particles": settings["particles"],
        "steps": settings["steps"], "n_sim_over_n_eos": measurement.density_ratio.value,
        "n_sim_over_n_eos_err": measurement.density_ratio.error,
        "cw28_from_gr": n_sim / (w0 + integral), "cw28_from_kernel_density": n_sim / mean_kernel,
        "r_over_rc": (r / model.rc).tolist(), "g": g.tolist(),
    }


def parse(argv):
    parser = script_parser(__doc__, out="docs/figure2", quick="W1t only, Nc = 64, 500 particles, 600 steps")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-progress", action="store_true")
    return parser.parse_args(argv)


def main(argv=None):
    args = parse(sys.argv[1:] if argv is None else argv)
    settings = QUICK if args.quick else FULL
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    cws = calibrated_cw()
    rows = []
    for name in settings["systems"]:
        for cw in (1.0, cws[name]):
            rows.append(run_point(name, cw, settings, args.out, args.seed, not args.no_progress))
    write(rows, settings, args, time.perf_counter() - started, argv)
    return rows


def write(rows, settings, args, seconds, argv):
    import matplotlib.figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    keys = [k for k in rows[0] if k not in ("r_over_rc", "g")]
    with open(args.out / "figure2.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, keys)
        writer.writeheader()
        writer.writerows({k: row[k] for k in keys} for row in rows)
    with open(args.out / "gr.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["system", "cw", "r_over_rc", "g"])
        for row in rows:
            for x, g in zip(row["r_over_rc"], row["g"]):
                writer.writerow([row["system"], f"{row['cw']:.4f}", f"{x:.4f}", f"{g:.5f}"])
    figure = matplotlib.figure.Figure(figsize=(6.5, 4.5))
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    styles = {"W1t": "-", "W10t": "--", "W100t": ":"}
    for row in rows:
        plain = row["cw"] == 1.0
        axes.plot(row["r_over_rc"], row["g"], styles[row["system"]], color="k" if plain else None, lw=0.8 if plain else 2,
                  label=f"{row['system']}, Cw = {row['cw']:.4f}")
    axes.axhline(1.0, color="grey", ls="--", lw=0.8)
    axes.set_xlabel("r / rc")
    axes.set_ylabel("g(r)")
    axes.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(args.out / "figure2.png", dpi=120)

    command = command_line(__file__, argv)
    lines = [
        "# Figure 2: g(r) of water W1t, W10t, W100t with Cw = 1 and calibrated Cw",
        "",
        f"Command: `{command}` ({seconds:.0f} s)  ",
        f"Machine: {describe_machine()}. N = {settings['particles']}, Nc = {settings['nc']}, NPT 277 K, 1 atm, Euler at "
        f"0.1 dt_crit (estimate), {settings['steps']} steps per run, g(r) and densities over the second half. "
        "Calibrated Cw from docs/water/table2.csv. Cw_28: the mean-field estimate n_sim/(w(0) + n_sim int g w dV) "
        "from the Cw = 1 run (this project's reading of the paper's lost eq 28, see the script's docstring), "
        "by two routes: the measured g(r) up to rc, and the run's mean kernel density.",
        "",
        "| system | Nm | rc [nm] | Cw of the run | n_sim/n_eos | Cw_28 from g(r) | Cw_28 from kernel density | "
        "one-shot Cw (eq 38) | calibrated Cw | paper: fitted (eq 28) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        if row["cw"] != 1.0:
            continue
        calibrated = next(r["cw"] for r in rows if r["system"] == row["system"] and r["cw"] != 1.0)
        paper = PAPER_CAPTION.get(row["system"], (math.nan, math.nan))
        lines.append(
            f"| {row['system']} | {row['nm']} | {row['rc_nm']:.3f} | 1 | {row['n_sim_over_n_eos']:.4f} ± {row['n_sim_over_n_eos_err']:.4f} | "
            f"{row['cw28_from_gr']:.4f} | {row['cw28_from_kernel_density']:.4f} | {row['n_sim_over_n_eos']:.4f} | "
            f"{calibrated:.4f} | {paper[0]} ({paper[1]}) |"
        )
    lines += ["", "Runs with the calibrated Cw:", "", "| system | Cw | n_sim/n_eos |", "|---|---|---|"]
    lines += [f"| {r['system']} | {r['cw']:.4f} | {r['n_sim_over_n_eos']:.4f} ± {r['n_sim_over_n_eos_err']:.4f} |" for r in rows if r["cw"] != 1.0]
    deviation = []
    for name in settings["systems"]:
        pair = [r for r in rows if r["system"] == name]
        if len(pair) == 2:
            deviation.append(f"{name}: {max(abs(a - b) for a, b in zip(pair[0]['g'], pair[1]['g'])):.3f}")
    lines += ["", "Largest |g(Cw) - g(Cw = 1)| over the bins: " + ", ".join(deviation) + ".", ""]
    (args.out / "figure2.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
