"""The EoS force call in mixed precision against double, and two float32 layouts that lost (issue 24).

Times, interleaved in one process on one thread (CPU time), the package's two
numba EoS computations on the same positions:

- ``numba_eos.KernelDensityComputation`` (backend 'numba'): double precision,
  pairs compacted into a cache in pass 1;
- ``numba_mixed.MixedPrecisionComputation`` (backend 'numba-mixed'): float32
  pairs over x-rows of cells, one SIMD loop of ~250 partners per particle;

and two float32 layouts tried first and kept as trials:
``trial_dense_float32.py`` (partners gathered per cell: about one slot per
pair to copy and scatter back) and ``trial_blocks_float32.py`` (four
particles against each run of cells, nothing gathered: loops of ~16 partners,
which LLVM's 8-float loop does not pay for). Each row reports the phases
(``profile``) and the agreement with the double computation: the largest
kernel-density difference over the largest density, the energy's relative
difference, the largest force and virial difference over the largest.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_mixed_pass.py --out docs/benchmarks/mixed_pass
    python benchmarks/bench_mixed_pass.py --quick --out /tmp/mixed_pass      # smoke run (tests)

Writes ``mixed_pass.md`` and ``mixed_pass.csv`` to ``--out``.
"""

from __future__ import annotations

import datetime
import os
import re
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np

from openmm_kernelbd.forces import numba_mixed
from openmm_kernelbd.forces.cell_pass import PAIR_FASTMATH, sort_into_cells
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.forces.numba_mixed import MixedPrecisionComputation
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scripting import script_parser, write_csv

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pair_pass import cached_pairs, scene  # noqa: E402
from trial_blocks_float32 import BlockPassTrial  # noqa: E402
from trial_dense_float32 import MixedPassTrial  # noqa: E402

REPOSITORY = Path(__file__).resolve().parents[1]


def packed_float_instructions() -> dict:
    """Packed-float square roots (pass 1) and multiplies (pass 2) on ymm registers in the mixed backend's pair loops.

    Its chunk kernels come from numba's on-disk cache, which keeps no assembly: each is
    compiled again here without the cache, for the signatures it was called with (from
    Python on one thread; on several, from its parallel pass, with the chunk index in front).
    """

    def count(chunk, parallel_pass, pattern):
        fresh = numba.njit(fastmath=PAIR_FASTMATH)(chunk.py_func)
        signatures = chunk.signatures or [(numba.types.int64, *signature) for signature in parallel_pass.signatures]
        for signature in signatures:
            fresh.compile(signature)
        return sum(len(re.findall(pattern, asm)) for asm in fresh.inspect_asm().values())

    return {
        "pass 1 vsqrtps ymm": count(numba_mixed._density_chunk, numba_mixed._density_pass, r"vsqrtps\s+%ymm"),
        "pass 2 vmulps/vfmadd..ps ymm": count(
            numba_mixed._force_chunk, numba_mixed._force_pass, r"(vmulps|vfn?m(add|sub)\d+ps)\s+[^\n]*%ymm"
        ),
    }


def density_of(computation, positions, box, cw):
    """Any variant's kernel density on ``positions``, in particle order (the trials keep theirs as ``last_density``)."""
    if not hasattr(computation, "last_density"):
        return computation.kernel_density(positions, box, cw)
    computation.energy_and_forces(positions, box, cw)
    order = sort_into_cells(np.ascontiguousarray(positions), box, computation._cells(box))[3]
    density = np.empty_like(computation.last_density)
    density[order] = computation.last_density  # cell order to particle order
    return density


REFERENCE = "numba (double)"
VARIANTS = {
    REFERENCE: KernelDensityComputation,
    "numba-mixed (float32, x-rows)": MixedPrecisionComputation,
    "trial (float32, dense per cell)": MixedPassTrial,
    "trial (float32, blocks x runs)": BlockPassTrial,
}


def run(sizes, nc, repeats, variants=VARIANTS, out=print):
    rows = []
    for n_particles in sizes:
        model, positions, box = scene(n_particles, nc)
        computations = {name: cls(model.fluid, model.kernel, model.rc, threads=1) for name, cls in variants.items()}
        results = {name: c.energy_and_forces(positions, box, model.cw) for name, c in computations.items()}  # compiles
        virials = {name: c.last_virial.copy() for name, c in computations.items()}
        e0, f0 = results[REFERENCE]
        v0 = virials[REFERENCE]
        densities = {name: density_of(c, positions, box, model.cw) for name, c in computations.items()}
        n0 = densities[REFERENCE]
        pairs = cached_pairs(computations[REFERENCE], positions, box)
        load = os.getloadavg()[0]
        samples = {name: [] for name in computations}
        for _ in range(repeats):
            for name, computation in computations.items():
                start = time.process_time()
                computation.energy_and_forces(positions, box, model.cw)
                samples[name].append(time.process_time() - start)
        for name, computation in computations.items():
            e1, f1 = results[name]
            density = densities[name]
            phases = computation.profile(positions, box, model.cw, repeats=max(5, repeats // 2), clock=time.process_time)
            cpu = samples[name]
            row = {
                "n": n_particles, "nc": nc, "variant": name, "pairs": pairs,
                "cpu_median_ms": 1e3 * statistics.median(cpu), "cpu_min_ms": 1e3 * min(cpu),
                "ns_per_pair_median": 1e9 * statistics.median(cpu) / pairs, "ns_per_pair_min": 1e9 * min(cpu) / pairs,
                **{f"{phase}_ns_per_pair": 1e9 * value / pairs for phase, value in phases.items() if phase != "total"},
                "density_rel": float(np.abs(density - n0).max() / np.abs(n0).max()),
                "energy_rel": abs(e1 - e0) / abs(e0),
                "force_rel": float(np.abs(f1 - f0).max() / np.abs(f0).max()),
                "virial_rel": float(np.abs(virials[name] - v0).max() / np.abs(v0).max()),
                "load_before": load, "load_after": os.getloadavg()[0],
            }  # fmt: skip
            rows.append(row)
            out(f"N = {n_particles}, {name}: {row['ns_per_pair_median']:.2f} ns/pair CPU (min {row['ns_per_pair_min']:.2f}), "
                f"pass 1 {row['density_pass_ns_per_pair']:.2f}, pass 2 {row['force_pass_ns_per_pair']:.2f}, "
                f"density {row['density_rel']:.1e}, force {row['force_rel']:.1e}, virial {row['virial_rel']:.1e}, load {load:.1f}")
    return rows


def markdown(rows, instructions, command, machine) -> str:
    phases = [key for key in rows[0] if key.endswith("_ns_per_pair")]
    lines = [
        "# The EoS force call: the mixed-precision backend and two float32 trials against double (issue 24)",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        f"Machine: {machine}; 1-min load average at the start and end of each size in the table.",
        "",
        "Scene: Table 1 HDPE melt (Nm = 32, kt_rm = 1), uniform random positions at the reference density, one thread;"
        " one `energy_and_forces` call of each variant in turn, `--repeats` rounds; CPU time (`time.process_time`), per pair"
        " inside rc (pairs counted by a k-d tree); phases from `profile` (medians). Agreement: each variant against the"
        " double computation on the same positions (largest kernel-density difference over the largest density, energy"
        " relative, largest force and virial difference over the largest). numba-mixed: `forces/numba_mixed.py`;"
        " the trials: `benchmarks/trial_dense_float32.py`, `benchmarks/trial_blocks_float32.py`.",
        "",
        "Compiled code of numba-mixed: " + ", ".join(f"{name}: {value}" for name, value in instructions.items()) + ".",
        "",
        "| N / Nc | variant | pairs | ns/pair, median | ns/pair, min | "
        + " | ".join(p.replace("_ns_per_pair", "") + " ns/pair" for p in phases)
        + " | density rel | energy rel | force rel | virial rel | load before / after |",
        "|---|---|---|---|---|" + "---|" * len(phases) + "---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['n']} / {row['nc']} | {row['variant']} | {row['pairs']} | {row['ns_per_pair_median']:.2f} | {row['ns_per_pair_min']:.2f} | "
            + " | ".join(f"{row[p]:.2f}" for p in phases)
            + f" | {row['density_rel']:.1e} | {row['energy_rel']:.1e} | {row['force_rel']:.1e} | {row['virial_rel']:.1e}"
            f" | {row['load_before']:.1f} / {row['load_after']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=REPOSITORY / "docs" / "benchmarks" / "mixed_pass", quick="N = 600, Nc = 32, 3 repeats, the two backends only")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--nc", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=40)
    parser.add_argument("--backends-only", action="store_true",
                        help="time the package's two backends only, without the trials between their calls")
    args = parser.parse_args(argv)
    variants = VARIANTS
    if args.quick:  # the trials' kernels take most of a minute to compile
        args.sizes, args.nc, args.repeats, args.backends_only = [600], 32, 3, True
    if args.backends_only:
        variants = {name: VARIANTS[name] for name in list(VARIANTS)[:2]}
    command = "python benchmarks/bench_mixed_pass.py " + " ".join(argv if argv is not None else sys.argv[1:])
    rows = run(args.sizes, args.nc, args.repeats, variants)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "mixed_pass.md").write_text(markdown(rows, packed_float_instructions(), command, describe_machine()))
    write_csv(args.out / "mixed_pass.csv", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
