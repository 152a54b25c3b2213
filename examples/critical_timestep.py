"""Critical time step: the onset detector's bracket, checked against long reference runs.

For each grid point (HDPE melt of Table 1 at Nm, kt_rm, Nc; Euler or
Leimkuhler-Matthews; NVT or NPT at 1 atm; with or without the square-gradient
term at a fraction of kappa* = rc^2/(kappa_r nr^2)):

1. the detector's bracket: ``measure_critical_timestep`` bisects, to a 2 %
   bracket, the step at which ``StabilityGuard`` fires within 2000 steps from
   a lattice (``blows_up``); ``stable`` and ``unstable`` are its bounds;
2. the reference, independent of the guard's window and statistics: runs of
   ``--reference-steps`` steps, in which the structure factor of the kernel's
   stiff band, averaged over the second half, is compared with the ideal gas
   (onset: above ``REFERENCE_S``, or NaN). They are made at ``unstable/1.1``
   and ``stable/0.8``: reference-stable at the first and reference-unstable at
   the second puts the true onset in [unstable/1.1, stable/0.8], which is
   what "fires at 1.1x the onset, never at 0.8x" requires. Each run also
   records the other candidate signals (energy, kernel-density spread, lag-1
   amplification, NPT density) for the comparison in signals.md.

    nice -n 19 python examples/critical_timestep.py --out docs/critical_timestep   # committed results
    python examples/critical_timestep.py --quick --out /tmp/critical_timestep      # smoke run (~1 min)
"""

from __future__ import annotations

import csv
import math
import time
import warnings

import numpy as np
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel, units
from openmm_kernelbd.stability.bias import predicted_onset
from openmm_kernelbd.box import state_edges
from openmm_kernelbd.workflows.critical_step import measure_critical_timestep
from openmm_kernelbd.density import kernel_densities
from openmm_kernelbd.stability.guard import SimulationBlowUp, StabilityGuard
from openmm_kernelbd.kernels import cutoff_from_neighbors
from openmm_kernelbd.stability.onset import amplification, band_power, band_wavevectors, density_modes
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.running.runner import run
from openmm_kernelbd.workflows.scan import process_pool, run_scan
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import TimestepWarning, critical_timestep
from openmm_kernelbd.scripting import arguments_text, script_parser

#: Particles per trial: at least this many, and enough for a box of 2.6 rc.
MIN_PARTICLES = 1000
#: The reference calls a run unstable when the stiff band's structure factor,
#: averaged over the run's second half, exceeds the ideal gas's by 10 %: a mode
#: with positive stiffness is below 1 at every stable step (onset.py), and the
#: 10 % keeps a soft fluid whose modes sit at 1.00 +- 0.02 (diffusion erasing
#: them every step) from counting.
REFERENCE_S = 1.1
#: Atmospheric pressure, the NPT points' pressure (Table 1).
ATMOSPHERE = 1.01325 * unit.bar
PLATFORM_PROPERTIES = {"Threads": "1"}

#: The committed grid: (Nm, kt_rm, Nc, integrator, NPT, kappa_SG/kappa*).
GRID = [
    (16, 0.1, 32, "euler", False, 0.0), (32, 1.0, 64, "euler", False, 0.0), (128, 1.0, 256, "euler", False, 0.0),
    (512, 0.1, 256, "euler", False, 0.0), (512, 10.0, 128, "euler", False, 0.0), (16, 1.0, 128, "euler", False, 0.0),
    (128, 10.0, 32, "euler", False, 0.0), (16, 10.0, 64, "euler", False, 0.0),
    (32, 1.0, 64, "leimkuhler-matthews", False, 0.0), (512, 0.1, 128, "leimkuhler-matthews", False, 0.0),
    (16, 10.0, 32, "leimkuhler-matthews", False, 0.0),
    (32, 1.0, 64, "euler", True, 0.0), (128, 0.1, 128, "euler", True, 0.0), (128, 1.0, 64, "leimkuhler-matthews", True, 0.0),
    (32, 1.0, 64, "euler", False, 0.1), (32, 1.0, 64, "euler", False, 0.3), (32, 1.0, 64, "leimkuhler-matthews", False, 0.3),
]


def particles_for(nc: float) -> int:
    return max(MIN_PARTICLES, math.ceil((2.6 * cutoff_from_neighbors(nc, 1.0)) ** 3))


def build(point):
    scene = hdpe_melt(point["nm"], point["kt_rm"])
    plain = KernelBDModel(scene.fluid, n_neighbors=point["nc"])
    kappa = None
    if point["sg"] > 0:
        fluid = scene.fluid
        kappa_star = plain.rc**2 / (fluid.eos.reference_compressibility(fluid.kelvin) * fluid.reference_number_density**2)
        kappa = point["sg"] * kappa_star * unit.kilojoule_per_mole * unit.nanometer**5
    model = KernelBDModel(scene.fluid, n_neighbors=point["nc"], square_gradient=kappa)
    pressure = ATMOSPHERE if point["npt"] else None
    return scene, model, pressure


def reference_run(model, dynamics, n_particles: int, n_steps: int, seed: int = 2) -> dict:
    """One long run from a lattice (no guard): the stiff band's S over the second half and the other signals."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimestepWarning)
        simulation = model.create_simulation(n_particles, dynamics, seed=seed, platform_properties=PLATFORM_PROPERTIES)
    every, triple_every = 20, 100
    power, modes, energy, spread, volume, cross = [], [], [], [], [], []
    nan = False
    for step in range(every, n_steps + 1, every):
        try:
            simulation.step(every - (2 if step % triple_every == 0 else 0))
            states = [simulation.context.getState(getPositions=True, getEnergy=True, enforcePeriodicBox=False)]
            if step % triple_every == 0:
                for _ in range(2):
                    simulation.step(1)
                    states.append(simulation.context.getState(getPositions=True, getEnergy=True, enforcePeriodicBox=False))
        except Exception:  # an OpenMM NaN error: the run is gone
            nan = True
            break
        x = states[-1].getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        e = states[-1].getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole)
        if not (np.all(np.isfinite(x)) and math.isfinite(e)):
            nan = True
            break
        if step <= n_steps // 2:
            continue
        box = state_edges(states[-1])
        p, m = band_power(x, box, model.kernel, model.rc)
        power.append(p)
        modes.append(m)
        volume.append(float(np.prod(box)))
        if len(states) == 3:
            energy.append(e / n_particles / model.fluid.kT)
            n = kernel_densities(x, box, model.kernel, model.rc, model.cw)
            spread.append(float(np.std(n) / np.mean(n)))
            stiff = np.concatenate(band_wavevectors(box, model.kernel, model.rc))
            cross.append(amplification([density_modes(s.getPositions(asNumpy=True).value_in_unit(unit.nanometer), state_edges(s), stiff)
                                        for s in states]))
    if nan:
        return {"nan": True, "unstable": True}
    s_bins = np.sum(power, axis=0) / np.sum(modes, axis=0)
    result = {"nan": False, "S_max_bin": float(s_bins.max()), "S_bins": s_bins.tolist(), "energy_kT": float(np.mean(energy)),
              "density_spread": float(np.mean(spread)), "amplification": float(np.mean(cross)),
              "unstable": bool(s_bins.max() > REFERENCE_S)}
    if dynamics.pressure is not None:
        n_eos = model.fluid.equilibrium_number_density(units.pressure(dynamics.pressure))
        result["density_over_eos"] = float(n_particles / np.mean(volume) / n_eos)
    return result


def measure_point(point: dict) -> dict:
    """One grid point (picklable, for the scan's worker process)."""
    scene, model, pressure = build(point)
    n_particles = particles_for(point["nc"])
    started = time.perf_counter()
    common = dict(n_steps=point["steps"], width=point["width"], integrator=point["integrator"], pressure=pressure,
                  platform_properties=PLATFORM_PROPERTIES)
    estimate, onset = None, None
    for high in (1.6, 3.0):
        try:
            estimate, (stable, unstable) = measure_critical_timestep(model, scene.friction, n_particles, low=0.5, high=high, **common)
            onset = (stable / estimate, unstable / estimate)
            break
        except ValueError as error:
            if "still stable" not in str(error):
                raise
    if estimate is None:
        estimate = critical_timestep(model, BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction, pressure=pressure))
    ps = estimate.value_in_unit(unit.picosecond)

    def reference(fraction):
        dynamics = BrownianDynamics(timestep=fraction * estimate, friction=scene.friction, integrator=point["integrator"], pressure=pressure)
        return {"fraction": fraction, **reference_run(model, dynamics, n_particles, point["reference_steps"])}

    if onset is None:  # no onset up to 3x: the reference must agree there
        below, above = reference(3.0), None
        separated = not below["unstable"]
    else:
        below, above = reference(onset[1] / 1.1), reference(onset[0] / 0.8)
        separated = (not below["unstable"]) and above["unstable"]
    return {"kt_r": scene.fluid.reduced_compressibility, "n_particles": n_particles, "estimate_ps": ps,
            "stable": None if onset is None else onset[0], "unstable": None if onset is None else onset[1],
            "reference_below": below, "reference_above": above, "separated": separated,
            "wall_s": time.perf_counter() - started}


def table1_point(point: dict) -> dict:
    """A Table 1 cell (N = 2000) at ``fraction`` x the estimate: does the guard fire within ``steps``, and when."""
    scene, model, _ = build({**point, "sg": 0.0, "npt": False})
    estimate = critical_timestep(model, BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction))
    dynamics = BrownianDynamics(timestep=point["fraction"] * estimate, friction=scene.friction)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimestepWarning)
        simulation = model.create_simulation(point["n_particles"], dynamics, platform_properties=PLATFORM_PROPERTIES)
    try:
        run(simulation, point["steps"], StabilityGuard(model, dynamics, interval=50), progress=False)
    except SimulationBlowUp as error:
        return {"kt_r": scene.fluid.reduced_compressibility, "fired_at": simulation.currentStep, "cause": str(error).split(". Time step")[0]}
    return {"kt_r": scene.fluid.reduced_compressibility, "fired_at": None, "cause": None}


def table1(args, argv_text) -> None:
    points = [{"nm": nm, "kt_rm": kt, "nc": nc, "fraction": 1.2, "n_particles": 2000, "steps": 2000}
              for nm in (32, 128, 512) for kt in (0.1, 1.0, 10.0) for nc in (32, 64, 128)]
    if args.quick:
        points = points[:1]
    with process_pool(max_workers=1) as executor:
        records = run_scan(table1_point, points, args.out / "table1_scan.jsonl", executor=executor)
    lines = ["# Table 1 cells at 1.2x the linear-stability estimate: does the guard fire within 2000 steps?", "",
             f"Command: `nice -n 19 python examples/critical_timestep.py {argv_text}`  ",
             f"Machine: {describe_machine()}; platform CPU, numba backend, 1 thread. NVT, N = 2000 from a lattice, "
             "`StabilityGuard(interval=50)`.", "",
             "| Nm | kt_rm | kt_r | Nc | fired at step | cause |", "|---|---|---|---|---|---|"]
    for record in records:
        p, r = record["point"], record.get("result", {})
        fired = r.get("fired_at")
        lines.append(f"| {p['nm']} | {p['kt_rm']:g} | {r.get('kt_r', float('nan')):.3g} | {p['nc']} | "
                     f"{fired if fired is not None else 'silent'} | {r.get('cause') or record.get('error', '-')} |")
    (args.out / "table1.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


FAR_FRACTIONS = (2.0, 3.0, 5.0, 10.0)


def far_point(point: dict) -> dict:
    """One grid point's guard (as now) at the committed bracket's bounds and far past the onset."""
    scene, model, pressure = build(point)
    estimate = critical_timestep(model, BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction, pressure=pressure))
    outcome = {}
    for name, fraction in [("stable", point["stable"]), ("unstable", point["unstable"])] + [(f"{f:g}x", f) for f in FAR_FRACTIONS]:
        if fraction is None:
            continue
        dynamics = BrownianDynamics(timestep=fraction * estimate, friction=scene.friction, integrator=point["integrator"], pressure=pressure)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TimestepWarning)
            simulation = model.create_simulation(particles_for(point["nc"]), dynamics, platform_properties=PLATFORM_PROPERTIES)
        try:
            run(simulation, point["steps"], StabilityGuard(model, dynamics, interval=50), progress=False)
            outcome[name] = None
        except SimulationBlowUp as error:
            outcome[name] = {"step": simulation.currentStep, "cause": str(error).split(": ", 1)[1].split(". Time step")[0]}
    return outcome


def far(args, argv_text) -> None:
    """The guard as it is now, on the committed grid: silent at each stable bound, firing at each
    unstable bound and at 2-10x the estimate (or silent throughout where there is no onset)."""
    import json

    grid = [{**r["point"], "stable": r["result"]["stable"], "unstable": r["result"]["unstable"]}
            for r in map(json.loads, (args.out / "scan.jsonl").read_text().splitlines()) if "result" in r]
    if args.quick:
        grid = grid[:1]
    with process_pool(max_workers=1) as executor:
        records = run_scan(far_point, grid, args.out / "far_scan.jsonl", executor=executor)
    names = ["stable", "unstable"] + [f"{f:g}x" for f in FAR_FRACTIONS]
    lines = ["# The guard far past the onset, and at the committed brackets", "",
             f"Command: `nice -n 19 python examples/critical_timestep.py {argv_text}`  ",
             f"Machine: {describe_machine()}; platform CPU, numba backend, 1 thread. Each cell: one run of "
             "2000 steps from a lattice with `StabilityGuard(interval=50)` as it is now (the structure test "
             "and the drift test), at the bracket bounds of critical_timestep.md and at 2-10 x the estimate: "
             "the step it fired at and which test, or 'silent'. S = the structure test, drift = the drift test.", "",
             "| Nm | kt_rm | Nc | scheme | " + " | ".join(names) + " |", "|---|---|---|---|" + "---|" * len(names)]
    for record in records:
        p, r = record["point"], record.get("result", {})

        def cell(name):
            if name not in r:
                return "-"
            if r[name] is None:
                return "silent"
            return f"{r[name]['step']} ({'drift' if 'grow by' in r[name]['cause'] else 'S' if 'overshoot' in r[name]['cause'] else r[name]['cause'][:30]})"

        lines.append(f"| {p['nm']} | {p['kt_rm']:g} | {p['nc']:g} | {label(p)} | " + " | ".join(cell(n) for n in names) + " |")
    (args.out / "far.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def label(point) -> str:
    return (f"{'LM' if point['integrator'] != 'euler' else 'Euler'} {'NPT' if point['npt'] else 'NVT'}"
            + (f" SG {point['sg']:g}k*" if point["sg"] > 0 else ""))


def main(argv=None) -> None:
    parser = script_parser(__doc__, out="docs/critical_timestep", quick="one grid point, 600 steps, a 10 %% bracket")
    parser.add_argument("--steps", type=int, default=2000, help="steps per detector trial")
    parser.add_argument("--reference-steps", type=int, default=4000)
    parser.add_argument("--width", type=float, default=0.02, help="relative width of the detector's bracket")
    parser.add_argument("--table1", action="store_true", help="instead: every Table 1 cell at 1.2x the estimate (table1.md)")
    parser.add_argument("--far", action="store_true", help="instead: the guard at the committed brackets and at 2-10x (far.md)")
    args = parser.parse_args(argv)
    argv_text = arguments_text(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.table1:
        table1(args, argv_text)
        return
    if args.far:
        far(args, argv_text)
        return
    grid = GRID
    if args.quick:
        grid, args.steps, args.reference_steps, args.width = [(32, 1.0, 32, "euler", False, 0.0)], 600, 1200, 0.1
    points = [{"nm": nm, "kt_rm": kt, "nc": nc, "integrator": integrator, "npt": npt, "sg": sg, "steps": args.steps,
               "reference_steps": args.reference_steps, "width": args.width} for nm, kt, nc, integrator, npt, sg in grid]
    args.out.mkdir(parents=True, exist_ok=True)
    with process_pool(max_workers=1) as executor:
        records = run_scan(measure_point, points, args.out / "scan.jsonl", executor=executor)
    rows = [{**record["point"], **record["result"]} for record in records if "result" in record]
    write_tables(rows, args, argv_text)


def rpa_onset(point) -> float | None:
    """The RPA mode sum's onset (``bias.predicted_onset``) over the estimate, for the point's box."""
    scene, model, pressure = build(point)
    dynamics = BrownianDynamics(timestep=point["estimate_ps"] * unit.picosecond, friction=scene.friction,
                                pressure=pressure, integrator=point["integrator"])
    onset = predicted_onset(model, dynamics, point["n_particles"])
    return None if onset is None else onset.value_in_unit(unit.picosecond) / point["estimate_ps"]


def write_tables(rows, args, argv_text) -> None:
    flat = []
    for r in rows:
        below, above = r["reference_below"], r["reference_above"] or {}
        flat.append({"nm": r["nm"], "kt_rm": r["kt_rm"], "kt_r": r["kt_r"], "nc": r["nc"], "scheme": label(r), "n_particles": r["n_particles"],
                     "estimate_ps": r["estimate_ps"], "stable_over_estimate": r["stable"], "unstable_over_estimate": r["unstable"],
                     "reference_below_fraction": below["fraction"], "reference_below_S": below.get("S_max_bin"),
                     "reference_above_fraction": above.get("fraction"), "reference_above_S": above.get("S_max_bin"),
                     "reference_above_nan": above.get("nan"), "separated": r["separated"], "rpa_onset_over_estimate": rpa_onset(r)})
    with open(args.out / "critical_timestep.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, list(flat[0]))
        writer.writeheader()
        writer.writerows(flat)

    def s(value, digits=3):
        return "-" if value is None else f"{value:.{digits}g}"

    lines = ["# Critical time step: the onset detector against long reference runs", "",
             f"Command: `nice -n 19 python examples/critical_timestep.py {argv_text}`  ",
             f"Machine: {describe_machine()}; platform CPU, numba backend, 1 thread.  ",
             f"HDPE melt (Table 1), from a lattice. Detector: `StabilityGuard` (interval 50) fires within {args.steps} steps; "
             f"bisection to a {100 * args.width:g} % bracket in [0.5, 1.6] (then [0.5, 3.0]) x the linear-stability estimate. "
             f"Reference: {args.reference_steps}-step runs without the guard, unstable when the stiff band's S over the "
             f"second half exceeds {REFERENCE_S} (or NaN), made at unstable/1.1 and stable/0.8. 'separated' = "
             "reference stable at the first and unstable at the second, i.e. the true onset lies where the detector "
             "fires at 1.1x it and is silent at 0.8x it. RPA onset: where the linear-response chain of some mode "
             "of the box first grows (`bias.predicted_onset`; Euler with its free-diffusion factor, LM at x = 2).", "",
             "| Nm | kt_rm | kt_r | Nc | scheme | estimate [ps] | stable / estimate | unstable / estimate | reference S at unstable/1.1 | reference S at stable/0.8 | separated | RPA onset / estimate |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for f in flat:
        if f["reference_above_fraction"] is None:
            above = "-"
        else:
            above = ("NaN" if f["reference_above_nan"] else s(f["reference_above_S"])) + f" (at {f['reference_above_fraction']:.3g})"
        unstable = s(f["unstable_over_estimate"], 4) if f["unstable_over_estimate"] else "> 3 (none)"
        lines.append(f"| {f['nm']} | {f['kt_rm']:g} | {f['kt_r']:.3g} | {f['nc']:g} | {f['scheme']} | {f['estimate_ps']:.4g} "
                     f"| {s(f['stable_over_estimate'], 4)} | {unstable} "
                     f"| {s(f['reference_below_S'])} (at {f['reference_below_fraction']:.3g}) | {above} "
                     f"| {'yes' if f['separated'] else 'NO'} | {s(f['rpa_onset_over_estimate'], 3) if f['rpa_onset_over_estimate'] else '> 3 (none)'} |")
    (args.out / "critical_timestep.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    write_signals(rows, args, argv_text)


def write_signals(rows, args, argv_text) -> None:
    """The candidate signals in the reference runs on either side of the onset."""
    lines = ["# Candidate onset signals on either side of the onset", "",
             f"From the reference runs of `python examples/critical_timestep.py {argv_text}` (critical_timestep.md: "
             f"{args.reference_steps} steps from a lattice, averages over the second half). 'below' is at unstable/1.1 "
             "(about 0.92x the onset), 'above' at stable/0.8 (about 1.25x). S: the stiff band's structure factor "
             "(largest of its three bins; the guard's signal, threshold 1); E: energy per particle; spread: sd/mean "
             "of the kernel densities n_i; a_hat: lag-1 regression of the band's modes; n/n_eos: NPT density.", "",
             "| Nm | kt_rm | Nc | scheme | S below | S above | E/kT below | E/kT above | spread below | spread above "
             "| a_hat below | a_hat above | n/n_eos below | n/n_eos above |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def g(run, key, digits=3):
        if not run:
            return "-"
        if run.get("nan"):
            return "NaN"
        value = run.get(key)
        return "-" if value is None else f"{value:.{digits}g}"

    for r in rows:
        below, above = r["reference_below"], r["reference_above"]
        lines.append(f"| {r['nm']} | {r['kt_rm']:g} | {r['nc']:g} | {label(r)} | " + " | ".join(
            g(run, key) for key in ("S_max_bin", "energy_kT", "density_spread", "amplification", "density_over_eos")
            for run in (below, above)) + " |")
    (args.out / "signals.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
