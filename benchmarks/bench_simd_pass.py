"""A trial for issue 24: both EoS passes as SIMD loops over every candidate, no pair cache.

The package's numba pass (``forces/cell_pass.py``, ``forces/numba_eos.py``)
tests 3.7 candidates per pair in a vectorised loop, compacts the pairs within
rc with a scalar store per candidate, computes sqrt, w and w'/r of those in a
scalar loop and caches them for pass 2. This script times, against it and
interleaved in one process, the other way round: each pass one loop over all
candidates of a cell's gathered partners that LLVM turns into AVX2 code
(``vsqrtpd ymm`` counted in the compiled assembly), w or the force masked to
zero beyond rc instead of compacted, the partners' sums and forces added into
the gathered slots and scattered once per cell, and the virial summed per
cell from the slots (sum_t x_t (x) F_t, coordinates relative to the cell's
first particle: equal to the sum over pairs of d (x) F because every pair adds
+F and -F to two slots). Pass 2 recomputes the distances, so nothing is cached.

Only the Lucy kernel (w'/r a polynomial) and grids of at least 5 cells per
axis, which the scenes timed here have. The trial lives here, not in the
package: it was measured slower (docs/benchmarks/simd_pass/).

    NUMBA_NUM_THREADS=1 python benchmarks/bench_simd_pass.py --out docs/benchmarks/simd_pass
    python benchmarks/bench_simd_pass.py --quick --out /tmp/simd_pass      # smoke run (tests)

Writes ``simd_pass.md`` and ``simd_pass.csv`` to ``--out``.
"""

from __future__ import annotations

import datetime
import math
import os
import re
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np

from openmm_kernelbd.forces.cell_pass import PAIR_FASTMATH, sum_chunks, sort_into_cells, unsort_forces
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scripting import script_parser, write_csv

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pair_pass import cached_pairs, scene  # noqa: E402

REPOSITORY = Path(__file__).resolve().parents[1]

# No on-disk cache: inspect_asm needs the compiled module of this process.
jit = numba.njit(fastmath=PAIR_FASTMATH)


# A copy of cell_pass.horner that numba inlines (inline="always"): the trial keeps its pair loops free of calls.
@numba.njit(inline="always", fastmath=PAIR_FASTMATH)
def _horner(coefficients, r):
    value = coefficients[-1]
    for k in range(len(coefficients) - 2, -1, -1):
        value = value * r + coefficients[k]
    return value


@numba.njit(inline="always")
def _copy_run(gx, gy, gz, gj, xs, ys, zs, start, sx, sy, sz):
    # Slices and range(len): numba can drop its negative-index checks, so the copy vectorises.
    for t in range(xs.shape[0]):
        gx[t] = xs[t] + sx
        gy[t] = ys[t] + sy
        gz[t] = zs[t] + sz
        gj[t] = start + t


@numba.njit(inline="always")
def _gather_cell(a, xs, ys, zs, cell_start, run_start, runs, lx, ly, lz, gx, gy, gz, gj):
    """Cell a's own particles, then its half stencil's runs at their images; returns the count."""
    start = cell_start[a]
    m = cell_start[a + 1] - start
    _copy_run(gx[:m], gy[:m], gz[:m], gj[:m], xs[start : start + m], ys[start : start + m], zs[start : start + m], start, 0.0, 0.0, 0.0)
    for q in range(run_start[a], run_start[a + 1]):
        start = cell_start[runs[q, 0]]
        length = cell_start[runs[q, 1] + 1] - start
        sx, sy, sz = lx * runs[q, 2], ly * runs[q, 3], lz * runs[q, 4]
        end = m + length
        _copy_run(gx[m:end], gy[m:end], gz[m:end], gj[m:end], xs[start : start + length], ys[start : start + length], zs[start : start + length], start, sx, sy, sz)
        m = end
    return m


@jit
def _density_chunk(c, xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, cutoff2, w_coefficients, nsum):
    n = xs.shape[0]
    buffer = nsum[c]
    buffer[:] = 0.0
    gx, gy, gz, gw = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    gj = np.empty(n, dtype=np.uint32)
    for a in range(chunk_cells[c], chunk_cells[c + 1]):
        m = _gather_cell(a, xs, ys, zs, cell_start, run_start, runs, box[0], box[1], box[2], gx, gy, gz, gj)
        gw[:m] = 0.0
        for p in range(cell_start[a + 1] - cell_start[a]):
            xi, yi, zi = gx[p], gy[p], gz[p]
            px, py, pz, pw = gx[p + 1 : m], gy[p + 1 : m], gz[p + 1 : m], gw[p + 1 : m]
            ni = 0.0
            for t in range(m - p - 1):
                dx = xi - px[t]
                dy = yi - py[t]
                dz = zi - pz[t]
                r2 = dx * dx + dy * dy + dz * dz
                w = _horner(w_coefficients, math.sqrt(r2))
                w = w if r2 < cutoff2 else 0.0
                ni += w
                pw[t] += w
            gw[p] += ni
        for t in range(m):
            buffer[gj[t]] += gw[t]


@numba.njit(parallel=True)
def _density_pass(xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, cutoff2, w_coefficients, nsum):
    for c in numba.prange(chunk_cells.shape[0] - 1):
        _density_chunk(c, xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, cutoff2, w_coefficients, nsum)


@jit
def _force_chunk(c, xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, cutoff2, g_coefficients, fprime, forces, virials):
    n = xs.shape[0]
    buffer = forces[c]
    buffer[:, :] = 0.0
    gx, gy, gz, gf = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    ax, ay, az = np.empty(n), np.empty(n), np.empty(n)
    gj = np.empty(n, dtype=np.uint32)
    wxx = wyy = wzz = wxy = wxz = wyz = 0.0
    for a in range(chunk_cells[c], chunk_cells[c + 1]):
        m = _gather_cell(a, xs, ys, zs, cell_start, run_start, runs, box[0], box[1], box[2], gx, gy, gz, gj)
        for t in range(m):
            gf[t] = fprime[gj[t]]
        ax[:m] = 0.0
        ay[:m] = 0.0
        az[:m] = 0.0
        own = cell_start[a + 1] - cell_start[a]
        for p in range(own):
            xi, yi, zi, fpi = gx[p], gy[p], gz[p], gf[p]
            qx, qy, qz, qf = gx[p + 1 : m], gy[p + 1 : m], gz[p + 1 : m], gf[p + 1 : m]
            bx, by, bz = ax[p + 1 : m], ay[p + 1 : m], az[p + 1 : m]
            fx = 0.0
            fy = 0.0
            fz = 0.0
            for t in range(m - p - 1):
                dx = xi - qx[t]
                dy = yi - qy[t]
                dz = zi - qz[t]
                r2 = dx * dx + dy * dy + dz * dz
                s = -(fpi + qf[t]) * _horner(g_coefficients, math.sqrt(r2))
                s = s if r2 < cutoff2 else 0.0
                px = s * dx
                py = s * dy
                pz = s * dz
                fx += px
                fy += py
                fz += pz
                bx[t] -= px
                by[t] -= py
                bz[t] -= pz
            ax[p] += fx
            ay[p] += fy
            az[p] += fz
        if own == 0:
            continue
        x0, y0, z0 = gx[0], gy[0], gz[0]
        for t in range(m):
            k = gj[t]
            buffer[k, 0] += ax[t]
            buffer[k, 1] += ay[t]
            buffer[k, 2] += az[t]
            ux, uy, uz = gx[t] - x0, gy[t] - y0, gz[t] - z0
            wxx += ux * ax[t]
            wyy += uy * ay[t]
            wzz += uz * az[t]
            wxy += ux * ay[t]
            wxz += ux * az[t]
            wyz += uy * az[t]
    virials[c, 0, 0], virials[c, 1, 1], virials[c, 2, 2] = wxx, wyy, wzz
    virials[c, 0, 1], virials[c, 0, 2], virials[c, 1, 2] = wxy, wxz, wyz
    virials[c, 1, 0], virials[c, 2, 0], virials[c, 2, 1] = wxy, wxz, wyz


@numba.njit(parallel=True)
def _force_pass(xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, cutoff2, g_coefficients, fprime, forces, virials):
    for c in numba.prange(chunk_cells.shape[0] - 1):
        _force_chunk(c, xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, cutoff2, g_coefficients, fprime, forces, virials)


class SimdPassTrial(KernelDensityComputation):
    """``KernelDensityComputation`` with the trial's two passes (same phases, same profile)."""

    def _evaluate(self, positions, box_lengths, cw, marks, clock):
        mark = (lambda name: marks.append((name, clock()))) if marks is not None else (lambda name: None)
        mark("start")
        positions, box = self._inputs(positions, box_lengths)
        n_cells = self._cells(box)
        run_start, runs, by_rounding = self._stencil
        if by_rounding.any() or self._g_inverse != 0.0:
            raise ValueError("the trial needs >= 5 cells per axis and a kernel with w'/r a polynomial (Lucy)")
        with self._numba_threads():
            xs, ys, zs, order, cell_start = sort_into_cells(positions, box, n_cells)
            mark("cell_list")
            n, chunks = len(xs), self._n_chunks
            chunk_cells = np.searchsorted(cell_start, np.linspace(0, n, chunks + 1)[1:-1])
            chunk_cells = np.concatenate(([0], chunk_cells, [len(cell_start) - 1])).astype(np.int64)
            nsum = np.empty((chunks, n))
            _density_pass(xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, self.cutoff**2, self._w_poly, nsum)
            nsum = sum_chunks(nsum)
            mark("density_pass")
            density = cw * (nsum + self._self_value)
            energy = float(np.sum(self.fluid.f_ex(density)))
            fprime = cw * self.fluid.p_ex(density) / density**2
            mark("eos")
            forces, virials = np.empty((chunks, n, 3)), np.empty((chunks, 3, 3))
            _force_pass(xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, self.cutoff**2, self._g_poly, fprime, forces, virials)
            self.last_virial = virials.sum(axis=0)
            mark("force_pass")
            forces = unsort_forces(forces, order)
            mark("reduce")
        return energy, forces


def simd_sqrts() -> dict:
    """Packed-double square roots (``vsqrtpd`` on ymm registers) in each trial pass's compiled code."""
    return {
        name: sum(len(re.findall(r"vsqrtpd\s+%ymm", asm)) for asm in function.inspect_asm().values())
        for name, function in (("pass 1", _density_chunk), ("pass 2", _force_chunk))
    }


def run(sizes, nc, repeats, out=print):
    rows = []
    for n_particles in sizes:
        model, positions, box = scene(n_particles, nc)
        variants = {
            "package (cache)": KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=1),
            "trial (SIMD, no cache)": SimdPassTrial(model.fluid, model.kernel, model.rc, threads=1),
        }
        results = {name: c.energy_and_forces(positions, box, model.cw) for name, c in variants.items()}  # compiles
        virials = {name: c.last_virial.copy() for name, c in variants.items()}
        (e0, f0), (e1, f1) = results.values()
        v0, v1 = virials.values()
        agreement = {
            "energy_rel": abs(e1 - e0) / abs(e0),
            "force_rel": float(np.abs(f1 - f0).max() / np.abs(f0).max()),
            "virial_rel": float(np.abs(v1 - v0).max() / np.abs(v0).max()),
        }
        pairs = cached_pairs(variants["package (cache)"], positions, box)
        load = os.getloadavg()[0]
        samples = {name: [] for name in variants}
        for _ in range(repeats):
            for name, computation in variants.items():
                start = time.process_time()
                computation.energy_and_forces(positions, box, model.cw)
                samples[name].append(time.process_time() - start)
        for name, computation in variants.items():
            phases = computation.profile(positions, box, model.cw, repeats=max(5, repeats // 2), clock=time.process_time)
            cpu = samples[name]
            row = {
                "n": n_particles, "nc": nc, "variant": name, "pairs": pairs,
                "cpu_median_ms": 1e3 * statistics.median(cpu), "cpu_min_ms": 1e3 * min(cpu),
                "ns_per_pair_median": 1e9 * statistics.median(cpu) / pairs, "ns_per_pair_min": 1e9 * min(cpu) / pairs,
                **{f"{phase}_ns_per_pair": 1e9 * value / pairs for phase, value in phases.items() if phase != "total"},
                **agreement, "load_before": load, "load_after": os.getloadavg()[0],
            }  # fmt: skip
            rows.append(row)
            out(f"N = {n_particles}, {name}: {row['ns_per_pair_median']:.2f} ns/pair CPU (min {row['ns_per_pair_min']:.2f}), "
                f"pass 1 {row['density_pass_ns_per_pair']:.2f}, pass 2 {row['force_pass_ns_per_pair']:.2f}, load {load:.1f}")
    return rows


def markdown(rows, sqrts, command, machine) -> str:
    phases = [key for key in rows[0] if key.endswith("_ns_per_pair")]
    lines = [
        "# Both EoS passes as SIMD loops without a pair cache, against the package's pass (issue 24)",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        f"Machine: {machine}; 1-min load average at the start and end of each size in the table.",
        "",
        "Scene: Table 1 HDPE melt (Nm = 32, kt_rm = 1), uniform random positions at the reference density, one thread;"
        " one `energy_and_forces` call each, the two called alternately; CPU time (`time.process_time`), per pair"
        " inside rc (pairs counted by a k-d tree); phases from `profile` (medians). Agreement: the trial against the"
        " package on the same positions (energy relative, largest force and virial difference over the largest).",
        "",
        f"Compiled code of the trial: `vsqrtpd ymm` instructions: pass 1 {sqrts['pass 1']}, pass 2 {sqrts['pass 2']}"
        " (its pair loops run on 4 doubles at a time).",
        "",
        "| N / Nc | variant | pairs | ns/pair, median | ns/pair, min | "
        + " | ".join(p.replace("_ns_per_pair", "") + " ns/pair" for p in phases)
        + " | energy rel | force rel | virial rel | load before / after |",
        "|---|---|---|---|---|" + "---|" * len(phases) + "---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['n']} / {row['nc']} | {row['variant']} | {row['pairs']} | {row['ns_per_pair_median']:.2f} | {row['ns_per_pair_min']:.2f} | "
            + " | ".join(f"{row[p]:.2f}" for p in phases)
            + f" | {row['energy_rel']:.1e} | {row['force_rel']:.1e} | {row['virial_rel']:.1e} | {row['load_before']:.1f} / {row['load_after']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=REPOSITORY / "docs" / "benchmarks" / "simd_pass", quick="N = 600, Nc = 32, 3 repeats")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--nc", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=40)
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.nc, args.repeats = [600], 32, 3
    command = "python benchmarks/bench_simd_pass.py " + " ".join(argv if argv is not None else sys.argv[1:])
    rows = run(args.sizes, args.nc, args.repeats)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "simd_pass.md").write_text(markdown(rows, simd_sqrts(), command, describe_machine()))
    write_csv(args.out / "simd_pass.csv", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
