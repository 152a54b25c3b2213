"""The bulk default scene is no slower with the chi and wall code: ms/step of main against this branch.

The default scene of ``kernelbd run`` (Table 1 HDPE melt, Nm = 32, kt_rm = 1,
Nc = 128, 2000 particles, NPT, a tenth of the estimated critical step, numba
backend on the CPU platform, 1 thread), built by ``create_simulation`` from
two source trees: a checkout of another branch (``--baseline``, e.g. main
exported with ``git archive``) and this one. Each measurement runs in a fresh
process with that tree first on ``sys.path``; the two alternate
(``--repeats`` pairs, in ABBA order), and the medians are compared. The
step itself runs the same code in both trees (forces/numba_eos.py and
cell_pass.py are unchanged, and the bulk System holds the same two forces);
what differs is the builder and the opt-in terms it does not add. Run it under the timing
lock:

    git archive main | tar -x -C /tmp/kbd_main
    flock /tmp/kbd-timing.lock python benchmarks/bench_bulk_unchanged.py --baseline /tmp/kbd_main --out docs/blend/bulk_timing.md
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from openmm_kernelbd.scripting import script_parser

HERE = Path(__file__).resolve().parent.parent

MEASURE = r"""
import sys, time
import openmm.unit as u
from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
import openmm_kernelbd
assert openmm_kernelbd.__file__.startswith(sys.argv[1]), openmm_kernelbd.__file__
scene = hdpe_melt(32, 1.0)
model = KernelBDModel(scene.fluid, n_neighbors=128)
probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction, pressure=1 * u.atmosphere)
dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe), friction=scene.friction, pressure=1 * u.atmosphere)
simulation = model.create_simulation(2000, dynamics, platform="CPU", platform_properties={"Threads": "1"})
simulation.step(50)
started = time.perf_counter()
simulation.step(int(sys.argv[2]))
print((time.perf_counter() - started) / int(sys.argv[2]) * 1e3)
"""


def measure(tree: Path, steps: int) -> float:
    environment = dict(os.environ, PYTHONPATH=str(tree), NUMBA_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", MEASURE, str(tree), str(steps)], env=environment, check=True,
                         capture_output=True, text=True, cwd=tree)
    return float(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = script_parser(__doc__, quick=None)
    parser.add_argument("--baseline", type=Path, required=True, help="source tree of the baseline (its openmm_kernelbd/)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE))
    from openmm_kernelbd.provenance import describe_machine

    load_before = Path("/proc/loadavg").read_text().split()[:3]
    started = time.perf_counter()
    baseline, branch = [], []
    for k in range(args.repeats):
        # ABBA order: whichever runs second in a pair (a warmer cache, a busier
        # neighbour) is baseline as often as branch.
        if k % 2 == 0:
            baseline.append(measure(args.baseline.resolve(), args.steps))
            branch.append(measure(HERE, args.steps))
        else:
            branch.append(measure(HERE, args.steps))
            baseline.append(measure(args.baseline.resolve(), args.steps))
    load_after = Path("/proc/loadavg").read_text().split()[:3]
    ratio = statistics.median(branch) / statistics.median(baseline)
    lines = [
        "# Bulk default scene: ms/step with and without the chi and wall code",
        "",
        f"Made by `flock /tmp/kbd-timing.lock python benchmarks/bench_bulk_unchanged.py --baseline {args.baseline} "
        f"--repeats {args.repeats} --steps {args.steps}` ({time.perf_counter() - started:.0f} s) on {describe_machine()}; "
        f"load average {' '.join(load_before)} before, {' '.join(load_after)} after.",
        "",
        "HDPE Table 1 melt, Nm = 32, kt_rm = 1, Nc = 128, 2000 particles, NPT, 0.1 x the estimated critical step, numba "
        f"backend, CPU platform, 1 thread; {args.steps} steps after 50, each measurement a fresh process, baseline and branch in ABBA order.",
        "",
        "| tree | ms/step, each repeat | median |",
        "|---|---|---|",
        f"| baseline ({args.baseline}) | {', '.join(f'{x:.2f}' for x in baseline)} | {statistics.median(baseline):.2f} |",
        f"| this branch | {', '.join(f'{x:.2f}' for x in branch)} | {statistics.median(branch):.2f} |",
        "",
        f"Median ratio branch/baseline: {ratio:.3f}; median of the per-pair ratios: "
        f"{statistics.median(b / a for a, b in zip(baseline, branch)):.3f}; spread of the baseline (max/min): {max(baseline) / min(baseline):.2f}.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
