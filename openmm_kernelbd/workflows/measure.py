"""Measure a scene: run it, then compare with the exact EoS and Einstein values.

``measure_run`` runs one simulation with a ``KernelStateReporter`` CSV and an
unwrapped DCD (with ``topology.pdb`` beside it) in a folder, then reads them back (docs/theory.md section 11):

- density: box number density N/V, equilibration cut, block error, against
  n_eos (NPT: the EoS density at the pressure; NVT: the box density);
- compressibility from NPT volume fluctuations (NPT only) and, with
  ``compressibility_steps``, from the NVT pressure slope at the measured
  density (``nvt_pressure_slope``), both against the EoS total
  compressibility at the measured density;
- self-diffusion from the MSD, against Einstein's kT/zeta.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import contextlib
import ctypes
import dataclasses
import math
import os
import sys
import warnings

import mdtraj
import numpy as np
import openmm.app as app
import openmm.unit as u
from tqdm.auto import tqdm

from .. import analysis, units
from ..analysis import Estimate
from ..analysis.pressure_line import PressureCurve
from ..analysis.statistics import MIN_SERIES_LENGTH
from ..forces.customgb import CW
from ..kernels import kernel_transform
from ..pressure import pressure_by_volume_scaling, pressure_tensor
from ..running.checkpoint import resume as resume_from
from ..running.reporters import KernelStateReporter
from ..running.runner import run
from ..stability.guard import SimulationBlowUp, StabilityGuard
from ..terms import build_of, check_needs, refuse, require

#: The checkpoint file of a run folder (``measure_run(..., checkpoint_interval=k)``).
CHECKPOINT = "checkpoint.chk"

#: The fewest trajectory frames from which a diffusion coefficient is fitted.
MIN_DIFFUSION_FRAMES = 10


@dataclass(frozen=True)
class Measurement:
    """What one run measured [nm^-3, nm^3 mol/kJ, nm^2/ps] and the exact values."""

    density: Estimate
    compressibility: Estimate | None
    diffusion: Estimate | None
    n_eos: float
    kappa_eos: float  # at the measured density
    d_einstein: float
    pressure_slope: Estimate | None = None  # kappa_sim/kappa_eos by the NVT pressure slope

    @property
    def density_ratio(self) -> Estimate:
        return self.density.ratio_to(self.n_eos)

    @property
    def compressibility_ratio(self) -> Estimate | None:
        return None if self.compressibility is None else self.compressibility.ratio_to(self.kappa_eos)

    @property
    def diffusion_ratio(self) -> Estimate | None:
        return None if self.diffusion is None else self.diffusion.ratio_to(self.d_einstein)

    def lines(self) -> list[str]:
        out = [f"n_sim/n_eos             = {self.density_ratio}"]
        if self.pressure_slope is not None:
            out.append(f"kappa_sim/kappa_eos     = {self.pressure_slope}   (NVT pressure slope at n_sim; kappa_eos at n_sim)")
        if self.compressibility is not None:
            out.append(f"kappa_sim/kappa_eos     = {self.compressibility_ratio}   (NPT volume fluctuations, cross-check)")
        if self.diffusion is not None:
            out.append(f"D_sim/D_Einstein        = {self.diffusion_ratio}")
        return out


def read_state(path) -> dict[str, np.ndarray]:
    """The columns of a ``KernelStateReporter`` CSV as float arrays."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.atleast_1d(data[name]) for name in data.dtype.names}


def check_run_lengths(n_steps, report_interval, frame_interval, compressibility_steps: int = 0) -> None:
    """Refuse, before anything runs, a run whose files ``analyse_run`` could not read.

    The density needs ``2 MIN_SERIES_LENGTH`` rows of state.csv (the
    equilibration cut, ``analysis.detect_equilibration``), the MSD two frames,
    the pressure slope 20 samples of each of its runs.
    """
    for name, value in (("n_steps", n_steps), ("report_interval", report_interval), ("frame_interval", frame_interval)):
        if not (isinstance(value, int) and not isinstance(value, bool) and value > 0):
            raise ValueError(f"{name} must be a positive int of steps, got {value!r}")
    rows = 2 * MIN_SERIES_LENGTH
    if n_steps // report_interval < rows:
        raise ValueError(f"{n_steps} steps with a state row every {report_interval} give {n_steps // report_interval} rows; "
                         f"the density needs at least {rows}: run at least {rows * report_interval} steps or report more often")
    if n_steps // frame_interval < 2:
        raise ValueError(f"{n_steps} steps with a frame every {frame_interval} give {n_steps // frame_interval} trajectory "
                         f"frames; the diffusion needs at least 2 (and {MIN_DIFFUSION_FRAMES} to fit D): "
                         f"give a frame interval of at most {n_steps // 2} steps")
    if compressibility_steps and not compressibility_steps >= 20 * SLOPE_SAMPLE_INTERVAL:
        raise ValueError(f"the pressure slope needs at least {20 * SLOPE_SAMPLE_INTERVAL} steps per run "
                         f"(20 samples every {SLOPE_SAMPLE_INTERVAL}), got {compressibility_steps} (0 skips it)")


def measure_run(
    model,
    dynamics,
    n_particles: int,
    n_steps: int,
    out_dir,
    *,
    report_interval: int = 50,
    frame_interval: int = 100,
    seed: int = 1,
    platform: str = "CPU",
    progress: bool = True,
    guard: StabilityGuard | None = None,
    plot: bool = True,
    box_length=None,
    simulation=None,
    checkpoint_interval: int | None = None,
    resume: bool | str = False,
    compressibility_steps: int = 0,
    chain_length: int = 1,
    bond_length=None,
    species=None,
) -> Measurement:
    """Run ``n_steps`` and measure; files go to ``out_dir`` (state.csv, trajectory.dcd, summary.png).

    ``chain_length``, ``bond_length`` and ``species`` build the Simulation as
    in ``create_simulation`` (a term that needs one of them and lacks it is
    refused before anything runs); a given ``simulation`` brings its own.

    With ``compressibility_steps`` > 0 the compressibility is also measured by
    ``nvt_pressure_slope`` at the run's measured density (three NVT runs of that
    many steps each, from the EoS box; no density search needed).

    A ready ``simulation`` may be passed (for a live Context, e.g. after a Cw
    change); otherwise one is created from ``model`` and ``dynamics`` in a box
    of ``box_length`` (default: the EoS density at the dynamics' pressure, the
    reference density in NVT).

    ``checkpoint_interval`` saves ``out_dir/checkpoint.chk`` every that many
    steps and at the end. ``resume`` continues a killed run of the same
    settings from that checkpoint to step ``n_steps``: state.csv and
    trajectory.dcd are cut back to the checkpoint's step and continued (with no
    checkpoint there, the run starts from step 0; it says which). A checkpoint
    that does not match its manifest is refused (``checkpoint.CheckpointError``);
    ``resume="previous"`` continues from the one before it instead.
    """
    check_run_lengths(n_steps, report_interval, frame_interval, compressibility_steps)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    npt = dynamics.pressure is not None
    if simulation is None:
        check_needs(model.terms, "measure_run", species=species, chain_length=chain_length)
        simulation = model.create_simulation(n_particles, dynamics, box_length=box_length, seed=seed, platform=platform,
                                             chain_length=chain_length, bond_length=bond_length, species=species)
    build = build_of(simulation)
    volume = simulation.context.getState().getPeriodicBoxVolume().value_in_unit(u.nanometer**3)
    n_eos = model.fluid.equilibrium_number_density(units.pressure(dynamics.pressure)) if npt else n_particles / volume
    state_csv, dcd, checkpoint = out / "state.csv", out / "trajectory.dcd", out / CHECKPOINT
    if resume:
        if (checkpoint.exists() or resume == "previous") and not state_csv.exists():
            raise ValueError(f"cannot resume from {checkpoint}: {state_csv} is missing")
        step = resume_from(simulation, checkpoint, state_csv, dcd, previous=resume == "previous")
        print(f"no checkpoint in {out}: starting at step 0" if step is None else
              f"resumed from step {step} ({checkpoint.name}{'.prev' if resume == 'previous' else ''}, verified against its manifest)")
        resume = step is not None
    write_topology_pdb(simulation, out / "topology.pdb")
    steps = max(n_steps - simulation.currentStep, 0) if resume else n_steps
    reporter = KernelStateReporter(state_csv, report_interval, model, append=resume)
    # a run killed before its first frame leaves an empty DCD (the header comes with the first frame)
    append_frames = resume and dcd.exists() and dcd.stat().st_size > 0
    trajectory = app.DCDReporter(str(dcd), frame_interval, append=append_frames, enforcePeriodicBox=False)
    simulation.reporters.extend([reporter, trajectory])
    try:
        run(simulation, steps, guard or StabilityGuard(model, dynamics, bond_length=_bond_quantity(build)), progress=progress,
            checkpoint=checkpoint if checkpoint_interval else None, checkpoint_interval=checkpoint_interval)  # fmt: skip
    finally:
        simulation.reporters.remove(reporter)
        simulation.reporters.remove(trajectory)
        reporter.close()
        with contextlib.suppress(OSError):  # a failed flush (a full disk): the run's own error says so, no __del__ traceback
            trajectory._out.close()  # DCDReporter has no close()
        del trajectory
    measurement = analyse_run(model, dynamics, n_particles, n_eos, state_csv, dcd, frame_interval, out / "summary.png" if plot else None)
    if compressibility_steps:
        slope = nvt_pressure_slope(model, dynamics, n_particles, compressibility_steps, seed=seed, platform=platform,
                                   number_density=measurement.density.value * u.nanometer**-3, progress=progress)
        measurement = dataclasses.replace(measurement, pressure_slope=slope.ratio)
    return measurement


def _bond_quantity(build):
    """The build's chain bond length as a Quantity (the guard's estimate includes the springs), or None."""
    return None if build.bond_length is None else build.bond_length * u.nanometer


def write_topology_pdb(simulation, path) -> None:
    """The Simulation's topology and current positions as PDB, so ``mdtraj.load(dcd, top=path)`` works."""
    positions = simulation.context.getState(getPositions=True).getPositions()
    with open(path, "w") as handle:
        app.PDBFile.writeFile(simulation.topology, positions, handle)


def analyse_run(model, dynamics, n_particles: int, n_eos: float, state_csv, dcd, frame_interval: int, png=None) -> Measurement:
    """Measurement from a run's files; a figure to ``png`` if given.

    ``frame_interval`` is the steps between DCD frames (mdtraj does not read
    OpenMM's DCD time stamps in ps, so the frame spacing is given here).
    """
    state = read_state(state_csv)
    number_density = n_particles / state["volume_nm3"]
    npt = dynamics.pressure is not None
    compressibility = None
    if npt:
        compressibility = analysis.compressibility_from_volume_fluctuations(state["volume_nm3"], model.fluid.kelvin)
    box = state["volume_nm3"][0] ** (1 / 3)
    topology = mdtraj.Topology.from_openmm(model.create_topology(n_particles, box * u.nanometer))
    with _quiet_stdout():  # mdtraj's DCD reader prints "dcdplugin) ..." lines from C
        frames = mdtraj.load_dcd(str(dcd), top=topology)
    frame_ps = frame_interval * dynamics.dt
    lags, msd = analysis.mean_squared_displacement(frames, frame_ps)
    diffusion = analysis.self_diffusion(frames, frame_ps) if len(lags) >= MIN_DIFFUSION_FRAMES else None
    density = analysis.equilibrium_density(number_density)
    measurement = Measurement(
        density=density,
        compressibility=compressibility,
        diffusion=diffusion,
        n_eos=n_eos,
        kappa_eos=1.0 / float(model.fluid.inverse_compressibility(density.value)),
        d_einstein=analysis.einstein_diffusion(model.fluid.kelvin, dynamics.zeta),
    )
    if png is not None:
        _plot(state, number_density, n_eos, lags, msd, measurement.d_einstein, png)
    return measurement


@contextlib.contextmanager
def _quiet_stdout():
    """Send file descriptor 1 (where C code prints) to /dev/null for the block."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        libc.fflush(None)  # C's buffered printf output goes to /dev/null, not out after the block
        os.dup2(saved, 1)
        os.close(saved)


def _plot(state, number_density, n_eos, lags, msd, d_einstein, png) -> None:
    # The Agg canvas is used explicitly, so importing this module never changes
    # pyplot's backend (a Jupyter user's inline plots keep working).
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    time_ns = state["time_ps"] / 1000.0
    figure = Figure(figsize=(7, 9), constrained_layout=True)
    FigureCanvasAgg(figure)
    top, middle, bottom = figure.subplots(3, 1)
    top.plot(time_ns, number_density / n_eos, lw=1, label="box density N/V")
    top.plot(time_ns, state["mean_kernel_density_nm3"] / n_eos, lw=1, label="mean kernel density (self term included)")
    top.axhline(1.0, color="k", ls="--", lw=1, label="EoS")
    top.set_ylabel("density / n_eos")
    top.legend(fontsize=8)
    middle.plot(time_ns, state["energy_per_particle_kj_mol"], lw=1)
    middle.set_ylabel("energy per particle [kJ/mol]")
    middle.set_xlabel("time [ns]")
    bottom.plot(lags / 1000.0, msd, label="simulation")
    bottom.plot(lags / 1000.0, 6 * d_einstein * lags, "k--", label="Einstein 6 kT t/zeta")
    bottom.set_xlabel("lag time [ns]")
    bottom.set_ylabel("MSD [nm$^2$]")
    bottom.legend(fontsize=8)
    figure.savefig(png, dpi=110)


# ----------------------------------------------------------------------------------------
# Pressure and compressibility (runs simulations; the pure pressure formulas are in pressure.py)
# ----------------------------------------------------------------------------------------


def sample_pressure(simulation, model, dynamics, n_steps: int, *, sample_interval: int = 50):
    """Run ``n_steps`` (guarded) sampling the pressure every ``sample_interval`` steps.

    The pressure is ``pressure.pressure_tensor``'s trace/3: the EoS virial,
    the ideal part and every term of the Simulation's System (chains, chi,
    square gradient, wall), with the Context's Cw. Returns an
    ``analysis.Estimate`` of the isotropic pressure [kJ/mol/nm^3]
    (equilibration cut, block error) and the raw samples.
    """
    if not (isinstance(sample_interval, int) and sample_interval >= 2):
        raise ValueError(f"sample_interval must be an int >= 2, got {sample_interval!r}")
    build = build_of(simulation)
    require(build.terms, "virial", "sample_pressure")
    guard = StabilityGuard(model, dynamics, interval=sample_interval, bond_length=_bond_quantity(build))
    samples = []
    for _ in range(n_steps // sample_interval):
        run(simulation, sample_interval, guard, progress=False)
        state = simulation.context.getState(getPositions=True, getParameters=True)
        positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
        box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
        samples.append(np.trace(pressure_tensor(build, positions, box, cw=state.getParameters()[CW])) / 3.0)
    samples = np.asarray(samples)
    return analysis.block_average(samples[analysis.detect_equilibration(samples):]), samples


#: Relative density step of the NVT pressure curve: the runs are at n (1 - delta), n and
#: n (1 + delta). The quadratic through them takes out P''; what is left is the cubic term,
#: which moves the slope at n by P'''(n) (n delta)^2 / 6 and the root by a fraction of that
#: times (n* - n)/(n delta). On the Table 1 melt at Nc = 128, delta = 5 % gives kappa 4 %
#: above delta = 2 % (docs/compressibility), so about 0.8 % at 2 % and 0.2 % at 1 %.
SLOPE_DELTA = 0.01
#: With ``adapt_delta``, delta is shrunk when the curvature term (the middle pressure's
#: distance from the chord, -P'' (n delta)^2 / 2) exceeds this many of its standard errors
#: (W100t at Nc = 64: 30 bar against 1.4), in case the cubic term is large too. Three, not
#: one: a needless shrink costs two more runs and a larger kappa error, so noise alone
#: should trigger it rarely (0.3 % of runs).
CURVATURE_SIGMAS = 3.0
#: A shrink aims the curvature term at one standard error (it scales as delta^2), but never
#: cuts delta below this fraction in one step (the slope's error grows as 1/delta).
MIN_DELTA_FACTOR = 0.25
#: A curvature term below this fraction of the pressures is round-off, not curvature.
ROUND_OFF = 1e-9
#: At most this many shrinks; each reruns the two outer densities.
MAX_DELTA_SHRINKS = 2
#: Steps between pressure samples: a sample costs two energy evaluations.
SLOPE_SAMPLE_INTERVAL = 10
#: Steps between stability checks during the slope runs.
SLOPE_GUARD_INTERVAL = 500
#: Relative volume step of the energy difference: truncation ~1e-8 of the bulk modulus,
#: round-off ~1e-6 of it even with the single-precision CustomGBForce on CPU (1e-5 there
#: gives 1e-4; measured against the virial).
PRESSURE_RELATIVE_STEP = 1e-4
#: When the quadratic's root lies outside the three densities, the runs are repeated
#: around a Newton step from its nearer end (moving at most this many delta), at most
#: MAX_RECENTRES times.
MAX_RECENTRE_DELTAS = 3.0
MAX_RECENTRES = 2
#: Most secant steps of the search for the equilibrium density.
MAX_SECANT_STEPS = 4
#: The run that finds the equilibrium density is this fraction of ``steps``.
ROOT_RUN_FRACTION = 0.25


@dataclasses.dataclass(frozen=True)
class PressureSlope:
    """The NVT pressure at n (1 - delta), n, n (1 + delta) around ``number_density`` = n,
    and what the quadratic through them (``analysis.pressure_line.PressureCurve``) gives.

    Densities in nm^-3, pressures in kJ/mol/nm^3, compressibilities in nm^3 mol/kJ.
    ``first_pass`` holds the wider curve when delta was shrunk (``nvt_pressure_slope``).
    """

    number_density: float
    densities: tuple
    pressures: tuple  # Estimate per density
    kappa_eos: float
    target_pressure: float | None
    cpu_seconds: float
    diffusion: Estimate | None = None  # nm^2/ps, mean of the three runs' MSD fits (diffusion_frames > 0)
    first_pass: PressureCurve | None = None

    @property
    def curve(self) -> PressureCurve:
        return PressureCurve(tuple(self.densities), tuple(self.pressures))

    @property
    def delta(self) -> float:
        return (self.densities[-1] - self.densities[0]) / (2.0 * self.number_density)

    @property
    def curvature_term(self) -> Estimate:
        """The middle pressure minus the chord through the outer two [kJ/mol/nm^3]."""
        return self.curve.curvature_term

    @property
    def slope(self) -> Estimate:
        """dP/dn at ``number_density`` (equal to the chord of the outer runs)."""
        return self.curve.slope(self.number_density)

    @property
    def compressibility(self) -> Estimate:
        """kappa_sim = 1/(n dP/dn) at ``number_density``, isothermal, ideal part included.
        A slope measured below zero (unresolved, or a mechanically unstable fluid) gives a
        negative kappa, reported as measured with a positive error."""
        return self.curve.compressibility(self.number_density)

    @property
    def ratio(self) -> Estimate:
        """kappa_sim/kappa_eos at ``number_density``."""
        return self.compressibility.ratio_to(self.kappa_eos)

    @property
    def equilibrium_density(self) -> Estimate | None:
        """Where the quadratic meets the target pressure on its stable branch (None in NVT)."""
        return None if self.target_pressure is None else self.curve.root(self.target_pressure)

    @property
    def equilibrium_compressibility(self) -> Estimate | None:
        """kappa_sim at ``equilibrium_density``, from the quadratic's slope there."""
        return None if self.target_pressure is None else self.curve.compressibility_at_root(self.target_pressure)

    @property
    def chord_equilibrium_density(self) -> Estimate | None:
        """The two-point root (straight line through the outer runs) used before issue 23."""
        return None if self.target_pressure is None else self.curve.chord_root(self.target_pressure)


class _PressureSampler:
    """An NVT Simulation whose density is set by affine rescaling and whose pressure
    ``N kT/V - dE/dV`` is sampled every ``interval`` steps."""

    def __init__(self, model, dynamics, n_particles, number_density, seed, platform, platform_properties, backend, interval,
                 chain_length=1, bond_length=None):
        self.model, self.n_particles, self.interval = model, n_particles, interval
        self.dynamics = dataclasses.replace(dynamics, pressure=None)
        box = (n_particles / number_density) ** (1.0 / 3.0) * u.nanometer
        self.simulation = model.create_simulation(
            n_particles, self.dynamics, box_length=box, seed=seed, platform=platform,
            platform_properties=platform_properties, backend=backend, chain_length=chain_length, bond_length=bond_length,
        )
        self.guard = StabilityGuard(model, self.dynamics, interval=max(2, interval), bond_length=bond_length if chain_length > 1 else None)

    def set_density(self, number_density: float) -> None:
        context = self.simulation.context
        state = context.getState(getPositions=True, enforcePeriodicBox=False)
        vectors = state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer)
        scale = (self.n_particles / number_density / float(np.linalg.det(vectors))) ** (1.0 / 3.0)
        context.setPeriodicBoxVectors(*(vectors * scale))
        context.setPositions(state.getPositions(asNumpy=True).value_in_unit(u.nanometer) * scale)

    def pressure(self, n_steps: int, bar=None, quiet: bool = False, frames: list | None = None, frame_every: int = 0) -> Estimate:
        """Run ``n_steps``; the equilibrated block average of the pressure samples
        (``quiet``: no warning about a short series, for runs whose error is unused).
        With ``frames``, unwrapped positions are appended to it every ``frame_every`` samples."""
        samples = []
        for done in range(0, n_steps - self.interval + 1, self.interval):
            if frames is not None and len(samples) % frame_every == 0:
                state = self.simulation.context.getState(getPositions=True, enforcePeriodicBox=False)
                frames.append(state.getPositions(asNumpy=True).value_in_unit(u.nanometer))
            if (done + self.interval) % SLOPE_GUARD_INTERVAL < self.interval:
                run(self.simulation, self.interval, self.guard, progress=False)  # checked step
            else:
                self.simulation.step(self.interval)
            p = pressure_by_volume_scaling(self.simulation.context, self.model, PRESSURE_RELATIVE_STEP)
            if not math.isfinite(p):
                raise SimulationBlowUp(f"the pressure became {p} at step {self.simulation.currentStep}; time step {self.dynamics.dt:.4g} ps")
            samples.append(p)
            if bar is not None:
                bar.update(self.interval)
        samples = np.asarray(samples)
        with warnings.catch_warnings():
            if quiet:
                warnings.simplefilter("ignore", UserWarning)
            return analysis.block_average(samples[analysis.detect_equilibration(samples):])


def shrunk_delta(curve: PressureCurve, delta: float) -> float | None:
    """The smaller delta to measure again with, or None when ``curve`` (measured at
    ``delta``) is straight within its errors: its curvature term is at most
    ``CURVATURE_SIGMAS`` of its standard error. The new delta brings the term (which
    scales as delta^2) to about one standard error, cutting delta at most to
    ``MIN_DELTA_FACTOR`` of itself."""
    term = curve.curvature_term
    round_off = ROUND_OFF * max(abs(p.value) for p in curve.pressures)  # noise-free pressures (an ideal gas)
    if not abs(term.value) > max(CURVATURE_SIGMAS * term.error, round_off):
        return None
    return delta * max(MIN_DELTA_FACTOR, math.sqrt(term.error / abs(term.value)))


def nvt_pressure_slope(
    model, dynamics, n_particles: int, steps: int, *, seed: int = 1, number_density=None,
    delta: float = SLOPE_DELTA, adapt_delta: bool = False, sample_interval: int = SLOPE_SAMPLE_INTERVAL,
    platform: str = "CPU", platform_properties: dict | None = None, backend: str = "auto", progress: bool = False,
    diffusion_frames: int = 0, chain_length: int = 1, bond_length=None,
) -> PressureSlope:
    """NVT pressures at ``n``, ``n (1 - delta)`` and ``n (1 + delta)``, ``steps`` each (see ``measure_compressibility``).

    With ``adapt_delta``, when the curvature term of the three pressures
    exceeds ``CURVATURE_SIGMAS`` of its error (``shrunk_delta``), delta is
    shrunk (by sqrt(error/term), at least to ``MIN_DELTA_FACTOR`` of itself, at
    most ``MAX_DELTA_SHRINKS`` times) and the two outer runs are repeated; the
    middle run is kept and the wider curve is returned as ``first_pass``. It is
    off by default: where P(n) bends most (W100t and W10t at Nc = 64), the
    root and kappa at the root of the 1 % quadratic equal those after the
    shrink within errors, while the shrink makes kappa's error 2.5-8x larger
    (docs/pressure_curvature/README.md). The curvature term (``curvature_term``)
    is reported either way.

    With ``diffusion_frames`` > 0 each run also keeps that many unwrapped
    frames and ``diffusion`` is the mean of the three runs' MSD fits
    (``analysis.self_diffusion``): D at the middle density to first order in delta.

    ``chain_length`` and ``bond_length`` build chains, as in ``create_simulation``
    (the pressure is then the atomic one: every position scaled, springs included).
    """
    import time

    # the pressure is -dE/dV of the whole System (pressure_by_volume_scaling), so every term
    # is in it; Systems without species are built, so a term needing them is refused
    check_needs(model.terms, "nvt_pressure_slope", chain_length=chain_length)
    if not (isinstance(steps, int) and steps >= 20 * sample_interval):
        raise ValueError(f"steps must be an int of at least {20 * sample_interval} (20 pressure samples), got {steps!r}")
    if not 0.0 < delta < 0.2:
        raise ValueError(f"delta must be in (0, 0.2), got {delta!r}")
    fluid = model.fluid
    target = None if dynamics.pressure is None else units.pressure(dynamics.pressure)
    start_clock = time.process_time()
    if number_density is not None:
        centre = units.number_density(number_density, "number_density")
        if not centre > 0:
            raise ValueError(f"number_density must be positive, got {number_density}")
    elif target is None:
        centre = fluid.reference_number_density  # the density an NVT run of these dynamics uses
    else:
        centre = fluid.equilibrium_number_density(target)
    root_steps = 0
    if number_density is None and target is not None:
        root_steps = max(40 * sample_interval, int(ROOT_RUN_FRACTION * steps) // (2 * sample_interval) * 2 * sample_interval)
    sampler = _PressureSampler(model, dynamics, n_particles, centre, seed, platform, platform_properties, backend, sample_interval,
                               chain_length, bond_length)
    every = max(1, steps // sample_interval // diffusion_frames) if diffusion_frames else 0

    def measure_at(n, bar):
        sampler.set_density(n)
        frames = [] if diffusion_frames else None
        pressure = sampler.pressure(steps, bar, frames=frames, frame_every=every)
        diffusion = analysis.self_diffusion(np.asarray(frames), every * sample_interval * dynamics.dt) if frames is not None else None
        return pressure, diffusion

    with tqdm(total=root_steps + 3 * steps, desc="compressibility", unit="step", disable=not progress, mininterval=1.0) as bar:
        if root_steps:
            # A Newton step from the EoS density with the EoS slope, then a secant step
            # with the measured one: the kernel fluid's slope and density differ from the
            # EoS by tens of percent at small Nc.
            # Secant steps repeat (at most MAX_SECANT_STEPS) while they move the density by
            # more than delta/2: far from the EoS (Nc = 32) P(n) bends over the first step.
            p_previous = sampler.pressure(root_steps // 2, bar, quiet=True).value
            previous, centre = centre, centre - (p_previous - target) / (float(fluid.inverse_compressibility(centre)) / centre)
            for _ in range(MAX_SECANT_STEPS):
                sampler.set_density(centre)
                p = sampler.pressure(root_steps // 2, bar, quiet=True).value
                step = -(p - target) * (centre - previous) / (p - p_previous)
                previous, p_previous, centre = centre, p, centre + step
                if abs(step) < 0.5 * delta * centre:
                    break
        for attempt in range(MAX_RECENTRES + 1):
            middle = measure_at(centre, bar)  # from the last configuration: the shortest jump
            outer = [measure_at(centre * (1.0 - delta), bar), measure_at(centre * (1.0 + delta), bar)]
            first_pass = None
            for _ in range(MAX_DELTA_SHRINKS if adapt_delta else 0):
                curve = PressureCurve((centre * (1.0 - delta), centre, centre * (1.0 + delta)), (outer[0][0], middle[0], outer[1][0]))
                smaller = shrunk_delta(curve, delta)
                if smaller is None:
                    break
                first_pass, delta = first_pass or curve, smaller
                bar.total += 2 * steps
                outer = [measure_at(centre * (1.0 - delta), bar), measure_at(centre * (1.0 + delta), bar)]
            curve = PressureCurve((centre * (1.0 - delta), centre, centre * (1.0 + delta)), (outer[0][0], middle[0], outer[1][0]))
            moved = None if root_steps == 0 or attempt == MAX_RECENTRES else curve.recentred(target, MAX_RECENTRE_DELTAS * delta)
            if moved is None:
                break
            # The root lies outside the three densities (a short or noisy search): a bent curve
            # must not be extrapolated, so measure again around a Newton step from its end.
            centre = moved
            bar.total += 3 * steps
    runs = (outer[0], middle, outer[1])
    diffusion = None
    if diffusion_frames:
        values = [d for _, d in runs]
        diffusion = Estimate(sum(d.value for d in values) / 3.0, math.sqrt(sum(d.error**2 for d in values)) / 3.0)
    return PressureSlope(
        number_density=centre, densities=(centre * (1.0 - delta), centre, centre * (1.0 + delta)),
        pressures=tuple(p for p, _ in runs), kappa_eos=1.0 / float(fluid.inverse_compressibility(centre)),
        target_pressure=target, cpu_seconds=time.process_time() - start_clock, diffusion=diffusion, first_pass=first_pass,
    )


def measure_compressibility(model, dynamics, n_particles: int, steps: int, *, seed: int = 1, number_density=None, **options) -> Estimate:
    """kappa_sim/kappa_eos of the simulated fluid, from the slope of its NVT pressure.

    kappa_sim = 1/(n dP/dn) is the isothermal compressibility, ideal and excess
    parts, at ``number_density`` (Quantity, nm^-3); kappa_eos is the EoS
    compressibility at the same density. By default the density is the fluid's
    own equilibrium density at ``dynamics.pressure``, found by NVT runs of
    ``steps/8`` each: a Newton step from the EoS density, then secant steps
    until one moves it by less than delta/2 (usually one; the reference
    density when the dynamics are NVT).

    Three NVT runs of ``steps`` each, at ``n``, ``n (1 - delta)`` and
    ``n (1 + delta)`` (``delta`` 1 %; optionally shrunk where P(n) bends, see
    ``nvt_pressure_slope``), sample the pressure ``N kT/V - dE/dV``
    (``pressure.pressure_by_volume_scaling``; under Brownian dynamics the kinetic
    pressure is ``N kT/V`` exactly) every 10 steps; each run's mean and error come
    from the equilibration cut and a block average with blocks of 4 statistical
    inefficiencies. The slope at ``n`` is that of the quadratic through the three
    (the chord of the outer two), its error propagated. Each run starts from the
    previous one's last configuration, rescaled.

    ``options`` go to ``nvt_pressure_slope`` (delta, adapt_delta, sample_interval,
    platform, platform_properties, backend, progress), which returns the details
    (pressures, densities, the equilibrium density where the quadratic meets the
    target and kappa there, CPU seconds).
    """
    return nvt_pressure_slope(model, dynamics, n_particles, steps, seed=seed, number_density=number_density, **options).ratio


@dataclasses.dataclass(frozen=True)
class NptCompressibility:
    """Cross-check routes from one NPT run, both against kappa_eos at its mean density."""

    number_density: Estimate  # nm^-3
    volume_fluctuations: Estimate  # kappa_sim/kappa_eos
    structure_factor: Estimate  # kappa_sim/kappa_eos from S(k -> 0)
    cpu_seconds: float


def npt_compressibility(model, dynamics, n_particles: int, steps: int, *, seed: int = 1, sample_interval: int = 25,
                        frame_interval: int | None = None, max_index: int = 3, platform: str = "CPU",
                        platform_properties: dict | None = None, progress: bool = False, chain_length: int = 1,
                        bond_length=None) -> NptCompressibility:
    """kappa_sim/kappa_eos by NPT volume fluctuations and by the structure factor S(k -> 0).

    One NPT run of ``steps`` at ``dynamics.pressure`` from the EoS density: the
    volume every ``sample_interval`` steps (``analysis.compressibility_from_volume_fluctuations``),
    S(k) of the frames every ``frame_interval`` steps (default: 200 frames in
    the run) after the volume series' equilibration cut (``analysis.compressibility_from_structure_factor``: the
    mean-field form of the kernel model carries S(k) from the box's smallest k,
    about 1.5/rc, to k = 0; it holds for unbonded particles only, so it means
    nothing for chains, built by ``chain_length`` and ``bond_length`` as in
    ``create_simulation``).
    """
    import time

    refuse(model.terms, "npt_compressibility", "its S(k -> 0) route is the mean-field form of the EoS alone")
    if dynamics.pressure is None:
        raise ValueError("npt_compressibility needs dynamics with a pressure (NPT)")
    if frame_interval is None:
        frame_interval = max(1, steps // 200 // sample_interval) * sample_interval
    clock = time.process_time()
    simulation = model.create_simulation(n_particles, dynamics, seed=seed, platform=platform, platform_properties=platform_properties,
                                         chain_length=chain_length, bond_length=bond_length)
    guard = StabilityGuard(model, dynamics, interval=SLOPE_GUARD_INTERVAL, bond_length=bond_length if chain_length > 1 else None)
    volumes, frames, boxes, frame_index = [], [], [], []
    for done in tqdm(range(0, steps, sample_interval), desc="NPT", disable=not progress, mininterval=1.0):
        run(simulation, sample_interval, guard, progress=False)
        state = simulation.context.getState(getPositions=(done + sample_interval) % frame_interval == 0)
        volumes.append(state.getPeriodicBoxVolume().value_in_unit(u.nanometer**3))
        if (done + sample_interval) % frame_interval == 0:
            frames.append(state.getPositions(asNumpy=True).value_in_unit(u.nanometer))
            boxes.append(np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer)))
            frame_index.append(len(volumes) - 1)
    volumes = np.asarray(volumes)
    start = analysis.detect_equilibration(volumes)
    density = analysis.equilibrium_density(n_particles / volumes, equilibration_start=start)
    kappa_eos = 1.0 / float(model.fluid.inverse_compressibility(density.value))
    fluctuations = analysis.compressibility_from_volume_fluctuations(volumes, model.fluid.kelvin, equilibration_start=start)
    keep = np.asarray(frame_index) >= start
    k, s = analysis.structure_factor(np.asarray(frames)[keep], np.asarray(boxes)[keep], max_index)
    w = kernel_transform(model.kernel, k * model.rc)
    from_s = analysis.compressibility_from_structure_factor(k, s, w, density.value, model.fluid.kelvin)
    return NptCompressibility(density, fluctuations.ratio_to(kappa_eos), from_s.ratio_to(kappa_eos), time.process_time() - clock)
