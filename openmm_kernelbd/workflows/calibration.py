"""Calibration: make the density and the diffusion exact (docs/theory.md section 7).

The kernel density of a fluid is biased (the self term, the correlation hole),
so an NPT run settles off the EoS density, and the dynamics come out slower
than Einstein's. The paper's recipe, in one call:

1. ``Cw``: renormalise the kernel, ``w -> Cw w`` (eq 27). Start from the
   one-shot estimate ``Cw = n_sim(Cw0)/n_eos * Cw0`` (eqs 28, 38), then secant
   steps on ``n_sim(Cw) = n_eos``, each in the same live Context (``Cw`` is a
   global parameter), until the density error is inside ``tolerance_sigma``
   standard errors.
2. ``C_zeta = D_sim/D_Einstein`` from the last density run; friction and time
   step are both scaled by it (eqs 39-41: same dt/zeta, same stability), which
   restores ``D = kT/zeta`` of the original friction. A confirming run
   measures it.

With ``compressibility=True`` (beyond the paper) ``Cw`` and the EoS's stiffness
are adjusted together until the measured density and the measured
compressibility (NVT pressure slope, ``measure.nvt_pressure_slope``) both
meet their targets; see ``joint_step`` and ``retarget_eos``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import openmm.unit as u

from .. import units
from ..analysis import Estimate
from ..eos import EquationOfState, Helfand, SanchezLacombe
from ..fluid import Fluid
from ..forces import CW
from .measure import Measurement, measure_run
from ..model import BrownianDynamics, KernelBDModel
from ..terms import check_needs


@dataclass(frozen=True)
class CalibrationReport:
    """What calibration did and measured (densities nm^-3, D nm^2/ps)."""

    cw: float
    c_zeta: Estimate
    cw_history: list[tuple[float, Estimate]] = field(repr=False)
    before: Measurement = field(repr=False)
    after_cw: Measurement = field(repr=False)
    after: Measurement | None = field(repr=False)
    d_target: float = math.nan

    def lines(self) -> list[str]:
        out = [f"Cw iterations (Cw, n_sim/n_eos): " + ", ".join(f"({cw:.5f}, {d.ratio_to(self.before.n_eos)})" for cw, d in self.cw_history)]
        out.append(f"Cw = {self.cw:.5f}, C_zeta = {self.c_zeta}")
        rows = [("before", self.before), ("after Cw", self.after_cw)] + ([("after Cw and C_zeta", self.after)] if self.after else [])
        for label, m in rows:
            kappa = "" if m.compressibility is None else f", kappa/kappa_eos = {m.compressibility_ratio}"
            diffusion = "" if m.diffusion is None else f", D/D_Einstein = {m.diffusion.ratio_to(self.d_target)}"
            out.append(f"{label:>20}: n/n_eos = {m.density_ratio}{kappa}{diffusion}")
        return out


def calibrate(
    model: KernelBDModel,
    dynamics: BrownianDynamics,
    n_particles: int,
    steps: int,
    out_dir,
    *,
    max_iterations: int = 6,
    tolerance_sigma: float = 2.0,
    restore_diffusion: bool = True,
    seed: int = 1,
    platform: str = "CPU",
    progress: bool = True,
    report_interval: int = 25,
    frame_interval: int = 100,
    compressibility: bool = False,
    target_density=None,
    target_compressibility=None,
    platform_properties: dict | None = None,
    chain_length: int = 1,
    bond_length=None,
    species=None,
):
    """Calibrate ``Cw`` (and, with ``restore_diffusion``, ``C_zeta``) for an NPT scene.

    The calibrated model keeps every term of ``model`` (``model.replace``);
    ``chain_length``, ``bond_length`` and ``species`` go to every System the
    calibration builds, as to ``create_simulation``, and a term that needs one
    of them is refused before anything runs when it is missing.

    Each measurement runs ``steps`` steps (equilibration is detected and cut).
    Returns the calibrated model, the calibrated dynamics and a report; run
    files go to ``out_dir/<stage>``.

    ``compressibility=True``: joint calibration. ``Cw`` and the EoS are moved
    together until the measured n_sim is within ``DENSITY_TOLERANCE`` (0.1 %)
    of ``target_density`` (Quantity [mass/length^3]) and the measured
    kappa_sim within ``COMPRESSIBILITY_TOLERANCE`` (2 %) of
    ``target_compressibility`` (Quantity [1/pressure]), each or within
    ``tolerance_sigma`` standard errors of its measurement where that is the
    coarser (then ``report.resolved`` is False and the reason says to run
    more steps); by default the targets
    are the original EoS's density and total compressibility at the
    dynamics' pressure. The new EoS is of the same kind, pinned to the target
    density at the pressure, with the total compressibility kappa_eos' that
    the iteration chooses (``retarget_eos``); the cutoff is kept. Each of at
    most ``max_iterations`` measurements is ``measure.nvt_pressure_slope``
    with ``steps`` steps per density (about 2.25 ``steps`` in all), which
    gives n_sim (where the measured P(n) meets the pressure) and kappa_sim;
    ``joint_step`` proposes the next point (Newton with Broyden updates of
    the measured response). ``restore_diffusion`` adds one NPT run of the
    result (``steps``) that checks the density a second way and gives
    C_zeta; the returned dynamics carry it. The report is a
    ``JointCalibrationReport``; it says whether both targets were met and,
    if not, why the iteration stopped.
    """
    if dynamics.pressure is None:
        raise ValueError("Cw calibration targets the EoS density at a pressure: give the dynamics a pressure (NPT)")
    if not (isinstance(max_iterations, int) and max_iterations >= 1):
        raise ValueError(f"max_iterations must be a positive int, got {max_iterations!r}")
    check_needs(model.terms, "calibrate", species=species, chain_length=chain_length)
    out = Path(out_dir)
    if compressibility:
        if chain_length != 1 or species is not None:
            raise ValueError("the joint calibration (compressibility=True) measures through nvt_pressure_slope, which builds "
                             "unbonded Systems without species: it cannot calibrate chains or a blend; use compressibility=False")
        return _calibrate_jointly(model, dynamics, n_particles, steps, out, target_density=target_density,
                                  target_compressibility=target_compressibility, max_iterations=max_iterations,
                                  restore_diffusion=restore_diffusion, seed=seed, platform=platform,
                                  platform_properties=platform_properties, progress=progress,
                                  report_interval=report_interval, frame_interval=frame_interval,
                                  tolerance_sigma=tolerance_sigma)
    if target_density is not None or target_compressibility is not None:
        raise ValueError("target_density and target_compressibility are the joint calibration's: pass compressibility=True")
    system_options = dict(chain_length=chain_length, bond_length=bond_length, species=species)
    simulation = model.create_simulation(n_particles, dynamics, seed=seed, platform=platform,
                                         platform_properties=platform_properties, **system_options)

    def measure(stage, dyn=dynamics):
        return measure_run(model, dyn, n_particles, steps, out / stage, report_interval=report_interval,
                           frame_interval=frame_interval, progress=progress, simulation=simulation)

    cw = model.cw
    before = last = measure("cw0")
    n_eos = before.n_eos
    history = [(cw, before.density)]
    previous = None
    for iteration in range(1, max_iterations + 1):
        if abs(last.density.value - n_eos) <= tolerance_sigma * last.density.error:
            break
        cw = _next_cw(cw, last.density.value, previous, n_eos)
        previous = history[-1]
        simulation.context.setParameter(CW, cw)
        last = measure(f"cw{iteration}")
        history.append((cw, last.density))
    after_cw = last
    calibrated_model = model.replace(cw=cw)
    d_target = after_cw.d_einstein
    c_zeta = after_cw.diffusion.ratio_to(d_target) if after_cw.diffusion else Estimate(1.0, math.inf)
    calibrated = dynamics
    after = None
    if restore_diffusion and after_cw.diffusion is not None:
        calibrated = replace_dynamics(dynamics, c_zeta.value)
        integrator = simulation.integrator
        integrator.setFriction(calibrated.zeta / model.fluid.mass)
        integrator.setStepSize(calibrated.dt)
        after = measure("czeta", calibrated)
    report = CalibrationReport(cw, c_zeta, history, before, after_cw, after, d_target)
    return calibrated_model, calibrated, report


def _next_cw(cw: float, n_sim: float, previous: tuple[float, Estimate] | None, n_eos: float) -> float:
    """Secant on n_sim(Cw) = n_eos; the mean-field step (eq 28) when there is no
    previous point or the secant slope has the wrong sign (noise)."""
    mean_field = cw * n_sim / n_eos
    if previous is None:
        return mean_field
    cw0, n0 = previous[0], previous[1].value
    if cw == cw0:
        return mean_field
    slope = (n_sim - n0) / (cw - cw0)
    if slope >= 0:  # more Cw must mean a lower box density
        return mean_field
    return cw + (n_eos - n_sim) / slope


def replace_dynamics(dynamics: BrownianDynamics, c_zeta: float) -> BrownianDynamics:
    """Friction and time step both scaled by C_zeta (eqs 39-41)."""
    return replace(dynamics, friction=dynamics.friction * c_zeta, timestep=dynamics.timestep * c_zeta)


# ----------------------------------------------------------------------------------------
# Joint calibration: the density and the compressibility (beyond the paper)
# ----------------------------------------------------------------------------------------

#: Stop when the measured n_sim is within this fraction of the target density (issue 13).
DENSITY_TOLERANCE = 1e-3
#: Stop when the measured kappa_sim is within this fraction of the target compressibility.
COMPRESSIBILITY_TOLERANCE = 0.02

#: Prior Jacobian of (ln n_sim, ln kappa_sim) on (ln Cw, ln kappa_eos'): the box density
#: goes as 1/Cw (eq 28) and the fluid's compressibility follows the EoS's. Broyden's
#: updates replace it with the measured response from the second point on.
PRIOR_JACOBIAN = np.array([[-1.0, 0.0], [0.0, 1.0]])
#: Largest change of ln Cw or ln kappa_eos' in one step (a factor 2): a noisy secant
#: must not throw the EoS to where the time step is unstable.
MAX_LOG_STEP = math.log(2.0)


#: Below this measured d ln kappa_sim/d ln kappa_eos' the iteration stops: the fluid's
#: compressibility no longer answers to the EoS (W100t at Nc = 64: 0.05), and chasing the
#: target with ever stiffer EoS only drives the time step towards instability.
MIN_COMPRESSIBILITY_RESPONSE = 0.2
#: The response is judged only after a step that moved ln kappa_eos' by at least this much.
MIN_PROBE = 0.2


def _within(limit: float, tolerance: float, sigmas: float) -> str:
    """How a target was met: within its tolerance, or within ``sigmas`` errors of a coarser measurement."""
    if limit <= tolerance:
        return f"within {tolerance:g}"
    return (f"within {sigmas:g} standard errors of its measurement, {limit:.3g}: the {tolerance:g} tolerance is finer than "
            "this run length resolves; run more steps to meet it")


@dataclass(frozen=True)
class JointPoint:
    """One measurement of the joint iteration: the parameters and what the NVT slope gave.

    ``kappa_parameter`` is the total compressibility [nm^3 mol/kJ] that the EoS itself
    has at the target density (the EoS is pinned to the target density at the pressure);
    ``density`` [nm^-3] is where the fluid's measured P(n) meets the pressure and
    ``compressibility`` [nm^3 mol/kJ] is kappa_sim there; ``dt_ratio`` is dt over the
    linear-stability estimate of the critical step for this EoS.
    """

    cw: float
    kappa_parameter: float
    density: Estimate
    compressibility: Estimate
    dt_ratio: float
    cpu_seconds: float


@dataclass(frozen=True)
class JointCalibrationReport:
    """What ``calibrate(..., compressibility=True)`` did (nm^-3, nm^3 mol/kJ, nm^2/ps)."""

    cw: float
    eos: EquationOfState
    target_density: float
    target_compressibility: float
    history: list[JointPoint] = field(repr=False)
    converged: bool
    reason: str
    after: Measurement | None = field(default=None, repr=False)
    c_zeta: Estimate | None = None
    #: Converged within the fixed tolerances themselves, not only within the last measurement's resolution.
    resolved: bool = False

    @property
    def density_ratio(self) -> Estimate:
        """n_sim/n_target of the returned model (the last measurement)."""
        return self.history[-1].density.ratio_to(self.target_density)

    @property
    def compressibility_ratio(self) -> Estimate:
        """kappa_sim/kappa_target of the returned model (the last measurement)."""
        return self.history[-1].compressibility.ratio_to(self.target_compressibility)

    def lines(self) -> list[str]:
        per_gpa = units.as_compressibility(1.0).value_in_unit(u.gigapascal**-1)
        out = [f"targets: n = {self.target_density:.6g} nm^-3, kappa = {self.target_compressibility * per_gpa:.4g} GPa^-1"]
        for k, p in enumerate(self.history):
            out.append(
                f"  {k}: Cw = {p.cw:.5f}, kappa_eos' = {p.kappa_parameter * per_gpa:.4g} GPa^-1, dt/dt_crit = {p.dt_ratio:.3f}"
                f" -> n_sim/n_t = {p.density.ratio_to(self.target_density)}, kappa_sim/kappa_t = {p.compressibility.ratio_to(self.target_compressibility)}"
            )
        out.append(f"{'converged' if self.converged else 'NOT converged'}: {self.reason}")
        out.append(f"Cw = {self.cw:.5f}, EoS = {self.eos!r}")
        if self.after is not None:
            diffusion = "" if self.after.diffusion is None else f", D/D_Einstein = {self.after.diffusion_ratio}"
            out.append(f"NPT check: n/n_t = {self.after.density.ratio_to(self.target_density)}{diffusion}, C_zeta = {self.c_zeta}")
        return out


def retarget_eos(fluid: Fluid, number_density: float, compressibility: float, pressure: float) -> EquationOfState:
    """An EoS of the same kind as ``fluid.eos`` whose own state at ``pressure`` has
    ``number_density`` [nm^-3] and total compressibility ``compressibility`` [nm^3 mol/kJ].

    Helfand: new ``density`` and ``compressibility`` (eqs 44-46, ``Helfand.for_target``).
    Sanchez-Lacombe: new P* and rho*, T* kept. Scaling P* scales the whole excess free
    energy at a fixed reduced state, so it sets the stiffness without changing the shape
    of phi(rho/rho*) (T/T* fixes the shape: its curvature and higher derivatives); rho*
    then moves the density back, as rho_eos is nearly proportional to it at P << P*.
    Both are solved together by fixed-point steps that are exact in the reduced state.
    """
    eos, mass, kT = fluid.eos, fluid.mass, fluid.kT
    stiffness = 1.0 / compressibility - number_density * kT  # the excess part, 1/kappa_ex
    if not stiffness > 0:
        raise ValueError(
            f"a compressibility of {units.as_compressibility(compressibility)} at {number_density:.6g} nm^-3 "
            "is above the ideal gas's: no excess free energy reaches it"
        )
    if isinstance(eos, Helfand):
        return Helfand.for_target(units.as_mass_density(mass * number_density), units.as_compressibility(compressibility),
                                  particle_mass=fluid.particle_mass, temperature=fluid.temperature,
                                  pressure=units.as_pressure(pressure))
    if isinstance(eos, SanchezLacombe):
        t_star, p_star, rho_star = eos._t_star, eos._p_star, eos._rho_star
        for _ in range(200):
            trial = Fluid(_sanchez_lacombe(t_star, p_star, rho_star), particle_mass=fluid.particle_mass, temperature=fluid.temperature)
            n_eos = trial.equilibrium_number_density(pressure)
            excess = float(trial.eos.excess_inverse_compressibility(mass * n_eos, fluid.kelvin))
            if abs(n_eos / number_density - 1) < 1e-13 and abs(excess / stiffness - 1) < 1e-13:
                return trial.eos
            rho_star *= number_density / n_eos
            p_star *= stiffness / excess
        raise ValueError(f"no Sanchez-Lacombe P*, rho* found for {number_density:.6g} nm^-3 and {units.as_compressibility(compressibility)}")
    raise TypeError(f"joint calibration knows Helfand and Sanchez-Lacombe, not {type(eos).__name__}")


def _sanchez_lacombe(t_star: float, p_star: float, rho_star: float) -> SanchezLacombe:
    return SanchezLacombe(temperature=t_star * u.kelvin, pressure=units.as_pressure(p_star),
                          density=units.as_mass_density(rho_star))


def joint_step(points, target_density: float, target_compressibility: float, prior=PRIOR_JACOBIAN) -> tuple[float, float]:
    """The next (Cw, kappa_eos') from the measurements so far: a Newton step on the
    residual r = (ln n_sim/n_t, ln kappa_sim/kappa_t) in x = (ln Cw, ln kappa_eos').

    ``points`` are (cw, kappa_parameter, n_sim, kappa_sim) in order. The Jacobian starts
    at ``prior`` and takes one Broyden update per measured step (the measured secant
    replaces the assumed response along the direction moved); if noise gives it the
    wrong signs on the diagonal (more Cw must lower the density, a stiffer EoS must lower
    kappa_sim) or makes it singular, the prior is used. Each step is capped at
    ``MAX_LOG_STEP`` per coordinate.
    """
    x = np.array([[math.log(p[0]), math.log(p[1])] for p in points])
    r = np.array([[math.log(p[2] / target_density), math.log(p[3] / target_compressibility)] for p in points])
    jacobian = measured_jacobian(points, prior)
    if not (jacobian[0, 0] < 0 < jacobian[1, 1] and np.linalg.det(jacobian) < 0):
        jacobian = np.array(prior, dtype=float)
    step = np.clip(-np.linalg.solve(jacobian, r[-1]), -MAX_LOG_STEP, MAX_LOG_STEP)
    cw, kappa = np.exp(x[-1] + step)
    return float(cw), float(kappa)


def measured_jacobian(points, prior=PRIOR_JACOBIAN) -> np.ndarray:
    """d(ln n_sim, ln kappa_sim)/d(ln Cw, ln kappa_eos'): ``prior`` with one Broyden
    update per step between consecutive ``points`` (cw, kappa_parameter, n_sim, kappa_sim)."""
    x = np.array([[math.log(p[0]), math.log(p[1])] for p in points])
    v = np.array([[math.log(p[2]), math.log(p[3])] for p in points])
    jacobian = np.array(prior, dtype=float)
    for k in range(1, len(points)):
        dx, dv = x[k] - x[k - 1], v[k] - v[k - 1]
        if dx @ dx > 0:
            jacobian = jacobian + np.outer(dv - jacobian @ dx, dx) / (dx @ dx)
    return jacobian


def _calibrate_jointly(model, dynamics, n_particles, steps, out, *, target_density, target_compressibility,
                       max_iterations, restore_diffusion, seed, platform, platform_properties, progress,
                       report_interval, frame_interval, tolerance_sigma):
    from .measure import nvt_pressure_slope
    from ..stability.estimate import critical_timestep

    fluid = model.fluid
    pressure = units.pressure(dynamics.pressure)
    n_t = fluid.equilibrium_number_density(pressure) if target_density is None else \
        units.positive(target_density, "target_density", units.mass_density, "the target density") / fluid.mass
    kappa_t = 1.0 / float(fluid.inverse_compressibility(n_t)) if target_compressibility is None else \
        units.positive(target_compressibility, "target_compressibility", units.compressibility, "the target compressibility")

    def build(cw, kappa_parameter):
        eos = retarget_eos(fluid, n_t, kappa_parameter, pressure)
        new_fluid = Fluid(eos, particle_mass=fluid.particle_mass, temperature=fluid.temperature)
        return model.replace(fluid=new_fluid, cw=cw)

    cw, kappa_parameter = model.cw, kappa_t
    history, raw = [], []
    converged, resolved, reason = False, False, f"{max_iterations} measurements did not reach the targets"
    for iteration in range(max_iterations):
        candidate = build(cw, kappa_parameter)
        dt_ratio = dynamics.dt / critical_timestep(candidate, dynamics).value_in_unit(u.picosecond)
        if dt_ratio >= 1.0:
            reason = (f"the next step asks for kappa_eos' = {units.as_compressibility(kappa_parameter)}, whose critical "
                      f"time step is below dt ({dt_ratio:.2f} x the estimate): use a smaller time step")
            break
        slope = nvt_pressure_slope(candidate, dynamics, n_particles, steps, seed=seed + iteration, platform=platform,
                                   platform_properties=platform_properties, backend="auto", progress=progress)
        point = JointPoint(cw, kappa_parameter, slope.equilibrium_density, slope.equilibrium_compressibility, dt_ratio, slope.cpu_seconds)
        history.append(point)
        raw.append((cw, kappa_parameter, point.density.value, point.compressibility.value))
        calibrated_model = candidate
        density_error = point.density.value / n_t - 1.0
        kappa_error = point.compressibility.value / kappa_t - 1.0
        # a tolerance finer than the measurement resolves would make stopping a coin flip: each
        # target is met within its tolerance or, where the measurement is coarser, within
        # tolerance_sigma of its own error, and the reason says which (and to run longer)
        density_limit = max(DENSITY_TOLERANCE, tolerance_sigma * point.density.error / n_t)
        kappa_limit = max(COMPRESSIBILITY_TOLERANCE, tolerance_sigma * point.compressibility.error / kappa_t)
        if abs(density_error) <= density_limit and abs(kappa_error) <= kappa_limit:
            converged = True
            resolved = abs(density_error) <= DENSITY_TOLERANCE and abs(kappa_error) <= COMPRESSIBILITY_TOLERANCE
            reason = (f"measured n_sim/n_t - 1 = {density_error:+.2e} ({_within(density_limit, DENSITY_TOLERANCE, tolerance_sigma)}) "
                      f"and kappa_sim/kappa_t - 1 = {kappa_error:+.3f} "
                      f"({_within(kappa_limit, COMPRESSIBILITY_TOLERANCE, tolerance_sigma)})")
            break
        response = measured_jacobian(raw)[1, 1]
        if len(raw) >= 2 and abs(math.log(raw[-1][1] / raw[-2][1])) >= MIN_PROBE and response < MIN_COMPRESSIBILITY_RESPONSE:
            reason = (f"kappa_sim barely follows the EoS (d ln kappa_sim/d ln kappa_eos' = {response:.2f} measured, below "
                      f"{MIN_COMPRESSIBILITY_RESPONSE}): the kernel is too short for any EoS stiffness to reach the target")
            break
        cw, kappa_parameter = joint_step(raw, n_t, kappa_t)
    if not history:
        raise ValueError(f"joint calibration could not start: {reason}")
    after, c_zeta, calibrated = None, None, dynamics
    if restore_diffusion:
        simulation = calibrated_model.create_simulation(n_particles, dynamics, seed=seed, platform=platform,
                                                        platform_properties=platform_properties)
        after = measure_run(calibrated_model, dynamics, n_particles, steps, Path(out) / "joint", report_interval=report_interval,
                            frame_interval=frame_interval, progress=progress, simulation=simulation)
        if after.diffusion is not None:
            c_zeta = after.diffusion_ratio
            calibrated = replace_dynamics(dynamics, c_zeta.value)
    report = JointCalibrationReport(calibrated_model.cw, calibrated_model.fluid.eos, n_t, kappa_t, history, converged, reason, after, c_zeta,
                                    resolved)
    return calibrated_model, calibrated, report
