"""Process pools never fork a threaded process (issue 20: ``BrokenProcessPool`` after
``terminate called after throwing ... std::system_error`` in the full suite).

OpenMM's CPU platform and numba run thread pools; a child forked from a process whose
threads have run inherits their locks in whatever state they were and can die. Every
pool of the package, its examples and its benchmarks comes from
``workflows.scan.process_pool``, which spawns.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numba
import numpy as np
import openmm.unit as u

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.workflows.scan import START_METHOD, process_pool

ROOT = Path(__file__).resolve().parent.parent


def _worker_pid(_: int) -> int:
    return os.getpid()


def test_a_pool_made_after_threaded_forces_ran_spawns_and_its_workers_run():
    scene = hdpe_melt(32)
    model = KernelBDModel(scene.fluid, n_neighbors=32)
    dynamics = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    threads = str(min(2, numba.config.NUMBA_NUM_THREADS))  # two where numba may use two
    for backend in ("numba", "customgb"):  # numba's threads, then OpenMM CPU's thread pool
        simulation = model.create_simulation(300, dynamics, seed=1, platform="CPU", backend=backend,
                                             platform_properties={"Threads": threads})
        simulation.step(2)
        assert np.isfinite(simulation.context.getState(getEnergy=True).getPotentialEnergy()._value)
    with process_pool(max_workers=1) as pool:
        assert pool._mp_context.get_start_method() == START_METHOD != "fork"
        pids = list(pool.map(_worker_pid, range(3)))
    assert all(pid != os.getpid() for pid in pids)


#: Constructors of process pools: none may appear outside ``process_pool``.
POOL_CONSTRUCTORS = re.compile(r"ProcessPoolExecutor\s*\(|multiprocessing\.Pool\s*\(|\bget_context\s*\(|set_start_method\s*\(")


def test_no_file_makes_a_pool_outside_the_helper():
    helper = ROOT / "openmm_kernelbd" / "workflows" / "scan.py"
    offenders = []
    for folder in ("openmm_kernelbd", "examples", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for number, line in enumerate(path.read_text().splitlines(), 1):
                if POOL_CONSTRUCTORS.search(line) and not (path == helper and "def process_pool" not in line
                                                           and "return cf.ProcessPoolExecutor" in line):
                    offenders.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not offenders, "make pools with openmm_kernelbd.workflows.scan.process_pool:\n" + "\n".join(offenders)
