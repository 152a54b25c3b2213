"""Running a Simulation in guarded chunks with a progress bar.

``run`` advances ``simulation`` by ``n_steps``, checking for a blow-up every
``guard.interval`` steps (one state read, see ``guard.StabilityGuard.check``).
With ``guard=None`` nothing is checked during the run but NaN: the state is
read once every ``UNGUARDED_CHUNK`` steps and at the end.
When OpenMM stops with an exception, the state is read: NaN or infinite
positions or energy make it the same ``SimulationBlowUp``, so a user sees one
kind of error, whatever the exception's wording; any other exception passes
unchanged.

With ``checkpoint`` (a path) and ``checkpoint_interval`` (k steps), a
checkpoint is saved atomically (``checkpoint.save_checkpoint``) whenever the
step count is a multiple of k, and at the end, so a killed run resumes from
at most k steps back (``checkpoint.resume``). Terms with moves of their own
(``Term.hop_interval``, e.g. slip-springs) get ``after_steps`` on every
multiple of their interval, counted from step 0 so a resumed run moves on the
same steps. In NPT, k must be a multiple of
the barostat interval: OpenMM does not checkpoint the barostat's step counter.
The checkpoint's folder is checked before the first step. A save that fails
(a full disk) stops the run with an ``OSError`` that names the step and says
the last checkpoint was kept.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import openmm
import openmm.unit as u
from tqdm.auto import tqdm

from .checkpoint import manifest_path, save_checkpoint
from ..integrators import physical_force_groups
from ..stability.guard import SimulationBlowUp, StabilityGuard

#: Steps between the NaN checks of an unguarded run (``guard=None``).
UNGUARDED_CHUNK = 1000


def _state(simulation, forces: bool = True):
    # without Leimkuhler-Matthews' noise force: the guard checks the model's forces, not the noise
    return simulation.context.getState(getPositions=True, getEnergy=True, getForces=forces, enforcePeriodicBox=False,
                                       groups=physical_force_groups(simulation.system))


def _broken(simulation) -> bool:
    """Whether the context's positions or energy are NaN or infinite (read after an OpenMM error)."""
    try:
        state = _state(simulation, forces=False)
    except openmm.OpenMMException:
        return True  # the state cannot even be read back: the run is gone
    positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    return not (np.all(np.isfinite(positions)) and math.isfinite(state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole)))


def _check_barostat_phase(simulation, checkpoint_interval: int) -> None:
    """A resumed Context counts barostat steps from 0 again, so checkpoints must fall on volume-move steps."""
    for force in simulation.system.getForces():
        if isinstance(force, openmm.MonteCarloBarostat) and checkpoint_interval % force.getFrequency():
            raise ValueError(
                f"checkpoint_interval {checkpoint_interval} steps must be a multiple of the barostat interval "
                f"{force.getFrequency()} steps, so that a resumed run makes its volume moves on the same steps"
            )


def _check_checkpoint_folder(checkpoint) -> None:
    """A checkpoint that cannot be written should stop the run before its first step, not at its first save."""
    folder = Path(checkpoint).resolve().parent
    if not folder.is_dir():
        raise ValueError(f"the checkpoint's folder {folder} does not exist: create it, or give another checkpoint path")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"the checkpoint's folder {folder} is not writable")
    if Path(checkpoint).is_dir():
        raise ValueError(f"the checkpoint path {checkpoint} is a folder; give a file name in it")


def _save(simulation, checkpoint) -> None:
    try:
        save_checkpoint(simulation, checkpoint)
    except OSError as error:
        kept = "the last checkpoint is kept" if manifest_path(checkpoint).exists() else "no earlier checkpoint exists"
        raise OSError(error.errno, f"could not save the checkpoint {checkpoint} at step {simulation.currentStep} "
                                   f"({error.strerror or error}); {kept}") from error


def run(
    simulation, n_steps: int, guard: StabilityGuard | None, *, progress: bool = True, description: str = "kernelbd",
    checkpoint=None, checkpoint_interval: int | None = None,
) -> None:  # fmt: skip
    """Advance ``simulation`` by ``n_steps``, raising ``SimulationBlowUp`` on a blow-up.

    ``guard`` is a ``StabilityGuard``, or None for no run-time checks but NaN.

    With ``checkpoint`` and ``checkpoint_interval``, save a checkpoint every
    ``checkpoint_interval`` steps (counted from step 0, so a resumed run saves
    at the same steps) and once more at the end.
    """
    if not (isinstance(n_steps, int) and n_steps >= 0):
        raise ValueError(f"n_steps must be a non-negative int, got {n_steps!r}")
    if (checkpoint is None) != (checkpoint_interval is None):
        raise ValueError("give both checkpoint (a path) and checkpoint_interval (steps), or neither")
    if checkpoint_interval is not None and not (isinstance(checkpoint_interval, int) and checkpoint_interval > 0):
        raise ValueError(f"checkpoint_interval must be a positive int of steps, got {checkpoint_interval!r}")
    if guard is not None and not isinstance(guard, StabilityGuard):
        raise TypeError(f"guard must be a StabilityGuard or None (no run-time checks), got {guard!r}")
    if checkpoint_interval is not None:
        _check_barostat_phase(simulation, checkpoint_interval)
        _check_checkpoint_folder(checkpoint)
    interval = UNGUARDED_CHUNK if guard is None else guard.interval
    timestep = simulation.integrator.getStepSize().value_in_unit(u.picosecond)
    build = getattr(simulation.system, "kernelbd_build", None)
    movers = [t for t in (build.terms if build is not None else ()) if t.hop_interval]  # terms with moves of their own
    done = 0
    since_check = 0
    with tqdm(total=n_steps, desc=description, unit="step", disable=not progress, mininterval=1.0) as bar:
        while done < n_steps:
            chunk = min(interval, n_steps - done)
            if checkpoint_interval:
                chunk = min(chunk, checkpoint_interval - simulation.currentStep % checkpoint_interval)
            for term in movers:  # stop on every multiple of each term's interval, counted from step 0
                chunk = min(chunk, term.hop_interval - simulation.currentStep % term.hop_interval)
            start = simulation.currentStep
            try:
                simulation.step(chunk)
            except openmm.OpenMMException as error:
                if "allocation failed" in str(error).lower():  # not a blow-up: the box or N is too large for memory
                    detail = str(error).strip("(),'\" ")  # the numba force's message arrives as a tuple's repr
                    raise MemoryError(f"OpenMM could not allocate memory between steps {start} and {start + chunk} "
                                      f"({detail}): the box or the particle count is too large for this machine") from error
                if not _broken(simulation):
                    raise
                raise SimulationBlowUp(
                    f"blow-up between steps {start} and {start + chunk}: the positions or the energy became NaN "
                    f"(OpenMM: {error}). Time step {timestep:.4g} ps."
                ) from error
            for term in movers:
                if simulation.currentStep % term.hop_interval == 0:
                    term.after_steps(simulation, term.hop_interval)
            done += chunk
            since_check += chunk
            at_checkpoint = checkpoint_interval and (simulation.currentStep % checkpoint_interval == 0 or done == n_steps)
            if since_check >= interval or done == n_steps or at_checkpoint:  # the terms' stops add no state reads
                if guard is not None:
                    guard.check(simulation.currentStep, _state(simulation))
                elif _broken(simulation):
                    raise SimulationBlowUp(f"blow-up between steps {start} and {simulation.currentStep}: the positions or "
                                           f"the energy became NaN or infinite (unguarded run). Time step {timestep:.4g} ps.")
                since_check = 0
            bar.update(chunk)
            if checkpoint_interval and (simulation.currentStep % checkpoint_interval == 0 or done == n_steps):
                _save(simulation, checkpoint)
