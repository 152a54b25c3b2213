"""This machine's ceilings for the pair passes: peak flop rates (scalar and SIMD), sqrt and memory bandwidth.

Micro-benchmarks compiled with numba, as the force passes are:

- ``fma``: 8 dependent ``v = v*a + b`` per element of a 256-double array (in
  L1), repeated; 16 flops per element and pass, compute-bound. Compiled once
  with LLVM's vectorisers on (SIMD, AVX2 here: 4 doubles per instruction) and
  once in a child process with ``NUMBA_LOOP_VECTORIZE=0 NUMBA_SLP_VECTORIZE=0``
  (scalar). ``fastmath={"contract"}`` lets a*b + c become one FMA, as in the
  force passes.
- ``sqrt``: ``y[i] = sqrt(x[i])`` over an array in L1, scalar and SIMD.
- ``triad``: ``a[i] = b[i] + s c[i]`` for arrays in L1, L2, L3 and DRAM;
  24 bytes per element counted (the write-allocate read not counted).

Each number is the best of ``--repeats`` CPU-time measurements (a shared
machine only ever slows a micro-benchmark down), beside the median. Writes ``roofline.csv``
and a table ``roofline_peaks.md`` to --out (``docs/benchmarks``)::

    python benchmarks/roofline.py
    python benchmarks/roofline.py --quick --out /tmp/roofline    # smoke run (tests)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

from openmm_kernelbd.scripting import script_parser, write_csv
from pathlib import Path

import numba
import numpy as np

FMA_WIDTH = 256  # doubles: 2 KiB, in L1
FMA_CHAIN = 8  # dependent FMAs per element and pass


@numba.njit(fastmath={"contract"})
def _fma(y, a, b, passes):
    for _ in range(passes):
        for i in range(y.shape[0]):
            v = y[i]
            v = v * a + b
            v = v * a + b
            v = v * a + b
            v = v * a + b
            v = v * a + b
            v = v * a + b
            v = v * a + b
            v = v * a + b
            y[i] = v
    return y[0]


@numba.njit
def _sqrt(x, y, passes):
    for _ in range(passes):
        for i in range(x.shape[0]):
            y[i] = np.sqrt(x[i])
    return y[0]


@numba.njit(fastmath={"contract"})
def _triad(a, b, c, s, passes):
    for _ in range(passes):
        for i in range(a.shape[0]):
            a[i] = b[i] + s * c[i]
    return a[0]


def _best(function, repeats):
    """Best and median CPU seconds of ``function()``: CPU time (``time.process_time``), so
    that the time this process waits for a core on a shared machine is not counted."""
    samples = []
    for _ in range(repeats):
        start = time.process_time()
        function()
        samples.append(time.process_time() - start)
    return min(samples), statistics.median(samples)


def measure(repeats: int, scale: float) -> list[dict]:
    """Rows (kernel, size, best and median rate) for the vectorisation setting of this process."""
    rows = []
    y = np.ones(FMA_WIDTH)
    passes = max(1, int(40000 * scale))
    _fma(y, 0.999999, 1e-6, 1)
    best, median = _best(lambda: _fma(y, 0.999999, 1e-6, passes), repeats)
    flops = 2 * FMA_CHAIN * FMA_WIDTH * passes
    rows.append({"kernel": "fma", "bytes": y.nbytes, "unit": "GFLOP/s", "best": flops / best / 1e9, "median": flops / median / 1e9})
    x, out = np.linspace(1.0, 2.0, 1024), np.empty(1024)
    passes = max(1, int(20000 * scale))
    _sqrt(x, out, 1)
    best, median = _best(lambda: _sqrt(x, out, passes), repeats)
    rows.append({"kernel": "sqrt", "bytes": x.nbytes, "unit": "Gsqrt/s", "best": 1024 * passes / best / 1e9, "median": 1024 * passes / median / 1e9})
    sizes = (("L1", 1024), ("L2", 16384), ("L3", 262144), ("DRAM", 16777216))
    for label, elements in sizes[:2] if scale < 1 else sizes:  # --quick: no 400 MB arrays
        a, b, c = np.zeros(elements), np.ones(elements), np.ones(elements)
        passes = max(1, int(scale * 4e7 / elements))
        _triad(a, b, c, 0.5, 1)
        best, median = _best(lambda: _triad(a, b, c, 0.5, passes), repeats)
        moved = 24 * elements * passes
        rows.append({"kernel": f"triad {label}", "bytes": 3 * a.nbytes, "unit": "GB/s", "best": moved / best / 1e9, "median": moved / median / 1e9})
    return rows


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=Path(__file__).resolve().parents[1] / "docs" / "benchmarks", quick="1/50 of the work, 3 repeats, triads in L1 and L2 only")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    scale = 0.02 if args.quick else 1.0
    repeats = 3 if args.quick else args.repeats
    if args.child:  # the scalar run: print its rows for the parent
        print(json.dumps(measure(repeats, scale)))
        return 0
    load_before = os.getloadavg()[0]
    environment = {**os.environ, "NUMBA_LOOP_VECTORIZE": "0", "NUMBA_SLP_VECTORIZE": "0", "NUMBA_DISABLE_CACHING": "1"}
    child = [sys.executable, __file__, "--child", "--repeats", str(repeats)] + (["--quick"] if args.quick else [])
    scalar = json.loads(subprocess.run(child, env=environment, check=True, capture_output=True, text=True).stdout)
    simd = measure(repeats, scale)
    rows = [{"mode": "scalar", **row} for row in scalar] + [{"mode": "SIMD", **row} for row in simd]
    from openmm_kernelbd.provenance import describe_machine

    command = "python benchmarks/roofline.py " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = [
        "# Peaks of this machine for numba-compiled loops",
        "",
        f"Made by `{command}`. Machine: {describe_machine()}; numba {numba.__version__}. "
        f"Load average (1 min) {load_before:.1f} before, {os.getloadavg()[0]:.1f} after (a shared machine: CPU time, best of {repeats}).",
        "",
        "| kernel | working set, bytes | scalar, best | scalar, median | SIMD, best | SIMD, median | unit |",
        "|---|---|---|---|---|---|---|",
    ]
    for s, v in zip(scalar, simd):
        lines.append(f"| {v['kernel']} | {v['bytes']} | {s['best']:.2f} | {s['median']:.2f} | {v['best']:.2f} | {v['median']:.2f} | {v['unit']} |")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "roofline_peaks.md").write_text("\n".join(lines) + "\n")
    write_csv(args.out / "roofline.csv", rows)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
