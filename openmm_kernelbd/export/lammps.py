"""The same model and dynamics as LAMMPS input, for systems larger than one device.

The kernel-density model has exactly the structure of an embedded-atom
potential (a density pass, one embedding function per particle, a force pass
over a half neighbour list), so LAMMPS's ``pair_style eam/alloy`` computes it
from a setfl table of one element 'P':

* density function ``rho(r) = w(r)``, Lucy's kernel of range rc, in nm^-3
  (tabulated against r in Angstrom, so LAMMPS's density is in nm^-3 too);
* pair term ``r phi(r) = 0``;
* embedding ``F(rho) = f_ex(Cw (rho + w(0)))`` in kcal/mol: the per-particle
  free energy of the Fluid with the self term a constant shift of the density
  (LAMMPS sums ``j != i`` only).

``write_lammps(simulation, model, dynamics, folder)`` writes, in LAMMPS
``units real`` (kcal/mol, Angstrom, fs, g/mol, atm):

* ``data.kernelbd``: the box and the Simulation's current positions, and its
  bonds when the System has a ``HarmonicBondForce`` (``bond_style harmonic``,
  K = k/2; bonded pairs keep their kernel interaction, ``special_bonds 1 1 1``);
* ``kernelbd.eam.alloy``: the setfl table (``write_setfl``);
* ``in.kernelbd``: ``fix brownian`` (Euler-Maruyama, Gaussian noise) with the
  same step, friction and temperature; in NPT a Berendsen barostat
  (``fix press/berendsen``, modulus the EoS bulk modulus) driven by the true
  pressure; thermo with the potential energy and volume; an unwrapped dump
  (``trajectory.lammpstrj``, read by ``mdtraj.load_lammpstrj``). Run it as
  ``lmp -in in.kernelbd -var steps N -var seed S`` (or under ``mpirun``);
  N = 0 evaluates the energy (printed as ``PE_KCAL_MOL``) and writes the
  forces to ``forces.dump``, nothing else.

Pressure under fix brownian: fix brownian sets v = dx/dt, a velocity with no
thermal meaning, so the kinetic part of LAMMPS's pressure would be wrong.
``fix temp/rescale`` sets the velocities' temperature to T every step (on its
own temperature compute with ``extra/dof 0``, 3N degrees of freedom, so that
``thermo_temp`` is evaluated fresh after it), which makes the kinetic part of
``thermo_press`` exactly N kT/V; the barostat uses that pressure
(``fix_modify ... press thermo_press``), and the positions never see the
velocities.

Table accuracy: LAMMPS interpolates each table with cubic Hermite pieces whose
node derivatives are 5-point finite differences (``PairEAM::interpolate``;
``lammps_spline`` here is its numpy twin). Inside the table the error of a
degree-4 polynomial such as Lucy's kernel is ``|w''''| h^4 / 384`` in value and
``|w''''| h^3 sqrt(3)/216`` in slope (the 5-point derivative is exact for it);
the first and last nodes use one-sided differences, larger but where w' and
the pair count vanish. ``table_errors`` measures the twin against the exact
functions on a fine grid, and ``force_error_bound`` turns that into a bound on
each particle's force error; with the default grid (Nr = 2000, Nrho = 5000)
the bound is below 1e-6 of the largest force (tests/test_lammps.py).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import openmm
import openmm.unit as u

from .. import units
from ..forces import CW
from ..integrators import NOISE_FORCE_NAME
from ..terms import build_of, require

KJ_PER_KCAL = 4.184  # LAMMPS units real: kcal/mol (thermochemical calorie)
ANGSTROM_PER_NM = 10.0
FS_PER_PS = 1000.0
ATM = u.atmosphere

#: setfl grid: Nr points for w(r) on [0, rc], Nrho points for F on [0, RHO_MAX_FACTOR nr].
N_R = 2000
N_RHO = 5000
RHO_MAX_FACTOR = 5.0
#: Neighbour-list skin [Angstrom]. LAMMPS rebuilds the list when a particle has moved half
#: the skin (checked every step), so the skin sets only the cost, never the result. At
#: 0.1 dt_crit the one-step noise sqrt(2 kT dt/zeta) is 1.7 A at Nc = 128 (Table 1 melt),
#: so among 10^4 particles one moves more than 7 A in a step and the list is rebuilt every
#: step for any skin below about 15 A; a small skin keeps that list short.
SKIN_ANGSTROM = 2.0
#: Berendsen pressure relaxation time in time steps.
PRESSURE_DAMPING_STEPS = 100

DATA, TABLE, INPUT = "data.kernelbd", "kernelbd.eam.alloy", "in.kernelbd"
TRAJECTORY, FORCES = "trajectory.lammpstrj", "forces.dump"
ELEMENT = "P"

#: System forces that LAMMPS input can express.
_KNOWN_FORCES = (openmm.HarmonicBondForce, openmm.MonteCarloBarostat)  # that may be added by hand


# -- the setfl table ---------------------------------------------------------------
def setfl_tables(model, n_r: int = N_R, n_rho: int = N_RHO, rho_max: float | None = None, cw: float | None = None):
    """Grids and values of the setfl table: (dr [A], w(r) [nm^-3], drho [nm^-3], F(rho) [kcal/mol], rho_max)."""
    rc = model.rc
    cw = model.cw if cw is None else cw
    r = np.linspace(0.0, rc, n_r)  # nm, last point exactly rc (w = 0 there)
    density = model.kernel.value(r, rc)
    if rho_max is None:
        rho_max = RHO_MAX_FACTOR * model.fluid.reference_number_density
    rho = np.arange(n_rho) * (rho_max / (n_rho - 1))
    w0 = model.kernel.self_value(rc)
    embedding = model.fluid.f_ex(cw * (rho + w0)) / KJ_PER_KCAL
    return ANGSTROM_PER_NM * rc / (n_r - 1), density, rho_max / (n_rho - 1), embedding, rho_max


def write_setfl(path, model, n_r: int = N_R, n_rho: int = N_RHO, rho_max: float | None = None, cw: float | None = None) -> float:
    """Write the eam/alloy (setfl) file of one element 'P'; returns rho_max [nm^-3]."""
    cw = model.cw if cw is None else cw
    dr, density, drho, embedding, rho_max = setfl_tables(model, n_r, n_rho, rho_max, cw)
    cutoff = ANGSTROM_PER_NM * model.rc
    lines = [
        "openmm_kernelbd kernel-density model as eam/alloy: rho(r) = Lucy w(r) [nm^-3], phi = 0",
        f"F(rho) = f_ex(Cw (rho + w(0))) [kcal/mol], Cw = {cw!r}, rc = {model.rc!r} nm",
        f"{model!r}",
        f"1 {ELEMENT}",
        f"{n_rho} {drho!r} {n_r} {dr!r} {cutoff!r}",
        f"1 {model.fluid.mass!r} 0.0 none",
    ]
    lines += [f"{value:.17g}" for value in embedding]
    lines += [f"{value:.17g}" for value in density]
    lines += ["0.0"] * n_r  # r*phi(r) of the 1-1 pair
    Path(path).write_text("\n".join(lines) + "\n")
    return rho_max


# -- LAMMPS's interpolation, and what it costs ------------------------------------
def lammps_spline(values: np.ndarray) -> np.ndarray:
    """Per-node cubic coefficients (c3, c4, c5, c6) of ``PairEAM::interpolate`` in grid units, shape (n, 4)."""
    f = np.asarray(values, dtype=float)
    n = len(f)
    slope = np.empty(n)
    slope[0] = f[1] - f[0]
    slope[1] = 0.5 * (f[2] - f[0])
    slope[n - 2] = 0.5 * (f[n - 1] - f[n - 3])
    slope[n - 1] = f[n - 1] - f[n - 2]
    slope[2 : n - 2] = ((f[: n - 4] - f[4:]) + 8.0 * (f[3 : n - 1] - f[1 : n - 3])) / 12.0
    c4, c3 = np.zeros(n), np.zeros(n)
    c4[:-1] = 3.0 * (f[1:] - f[:-1]) - 2.0 * slope[:-1] - slope[1:]
    c3[:-1] = slope[:-1] + slope[1:] - 2.0 * (f[1:] - f[:-1])
    return np.stack([c3, c4, slope, f], axis=1)


def evaluate_spline(coefficients: np.ndarray, x: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Value and derivative of the LAMMPS spline at ``x`` (same units as ``delta``), as PairEAM::compute does."""
    n = len(coefficients)
    p = np.asarray(x, dtype=float) / delta
    m = np.clip(np.floor(p).astype(int), 0, n - 2)
    p = np.minimum(p - m, 1.0)
    c3, c4, c5, c6 = coefficients[m].T
    value = ((c3 * p + c4) * p + c5) * p + c6
    slope = ((3.0 * c3 * p + 2.0 * c4) * p + c5) / delta
    return value, slope


def _interval_errors(table: np.ndarray, delta: float, value, slope, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Largest |value| and |slope| errors of the LAMMPS spline of ``table`` in each grid interval (sampled)."""
    n = len(table)
    t = np.linspace(0.0, 1.0, samples + 1)
    x = ((np.arange(n - 1)[:, None] + t[None, :]) * delta).ravel()
    got, got_slope = evaluate_spline(lammps_spline(table), x, delta)
    value_error = np.abs(got - value(x)).reshape(n - 1, samples + 1).max(1)
    slope_error = np.abs(got_slope - slope(x)).reshape(n - 1, samples + 1).max(1)
    return value_error, slope_error


def table_errors(model, n_r: int = N_R, n_rho: int = N_RHO, rho_max: float | None = None, samples: int = 16, cw: float | None = None) -> dict:
    """Errors of LAMMPS's interpolated w, w' [nm^-3, nm^-4] and F, F' [kJ/mol, kJ/mol nm^3] against the exact functions.

    Per grid interval (``w``, ``dw`` over r in [0, rc]; ``F``, ``dF`` over
    rho in [0, rho_max]), each sampled at ``samples`` + 1 points: the
    interpolant and the exact function are smooth polynomials or rational
    functions there, so the sampled maximum is the interval's maximum to a few
    per cent. Also ``max_w``, ``max_dw``, the largest over the interior
    intervals (away from the two one-sided end nodes), ``max_F``, ``max_dF``,
    the largest for kernel densities 0.5-2 nr (where a melt lives; the F
    table is less accurate towards rho = 0, which ``force_error_bound`` accounts
    for interval by interval), and ``max_abs_dw``, the kernel's steepest slope.
    """
    cw = model.cw if cw is None else cw
    dr_a, density, drho, embedding, rho_max = setfl_tables(model, n_r, n_rho, rho_max, cw)
    dr = dr_a / ANGSTROM_PER_NM
    rc, w0 = model.rc, model.kernel.self_value(model.rc)
    w, dw = _interval_errors(density, dr, lambda r: model.kernel.value(r, rc), lambda r: model.kernel.derivative(r, rc), samples)

    def slope_f(rho):  # dF/drho = Cw f_ex'(n) = Cw p_ex(n) / n^2 at n = Cw (rho + w(0))
        n = cw * (rho + w0)
        return cw * model.fluid.p_ex(n) / n**2

    f, df = _interval_errors(embedding * KJ_PER_KCAL, drho, lambda rho: model.fluid.f_ex(cw * (rho + w0)), slope_f, samples)
    inner = slice(2, -2)
    nr = model.fluid.reference_number_density
    melt = slice(int(0.5 * nr / drho), int(2.0 * nr / drho) + 1)
    return {
        "w": w, "dw": dw, "F": f, "dF": df, "dr": dr, "drho": drho, "rho_max": rho_max,
        "max_w": float(w[inner].max()), "max_dw": float(dw[inner].max()),
        "max_F": float(f[melt].max()), "max_dF": float(df[melt].max()),
        "max_abs_dw": float(np.abs(model.kernel.derivative(np.linspace(0, rc, 10001), rc)).max()),
    }  # fmt: skip


def force_error_bound(model, positions_nm, box_nm, errors: dict | None = None, cw: float | None = None) -> np.ndarray:
    """Per-particle bound [kJ/mol/nm] on |F_lammps - F_exact| from the tables' interval errors.

    The force on i is sum_j (F'(n_i) + F'(n_j)) w'(r_ij) r_hat, so its error is
    at most sum_j (e_F'(n_i) + e_F'(n_j)) |w'(r_ij)| + (|F'(n_i)| + |F'(n_j)|) e_w'(r_ij),
    each e the largest error of the interval the density or distance falls in.
    (LAMMPS evaluates F' at its interpolated density, off by at most
    sum_j e_w(r_ij), a far smaller shift than the F' grid step.)
    """
    from scipy.spatial import cKDTree

    cw = model.cw if cw is None else cw
    errors = errors or table_errors(model, cw=cw)
    box = np.broadcast_to(np.asarray(box_nm, dtype=float), (3,))
    x = np.mod(np.asarray(positions_nm, dtype=float), box)
    pairs = cKDTree(x, boxsize=box).query_pairs(model.rc, output_type="ndarray")
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    d -= box * np.round(d / box)
    r = np.sqrt((d * d).sum(1))
    count = len(x)
    rho = np.bincount(pairs[:, 0], model.kernel.value(r, model.rc), count) + np.bincount(pairs[:, 1], model.kernel.value(r, model.rc), count)
    if rho.max() >= errors["rho_max"]:
        raise ValueError(f"a kernel density {rho.max():.4g} nm^-3 lies beyond the table's rho_max {errors['rho_max']:.4g} nm^-3")
    w0 = model.kernel.self_value(model.rc)
    n = cw * (rho + w0)
    slope = np.abs(cw * model.fluid.p_ex(n) / n**2)
    e_slope = errors["dF"][np.minimum((rho / errors["drho"]).astype(int), len(errors["dF"]) - 1)]
    e_dw = errors["dw"][np.minimum((r / errors["dr"]).astype(int), len(errors["dw"]) - 1)]
    i, j = pairs[:, 0], pairs[:, 1]
    term = (e_slope[i] + e_slope[j]) * np.abs(model.kernel.derivative(r, model.rc)) + (slope[i] + slope[j]) * e_dw
    return np.bincount(i, term, count) + np.bincount(j, term, count)


# -- the three files ---------------------------------------------------------------------
def _box_nm(state) -> np.ndarray:
    vectors = state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer)
    if np.abs(vectors - np.diag(np.diag(vectors))).max() > 0:
        raise ValueError("write_lammps needs an orthorhombic box; this one is triclinic")
    return np.diag(vectors).copy()


def _bonds(forces) -> list[tuple[int, int, float, float]]:
    """(i, j, r0 [nm], k [kJ/mol/nm^2]) of every bond of the HarmonicBondForces among ``forces``."""
    bonds = []
    for force in forces:
        if isinstance(force, openmm.HarmonicBondForce):
            for b in range(force.getNumBonds()):
                i, j, r0, k = force.getBondParameters(b)
                bonds.append((i, j, r0.value_in_unit(u.nanometer), k.value_in_unit(u.kilojoule_per_mole / u.nanometer**2)))
    return bonds


def write_data(path, positions_nm, box_nm, mass: float, bonds=()) -> list[tuple[float, float]]:
    """The LAMMPS data file (Angstrom); returns the bond types as (r0 [nm], k [kJ/mol/nm^2])."""
    box = ANGSTROM_PER_NM * np.broadcast_to(np.asarray(box_nm, dtype=float), (3,))
    unwrapped = ANGSTROM_PER_NM * np.asarray(positions_nm, dtype=float)
    images = np.floor(unwrapped / box).astype(int)  # image flags keep OpenMM's unwrapped positions (bonds, MSD)
    xyz = unwrapped - images * box
    types = sorted({(r0, k) for _, _, r0, k in bonds})
    lines = [
        "openmm_kernelbd configuration (units real: Angstrom, g/mol)",
        "",
        f"{len(xyz)} atoms",
        "1 atom types",
    ]
    if bonds:
        lines += [f"{len(bonds)} bonds", f"{len(types)} bond types"]
    lines += [
        "",
        f"0.0 {float(box[0])!r} xlo xhi",
        f"0.0 {float(box[1])!r} ylo yhi",
        f"0.0 {float(box[2])!r} zlo zhi",
        "",
        "Masses",
        "",
        f"1 {float(mass)!r}",
        "",
    ]
    if bonds:
        # LAMMPS bond_style harmonic is K (r - r0)^2, OpenMM's HarmonicBondForce k/2 (r - r0)^2
        lines += ["Bond Coeffs # harmonic", ""]
        lines += [f"{t + 1} {k / 2 / KJ_PER_KCAL / ANGSTROM_PER_NM**2!r} {ANGSTROM_PER_NM * r0!r}" for t, (r0, k) in enumerate(types)]
        lines += ["", "Atoms # bond", ""]
        lines += [f"{i + 1} 1 1 {x!r} {y!r} {z!r} {a} {b} {c}" for i, ((x, y, z), (a, b, c)) in enumerate(zip(xyz.tolist(), images.tolist()))]
        index = {t: n + 1 for n, t in enumerate(types)}
        lines += ["", "Bonds", ""]
        lines += [f"{b + 1} {index[(r0, k)]} {i + 1} {j + 1}" for b, (i, j, r0, k) in enumerate(bonds)]
    else:
        lines += ["Atoms # atomic", ""]
        lines += [f"{i + 1} 1 {x!r} {y!r} {z!r} {a} {b} {c}" for i, ((x, y, z), (a, b, c)) in enumerate(zip(xyz.tolist(), images.tolist()))]
    Path(path).write_text("\n".join(lines) + "\n")
    return types


def lammps_friction(dynamics) -> float:
    """fix brownian's gamma_t for the particle friction zeta: zeta in g/mol/fs (Da/ps / 1000)."""
    return dynamics.zeta / FS_PER_PS


INPUT_TEMPLATE = """\
# openmm_kernelbd.export.lammps.write_lammps: {model}
# {ensemble}; fix brownian (Euler-Maruyama, Gaussian noise), dt = {dt_ps!r} ps, zeta = {zeta!r} Da/ps, T = {kelvin!r} K
#   lmp -in in.kernelbd -var steps N -var seed S          (N = 0: energy and forces only)
#   mpirun -np P lmp -in in.kernelbd -var steps N -var seed S
variable steps index 0
variable seed index 1
units real
atom_style {atom_style}
boundary p p p
{bond_lines}read_data {data}
pair_style eam/alloy
pair_coeff * * {table} {element}
neighbor {skin!r} bin
neigh_modify every 1 delay 0 check yes
timestep {dt_fs!r}
compute_modify thermo_temp extra/dof 0
thermo_style custom step time pe vol density press
thermo_modify format float %.15g
thermo {thermo}
if "${{steps}} > 0" then "jump SELF dynamics"
run 0
print "PE_KCAL_MOL $(pe:%.17g)"
write_dump all custom {forces} id fx fy fz modify sort id format float %.17g
jump SELF done
label dynamics
fix dynamics all brownian {kelvin!r} ${{seed}} rng gaussian gamma_t {gamma!r}
# the velocities at temperature T (3N degrees of freedom), so that the pressure's kinetic part is N kT/V
# (fix brownian sets v = dx/dt); thermo_press, which the barostat uses, is then virial + N kT/V
# (its own temperature compute: thermo_temp must not be evaluated, and cached, before the rescaling)
compute rescaled all temp
compute_modify rescaled extra/dof 0
fix kinetic all temp/rescale 1 {kelvin!r} {kelvin!r} 0.0 1.0
fix_modify kinetic temp rescaled
{barostat}dump trajectory all custom {frames} {trajectory} id type xu yu zu
dump_modify trajectory sort id format float %.10g
run ${{steps}}
label done
"""


def write_lammps(simulation, model, dynamics, folder, *, frame_interval: int = 100, thermo_interval: int = 50,
                 n_r: int = N_R, n_rho: int = N_RHO) -> dict:  # fmt: skip
    """Write data.kernelbd, kernelbd.eam.alloy and in.kernelbd for ``simulation`` into ``folder``.

    The configuration is the Simulation's current positions and box; Cw is
    read from its Context (a calibration may have changed it). ``dynamics``
    gives the step, friction, temperature of fix brownian and, when its
    pressure is set, the Berendsen barostat. Returns the written paths and
    the table's interpolation errors (``table_errors``).
    """
    from ..model import BrownianDynamics

    if not isinstance(dynamics, BrownianDynamics):
        raise TypeError(f"dynamics must be a BrownianDynamics, got {dynamics!r}")
    if dynamics.integrator != "euler":
        raise ValueError(f"LAMMPS fix brownian is the Euler-Maruyama scheme; got integrator {dynamics.integrator!r}")
    build = build_of(simulation)
    require(build.terms, "lammps", "write_lammps", "the export has no LAMMPS counterpart for it")
    by_hand = [force for index, force in enumerate(simulation.system.getForces()) if index not in build.force_terms]
    for force in by_hand:  # forces added to the System outside the model's terms
        if force.getName() == NOISE_FORCE_NAME:
            raise ValueError(f"the Simulation integrates with Leimkuhler-Matthews (its {NOISE_FORCE_NAME!r} force); "
                             f"LAMMPS fix brownian is the Euler-Maruyama scheme")
        if not isinstance(force, _KNOWN_FORCES):
            raise ValueError(f"write_lammps cannot express the System's {type(force).__name__} in LAMMPS input")
    for name, value in (("frame_interval", frame_interval), ("thermo_interval", thermo_interval)):
        if not (isinstance(value, int) and value > 0):
            raise ValueError(f"{name} must be a positive int of steps, got {value!r}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = simulation.context.getState(getPositions=True, enforcePeriodicBox=False)
    positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    box = _box_nm(state)
    cw = float(simulation.context.getParameters()[CW])
    parts = [term.lammps(build) for term in build.terms]
    bonds = [bond for part in parts for bond in part.bonds] + _bonds(by_hand)
    write_data(folder / DATA, positions, box, model.fluid.mass, bonds)
    rho_max = write_setfl(folder / TABLE, model, n_r, n_rho, cw=cw)
    barostat = ""
    if dynamics.pressure is not None:
        pressure = units.pressure(dynamics.pressure)  # kJ/mol/nm^3
        atm = float(dynamics.pressure.value_in_unit(ATM)) if dynamics.pressure.unit.is_compatible(ATM) else units.as_pressure(pressure).value_in_unit(ATM)
        n_eos = model.fluid.equilibrium_number_density(pressure)
        modulus = units.as_pressure(float(model.fluid.inverse_compressibility(n_eos))).value_in_unit(ATM)
        damping = PRESSURE_DAMPING_STEPS * dynamics.dt * FS_PER_PS
        barostat = (f"fix barostat all press/berendsen iso {atm!r} {atm!r} {damping!r} modulus {modulus!r}\n"
                    "fix_modify barostat press thermo_press\n")  # fmt: skip
    bond_lines = "bond_style harmonic\nspecial_bonds lj/coul 1.0 1.0 1.0\n" if bonds else ""
    bond_lines += "".join(part.commands for part in parts)
    text = INPUT_TEMPLATE.format(
        model=repr(model), ensemble="NPT (fix press/berendsen)" if barostat else "NVT",
        dt_ps=dynamics.dt, zeta=dynamics.zeta, kelvin=model.fluid.kelvin,
        atom_style="bond" if bonds else "atomic", bond_lines=bond_lines,
        data=DATA, table=TABLE, element=ELEMENT, skin=SKIN_ANGSTROM, dt_fs=dynamics.dt * FS_PER_PS,
        thermo=thermo_interval, forces=FORCES, gamma=lammps_friction(dynamics), barostat=barostat,
        frames=frame_interval, trajectory=TRAJECTORY,
    )  # fmt: skip
    (folder / INPUT).write_text(text)
    return {"data": folder / DATA, "table": folder / TABLE, "input": folder / INPUT, "rho_max": rho_max,
            "errors": table_errors(model, n_r, n_rho, rho_max, cw=cw)}  # fmt: skip


# -- running LAMMPS --------------------------------------------------------------------
def lammps_executable() -> Path | None:
    """``lmp`` beside this Python (the ``lammps`` extra installs it there), else on PATH."""
    import shutil
    import sys

    beside = Path(sys.executable).parent / "lmp"
    found = beside if beside.exists() else shutil.which("lmp")
    return Path(found) if found else None


def mpirun_executable() -> Path | None:
    """``mpirun`` beside this Python (the mpich wheel that ``lammps[mpi]`` brings), else on PATH."""
    import shutil
    import sys

    beside = Path(sys.executable).parent / "mpirun"
    found = beside if beside.exists() else shutil.which("mpirun")
    return Path(found) if found else None


def run_lammps(folder, steps: int = 0, seed: int = 1, *, ranks: int = 1, threads: int = 1, extra=(), log: str = "none") -> str:
    """Run ``in.kernelbd`` in ``folder`` (``mpirun -np ranks`` when ranks > 1); returns LAMMPS's screen output."""
    import os
    import subprocess

    lmp = lammps_executable()
    if lmp is None:
        raise RuntimeError("no LAMMPS: pip install 'openmm-kernelbd[lammps]' (LAMMPS with MPI from PyPI)")
    command = [str(lmp), "-in", INPUT, "-log", log, "-nocite", "-var", "steps", str(steps), "-var", "seed", str(seed), *extra]
    if ranks > 1:
        mpirun = mpirun_executable()
        if mpirun is None:
            raise RuntimeError("no mpirun next to this Python or on PATH")
        command = [str(mpirun), "-np", str(ranks), *command]
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    done = subprocess.run(command, cwd=folder, env=env, capture_output=True, text=True)
    if done.returncode != 0 or "ERROR" in done.stdout:
        raise RuntimeError(f"LAMMPS failed ({done.returncode}):\n{done.stdout[-3000:]}\n{done.stderr[-2000:]}")
    return done.stdout


def read_energy_forces(folder, output: str) -> tuple[float, np.ndarray]:
    """Energy [kJ/mol] and forces [kJ/mol/nm, by particle] of an N = 0 run, from its output and forces.dump."""
    import re

    energy = float(re.search(r"^PE_KCAL_MOL (\S+)", output, re.M).group(1)) * KJ_PER_KCAL
    table = np.loadtxt(Path(folder) / FORCES, skiprows=9, ndmin=2)
    table = table[np.argsort(table[:, 0])]
    return energy, table[:, 1:4] * (KJ_PER_KCAL * ANGSTROM_PER_NM)


def read_thermo(output: str) -> dict[str, np.ndarray]:
    """The thermo table (step time pe vol density press) of the last run in LAMMPS's output, as arrays."""
    header = ["Step", "Time", "PotEng", "Volume", "Density", "Press"]
    lines = output.splitlines()
    starts = [k for k, line in enumerate(lines) if line.split() == header]
    if not starts:
        raise ValueError("no thermo table in the LAMMPS output")
    rows = []
    for line in lines[starts[-1] + 1 :]:
        fields = line.split()
        if len(fields) != 6 or not fields[0].isdigit():
            break
        rows.append([float(v) for v in fields])
    data = np.array(rows)
    return dict(zip(("step", "time_fs", "pe_kcal_mol", "volume_a3", "density_g_cm3", "press_atm"), data.T))
