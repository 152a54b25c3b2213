"""Integrators of overdamped (Brownian) Langevin dynamics, made by one factory.

Two schemes, both one force evaluation per step, both with the particle
friction ``zeta = m * gamma`` (OpenMM's convention: ``gamma`` in 1/ps, ``m``
the particle mass in dalton):

``"euler"`` (Euler-Maruyama, the paper's eq 30, OpenMM's ``BrownianIntegrator``)::

    x_{n+1} = x_n + dt/zeta F(x_n) + sqrt(2 kT dt/zeta) R_{n+1}

``"leimkuhler-matthews"`` (the high-friction limit of BAOAB; Leimkuhler &
Matthews, Appl. Math. Res. Express 2013, 34)::

    x_{n+1} = x_n + dt/zeta F(x_n) + sqrt(kT dt/(2 zeta)) (R_n + R_{n+1})

with ``R`` independent standard Gaussians per degree of freedom, each used in
two consecutive steps. What that buys and what it does not:

- Configurational averages (density, energy, pressure, ``<x^2>`` in a well)
  carry an O(dt^2) error instead of Euler's O(dt); for a harmonic well the
  stationary variance is exactly ``kT/k`` at every stable step (Euler's is
  ``(kT/k)/(1 - dt k/(2 zeta))``), see tests/test_integrators.py.
- One step's displacement has the noise variance ``kT dt/zeta`` per dimension,
  half Euler's ``2 kT dt/zeta``, because R_n is shared with the previous step.
  Over n steps the noise telescopes to ``sqrt(kT dt/(2 zeta)) (R_0 + 2 R_1 +
  ... + 2 R_{n-1} + R_n)``: a free particle's mean-squared displacement is
  ``2 (kT/zeta) (t - dt/2)`` per dimension (between any two frames), so the
  slope of the MSD, which ``analysis.self_diffusion`` fits as ``6 D t + c``,
  gives Einstein's ``D = kT/zeta``. Do not estimate D from single-step
  displacements, or from MSD/6t at short t, with this scheme.
- Both are stable for a harmonic stiffness ``k`` while ``dt k/zeta < 2``.

Using one with the model: ``BrownianDynamics(..., integrator="leimkuhler-matthews")``;
``KernelBDModel.create_simulation`` builds the integrator the dynamics name.
"""

from __future__ import annotations

import openmm
import openmm.unit as u

from . import units


#: The names ``make_integrator`` knows.
INTEGRATORS = ("euler", "leimkuhler-matthews")


def _plain(value, unit, name) -> float:
    """``value`` in ``unit`` if a Quantity; a bare number is taken to be in it
    already, as OpenMM's own integrators do."""
    if u.is_quantity(value):
        if not value.unit.is_compatible(unit):
            raise TypeError(f"{name} has unit {value.unit}, which is not a {unit.get_name()!r}-like unit")
        value = value.value_in_unit(unit)
    value = float(value)
    if not value > 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return value


def _settings(temperature, friction_gamma, timestep) -> tuple[float, float, float]:
    """(T [K], gamma [1/ps], dt [ps]) from Quantities or OpenMM-unit floats."""
    return (
        _plain(temperature, u.kelvin, "temperature"),
        _plain(friction_gamma, u.picosecond**-1, "friction_gamma"),
        _plain(timestep, u.picosecond, "timestep"),
    )


def euler_maruyama_integrator(temperature, friction_gamma, timestep) -> openmm.BrownianIntegrator:
    """OpenMM's ``BrownianIntegrator``: explicit Euler-Maruyama (docs/theory.md eq 6.1).

    Parameters
    ----------
    temperature : Quantity [temperature] or float [K]
    friction_gamma : Quantity [1/time] or float [1/ps]
        ``zeta/m``; the per-particle friction is ``zeta = m * gamma``.
    timestep : Quantity [time] or float [ps]
    """
    return openmm.BrownianIntegrator(*_settings(temperature, friction_gamma, timestep))


def leimkuhler_matthews_integrator(temperature, friction_gamma, timestep) -> openmm.CustomIntegrator:
    """The Leimkuhler-Matthews scheme for overdamped Langevin, a ``CustomIntegrator``.

    ``x += dt/(m gamma) F + sqrt(kT dt/(2 m gamma)) (R_n + R_{n+1})`` per
    degree of freedom; ``R_{n+1}`` is kept in the per-DOF variable ``R`` and
    reused as ``R_n`` at the next step. The first step draws ``R_0`` (the
    global flag ``initialized`` is then set to 1; after
    ``context.reinitialize(preserveState=False)``, which zeroes ``R`` but
    keeps the flag, set it back to 0). Massless particles stay
    put, as under ``BrownianIntegrator``; velocities are set to the step's
    displacement over dt, as ``BrownianIntegrator`` sets them. Constraints
    are not supported (the model has none).

    Parameters are those of ``euler_maruyama_integrator``. The settings are
    the integrator's global variables ``kT`` [kJ/mol] and ``gamma`` [1/ps];
    seed it with ``setRandomNumberSeed``.
    """
    kelvin, gamma, dt = _settings(temperature, friction_gamma, timestep)
    integrator = openmm.CustomIntegrator(dt)
    integrator.addGlobalVariable("kT", units.R_KJ * kelvin)
    integrator.addGlobalVariable("gamma", gamma)
    integrator.addGlobalVariable("initialized", 0.0)
    integrator.addPerDofVariable("R", 0.0)  # R_n: drawn last step, used again in this one
    integrator.addPerDofVariable("R_next", 0.0)
    integrator.addUpdateContextState()  # lets a MonteCarloBarostat move the box, as in BrownianIntegrator
    integrator.beginIfBlock("initialized = 0")
    integrator.addComputePerDof("R", "gaussian")
    integrator.addComputeGlobal("initialized", "1")
    integrator.endBlock()
    integrator.addComputePerDof("R_next", "gaussian")
    # v is the step's displacement over dt; select(m, ...) leaves massless particles in
    # place (the untaken branch divides by zero, harmlessly).
    integrator.addComputePerDof("v", "select(m, f/(m*gamma) + sqrt(kT/(2*m*gamma*dt))*(R + R_next), 0)")
    integrator.addComputePerDof("x", "x + dt*v")
    integrator.addComputePerDof("R", "R_next")
    return integrator


_FACTORIES = {"euler": euler_maruyama_integrator, "leimkuhler-matthews": leimkuhler_matthews_integrator}


def make_integrator(name: str, temperature, friction_gamma, timestep) -> openmm.Integrator:
    """The integrator called ``name`` ('euler' or 'leimkuhler-matthews').

    Parameters are those of ``euler_maruyama_integrator``. Unknown names raise
    ``ValueError`` listing the choices.
    """
    if name not in _FACTORIES:
        raise ValueError(f"unknown integrator {name!r}; choose one of {', '.join(map(repr, INTEGRATORS))}")
    return _FACTORIES[name](temperature, friction_gamma, timestep)


#: Per-dimension variance of one step's noise, in units of kT dt/zeta: what a
#: healthy single-step displacement looks like (the stability guard's yardstick).
STEP_NOISE_VARIANCE = {"euler": 2.0, "leimkuhler-matthews": 1.0}
