"""The run-time guard: catches the onset of the explicit-step instability.

Too large a time step does not crash the scheme: the stiffest density modes
overshoot at every step, particles clump, and the numbers are simply wrong
long before anything turns NaN. ``StabilityGuard`` reads the structure factor
of those modes (``onset``) every ``interval`` steps and raises
``SimulationBlowUp`` naming the step, the time step and the estimated largest
stable step (``stability``). ``runner.run`` calls it.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import openmm.unit as u

from ..box import state_edges
from ..density import kernel_densities
from .onset import DEEP_AMPLIFICATION, band_power, drift_amplification, overshoot_threshold, stiff_band
from .estimate import critical_timestep


class SimulationBlowUp(RuntimeError):
    """The simulation left the regime where the scheme is valid."""


class StabilityGuard:
    """Checks a running simulation for the onset of the explicit-step instability.

    Every ``interval`` steps ``check`` reads one state and raises
    ``SimulationBlowUp`` (naming the step, the time step and the
    linear-stability estimate) when

    - the positions or the energy are NaN or infinite;
    - the stiff density modes are more structured than an ideal gas: in some
      bin of the kernel's stiff band (``onset.band_wavevectors``), the sum of
      ``|rho_k|^2/N`` over its modes and the last ``window`` checks exceeds
      the value that modes with S <= 1 pass with probability ``false_alarm``
      (``onset.overshoot_threshold``). No stable step produces that (see
      ``onset``), and past the onset S reaches 1.5-32 within a few hundred steps;
    - far past the onset, where every step scrambles those modes and S falls
      back to ~1: their linear chain, with the drift read from the forces and
      the exact free-diffusion factor, grows by more than ``DEEP_AMPLIFICATION``
      per step (``onset.drift_amplification``);
    - the energy per particle rose by more than ``energy_rise`` kT over its
      first reading (a backstop for instabilities outside the kernel's band,
      such as stiff bonds);
    - the mean kernel density exceeds ``density_limit`` times its homogeneous
      value ``Cw (N/V + w(0))`` (a backstop for a wrecked, clumped run).

    The tests read positions, forces and the box, no EoS, so they hold for any
    force in the System, either integrator, NVT and NPT; they do not use the
    estimate.

    Parameters
    ----------
    model, dynamics : KernelBDModel, BrownianDynamics
    interval : int
        Steps between checks (each costs one state read with energy and
        forces, about one force evaluation, and 20-45 ms of numpy for
        N ~ 1000-1500, docs/critical_timestep/signal_cost.md).
    window : int
        Checks pooled in the structure test (the stationary modes decorrelate
        within a few steps, so checks ``interval`` apart are independent).
    false_alarm : float
        Probability, per check and bin, that a stable run trips the test.
    density_limit : float or None
        Largest mean kernel density over its homogeneous value; None skips
        it (an inhomogeneous scene such as a free film may set its own).
    structure_test : bool or None
        Whether to run the structure test: off for a scene whose equilibrium
        structure at the kernel scale exceeds an ideal gas's, such as a
        free film's interfaces and layers, or bonded chains (their
        intrachain correlations lift S above 1: the stable chain run of
        tests/test_chains.py trips it). None (the default): on unless
        ``bond_length`` is given.
    drift_test : bool
        Whether to run the drift test; it holds for any scene (in
        equilibrium ``x_F = c (1/S - 1)`` whatever the structure, so it stays
        below 1 at a stable step).
    energy_rise : float or None
        Largest allowed rise of the energy per particle over its first
        reading, in kT (None skips it): a backstop for instabilities outside
        the kernel's band (bonds, walls). Below every measured onset the
        energy per particle stays under 2.5 kT (docs/critical_timestep/signals.md).
    bond_length : Quantity [length] or None
        The chains' b, so that the reported estimate includes the springs.
    """

    def __init__(self, model, dynamics, *, interval: int = 250, window: int = 10, false_alarm: float = 1e-6,
                 density_limit: float | None = 1.2, energy_rise: float | None = 10.0, structure_test: bool | None = None,
                 drift_test: bool = True, bond_length=None):
        if not (isinstance(interval, int) and interval >= 2):
            raise ValueError(f"the guard interval must be an int >= 2, got {interval!r}")
        if not (isinstance(window, int) and window >= 1):
            raise ValueError(f"the guard window must be a positive int, got {window!r}")
        self.model, self.dynamics = model, dynamics
        self.interval, self.window = interval, window
        if structure_test is None:  # chains, walls: their own structure lifts S above 1 in equilibrium
            structure_test = bond_length is None and not any(term.structured for term in model.terms)
        self.false_alarm, self.density_limit, self.structure_test = false_alarm, density_limit, structure_test
        self.drift_test, self.bond_length, self.energy_rise = drift_test, bond_length, energy_rise
        self._first_energy = None
        self._history = deque(maxlen=window)  # (power per bin, modes per bin) of the last checks

    def _fail(self, step: int, cause: str):
        try:
            estimate = critical_timestep(self.model, self.dynamics, bond_length=self.bond_length)
            estimate = f"{estimate.value_in_unit(u.picosecond):.4g} ps"
        except ValueError as error:
            estimate = f"not available ({error})"
        raise SimulationBlowUp(
            f"blow-up detected at step {step}: {cause}. Time step {self.dynamics.dt:.4g} ps; the "
            f"linear-stability estimate of the largest stable step is {estimate} "
            f"(docs/theory.md section 8). Use a smaller time step or a longer kernel."
        )

    def check(self, step: int, state) -> None:
        """Check one state (positions, energy and forces, read with enforcePeriodicBox=False)."""
        x = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
        energy = state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole)
        if not (math.isfinite(energy) and np.all(np.isfinite(x))):
            self._fail(step, "the energy or the positions became NaN")
        box = state_edges(state)
        if self.energy_rise is not None:
            per_particle = energy / len(x) / self.model.fluid.kT
            if self._first_energy is None:
                self._first_energy = per_particle
            elif per_particle - self._first_energy > self.energy_rise:
                self._fail(step, f"the energy per particle rose by {per_particle - self._first_energy:.3g} kT since the first check")
        if self.structure_test:
            self._check_structure(step, x, box)
        if self.drift_test:
            self._check_drift(step, x, state, box)
        if self.density_limit is not None:
            n = kernel_densities(x, box, self.model.kernel, self.model.rc, self.model.cw)
            homogeneous = self.model.cw * (len(x) / np.prod(box) + self.model.kernel.self_value(self.model.rc))
            if np.mean(n) > self.density_limit * homogeneous:
                self._fail(step, f"particles clumped: the mean kernel density is {np.mean(n) / homogeneous:.3g}x its homogeneous value")

    def _check_drift(self, step: int, x, state, box) -> None:
        forces = state.getForces(asNumpy=True).value_in_unit(u.kilojoule_per_mole / u.nanometer)
        growth = drift_amplification(x, forces, box, self.model.kernel, self.model.rc,
                                     self.dynamics.dt / self.dynamics.zeta, self.model.fluid.kT)
        if growth.max() > DEEP_AMPLIFICATION:
            self._fail(step, f"the stiff density modes grow by {growth.max():.3g}x per step (their drift, read from "
                             f"the forces, overshoots faster than diffusion damps it)")

    def _check_structure(self, step: int, x, box) -> None:
        self._history.append(band_power(x, box, self.model.kernel, self.model.rc))
        power = np.sum([p for p, _ in self._history], axis=0)
        modes = np.sum([m for _, m in self._history], axis=0)
        per_bin = self.false_alarm / len(modes)
        for b, (p, m) in enumerate(zip(power, modes)):
            if p > overshoot_threshold(int(m), per_bin):
                q_low, q_high = stiff_band(self.model.kernel)
                edges = np.linspace(q_low, q_high, len(modes) + 1)
                self._fail(step, f"the stiff density modes (k rc {edges[b]:.2f}-{edges[b + 1]:.2f}) overshoot: their "
                                 f"structure factor is {p / m:.3g} over the last {len(self._history)} checks, above "
                                 f"the ideal gas's 1, which no stable step reaches")
