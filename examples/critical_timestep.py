"""Critical time step of the explicit Euler scheme: predicted against measured.

Over a grid of kernel ranges Nc, reduced compressibilities (through the
per-monomer kt_rm of the HDPE melt) and coarse-graining degrees Nm, the
blow-up step is found by bisection with the stability guard (NVT, from a
lattice, ``n_steps`` per trial) and compared with the linear-stability
estimate ``dt_crit = 0.468 zeta~ kt_r rc~^2`` (MODEL.md section 5). A power
law ``measured/estimate = a Nc^b`` is fitted to say how far the estimate is off.

    python examples/critical_timestep.py --out docs/critical_timestep          # committed results
    python examples/critical_timestep.py --quick --out /tmp/critical_timestep  # smoke run
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import openmm.unit as unit  # noqa: E402

from openmm_kernelbd import KernelBDModel  # noqa: E402
from openmm_kernelbd.kernels import cutoff_from_neighbors  # noqa: E402
from openmm_kernelbd.provenance import describe_machine  # noqa: E402
from openmm_kernelbd.scan import run_scan  # noqa: E402
from openmm_kernelbd.scenes import hdpe_melt  # noqa: E402
from openmm_kernelbd.stability import measure_critical_timestep  # noqa: E402

#: Particles per trial: at least this many, and enough for a box of 2.6 rc.
MIN_PARTICLES = 400


def particles_for(nc: float) -> int:
    rc_reduced = cutoff_from_neighbors(nc, 1.0)
    return max(MIN_PARTICLES, math.ceil((2.6 * rc_reduced) ** 3))


def measure_point(point: dict) -> dict:
    """One grid point (picklable, for the scan's worker processes)."""
    scene = hdpe_melt(point["nm"], point["kt_rm"])
    model = KernelBDModel(scene.fluid, n_neighbors=point["nc"])
    started = time.perf_counter()
    estimate, (stable, unstable) = measure_critical_timestep(
        model, scene.friction, particles_for(point["nc"]), n_steps=point["steps"],
        low=point["low"], high=point["high"], iterations=point["iterations"], platform=point["platform"],
        integrator=point.get("integrator", "euler"),
    )
    ps = unit.picosecond
    return {"kt_r": scene.fluid.reduced_compressibility, "estimate_ps": estimate.value_in_unit(ps),
            "stable_ps": stable.value_in_unit(ps), "unstable_ps": unstable.value_in_unit(ps),
            "ratio": 0.5 * (stable + unstable) / estimate, "wall_s": time.perf_counter() - started}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--nc", type=float, nargs="+", default=[32, 64, 128, 256])
    parser.add_argument("--kt-rm", type=float, nargs="+", default=[1.0, 0.1])
    parser.add_argument("--nm", type=int, nargs="+", default=[32, 128])
    parser.add_argument("--steps", type=int, default=1000, help="steps per bisection trial")
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--low", type=float, default=0.5, help="bracket, multiples of the estimate")
    parser.add_argument("--high", type=float, default=3.0)
    parser.add_argument("--platform", default="CPU")
    parser.add_argument("--integrator", default="euler", help="euler or leimkuhler-matthews (the estimate is Euler's)")
    parser.add_argument("--workers", type=int, default=1, help="local worker processes (timings are not the point here)")
    parser.add_argument("--out", type=Path, default=Path("docs/critical_timestep"))
    parser.add_argument("--quick", action="store_true", help="Nc = 32 only, one kt_rm and Nm, 300 steps, 2 iterations")
    args = parser.parse_args(argv)
    argv_text = " ".join(list(argv) if argv is not None else sys.argv[1:])
    if args.quick:
        args.nc, args.kt_rm, args.nm, args.steps, args.iterations = [32], [1.0], [32], 300, 2
    args.out.mkdir(parents=True, exist_ok=True)
    points = [{"nc": nc, "kt_rm": kt, "nm": nm, "steps": args.steps, "iterations": args.iterations,
               "low": args.low, "high": args.high, "platform": args.platform}
              for nm in args.nm for kt in args.kt_rm for nc in args.nc]
    if args.integrator != "euler":  # Euler points keep the keys of the committed scan, so it resumes
        points = [{**p, "integrator": args.integrator} for p in points]
    with ProcessPoolExecutor(max_workers=args.workers) as executor:
        records = run_scan(measure_point, points, args.out / "scan.jsonl", executor=executor)
    rows = [{**record["point"], **record["result"]} for record in records if "result" in record]

    with open(args.out / "critical_timestep.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    nc = np.array([r["nc"] for r in rows])
    ratio = np.array([r["ratio"] for r in rows])
    fit = np.polyfit(np.log(nc), np.log(ratio), 1) if len(set(nc)) > 1 else (0.0, math.log(ratio.mean()))
    lines = ["# Critical time step: linear-stability estimate against measured blow-up", "",
             f"Command: `python examples/critical_timestep.py {argv_text}`  ",
             f"Machine: {describe_machine()}; platform {args.platform}. Integrator {args.integrator}. "
             "NVT from a lattice, HDPE melt (Table 1 parameters), "
             f"blow-up = the stability guard fires within {args.steps} steps; bisection with {args.iterations} halvings "
             f"of [{args.low}, {args.high}] x estimate.", "",
             "| Nm | kt_rm | kt_r | Nc | estimate [ps] | measured [ps] (stable-unstable) | measured/estimate |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['nm']} | {r['kt_rm']:g} | {r['kt_r']:.4g} | {r['nc']:g} | {r['estimate_ps']:.4g} "
                     f"| {r['stable_ps']:.4g}-{r['unstable_ps']:.4g} | {r['ratio']:.3f} |")
    lines += ["", f"Fit: measured/estimate = {math.exp(fit[1]):.3f} Nc^{fit[0]:.3f} "
              f"(spread of the ratio over the grid: {ratio.min():.3f}-{ratio.max():.3f})."]
    (args.out / "critical_timestep.md").write_text("\n".join(lines) + "\n")

    figure, axis = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for nm in args.nm:
        for kt in args.kt_rm:
            sel = [r for r in rows if r["nm"] == nm and r["kt_rm"] == kt]
            axis.errorbar([r["nc"] for r in sel], [r["ratio"] for r in sel],
                          yerr=[0.5 * (r["unstable_ps"] - r["stable_ps"]) / r["estimate_ps"] for r in sel],
                          marker="o", capsize=3, label=f"Nm = {nm}, kt_rm = {kt:g}")
    axis.axhline(1.0, color="k", ls="--", lw=1)
    axis.set_xscale("log", base=2)
    axis.set_xlabel("Nc")
    axis.set_ylabel(r"measured $\Delta t_{crit}$ / linear-stability estimate")
    axis.legend(fontsize=8)
    figure.savefig(args.out / "critical_timestep.png", dpi=110)
    plt.close(figure)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
