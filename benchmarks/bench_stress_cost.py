"""The cost of StressReporter against a step: Table 1 melt, N = 2000, Nc = 128, numba backend, one thread.

Both routes of the reporter (``running/stress.py``): the fast one (the numba
passes' own virials, ``fast=True``, the default) and the numpy recomputation
(``fast=False``, the only route before). Interleaved repeats, in each one: a
block of steps without a reporter, then blocks with ``StressReporter(None,
interval, fast=...)`` at interval 1, 10 and 100 for both routes (the order
rotated from repeat to repeat, so load drifts hit all alike), a block with a
reporter that does nothing at interval 1 (what OpenMM's reporting every step
costs whatever the reporter), and ``CALLS``
direct calls of ``reporter.report`` on a fresh State for each route (the
call's own cost: the ``getState`` the route needs, then the tensor). CPU time
of this process (one thread) per step, medians over repeats; wall medians
beside, for the load. The issue's goal: reporter cost at interval 1 <= 10 %
of a step.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_stress_cost.py --out docs/benchmarks
    python benchmarks/bench_stress_cost.py --quick --out stress_cost_quick
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import openmm.unit as unit

from openmm_kernelbd.scripting import script_parser, write_csv
from openmm_kernelbd import BrownianDynamics, KernelBDModel, StressReporter, critical_timestep
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt

INTERVALS = (1, 10, 100)


def parse(argv=None):
    parser = script_parser(__doc__, out="docs/benchmarks")
    parser.add_argument("--particles", type=int, default=2000)
    parser.add_argument("--nc", type=float, default=128.0)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--steps", type=int, default=100,
                        help="steps per numpy-route block at interval 1 (x interval, up to 1000, at the others)")
    parser.add_argument("--fast-steps", type=int, default=1000,
                        help="steps per block without a reporter, with the fast route and with the idle reporter")
    parser.add_argument("--threshold", type=float, default=0.10, help="the goal: overhead per step at interval 1")
    parser.add_argument("--calls", type=int, default=20, help="direct report calls per repeat")
    args = parser.parse_args(argv)
    args.command = "python benchmarks/bench_stress_cost.py " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.quick:
        args.particles, args.nc, args.repeats, args.steps, args.fast_steps, args.calls = 300, 32.0, 2, 10, 100, 3
    return args


def timed(function):
    cpu, wall = time.process_time(), time.perf_counter()
    function()
    return time.process_time() - cpu, time.perf_counter() - wall


ROUTES = {"fast": True, "numpy": False}


class IdleReporter:
    """Reports every step and does nothing: OpenMM's own cost of stopping for a report."""

    def describeNextReport(self, simulation):
        return {"steps": 1, "periodic": False, "include": []}

    def report(self, simulation, state):
        pass


def main(argv=None):
    args = parse(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=args.nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe), friction=scene.friction)
    simulation = model.create_simulation(args.particles, dynamics, platform="CPU", platform_properties={"Threads": "1"},
                                         backend="numba", seed=1)
    simulation.step(args.steps)  # compile and settle

    def block(interval, fast, idle=False):
        steps = args.fast_steps if (fast or interval is None) else min(1000, args.steps * interval)
        reporter = None if interval is None or idle else StressReporter(None, interval, fast=fast)
        simulation.reporters[:] = [IdleReporter()] if idle else [] if reporter is None else [reporter]
        cpu, wall = timed(lambda: simulation.step(steps))
        if reporter is not None:  # the route asked for is the route taken, every sample
            taken, other = ("numba", "numpy") if fast else ("numpy", "numba")
            assert reporter.samples[taken] == steps // interval and reporter.samples[other] == 0, reporter.samples
        return cpu / steps, wall / steps

    def calls(fast):
        reporter = StressReporter(None, 1, fast=fast)
        reporter.report(simulation, simulation.context.getState(getPositions=True, getParameters=True))  # its set-up

        def go():
            for _ in range(args.calls):  # the State each route asks OpenMM for (the fast one reads no positions)
                reporter.report(simulation, simulation.context.getState(getPositions=not fast, getParameters=True))
        cpu, wall = timed(go)
        assert reporter.route == ("numba" if fast else "numpy")
        return cpu / args.calls, wall / args.calls

    tasks = [("step", lambda: block(None, True)), ("idle interval 1", lambda: block(1, True, idle=True))]
    for route, fast in ROUTES.items():
        tasks += [(f"{route} interval {i}", lambda i=i, fast=fast: block(i, fast)) for i in INTERVALS]
        tasks += [(f"{route} call", lambda fast=fast: calls(fast))]
    samples = {name: [] for name, _ in tasks}
    walls = {name: [] for name, _ in tasks}
    for repeat in range(args.repeats):
        shift = repeat % len(tasks)
        for name, task in tasks[shift:] + tasks[:shift]:
            cpu, wall = task()
            samples[name].append(cpu)
            walls[name].append(wall)
        print(f"repeat {repeat + 1}/{args.repeats}: step {np.median(samples['step']) * 1e3:.3f} ms CPU, "
              f"fast call {np.median(samples['fast call']) * 1e3:.3f} ms, numpy call {np.median(samples['numpy call']) * 1e3:.3f} ms",
              flush=True)
    simulation.reporters[:] = []
    median = {k: float(np.median(v)) for k, v in samples.items()}
    wall = {k: float(np.median(v)) for k, v in walls.items()}
    step = median["step"]
    def paired(key):
        """Overhead per step against the same repeat's block without a reporter: median and quartiles over repeats."""
        ratios = np.array(samples[key]) / np.array(samples["step"]) - 1
        return float(np.median(ratios)), float(np.percentile(ratios, 25)), float(np.percentile(ratios, 75))

    rows = []
    for route in ROUTES:
        for i in INTERVALS:
            key = f"{route} interval {i}"
            overhead, low, high = paired(key)
            rows.append({"route": route, "interval": i, "cpu_ms_per_step": median[key] * 1e3,
                         "overhead_per_step": overhead, "overhead_q25": low, "overhead_q75": high,
                         "call_per_step_predicted": median[f"{route} call"] / i / step, "wall_ms_per_step": wall[key] * 1e3})
    write_csv(args.out / "stress_cost.csv", rows)
    load_after = os.getloadavg()
    fast_1 = next(r for r in rows if r["route"] == "fast" and r["interval"] == 1)
    idle, idle_low, idle_high = paired("idle interval 1")
    lines = [
        "# The cost of StressReporter against a step",
        "",
        f"Command: `NUMBA_NUM_THREADS=1 {args.command}`  ",
        f"Machine: {describe_machine()}; shared with other jobs, load average before {[round(x, 2) for x in load_before]}, "
        f"after {[round(x, 2) for x in load_after]}.",
        "",
        f"Table 1 HDPE melt (Nm = 32, kt_rm = 1), N = {args.particles}, Nc = {args.nc:g}, NVT, dt = 0.1 dt_crit, numba backend, "
        f"OpenMM CPU platform with 1 thread. Medians over {args.repeats} interleaved repeats of CPU time of this process "
        f"(`time.process_time`); an overhead is each repeat's block against the same repeat's block without a reporter, "
        f"median and quartiles over the repeats.",
        "",
        f"A step without a reporter: {step * 1e3:.3f} ms CPU (wall {wall['step'] * 1e3:.3f} ms). One report call: "
        f"fast route (`fast=True`, the numba passes' virials; `getState` without positions) "
        f"{median['fast call'] * 1e3:.3f} ms CPU = {100 * median['fast call'] / step:.1f} % of a step "
        f"(wall {wall['fast call'] * 1e3:.3f} ms); numpy route (`fast=False`, the route before; `getState` of the positions + "
        f"`pressure_tensor`) {median['numpy call'] * 1e3:.3f} ms CPU = {median['numpy call'] / step:.1f} steps "
        f"(wall {wall['numpy call'] * 1e3:.3f} ms). A reporter that does nothing, at interval 1: "
        f"{median['idle interval 1'] * 1e3:.3f} ms CPU per step, {100 * idle:.1f} % over a step "
        f"(quartiles {100 * idle_low:.1f} to {100 * idle_high:.1f} %; OpenMM's `Simulation.step` "
        f"stopping for a report every step, whatever the reporter does). Blocks of {args.fast_steps} steps without a "
        f"reporter, with the fast route and with the idle one; {args.steps} x interval (at most 1000) with the numpy route.",
        "",
        "| route | interval | CPU ms/step with the reporter | overhead per step (measured) | its quartiles | "
        "call / (interval x step) | wall ms/step |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['route']} | {r['interval']} | {r['cpu_ms_per_step']:.3f} | {100 * r['overhead_per_step']:.1f} % | "
                     f"{100 * r['overhead_q25']:.1f} to {100 * r['overhead_q75']:.1f} % | "
                     f"{100 * r['call_per_step_predicted']:.1f} % | {r['wall_ms_per_step']:.3f} |")
    met = fast_1["overhead_per_step"] <= args.threshold and fast_1["call_per_step_predicted"] <= args.threshold
    lines += [
        "",
        f"Goal (issue 22): <= {100 * args.threshold:g} % of a step at interval 1. The fast route "
        f"{'meets' if met else 'does not meet'} it: its call alone costs {100 * fast_1['call_per_step_predicted']:.1f} % "
        f"of a step, and the blocks at interval 1 measure {100 * fast_1['overhead_per_step']:.1f} % "
        f"(quartiles {100 * fast_1['overhead_q25']:.1f} to {100 * fast_1['overhead_q75']:.1f} %, the load's noise; "
        f"the idle reporter: {100 * idle:.1f} %). The numpy route: "
        f"{100 * rows[len(INTERVALS)]['overhead_per_step']:.0f} % at interval 1.",
    ]
    (args.out / "stress_cost.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return rows


if __name__ == "__main__":
    main()
