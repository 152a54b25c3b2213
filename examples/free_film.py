"""A free-standing film of HDPE melt: density profile and surface tension, with and without the square gradient.

A slab of the Table 1 HDPE melt (Helfand, Nm = 32, kt_rm = 1, Nc = 64)
between two vacuum gaps in a periodic box elongated in z, NVT Brownian
dynamics (Euler). For kappa_SG = 0 and two positive values it measures

- the density profile n(z) of particle centres (histogram, re-centred each
  frame on the slab's centre of mass, circular mean in z), with a tanh fit
  ``n(z) = n_l/2 [tanh((z + h)/w) - tanh((z - h)/w)]`` giving the width w;
- the surface tension from the pressure-tensor anisotropy,
  ``gamma = (Lz/2) (P_zz - (P_xx + P_yy)/2)`` (two interfaces), the tensor
  being ``pressure.virial_pressure`` (ideal + EoS pair virial) plus
  ``forces.square_gradient.square_gradient_virial``;

and compares both with square-gradient theory for the same model, solved
numerically (``sg_theory``): a local mean-field free-energy density of the
true particle density rho,

    a(rho) = rho f_ex(Cw (rho + w(0))) + kT rho (ln(rho/nr) - 1),

i.e. the EoS acting on the kernel density in the local-density
approximation *with the self term* w(0), plus the ideal term. The self term
is what makes a film possible at all: the plain Helfand a_ex(n) + ideal is
convex (a'' > 0 everywhere), so it has no liquid-vapour coexistence and a
liquid at P = 0 cannot coexist with vacuum; with the self term, an isolated
particle carries f_ex(Cw w(0)) (about 87 kT here), and the liquid at zero
pressure coexists with a vapour of density ~exp(-87) nr, i.e. vacuum. The
square gradient enters as ``sum_k V_k (kappa/2)|grad n_k|^2 ->
int kappa_eff(rho)/2 |grad rho|^2`` with ``kappa_eff = kappa Cw rho/(rho + w(0))``.
The Euler-Lagrange equation at the liquid's chemical potential mu_l has the
first integral ``kappa_eff rho'^2/2 = a(rho) - mu_l rho`` (the grand potential
density, zero in both bulk phases); it is integrated with scipy's solve_ivp
for the profile, and ``gamma = int kappa_eff rho'^2 dz = int sqrt(2 kappa_eff
(a - mu_l rho)) drho`` by quadrature. This local theory gives a step
profile and gamma = 0 at kappa_SG = 0, and its width ~ sqrt(kappa/kappa*) rc is
meaningful only where it exceeds the kernel range rc: whatever width and
tension the simulation shows at kappa_SG = 0 come from the kernel's own range
(a density sees its neighbours up to rc; the profile of kernel densities is
the centres' profile smoothed by the kernel projected on z, which is also
reported). A second, rigorous comparison needs no local approximation:
thermodynamic perturbation about the kappa = 0 film, ``d gamma/d kappa =
<A_SG(kappa = 1) - N e_bulk>_0 / (2 Lx Ly)`` (e_bulk the per-particle SG
energy in the slab's core: the bulk liquid has gradients too, from its
disorder, which shift the bulk free energy, not the tension); as the free
energy is concave in kappa,
``gamma(0) + kappa d gamma/d kappa`` is an upper bound on gamma(kappa).

It also bisects the critical Euler time step (bulk NVT, from a lattice, with
the stability guard) with and without the SG term, next to the linear-
stability estimate ``max_q q^2 w^(q)^2 / max_q q^2 w^(q)^2 (1 + (kappa/kappa*) q^2)``
of its reduction, kappa* = rc^2/(kappa_r nr^2).

    python examples/free_film.py --no-progress --out docs/free_film   # committed results (~6 min, 1 thread)
    python examples/free_film.py --quick --out /tmp/free_film         # smoke run (seconds)
"""

from __future__ import annotations

import csv
import math
import platform as host
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import openmm.unit as unit  # noqa: E402
from scipy.integrate import quad, solve_ivp  # noqa: E402
from scipy.optimize import brentq, curve_fit  # noqa: E402

from openmm_kernelbd import BrownianDynamics, KernelBDModel, initial_positions  # noqa: E402
from openmm_kernelbd.analysis import block_average  # noqa: E402
from openmm_kernelbd.workflows.critical_step import measure_critical_timestep  # noqa: E402
from openmm_kernelbd.pressure import virial_pressure  # noqa: E402
from openmm_kernelbd.running.runner import run  # noqa: E402
from openmm_kernelbd.scenes import hdpe_melt  # noqa: E402
from openmm_kernelbd.forces.square_gradient import KAPPA_UNIT, kernel_density_gradients, square_gradient_virial  # noqa: E402
from openmm_kernelbd.stability.guard import StabilityGuard  # noqa: E402
from openmm_kernelbd.stability import critical_timestep  # noqa: E402
from openmm_kernelbd import units  # noqa: E402
from openmm_kernelbd.scripting import command_line, script_parser, write_csv  # noqa: E402

#: kJ/mol/nm^2 -> mN/m: 1e3 J / N_A per 1e-18 m^2, times 1e3 mN/N.
MN_PER_M = 1e3 / 6.02214076e23 / 1e-18 * 1e3

FULL = dict(nc=64, lateral_rc=4.0, slab_rc=5.0, box_over_slab=3.0, kappas=(0.0, 0.1, 0.3), dt_fraction=0.25,
            equilibration_ps=5.0e4, production_ps=2.5e5, sample_ps=200.0, bin_nm=0.1,
            stability_particles=500, stability_steps=1000, stability_iterations=4)
QUICK = dict(nc=32, lateral_rc=2.2, slab_rc=2.5, box_over_slab=3.0, kappas=(0.0, 0.1, 0.3), dt_fraction=0.25,
             equilibration_ps=2.0e3, production_ps=6.0e3, sample_ps=100.0, bin_nm=0.5,
             stability_particles=0, stability_steps=0, stability_iterations=0)


# -- theory ---------------------------------------------------------------------------------


def kappa_star(model) -> float:
    """kappa* = rc^2/(kappa_r nr^2) [kJ/mol nm^5]: the SG coefficient whose interfacial width is ~rc."""
    fluid = model.fluid
    return model.rc**2 / (fluid.eos.reference_compressibility(fluid.kelvin) * fluid.reference_number_density**2)


def sg_theory(model, kappa: float) -> dict:
    """Local square-gradient theory with the self term (module docstring); kappa in kJ/mol nm^5.

    Returns the liquid density at zero pressure ``rho_l`` [nm^-3], the
    tension ``gamma`` [kJ/mol/nm^2] and, for kappa > 0, one interface's
    profile ``z`` [nm] (0 at rho_l/2, vacuum at +z), ``rho`` and its tanh width.
    """
    fluid, cw = model.fluid, model.cw
    w0, kT, n_r = model.kernel.self_value(model.rc), fluid.kT, fluid.reference_number_density

    def kernel_density(rho):
        return cw * (rho + w0)

    def a(rho):
        return rho * fluid.f_ex(kernel_density(rho)) + kT * rho * (math.log(rho / n_r) - 1.0)

    def mu(rho):
        nbar = kernel_density(rho)
        return fluid.f_ex(nbar) + rho * cw * fluid.p_ex(nbar) / nbar**2 + kT * math.log(rho / n_r)

    def pressure(rho):
        return rho * mu(rho) - a(rho)

    # The liquid at P = 0: P < 0 between it and a dilute root near 2 kappa_r kT w(0)^2 (the
    # self term's cohesion), so bracket from 0.1 nr, well above that root.
    rho_l = brentq(pressure, 0.1 * n_r, 2.0 * n_r / cw)
    mu_l = mu(rho_l)

    def grand(rho):  # a - mu_l rho, zero at rho_l and at rho -> 0
        return max(a(rho) - mu_l * rho, 0.0)

    def kappa_eff(rho):
        return kappa * cw * rho / (rho + w0)

    result = {"rho_l": rho_l, "mu_l": mu_l, "vapour_density": n_r * math.exp((mu_l - fluid.f_ex(cw * w0)) / kT)}
    if kappa == 0:
        return result | {"gamma": 0.0, "width": 0.0}
    gamma = quad(lambda r: math.sqrt(2.0 * kappa_eff(r) * grand(r)), 0.0, rho_l, limit=200)[0]

    def slope(rho, z):  # dz/drho on the vacuum side of z = 0
        return [-math.sqrt(kappa_eff(rho) / (2.0 * max(grand(rho), 1e-300)))]

    upper = solve_ivp(slope, (0.5 * rho_l, rho_l * (1 - 1e-7)), [0.0], rtol=1e-9, atol=1e-12, dense_output=True)
    lower = solve_ivp(slope, (0.5 * rho_l, rho_l * 1e-7), [0.0], rtol=1e-9, atol=1e-12, dense_output=True)
    rho = np.concatenate([np.geomspace(rho_l * 1e-7, 0.5 * rho_l, 200)[:-1], rho_l - np.geomspace(0.5 * rho_l, rho_l * 1e-7, 200)])
    z = np.array([(lower if r < 0.5 * rho_l else upper).sol(r)[0] for r in rho])
    order = np.argsort(z)
    z, rho = z[order], rho[order]
    grid = np.linspace(z[0], z[-1], 2000)
    fit, _ = curve_fit(lambda x, w: 0.5 * rho_l * (1.0 - np.tanh(x / w)), grid, np.interp(grid, z, rho), p0=[1.0])
    return result | {"gamma": gamma, "z": z, "rho": rho, "width": abs(float(fit[0]))}


def projected_kernel(model, z):
    """The kernel integrated over x and y, ``w1(z) = 2 pi int_|z|^rc w(r) r dr`` [nm^-1] (integral 1)."""
    kernel, rc = model.kernel, model.rc
    primitive = (np.polynomial.Polynomial(kernel.coefficients) * np.polynomial.Polynomial([0.0, 1.0])).integ()
    x = np.minimum(np.abs(z) / rc, 1.0)
    return 2.0 * math.pi * kernel.normalization / rc * (primitive(1.0) - primitive(x))


def with_square_gradient(model, kappa: float):
    """The film's model with the square-gradient term kappa [kJ/mol nm^5] (none at kappa = 0)."""
    return KernelBDModel(model.fluid, cutoff=model.cutoff, cw=model.cw, kernel=model.kernel, square_gradient=kappa * KAPPA_UNIT)


def stability_factor(model, kappa: float, friction) -> float:
    """Linear-stability estimate of dt_crit(kappa)/dt_crit(0) (``stability.critical_timestep``)."""
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=friction)
    return critical_timestep(with_square_gradient(model, kappa), probe) / critical_timestep(model, probe)


# -- simulation -------------------------------------------------------------------------------


def slab_start(model, settings, rho_l, seed, start="lattice"):
    """A slab at the theory's liquid density, centred in z, as a jittered lattice or uniformly random;
    returns positions and box [nm]."""
    lateral = settings["lateral_rc"] * model.rc
    thickness = settings["slab_rc"] * model.rc
    box = np.array([lateral, lateral, settings["box_over_slab"] * thickness])
    n_particles = int(round(rho_l * lateral**2 * thickness))
    rng = np.random.default_rng(seed)
    if start == "random":
        cube = rng.uniform(0.0, 1.0, (n_particles, 3))
    else:
        cube = initial_positions(n_particles, 1.0) + rng.uniform(-0.05, 0.05, (n_particles, 3))  # unit cube lattice
    positions = cube * np.array([lateral, lateral, thickness])
    positions[:, 2] += 0.5 * (box[2] - thickness)
    return positions, box


def centred_z(z, length):
    """z relative to the slab's centre of mass (circular mean), in [-L/2, L/2)."""
    angle = 2.0 * math.pi * z / length
    centre = length / (2.0 * math.pi) * math.atan2(np.mean(np.sin(angle)), np.mean(np.cos(angle)))
    return (z - centre + 0.5 * length) % length - 0.5 * length


def film_profile(z, h, w, n_l):
    return 0.5 * n_l * (np.tanh((z + h) / w) - np.tanh((z - h) / w))


def run_film(model, friction, kappa, settings, rho_l, seed, progress, start="lattice"):
    """Equilibrate and sample one film; returns the profile, the tension samples and the fit."""
    film_model = with_square_gradient(model, kappa)
    factor = stability_factor(model, kappa, friction)
    dt = settings["dt_fraction"] * critical_timestep(film_model, BrownianDynamics(timestep=1 * unit.picosecond, friction=friction)).value_in_unit(unit.picosecond)
    dynamics = BrownianDynamics(timestep=dt * unit.picosecond, friction=friction)
    positions, box = slab_start(model, settings, rho_l, seed, start)
    simulation = film_model.create_simulation(len(positions), dynamics, box_length=box * unit.nanometer, positions=positions * unit.nanometer,
                                              seed=seed, platform="CPU", platform_properties={"Threads": "1"})
    every = max(int(round(settings["sample_ps"] / dt)), 2)
    # The guard's clumping test compares with the box-averaged density, 3x below
    # the film's own: use the film's bound instead. The film's interfaces and layers are
    # structure above the ideal gas's at the kernel scale, so the structure test is off;
    # the NaN and drift tests run as usual.
    limit = 1.2 * settings["box_over_slab"]
    guard = StabilityGuard(model, dynamics, interval=10 * every, density_limit=limit, structure_test=False)
    run(simulation, int(settings["equilibration_ps"] / dt), guard, progress=progress, description=f"equilibrate k={kappa:.3g}")
    edges = np.arange(-0.5 * box[2], 0.5 * box[2] + 1e-9, settings["bin_nm"])
    counts = np.zeros(len(edges) - 1)
    tensors, sg_per_kappa = [], []
    n_samples = max(int(settings["production_ps"] / dt / every), 8)
    guard = StabilityGuard(model, dynamics, interval=every, density_limit=limit, structure_test=False)
    started = time.perf_counter()
    for _ in range(n_samples):
        run(simulation, every, guard, progress=False)
        state = simulation.context.getState(getPositions=True)
        x = state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        z = centred_z(x[:, 2], box[2])
        counts += np.histogram(z, edges)[0]
        tensors.append(virial_pressure(model, x, box) + square_gradient_virial(model, kappa * KAPPA_UNIT, x, box))
        # A_SG at unit kappa in excess of the bulk liquid's (the slab's core, 1.5 rc inside the
        # nominal surface): d gamma/d kappa by thermodynamic perturbation.
        n, grad = kernel_density_gradients(model, x, box)
        per_particle = 0.5 * np.sum(grad**2, axis=1) / n
        core = np.abs(z) < max(0.5 * settings["slab_rc"] * model.rc - 1.5 * model.rc, 0.25 * model.rc)  # thin --quick slabs: the middle
        sg_per_kappa.append(per_particle.sum() - len(x) * per_particle[core].mean())
    wall = time.perf_counter() - started
    tensors = np.array(tensors)
    gamma_samples = 0.5 * box[2] * (tensors[:, 2, 2] - 0.5 * (tensors[:, 0, 0] + tensors[:, 1, 1]))
    centres = 0.5 * (edges[1:] + edges[:-1])
    density = counts / (n_samples * box[0] * box[1] * settings["bin_nm"])
    (h, w, n_l), cov = curve_fit(film_profile, centres, density, p0=[0.5 * box[2] / settings["box_over_slab"], 1.0, rho_l])
    # What the EoS and the SG term see: the profile smoothed by the kernel (n_k without the self term).
    step = settings["bin_nm"]
    offsets = np.arange(-math.ceil(model.rc / step), math.ceil(model.rc / step) + 1) * step
    weights = projected_kernel(model, offsets)
    smoothed = np.convolve(np.concatenate([density[-len(offsets):], density, density[:len(offsets)]]), weights / weights.sum(), "same")[len(offsets):-len(offsets)]
    (_, w_kernel, _), _ = curve_fit(film_profile, centres, smoothed, p0=[h, model.rc, n_l])
    return {"dt": dt, "factor": factor, "n_particles": len(positions), "box": box, "centres": centres, "density": density,
            "gamma": block_average(gamma_samples, n_blocks=8), "p_zz": block_average(tensors[:, 2, 2], n_blocks=8),
            "width": abs(w), "width_err": math.sqrt(cov[1, 1]), "kernel_width": abs(w_kernel), "n_l": n_l,
            # d gamma/d kappa = <A_SG(kappa = 1) - bulk>/(2 Lx Ly) (thermodynamic perturbation; two interfaces)
            "dgamma_dkappa": float(np.mean(sg_per_kappa)) / (2.0 * box[0] * box[1]), "half_thickness": h, "steps": simulation.currentStep,
            "wall_s": wall}


def measure_critical_step(model, friction, kappa, settings, seed=1):
    """Bisect the blow-up step (bulk cubic box, lattice start, ``critical_step``) in units of the
    kappa = 0 estimate; returns that estimate, the factor and (stable, unstable) in ps."""
    factor = stability_factor(model, kappa, friction)
    estimate, (low, high) = measure_critical_timestep(
        with_square_gradient(model, kappa), friction, settings["stability_particles"], n_steps=settings["stability_steps"],
        low=0.5, high=3.0, iterations=settings["stability_iterations"], seed=seed)
    ps = unit.picosecond
    return estimate.value_in_unit(ps) / factor, factor, low.value_in_unit(ps), high.value_in_unit(ps)


# -- main ---------------------------------------------------------------------------------------


def parse(argv):
    parser = script_parser(__doc__, out="docs/free_film", quick="tiny film, short runs (seconds), no stability bisection")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--start", choices=("lattice", "random"), default="lattice", help="initial slab: jittered lattice or uniform random")
    parser.add_argument("--kappas", type=float, nargs="+", help="kappa_SG/kappa* values to run, the first of them 0 (default 0 0.1 0.3)")
    parser.add_argument("--no-stability", action="store_true", help="skip the critical-time-step bisection")
    return parser.parse_args(argv)


def main(argv=None):
    args = parse(sys.argv[1:] if argv is None else argv)
    settings = dict(QUICK if args.quick else FULL)
    if args.kappas:
        if args.kappas[0] != 0:
            raise SystemExit("--kappas must start with 0 (the reference film)")
        settings["kappas"] = tuple(args.kappas)
    if args.no_stability:
        settings["stability_steps"] = 0
    args.out.mkdir(parents=True, exist_ok=True)
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=settings["nc"])
    k_star = kappa_star(model)
    started = time.perf_counter()
    rows, films, theories = [], [], []
    for ratio in settings["kappas"]:
        kappa = ratio * k_star
        theory = sg_theory(model, kappa)
        film = run_film(model, scene.friction, kappa, settings, theory["rho_l"], args.seed, not args.no_progress, args.start)
        films.append(film)
        theories.append(theory)
        rows.append({
            "kappa_over_kappa_star": ratio, "kappa_kJmol_nm5": kappa,
            "kappa_J_m5": kappa * 1e3 / 6.02214076e23 * 1e-45,
            "n_particles": film["n_particles"], "dt_ps": film["dt"], "steps": film["steps"],
            "liquid_density_nm3": film["n_l"], "theory_liquid_density_nm3": theory["rho_l"],
            "width_nm": film["width"], "width_err_nm": film["width_err"], "kernel_density_width_nm": film["kernel_width"],
            "theory_width_nm": theory["width"],
            "gamma_mN_m": film["gamma"].value * MN_PER_M, "gamma_err_mN_m": film["gamma"].error * MN_PER_M,
            "theory_gamma_mN_m": theory["gamma"] * MN_PER_M,
            "p_zz_bar": units.as_pressure(film["p_zz"].value).value_in_unit(unit.bar),
            "p_zz_err_bar": units.as_pressure(film["p_zz"].error).value_in_unit(unit.bar),
            "production_wall_s": film["wall_s"],
        })
    # First order in kappa about the kappa = 0 film: gamma(0) + kappa <A_SG(1)>_0/(2 Lx Ly).
    slope = films[0]["dgamma_dkappa"]
    for row in rows:
        row["first_order_gamma_mN_m"] = (films[0]["gamma"].value + row["kappa_kJmol_nm5"] * slope) * MN_PER_M
    write_csv(args.out / "film.csv", rows)
    with open(args.out / "profiles.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["z_nm"] + [f"n_kappa{r['kappa_over_kappa_star']:g}_nm3" for r in rows])
        for k, z in enumerate(films[0]["centres"]):
            writer.writerow([f"{z:.4f}"] + [f"{f['density'][k]:.6g}" for f in films])

    stability = []
    if settings["stability_steps"]:
        for ratio in settings["kappas"]:
            base, factor, low, high = measure_critical_step(model, scene.friction, ratio * k_star, settings)
            stability.append({"kappa_over_kappa_star": ratio, "estimate_ps": base * factor, "estimate_factor": factor,
                              "stable_ps": low, "unstable_ps": high})
        with open(args.out / "stability.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(stability[0]))
            writer.writeheader()
            writer.writerows(stability)

    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for row, film, theory in zip(rows, films, theories):
        label = f"kappa = {row['kappa_over_kappa_star']:g} kappa*"
        line = axes[0].plot(film["centres"], film["density"], ".", ms=3, label=label)[0]
        axes[0].plot(film["centres"], film_profile(film["centres"], film["half_thickness"], film["width"], film["n_l"]), "-", color=line.get_color(), lw=0.8)
        if "z" in theory:
            axes[0].plot(film["half_thickness"] + theory["z"], theory["rho"], "--", color=line.get_color(), lw=1)
    axes[0].set_xlabel("z - z_com [nm]")
    axes[0].set_ylabel("n(z) [nm$^{-3}$]")
    axes[0].set_title("profiles: points, tanh fit (-), SG theory (--)")
    axes[0].legend(fontsize=8)
    ratios = [r["kappa_over_kappa_star"] for r in rows]
    axes[1].errorbar(ratios, [r["gamma_mN_m"] for r in rows], yerr=[r["gamma_err_mN_m"] for r in rows], fmt="o", label="simulation (pressure tensor)")
    axes[1].plot(ratios, [r["theory_gamma_mN_m"] for r in rows], "s--", label="SG theory")
    axes[1].plot(ratios, [r["first_order_gamma_mN_m"] for r in rows], "^:", label="first order in kappa from the kappa = 0 film")
    axes[1].set_xlabel("kappa_SG / kappa*")
    axes[1].set_ylabel("gamma [mN/m]")
    axes[1].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(args.out / "profiles.png", dpi=120)
    plt.close(figure)

    command = command_line(__file__, argv)
    lines = [
        "# Free film of HDPE melt: profile width and surface tension with the square gradient",
        "",
        f"Made by `{command}` ({time.perf_counter() - started:.0f} s on {host.node()}, 1 thread).",
        "",
        f"Helfand HDPE (Table 1, Nm = 32, kt_rm = 1), Nc = {settings['nc']} (rc = {model.rc:.3f} nm), Cw = {model.cw}, "
        f"box {films[0]['box'][0]:.2f} x {films[0]['box'][1]:.2f} x {films[0]['box'][2]:.2f} nm, NVT Euler at "
        f"{settings['dt_fraction']} x the estimated critical step (lowered with kappa by the linear-stability factor). "
        f"kappa* = rc^2/(kappa_r nr^2) = {k_star:.4g} kJ/mol nm^5 = {k_star * 1e3 / 6.02214076e23 * 1e-45:.4g} J m^5.",
        "",
        "| kappa/kappa* | N | dt [ps] | steps | n_l sim [nm^-3] | n_l theory | width of centres [nm] | width of kernel density [nm] | width theory | gamma sim [mN/m] | gamma theory | gamma first order | P_zz [bar] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['kappa_over_kappa_star']:g} | {r['n_particles']} | {r['dt_ps']:.3g} | {r['steps']} | {r['liquid_density_nm3']:.4f} | "
            f"{r['theory_liquid_density_nm3']:.4f} | {r['width_nm']:.3f} ± {r['width_err_nm']:.3f} | {r['kernel_density_width_nm']:.3f} | {r['theory_width_nm']:.3f} | "
            f"{r['gamma_mN_m']:.3f} ± {r['gamma_err_mN_m']:.3f} | {r['theory_gamma_mN_m']:.3f} | {r['first_order_gamma_mN_m']:.3f} | "
            f"{r['p_zz_bar']:.2f} ± {r['p_zz_err_bar']:.2f} |"
        )
    lines += ["", f"d gamma/d kappa at kappa = 0 (from <A_SG> of the kappa = 0 film): {slope * MN_PER_M * k_star:.4g} mN/m per kappa*.", ""]
    if stability:
        lines += ["| kappa/kappa* | estimate factor | estimate [ps] | stable [ps] | unstable [ps] | measured / measured at kappa = 0 |", "|---|---|---|---|---|---|"]
        zero = 0.5 * (stability[0]["stable_ps"] + stability[0]["unstable_ps"])
        for s in stability:
            lines.append(f"| {s['kappa_over_kappa_star']:g} | {s['estimate_factor']:.3f} | {s['estimate_ps']:.4g} | {s['stable_ps']:.4g} | "
                         f"{s['unstable_ps']:.4g} | {0.5 * (s['stable_ps'] + s['unstable_ps']) / zero:.3f} |")
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return rows


if __name__ == "__main__":
    main()
