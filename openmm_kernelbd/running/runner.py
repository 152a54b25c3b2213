"""Running a Simulation in guarded chunks with a progress bar.

``run`` advances ``simulation`` by ``n_steps``, checking for a blow-up every
``guard.interval`` steps (one state read, see ``guard.StabilityGuard.check``).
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
"""

from __future__ import annotations

import math

import numpy as np
import openmm
import openmm.unit as u
from tqdm.auto import tqdm

from .checkpoint import save_checkpoint
from ..stability.guard import SimulationBlowUp, StabilityGuard


def _state(simulation, forces: bool = True):
    return simulation.context.getState(getPositions=True, getEnergy=True, getForces=forces, enforcePeriodicBox=False)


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


def run(
    simulation, n_steps: int, guard: StabilityGuard, *, progress: bool = True, description: str = "kernelbd",
    checkpoint=None, checkpoint_interval: int | None = None,
) -> None:  # fmt: skip
    """Advance ``simulation`` by ``n_steps``, raising ``SimulationBlowUp`` on a blow-up.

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
    if checkpoint_interval is not None:
        _check_barostat_phase(simulation, checkpoint_interval)
    build = getattr(simulation.system, "kernelbd_build", None)
    movers = [t for t in (build.terms if build is not None else ()) if t.hop_interval]  # terms with moves of their own
    done = 0
    since_check = 0
    with tqdm(total=n_steps, desc=description, unit="step", disable=not progress, mininterval=1.0) as bar:
        while done < n_steps:
            chunk = min(guard.interval, n_steps - done)
            if checkpoint_interval:
                chunk = min(chunk, checkpoint_interval - simulation.currentStep % checkpoint_interval)
            for term in movers:  # stop on every multiple of each term's interval, counted from step 0
                chunk = min(chunk, term.hop_interval - simulation.currentStep % term.hop_interval)
            start = simulation.currentStep
            try:
                simulation.step(chunk)
            except openmm.OpenMMException as error:
                if not _broken(simulation):
                    raise
                raise SimulationBlowUp(
                    f"blow-up between steps {start} and {start + chunk}: the positions or the energy became NaN "
                    f"(OpenMM: {error}). Time step {guard.dynamics.dt:.4g} ps."
                ) from error
            for term in movers:
                if simulation.currentStep % term.hop_interval == 0:
                    term.after_steps(simulation, term.hop_interval)
            done += chunk
            since_check += chunk
            at_checkpoint = checkpoint_interval and (simulation.currentStep % checkpoint_interval == 0 or done == n_steps)
            if since_check >= guard.interval or done == n_steps or at_checkpoint:  # the terms' stops add no state reads
                guard.check(simulation.currentStep, _state(simulation))
                since_check = 0
            bar.update(chunk)
            if at_checkpoint:
                save_checkpoint(simulation, checkpoint)
