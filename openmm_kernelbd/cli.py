"""The ``kernelbd`` console command.

``kernelbd run`` simulates the paper's Table 1 HDPE melt (NPT, 450 K, 1 atm)
and reports how the measured density, compressibility and self-diffusion
compare with the exact EoS and Einstein values. Everything it writes goes to
one output folder: ``state.csv`` (time series), ``trajectory.dcd`` (unwrapped
positions) with ``topology.pdb`` beside it for mdtraj, ``summary.txt`` and
``summary.png``. ``--scene`` picks the paper's water or polymer systems instead.
With ``--checkpoint-every K`` also ``checkpoint.chk``, from which ``--resume``
continues a killed run (docs/checkpoint.md).

``kernelbd advise`` proposes the cheapest Nc, integrator and time step that
meet requested accuracies, from the measured chart (``advisor``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from pathlib import Path

import openmm
import openmm.unit as u
from tqdm.auto import tqdm

from . import scenes
from .integrators import INTEGRATORS
from .model import BrownianDynamics, KernelBDModel
from .stability.guard import SimulationBlowUp
from .stability.estimate import critical_timestep
from .workflows.advisor import Request, advise
from .workflows.measure import check_run_lengths, measure_run

#: What ``kernelbd run`` writes to its output folder.
OUTPUTS = ("state.csv", "trajectory.dcd", "topology.pdb", "summary.png", "summary.txt")

#: Fraction of the estimated critical step used when --dt is not given; the
#: paper ran its tables at 0.1 of the critical step.
SAFE_FRACTION = 0.1

#: ``kernelbd run``'s run-length options: their defaults, and their values with --quick.
#: An option given on the command line wins over both.
DEFAULTS = {"particles": 2000, "steps": 24000, "report": 50, "frames": 100, "kappa_steps": 3000}
QUICK = {"particles": 500, "steps": 600, "report": 20, "frames": 20, "kappa_steps": 200}
#: The pressure [atm] of an NPT run when --pressure is not given.
DEFAULT_PRESSURE = 1.0


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults in the help, except for options whose default is written in their help (None here)."""

    def _get_help_string(self, action):
        return action.help if action.default is None else super()._get_help_string(action)


def platform_names() -> list[str]:
    """The OpenMM platforms this installation can use."""
    return [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="kernelbd", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    scene = commands.add_parser(
        "run",
        help="simulate the Table 1 HDPE melt and compare with the EoS",
        description=(
            "Brownian dynamics of an HDPE melt (Sgouros & Theodorou 2024, Table 1): N particles of "
            "Nm monomers each, Helfand EoS with reduced monomer compressibility kt_rm "
            "(kappa_r = kt_rm x 4.8881 GPa^-1), Lucy kernel holding Nc ideal neighbours, NPT at "
            "1 atm and 450 K. Prints n_sim/n_eos, kappa_sim/kappa_eos and D_sim/D_Einstein."
        ),
        formatter_class=_HelpFormatter,
    )
    scene.add_argument("--scene", default="hdpe", choices=scenes.NAMES, metavar="NAME",
                       help=f"the system: 'hdpe' (Table 1, set by --nm and --kappa), a Table 2 water system or a Table 3 polymer ({', '.join(scenes.NAMES)})")
    scene.add_argument("--integrator", default="euler", choices=INTEGRATORS, help="Euler-Maruyama (the paper's) or Leimkuhler-Matthews")
    scene.add_argument("--nm", type=int, default=32, help="Nm, monomers per particle (sets mass m = Nm mm and friction zeta = Nm zeta_m)")
    scene.add_argument("--nc", type=float, default=128, help="Nc, ideal neighbours inside the kernel range (4 pi/3) rc^3 nr")
    scene.add_argument("--kappa", type=float, default=1.0, help="kt_rm, reduced per-monomer compressibility kappa_r (rho_r/mm) kB T (eq 34)")
    scene.add_argument("--particles", "-n", type=int, default=None, help=f"N, number of particles (default {DEFAULTS['particles']}; --quick: {QUICK['particles']})")
    scene.add_argument("--steps", type=int, default=None, help=f"number of time steps (default {DEFAULTS['steps']}; --quick: {QUICK['steps']})")
    scene.add_argument("--kappa-steps", type=int, default=None,
                       help="steps of each of the two NVT runs that measure the compressibility from the pressure slope at the "
                            f"measured density (0: skip; default {DEFAULTS['kappa_steps']}; --quick: {QUICK['kappa_steps']})")
    scene.add_argument("--dt", type=float, default=None, help=f"time step in ps (default: {SAFE_FRACTION} x the linear-stability estimate of dt_crit)")
    scene.add_argument("--pressure", type=float, default=None, help=f"pressure in atm of the NPT run (default {DEFAULT_PRESSURE})")
    scene.add_argument("--nvt", action="store_true",
                       help=f"constant volume at the EoS density at {DEFAULT_PRESSURE} atm instead of NPT (not with --pressure)")
    scene.add_argument("--report", type=int, default=None,
                       help=f"steps between rows of state.csv (default {DEFAULTS['report']}; --quick: {QUICK['report']})")
    scene.add_argument("--frames", type=int, default=None,
                       help=f"steps between trajectory frames (default {DEFAULTS['frames']}; --quick: {QUICK['frames']})")
    scene.add_argument("--platform", default="CPU", help="OpenMM platform: Reference, CPU, OpenCL, CUDA (those installed)")
    scene.add_argument("--seed", type=int, default=1, help="random seed of the integrator and barostat")
    scene.add_argument("--out", type=Path, default=Path("kernelbd-output"), help="output folder")
    scene.add_argument("--quick", action="store_true",
                       help="a seconds-long smoke run (500 particles, 600 steps; options given explicitly still win)")
    scene.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    scene.add_argument("--checkpoint-every", type=int, default=None, metavar="K",
                       help="save OUT/checkpoint.chk every K steps (atomically) and at the end")  # fmt: skip
    scene.add_argument("--resume", nargs="?", const="last", choices=("last", "previous"), default=None,
                       help="continue a killed run in OUT from its checkpoint to --steps (same other options; "
                            "state.csv and trajectory.dcd continue without repeated or missing rows); "
                            "'--resume previous' continues from the checkpoint before the last, when the last fails "
                            "its manifest's checks")  # fmt: skip

    advice = commands.add_parser(
        "advise",
        help="the cheapest Nc, integrator and dt that meet an accuracy, from the measured chart",
        description=(
            "Propose the cheapest kernel (Nc), integrator and time step for a fluid: the HDPE melt of Table 1 "
            "(Nm monomers per particle, compressibility kt_rm), a paper system by --scene, or a Helfand EoS given "
            "by --helfand DENSITY COMPRESSIBILITY with --mass, --temperature and --friction. It reads the measured "
            "accuracy-against-speed chart (docs/accuracy_speed, errors and a measured cost model) and says whether "
            "Cw and C_zeta calibration are needed. Tolerances are on |ratio - 1| of n_sim/n_eos, "
            "kappa_sim/kappa_eos and D_sim/D_Einstein."
        ),
        formatter_class=_HelpFormatter,
    )
    advice.add_argument("--scene", default="hdpe", choices=scenes.NAMES, metavar="NAME",
                        help=f"the system: 'hdpe' (set by --nm and --kappa) or a paper system ({', '.join(scenes.NAMES)})")
    advice.add_argument("--nm", type=int, default=32, help="Nm, monomers per particle")
    advice.add_argument("--kappa", type=float, default=1.0, help="kt_rm, reduced per-monomer compressibility")
    advice.add_argument("--helfand", type=float, nargs=2, metavar=("DENSITY", "COMPRESSIBILITY"),
                        help="a Helfand EoS instead of a scene: reference density [kg/m^3] and compressibility [1/GPa]")
    advice.add_argument("--mass", type=float, help="particle mass [g/mol] (with --helfand)")
    advice.add_argument("--temperature", type=float, help="temperature [K] (with --helfand)")
    advice.add_argument("--friction", type=float, help="particle friction zeta [kg/s] (with --helfand)")
    advice.add_argument("--density-tol", type=float, default=0.005, help="tolerance on n_sim/n_eos")
    advice.add_argument("--compressibility-tol", type=float, default=0.10, help="tolerance on kappa_sim/kappa_eos")
    advice.add_argument("--diffusion-tol", type=float, default=0.02, help="tolerance on D_sim/D_Einstein")
    advice.add_argument("--no-calibration", action="store_true", help="meet the tolerances without Cw or C_zeta calibration")
    advice.add_argument("--slip-springs", action="store_true",
                        help="the model has slip-springs (polyethylene defaults): their stiffness lowers the time step")
    advice.add_argument("--bond-length", type=float, metavar="NM",
                        help="chains of this bond length [nm]: their springs' stiffness lowers the time step")
    return parser


def _one_line_warnings():
    """A ``warnings.showwarning`` that prints each message once, on one line, above any progress bar."""
    seen = set()

    def show(message, category, filename, lineno, file=None, line=None):
        if str(message) not in seen:
            seen.add(str(message))
            tqdm.write(f"kernelbd: warning: {message}", file=sys.stderr if file is None else file)

    return show


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "run":
        for name, value in (QUICK if args.quick else DEFAULTS).items():
            if getattr(args, name) is None:  # given on the command line: it wins over --quick
                setattr(args, name, value)
    # Errors are one line and no traceback; so are warnings (no line of package source).
    with warnings.catch_warnings():
        warnings.showwarning = _one_line_warnings()
        try:
            return advise_scene(args) if args.command == "advise" else run_scene(args)
        except (ValueError, TypeError, SimulationBlowUp, OSError, MemoryError, openmm.OpenMMException) as error:
            where = f"writing {error.filename or 'the run files'} failed: " if isinstance(error, OSError) and error.strerror else ""
            print(f"kernelbd: error: {where}{' '.join(str(error).split())}", file=sys.stderr)
            return 2


def check_run_options(args) -> None:
    """Every ``kernelbd run`` option that can be checked before anything is built or run."""
    for name in ("particles", "steps", "report", "frames", "seed"):
        if not getattr(args, name) > 0:
            raise ValueError(f"--{name} must be a positive number, got {getattr(args, name)}")
    if args.kappa_steps < 0:
        raise ValueError(f"--kappa-steps must be 0 (skip) or a positive number of steps, got {args.kappa_steps}")
    if args.checkpoint_every is not None and args.checkpoint_every <= 0:
        raise ValueError(f"--checkpoint-every must be a positive number of steps, got {args.checkpoint_every}")
    if args.nvt and args.pressure is not None:
        raise ValueError(f"--nvt runs at constant volume (the EoS density at {DEFAULT_PRESSURE} atm) and --pressure "
                         f"{args.pressure} sets an NPT run's pressure: give one or the other")
    if args.platform not in platform_names():
        raise ValueError(f"--platform {args.platform} is not available here; the platforms that are: {', '.join(platform_names())}")
    check_run_lengths(args.steps, args.report, args.frames, 0 if args.nvt else args.kappa_steps)
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out {args.out} is a file, not a folder: give a folder (it is created if missing)")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"--out {args.out}: cannot create the folder ({error.strerror})") from error
    if not os.access(args.out, os.W_OK):
        raise ValueError(f"--out {args.out} is not writable")


def advise_scene(args) -> int:
    if args.helfand is not None:
        if None in (args.mass, args.temperature, args.friction):
            raise ValueError("--helfand needs --mass [g/mol], --temperature [K] and --friction [kg/s]")
        from .eos import Helfand
        from .fluid import Fluid

        eos = Helfand(density=args.helfand[0] * u.kilogram / u.meter**3, compressibility=args.helfand[1] / u.gigapascal)
        fluid = Fluid(eos, particle_mass=args.mass * u.dalton, temperature=args.temperature * u.kelvin)
        scene = scenes.Scene(fluid, args.friction * u.kilogram / u.second, name="Helfand EoS")
    else:
        scene = scenes.scene(args.scene, monomers_per_particle=args.nm, kt_rm=args.kappa)
    print(f"{scene.name}: kt_r = {scene.fluid.reduced_compressibility:.4g}")
    request = Request(args.density_tol, args.compressibility_tol, args.diffusion_tol, calibrate=not args.no_calibration)
    terms = ()
    if args.slip_springs:
        from .forces.slip_springs import SlipSprings

        terms = (SlipSprings(),)
    if args.bond_length is not None and not args.bond_length > 0:
        raise ValueError(f"--bond-length must be a positive length in nm, got {args.bond_length!r}")
    bond_length = None if args.bond_length is None else args.bond_length * u.nanometer
    print("\n".join(advise(scene.fluid, scene.friction, request, terms=terms, bond_length=bond_length).lines()))
    return 0


def run_scene(args) -> int:
    check_run_options(args)
    if args.pressure is None:
        args.pressure = DEFAULT_PRESSURE
    scene = scenes.scene(args.scene, monomers_per_particle=args.nm, kt_rm=args.kappa)
    fluid = scene.fluid
    model = KernelBDModel(fluid, n_neighbors=args.nc)
    pressure = None if args.nvt else args.pressure * u.atmosphere
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction, pressure=pressure)
    dt_crit = critical_timestep(model, probe).value_in_unit(u.picosecond)
    dt = args.dt if args.dt is not None else SAFE_FRACTION * dt_crit
    dynamics = BrownianDynamics(timestep=dt * u.picosecond, friction=scene.friction, pressure=pressure, integrator=args.integrator)

    print(
        f"{scene.name}: N = {args.particles}, m = {fluid.mass:.6g} Da, Nc = {model.n_neighbors:.4g} (rc = {model.rc:.4g} nm), "
        f"kt_r = {fluid.reduced_compressibility:.4g}, "
        f"{f'NVT at the EoS density at {args.pressure} atm' if args.nvt else f'NPT at {args.pressure} atm'}, "
        f"{args.integrator}, dt = {dt:.4g} ps ({dt / dt_crit:.3g} of the estimated dt_crit = {dt_crit:.4g} ps), "
        f"{args.steps} steps on {args.platform}"
    )
    _check_resume(args)
    measurement = measure_run(
        model, dynamics, args.particles, args.steps, args.out,
        report_interval=args.report, frame_interval=args.frames, seed=args.seed,
        platform=args.platform, progress=not args.no_progress,
        box_length=model.box_length_for(args.particles, args.pressure * u.atmosphere),
        checkpoint_interval=args.checkpoint_every, resume={None: False, "last": True, "previous": "previous"}[args.resume],
        compressibility_steps=0 if args.nvt else args.kappa_steps,
    )
    text = "\n".join(measurement.lines())
    (args.out / "summary.txt").write_text(text + "\n")
    print(text)
    print(f"wrote {', '.join(str(args.out / name) for name in OUTPUTS)}")
    print(f"load the trajectory with mdtraj.load('{args.out / 'trajectory.dcd'}', top='{args.out / 'topology.pdb'}')")
    return 0


#: Options a resumed run may change: the run length, how it reports progress, and how the
#: output folder is spelled (the record lives in it).
RESUMABLE_CHANGES = ("steps", "resume", "no_progress", "checkpoint_every", "out")


def _check_resume(args) -> None:
    """Record the run's options in OUT/run.json; on --resume, refuse options that differ from the killed run's."""
    options = {key: str(value) for key, value in sorted(vars(args).items()) if key not in RESUMABLE_CHANGES}
    record = args.out / "run.json"
    if args.resume and record.exists():
        before = json.loads(record.read_text())
        changed = [f"--{key.replace('_', '-')} {options.get(key)} (was {value})" for key, value in before.items() if options.get(key) != value]
        if changed:
            raise ValueError(f"--resume needs the options of the run in {args.out}; changed: {', '.join(changed)}")
    args.out.mkdir(parents=True, exist_ok=True)
    record.write_text(json.dumps(options, indent=1) + "\n")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
