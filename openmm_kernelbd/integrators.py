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

LM is built in one of two ways that make the same chain of positions in law:

- ``leimkuhler_matthews_integrator``, a ``CustomIntegrator`` (GPU platforms,
  where OpenMM compiles it into one kernel);
- ``leimkuhler_matthews_by_noise_force`` (OpenMM's CPU and Reference
  platforms): OpenMM's ``BrownianIntegrator`` at 0 K, whose step is the
  noiseless ``x + dt/zeta F``, and LM's noise added as a force
  ``(zeta/dt) sqrt(kT dt/(2 zeta)) (R_n + R_{n+1})`` by a ``PythonForce`` of
  zero energy in its own force group, ``NOISE_FORCE_GROUP``. On the CPU, a
  CustomIntegrator runs its per-DOF expressions through a generic evaluator,
  which cost 1.24x Euler's step at N = 2000 (docs/benchmarks/lm_tax); drawing
  the Gaussians (``gaussians.keyed_normals``) costs a few per cent. R_k is a function of the seed and
  the Context's step count k alone (``LeimkuhlerMatthewsNoise``), so every
  evaluation at one step (a ``getState(getForces=True)`` between steps, a
  barostat's trial box) gets the same noise, and a checkpoint, which keeps the
  step count, resumes the same chain. What it changes for a reader of the
  Context: ``getState(getForces=True)`` includes the noise unless it is asked
  for the groups ``physical_force_groups(system)``, as the package's runner
  and guard do, and the integrator's own temperature is 0 K (the barostat
  keeps its own).
"""

from __future__ import annotations

import numpy as np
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


#: The force group of LM's noise force (``leimkuhler_matthews_by_noise_force``): OpenMM's last.
NOISE_FORCE_GROUP = 31
#: The noise force's name, by which a System is recognised as integrated by LM.
NOISE_FORCE_NAME = "Leimkuhler-Matthews noise"


class LeimkuhlerMatthewsNoise:
    """A ``PythonForce`` computation: energy 0 and the force ``s_i (R_k + R_{k+1})`` at step k.

    ``s_i = sqrt(kT m_i gamma/(2 dt))`` (zero for a massless particle), so that
    a 0 K ``BrownianIntegrator``'s step ``dt/(m gamma)`` times it is LM's noise
    displacement ``sqrt(kT dt/(2 m gamma)) (R_k + R_{k+1})``. R_k, (N, 3)
    standard normals, is ``gaussians.keyed_normals(seed, k)``: a function of the
    seed and k alone. The last few are kept, since each is used in two steps.
    """

    def __init__(self, masses, temperature_k: float, gamma: float, dt: float, seed: int):
        masses = np.asarray(masses, dtype=float)
        # s_i repeated for x, y and z: numpy's multiply broadcasting an (N, 1) column over
        # (N, 3) is several times slower than one of two (N, 3) arrays
        self.scale = np.repeat(np.sqrt(units.R_KJ * temperature_k * masses * gamma / (2.0 * dt))[:, None], 3, axis=1)
        self.seed = int(seed)
        self._drawn = {}

    def gaussians(self, k: int) -> np.ndarray:
        if k not in self._drawn:
            from .gaussians import keyed_normals  # here, so that importing the package does not load numba

            self._drawn = {j: r for j, r in self._drawn.items() if k - 2 <= j <= k + 1}
            self._drawn[k] = keyed_normals(self.seed, k, np.empty(self.scale.shape))
        return self._drawn[k]

    def __call__(self, state):
        k = state.getStepCount()
        if getattr(self, "_force_step", None) != k:  # a second evaluation at one step reuses the force
            self._force = np.add(self.gaussians(k), self.gaussians(k + 1), out=getattr(self, "_force", None))
            self._force *= self.scale
            self._force_step = k
        return 0.0, self._force  # OpenMM copies it

    def __getstate__(self):
        return {"scale": self.scale, "seed": self.seed, "_drawn": {}}


def leimkuhler_matthews_by_noise_force(system: openmm.System, temperature, friction_gamma, timestep,
                                       seed: int) -> openmm.BrownianIntegrator:
    """LM as a 0 K ``BrownianIntegrator`` plus its noise as a force (module docstring).

    Adds the ``PythonForce`` (``NOISE_FORCE_NAME``, group ``NOISE_FORCE_GROUP``)
    to ``system`` and returns the integrator; ``seed`` (a positive int) sets the
    noise. Parameters are otherwise those of ``euler_maruyama_integrator``.
    """
    kelvin, gamma, dt = _settings(temperature, friction_gamma, timestep)
    if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed > 0):
        raise ValueError(f"seed must be a positive int, got {seed!r}")
    if noise_force(system) is not None:
        raise ValueError(f"the System already has a {NOISE_FORCE_NAME!r} force")
    used = {system.getForce(i).getForceGroup() for i in range(system.getNumForces())}
    if NOISE_FORCE_GROUP in used:
        raise ValueError(f"force group {NOISE_FORCE_GROUP} is taken by one of the System's forces; "
                         f"the {NOISE_FORCE_NAME} force needs it to itself")
    masses = [system.getParticleMass(i).value_in_unit(u.dalton) for i in range(system.getNumParticles())]
    force = openmm.PythonForce(LeimkuhlerMatthewsNoise(masses, kelvin, gamma, dt, seed))
    force.setName(NOISE_FORCE_NAME)
    force.setForceGroup(NOISE_FORCE_GROUP)
    system.addForce(force)
    integrator = openmm.BrownianIntegrator(0.0, gamma, dt)
    integrator.setRandomNumberSeed(int(seed))  # draws nothing that matters at 0 K; fixed all the same
    return integrator


def noise_force(system: openmm.System):
    """The System's LM noise force, or None."""
    for force in system.getForces():
        if force.getName() == NOISE_FORCE_NAME:
            return force
    return None


def physical_force_groups(system: openmm.System) -> set:
    """The force groups to read forces from: all but LM's noise force's, when the System has one."""
    return set(range(32)) - ({NOISE_FORCE_GROUP} if noise_force(system) is not None else set())


def integration_scheme(simulation) -> str:
    """'euler' or 'leimkuhler-matthews': the scheme that ``simulation``'s integrator runs."""
    integrator = simulation.integrator
    if isinstance(integrator, openmm.BrownianIntegrator):
        return "leimkuhler-matthews" if noise_force(simulation.system) is not None else "euler"
    if isinstance(integrator, openmm.CustomIntegrator):
        names = {integrator.getPerDofVariableName(i) for i in range(integrator.getNumPerDofVariables())}
        if {"R", "R_next"} <= names:
            return "leimkuhler-matthews"
    raise ValueError(f"{type(integrator).__name__} is neither of this package's integrators ({', '.join(INTEGRATORS)})")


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
