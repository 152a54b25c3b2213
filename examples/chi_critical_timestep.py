"""The chi term's effect on the critical Euler step: the linear-stability estimate against measured onsets.

Table 1's HDPE melt (Helfand, Nm = 32, kt_rm = 1, so kt_r = 1/32; Nc = 32,
NVT at the reference density) of unbonded particles, half A and half B at
random, for several chi. For each, ``critical_step.measure_critical_timestep`` bisects
the step at which the stability guard fires (from a lattice, the chi force
built in by ``create_simulation(species=...)``), and
``stability.critical_timestep`` gives the estimate, whose chi part bounds
the coupled density/composition stiffness by ``k^2 |c| n |w^(k)|/2``
(``stability`` module docstring). The chi part's ratio to the EoS's is
``chi kt_r/2``, so for this melt chi of order 1 (the blend scene) moves the
bound by a few percent and only chi of tens moves it visibly; such chi are
used here as a test of the bound, not as a blend anyone would simulate.

    nice -n 19 python examples/chi_critical_timestep.py --out docs/blend      # committed results
    python examples/chi_critical_timestep.py --quick --out /tmp/chi_dt        # smoke run
"""

from __future__ import annotations

import sys
import time

import numpy as np
import openmm.unit as unit

from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.workflows.critical_step import measure_critical_timestep
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.scripting import script_parser, write_csv

FULL = dict(chis=(0.0, 16.0, 32.0, 64.0), n_particles=500, n_steps=1000, iterations=5)
QUICK = dict(chis=(0.0, 64.0), n_particles=300, n_steps=300, iterations=1)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    parser = script_parser(__doc__, out="docs/blend")
    args = parser.parse_args(argv)
    settings = QUICK if args.quick else FULL
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    rows = []
    species = np.random.default_rng(1).permutation(np.arange(settings["n_particles"]) % 2)
    base = None
    scene = hdpe_melt(32, 1.0)
    for chi in settings["chis"]:
        model = KernelBDModel(scene.fluid, n_neighbors=32, chi=chi)
        estimate, (stable, unstable) = measure_critical_timestep(
            model, scene.friction, settings["n_particles"], n_steps=settings["n_steps"], low=0.5, high=3.0,
            iterations=settings["iterations"], species=species)
        estimate = estimate.value_in_unit(unit.picosecond)
        base = estimate if base is None else base
        rows.append({"chi": chi, "estimate_ps": estimate, "estimate_over_chi0": estimate / base,
                     "stable_ps": stable.value_in_unit(unit.picosecond), "unstable_ps": unstable.value_in_unit(unit.picosecond)})
    zero = 0.5 * (rows[0]["stable_ps"] + rows[0]["unstable_ps"])
    for row in rows:
        row["measured_over_chi0"] = 0.5 * (row["stable_ps"] + row["unstable_ps"]) / zero
        row["measured_over_estimate"] = 0.5 * (row["stable_ps"] + row["unstable_ps"]) / row["estimate_ps"]
    write_csv(args.out / "chi_stability.csv", rows)
    lines = [
        "# Critical Euler step with the chi term: estimate against measured onset",
        "",
        f"Made by `python examples/chi_critical_timestep.py {' '.join(argv)}` ({time.perf_counter() - started:.0f} s, 1 thread) on {describe_machine()}.",
        "",
        f"HDPE (Table 1, Nm = 32, kt_r = 1/32), Nc = 32, NVT at nr, {settings['n_particles']} unbonded particles, half A and half B at random, "
        f"lattice start, the guard over {settings['n_steps']} steps, {settings['iterations']} bisections between 0.5 and 3 x the estimate.",
        "",
        "| chi | estimate [ps] | estimate / chi=0 | stable [ps] | unstable [ps] | measured / chi=0 | measured / estimate |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['chi']:g} | {r['estimate_ps']:.4g} | {r['estimate_over_chi0']:.3f} | {r['stable_ps']:.4g} | {r['unstable_ps']:.4g} | "
                     f"{r['measured_over_chi0']:.3f} | {r['measured_over_estimate']:.3f} |")
    (args.out / "chi_stability.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return rows


if __name__ == "__main__":
    main()
