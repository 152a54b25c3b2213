"""Measuring the critical time step: runs from a lattice, bisected on whether the guard fires.

A workflow, apart from the estimates of ``stability``: ``blows_up`` runs one
simulation (NVT or NPT) with ``guard.StabilityGuard``; ``measure_critical_timestep``
bisects the time step between two multiples of the linear-stability estimate.
Every term of the model (the square gradient, when the model has it) is in
the runs, because they are built by ``model.create_simulation``.
"""

from __future__ import annotations

import warnings

import openmm.unit as u

from ..stability.guard import SimulationBlowUp, StabilityGuard
from ..model import BrownianDynamics
from ..running.runner import run
from ..stability.estimate import TimestepWarning, critical_timestep


def blows_up(model, dynamics, n_particles: int, n_steps: int, *, seed: int = 1, platform: str = "CPU",
             interval: int = 50, platform_properties: dict | None = None, species=None) -> bool:
    """Whether a run of ``n_steps`` from a lattice trips the guard (NVT, or NPT when
    ``dynamics`` has a pressure; its integrator), i.e. the stiff modes overshoot
    (``onset``) or the state turns NaN. ``species``: labels for a chi model."""
    with warnings.catch_warnings():  # a bisection probes steps beyond the estimate on purpose
        warnings.simplefilter("ignore", TimestepWarning)
        simulation = model.create_simulation(n_particles, dynamics, seed=seed, platform=platform,
                                             platform_properties=platform_properties, species=species)
    try:
        run(simulation, n_steps, StabilityGuard(model, dynamics, interval=interval), progress=False)
    except SimulationBlowUp:
        return True
    return False


def measure_critical_timestep(model, friction, n_particles: int, *, n_steps: int = 2000, low: float = 0.5,
                              high: float = 3.0, iterations: int = 6, seed: int = 1, platform: str = "CPU",
                              integrator: str = "euler", pressure=None, width: float | None = None,
                              platform_properties: dict | None = None, species=None):
    """Bisect the time step at which the guard fires within ``n_steps``.

    ``low`` and ``high`` bracket it as multiples of the linear-stability
    estimate (at ``pressure``: NPT when given, NVT when None); the bracket is
    halved ``iterations`` times, or, when ``width`` is given, until
    ``unstable/stable - 1 <= width``. Returns ``(estimate, (stable, unstable))``
    as Quantities in ps, the measured critical step lying between the two.
    ``species`` labels the particles of a model with a chi term. A bracket
    that does not hold (``low`` blows up or ``high`` does not) raises ValueError.
    """
    estimate = critical_timestep(model, BrownianDynamics(timestep=1 * u.picosecond, friction=friction, pressure=pressure))

    def unstable(fraction):
        dynamics = BrownianDynamics(timestep=fraction * estimate, friction=friction, integrator=integrator, pressure=pressure)
        return blows_up(model, dynamics, n_particles, n_steps, seed=seed, platform=platform,
                        platform_properties=platform_properties, species=species)

    if unstable(low):
        raise ValueError(f"{low} x the estimate already blows up: lower `low`")
    if not unstable(high):
        raise ValueError(f"{high} x the estimate is still stable after {n_steps} steps: raise `high`")
    done = 0
    while (done < iterations) if width is None else (high / low - 1.0 > width):
        middle = 0.5 * (low + high)
        if unstable(middle):
            high = middle
        else:
            low = middle
        done += 1
    return estimate, (low * estimate, high * estimate)
