"""A melt against a flat solid wall: density profile and depletion layer against square-gradient theory.

Table 1's HDPE melt (Helfand, Nm = 32, kt_rm = 1, 450 K; unbonded particles),
Nc = 32, in a periodic box whose slab ``|z| < h`` (h = rc/2) is the solid of
``forces.wall.FlatWall``: a stiff harmonic repulsion of the centres and an
affinity ``-affinity kT W(t/rc)``, W the fraction of a particle's kernel
inside the solid. NVT Euler, N set for the EoS reference density in the melt
slab. Runs vary the square-gradient coefficient (kappa_SG/kappa* = 0, 0.1,
0.3, kappa* = rc^2/(kappa_r nr^2) as in examples/free_film.py) and the
wall's affinity (0, 5, 10). For each it measures

- the density profile n(t) of centres against the distance t from the
  surface (both faces folded), the melt's bulk density n_b (t > 2 rc), the
  contact density n(t -> 0) (mean over 0 < t < 0.2 rc) and the excess
  adsorption ``Gamma = int (n - n_b) dt`` (negative: a depletion layer);

and compares them with Cahn's square-gradient theory of a wall, on the local
free-energy density of free_film.py (the EoS on the kernel density with the
self term, plus the ideal term):

    Omega/A = int_0^inf [omega(n) - omega_b + kappa_eff(n)/2 n'^2] dt + Phi_s(n_s),

``omega = a - mu_b n``, ``kappa_eff = kappa Cw n/(n + w(0))``. The surface term
``Phi_s`` comes from the same model in the sharp-kink approximation: a melt of
uniform density n_s against the wall, each particle at distance t missing the
fraction W(t/rc) of its kernel,

    Phi_s(n_s) = n_s rc int_0^1 [f_ex(Cw (n_s (1 - W(x)) + w(0))) - f_ex(Cw (n_s + w(0)))] dx
                 - affinity kT n_s rc int_0^1 W(x) dx.

The boundary condition ``kappa_eff(n_s) n'(0) = Phi_s'(n_s)`` with the first
integral ``kappa_eff n'^2/2 = omega(n) - omega_b`` fixes n_s; the profile and
Gamma follow by quadrature. At kappa = 0 the theory's layer has zero width
(Gamma = 0): whatever layer the simulation shows then comes from the kernel's
own range, as for the free surface (docs/free_film).

    nice -n 19 python examples/wall_melt.py --no-progress --out docs/wall   # committed results
    python examples/wall_melt.py --quick --out /tmp/wall                    # smoke run (seconds)
"""

from __future__ import annotations

import csv
import math
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import openmm.unit as unit  # noqa: E402
from scipy.integrate import quad  # noqa: E402
from scipy.optimize import brentq  # noqa: E402

from openmm_kernelbd import BrownianDynamics, KernelBDModel, initial_positions  # noqa: E402
from openmm_kernelbd.analysis import block_average  # noqa: E402
from openmm_kernelbd.forces.square_gradient import KAPPA_UNIT  # noqa: E402
from openmm_kernelbd.forces.wall import FlatWall, overlap, surface_distance  # noqa: E402
from openmm_kernelbd.stability.guard import StabilityGuard  # noqa: E402
from openmm_kernelbd.provenance import describe_machine  # noqa: E402
from openmm_kernelbd.running.runner import run  # noqa: E402
from openmm_kernelbd.scenes import hdpe_melt  # noqa: E402
from openmm_kernelbd.stability import critical_timestep  # noqa: E402
from openmm_kernelbd.scripting import script_parser, write_csv  # noqa: E402

FULL = dict(nc=32, lateral_rc=4.0, melt_rc=6.0, runs=((0.0, 0.0), (0.0, 5.0), (0.0, 10.0), (0.1, 0.0), (0.3, 0.0)),
            dt_fraction=0.25, equilibration_ps=2.0e4, production_ps=1.2e5, sample_ps=200.0, bin_nm=0.1)
QUICK = dict(nc=32, lateral_rc=2.2, melt_rc=3.0, runs=((0.0, 0.0), (0.3, 0.0)),
             dt_fraction=0.25, equilibration_ps=1.0e3, production_ps=4.0e3, sample_ps=100.0, bin_nm=0.25)


# -- theory -----------------------------------------------------------------------------------------


def kappa_star(model) -> float:
    """rc^2/(kappa_r nr^2) [kJ/mol nm^5], as in examples/free_film.py."""
    fluid = model.fluid
    return model.rc**2 / (fluid.eos.reference_compressibility(fluid.kelvin) * fluid.reference_number_density**2)


def cahn_wall_theory(model, kappa: float, affinity: float, n_b: float) -> dict:
    """Contact density n_s, Gamma [nm^-2] and the profile (t [nm], n) of Cahn's theory (module docstring)."""
    fluid, cw = model.fluid, model.cw
    w0, kT, n_r, rc = model.kernel.self_value(model.rc), fluid.kT, fluid.reference_number_density, model.rc

    def a(n):
        return n * fluid.f_ex(cw * (n + w0)) + kT * n * (math.log(n / n_r) - 1.0)

    def mu(n):
        nbar = cw * (n + w0)
        return fluid.f_ex(nbar) + n * cw * fluid.p_ex(nbar) / nbar**2 + kT * math.log(n / n_r)

    mu_b, a_b = mu(n_b), a(n_b)

    def excess(n):  # omega(n) - omega_b >= 0
        return max(a(n) - a_b - mu_b * (n - n_b), 0.0)

    def kappa_eff(n):
        return kappa * cw * n / (n + w0)

    def surface(n_s):
        missing = quad(lambda x: float(fluid.f_ex(cw * (n_s * (1.0 - overlap(model.kernel, x * rc, rc)) + w0))), 0.0, 1.0)[0]
        return n_s * rc * (missing - float(fluid.f_ex(cw * (n_s + w0)))) - affinity * kT * n_s * rc * quad(lambda x: float(overlap(model.kernel, x * rc, rc)), 0.0, 1.0)[0]

    def surface_slope(n_s):
        step = 1e-6 * n_b
        return (surface(n_s + step) - surface(n_s - step)) / (2.0 * step)

    result = {"n_b": n_b, "surface_slope_at_bulk": surface_slope(n_b)}
    if kappa == 0:
        return result | {"n_s": math.nan, "gamma_ads": 0.0, "t": np.array([]), "n": np.array([])}

    def mismatch(n_s):  # kappa_eff n'(0) - Phi_s'(n_s), with n'(0) from the first integral
        sign = 1.0 if n_s < n_b else -1.0
        return sign * math.sqrt(2.0 * kappa_eff(n_s) * excess(n_s)) - surface_slope(n_s)

    depleted = result["surface_slope_at_bulk"] > 0
    bracket = (1e-3 * n_b, n_b * (1 - 1e-9)) if depleted else (n_b * (1 + 1e-9), 10.0 * n_b)
    if mismatch(bracket[0]) * mismatch(bracket[1]) > 0:  # no contact density satisfies the boundary condition
        return result | {"n_s": math.nan, "gamma_ads": math.nan, "t": np.array([]), "n": np.array([])}
    n_s = brentq(mismatch, *bracket, xtol=1e-12 * n_b)

    def dt_dn(n):
        return math.sqrt(kappa_eff(n) / (2.0 * max(excess(n), 1e-300)))

    ends = np.linspace(n_s, n_b, 400)[:-1] if depleted else np.linspace(n_s, n_b, 400)[:-1]
    t = np.concatenate([[0.0], np.cumsum([quad(dt_dn, lo, hi)[0] * (1 if depleted else -1) for lo, hi in zip(ends[:-1], ends[1:])])])
    gamma_ads = quad(lambda n: (n - n_b) * dt_dn(n), n_s, n_b * (1 - 1e-12) if depleted else n_b * (1 + 1e-12), limit=200)[0]
    if not depleted:
        gamma_ads = -gamma_ads  # dt/dn < 0 on the adsorbed side
    return result | {"n_s": n_s, "gamma_ads": gamma_ads, "t": t, "n": ends}


# -- simulation ------------------------------------------------------------------------------------------


def run_wall(scene, settings, ratio, affinity, seed, progress):
    base = KernelBDModel(scene.fluid, n_neighbors=settings["nc"])
    kappa = ratio * kappa_star(base)
    wall = FlatWall(affinity=affinity, half_thickness=0.5 * base.rc * unit.nanometer)
    model = KernelBDModel(scene.fluid, n_neighbors=settings["nc"], wall=wall, square_gradient=kappa * KAPPA_UNIT if kappa else None)
    lateral, melt = settings["lateral_rc"] * model.rc, settings["melt_rc"] * model.rc
    box = np.array([lateral, lateral, melt + 2.0 * wall.h])
    n_particles = int(round(scene.fluid.reference_number_density * lateral**2 * melt))
    rng = np.random.default_rng(seed)
    positions = initial_positions(n_particles, [lateral, lateral, melt]) + rng.uniform(-0.05, 0.05, (n_particles, 3))
    positions[:, 2] += wall.h  # the melt between z = h and Lz - h
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dt = settings["dt_fraction"] * critical_timestep(model, probe).value_in_unit(unit.picosecond)
    dynamics = BrownianDynamics(timestep=dt * unit.picosecond, friction=scene.friction)
    simulation = model.create_simulation(n_particles, dynamics, box_length=box * unit.nanometer, positions=positions * unit.nanometer, seed=seed,
                                         platform="CPU", platform_properties={"Threads": "1"})
    every = max(int(round(settings["sample_ps"] / dt)), 2)
    # the melt's layers at the wall are equilibrium structure above the ideal gas's: no structure test
    guard = StabilityGuard(model, dynamics, interval=10 * every, density_limit=1.2 * box[2] / melt, structure_test=False)
    run(simulation, int(settings["equilibration_ps"] / dt), guard, progress=progress, description=f"equilibrate k={ratio:g} a={affinity:g}")
    edges = np.arange(-0.3 * model.rc, 0.5 * melt + 1e-9, settings["bin_nm"])
    counts, samples = [], max(int(settings["production_ps"] / dt / every), 8)
    started = time.perf_counter()
    for _ in range(samples):
        run(simulation, every, guard, progress=False)
        z = simulation.context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)[:, 2]
        counts.append(np.histogram(surface_distance(z, wall.h, box[2]), edges)[0])
    counts = np.array(counts, dtype=float) / (2.0 * lateral**2 * settings["bin_nm"])  # two faces
    centres = 0.5 * (edges[1:] + edges[:-1])
    bulk = centres > min(2.0 * model.rc, 0.3 * melt)  # --quick's thin melt: its middle
    contact = (centres > 0) & (centres < 0.2 * model.rc)
    n_b = block_average(counts[:, bulk].mean(axis=1), n_blocks=8)
    n_s = block_average(counts[:, contact].mean(axis=1), n_blocks=8)
    # Gamma from each sample against the run's bulk density, over the layer t < 2 rc (beyond it the profile is bulk by definition).
    layer = ~bulk
    gamma = block_average(((counts[:, layer] - n_b.value) * settings["bin_nm"]).sum(axis=1), n_blocks=8)
    return {"model": model, "kappa": kappa, "dt": dt, "n_particles": n_particles, "box": box, "steps": simulation.currentStep,
            "centres": centres, "density": counts.mean(axis=0), "n_b": n_b, "n_s": n_s, "gamma_ads": gamma,
            "wall_s": time.perf_counter() - started}


# -- main --------------------------------------------------------------------------------------------------


def parse(argv):
    parser = script_parser(__doc__, out="docs/wall", quick="a small box and short runs (seconds)")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--seed", type=int, default=1)
    return parser.parse_args(argv)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    args = parse(argv)
    settings = QUICK if args.quick else FULL
    args.out.mkdir(parents=True, exist_ok=True)
    scene = hdpe_melt(32, 1.0)
    started = time.perf_counter()
    rows, runs, theories = [], [], []
    for ratio, affinity in settings["runs"]:
        result = run_wall(scene, settings, ratio, affinity, args.seed, not args.no_progress)
        theory = cahn_wall_theory(result["model"], result["kappa"], affinity, result["n_b"].value)
        runs.append(result)
        theories.append(theory)
        rows.append({"kappa_over_kappa_star": ratio, "affinity": affinity, "N": result["n_particles"], "dt_ps": result["dt"],
                     "steps": result["steps"], "n_bulk_nm3": result["n_b"].value, "n_bulk_err": result["n_b"].error,
                     "n_contact_nm3": result["n_s"].value, "n_contact_err": result["n_s"].error,
                     "theory_n_contact_nm3": theory["n_s"], "gamma_ads_nm2": result["gamma_ads"].value,
                     "gamma_ads_err": result["gamma_ads"].error, "theory_gamma_ads_nm2": theory["gamma_ads"],
                     "theory_surface_slope_kJmol_nm": theory["surface_slope_at_bulk"], "production_wall_s": result["wall_s"]})
    write_csv(args.out / "wall.csv", rows)
    with open(args.out / "profiles.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t_nm"] + [f"n_kappa{r['kappa_over_kappa_star']:g}_aff{r['affinity']:g}_nm3" for r in rows])
        for k, t in enumerate(runs[0]["centres"]):
            writer.writerow([f"{t:.4f}"] + [f"{r['density'][k]:.5g}" for r in runs])

    figure, axis = plt.subplots(figsize=(7, 4.5))
    for row, result, theory in zip(rows, runs, theories):
        label = f"kappa = {row['kappa_over_kappa_star']:g} kappa*, affinity {row['affinity']:g}"
        line = axis.plot(result["centres"], result["density"], ".-", ms=3, lw=0.6, label=label)[0]
        if len(theory["t"]):
            axis.plot(theory["t"], theory["n"], "--", color=line.get_color(), lw=1.2)
    axis.axvline(0.0, color="k", lw=0.5)
    axis.axvline(runs[0]["model"].rc, color="grey", lw=0.5, ls=":")
    axis.set_xlabel("distance from the solid surface t [nm] (dotted: rc)")
    axis.set_ylabel("n(t) [nm$^{-3}$]")
    axis.set_title("melt at a wall: simulation (points), Cahn SG theory (dashed)")
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(args.out / "profiles.png", dpi=120)
    plt.close(figure)

    first = runs[0]
    lines = [
        "# Melt against a flat solid wall: density profile and depletion layer",
        "",
        f"Made by `python examples/wall_melt.py {' '.join(argv)}` ({time.perf_counter() - started:.0f} s, 1 thread) on {describe_machine()}.",
        "",
        f"HDPE (Table 1, Nm = 32, kt_rm = 1, unbonded), Nc = {settings['nc']} (rc = {first['model'].rc:.3f} nm), Cw = 1, "
        f"box {first['box'][0]:.2f} x {first['box'][1]:.2f} x {first['box'][2]:.2f} nm with the solid |z| < {0.5 * first['model'].rc:.3f} nm, "
        f"wall stiffness 100 kT/rc^2, NVT Euler at {settings['dt_fraction']} x the estimated critical step (kernel + SG + wall). "
        f"kappa* = {kappa_star(first['model']):.4g} kJ/mol nm^5. Errors from 8 blocks. Gamma = int_(t < 2 rc) (n - n_b) dt.",
        "",
        "| kappa/kappa* | affinity | N | dt [ps] | steps | n_b [nm^-3] | n contact sim | n contact theory | Gamma sim [nm^-2] | Gamma theory |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['kappa_over_kappa_star']:g} | {r['affinity']:g} | {r['N']} | {r['dt_ps']:.3g} | {r['steps']} | "
                     f"{r['n_bulk_nm3']:.4f} ± {r['n_bulk_err']:.4f} | {r['n_contact_nm3']:.3f} ± {r['n_contact_err']:.3f} | "
                     f"{r['theory_n_contact_nm3']:.3f} | {r['gamma_ads_nm2']:.3f} ± {r['gamma_ads_err']:.3f} | {r['theory_gamma_ads_nm2']:.3f} |")
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return rows


if __name__ == "__main__":
    main()
