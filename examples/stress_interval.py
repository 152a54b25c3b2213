"""What stress sampled every k steps misses in eta_0: the first lags' trapezoids, measured.

``examples/entangled_melt.py`` samples the stress every ``--stress-interval`` steps (default
50) and integrates G(t) by trapezoids over the correlator's lags. G falls fast at first
(the chains' fastest Rouse modes and the non-bonded stress relax over tens of steps), so a
trapezoid over the first coarse lag overstates that part of the integral. This script reads
two ``Nb<N>.json`` of the example at one chain length, best two runs that differ only in
``--stress-interval`` (the same seed, so the same trajectory: checked here on D_cm and
tau_d), and on each coarse interval [t_k, t_k+1] where the fine run has a lag inside, compares

- the fine run's own trapezoids over its lags (the resolved integral), with
- one trapezoid through the fine run's G at t_k and t_k+1 (the coarse scheme, same data),

so that the difference is the coarse quadrature's error alone, without the two correlators'
sampling noise (it uses the fine run's G only, so it holds for two different runs too; the
coarse run gives the lag grid). Its error is bounded by adding the G errors as if fully
correlated::

    python examples/stress_interval.py --fine docs/rheology/entangled/stress_interval_1/Nb5.json \\
        --coarse docs/rheology/entangled/Nb5.json --out docs/rheology/entangled/stress_interval_1

Writes ``quadrature.md``, ``quadrature.json`` and ``short_times.png`` to ``--out``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from openmm_kernelbd.analysis.rheology import PASCAL_PER_KJ_MOL_NM3
from openmm_kernelbd.scripting import command_line, script_parser

#: kJ/mol/nm^3 ps -> Pa s, and kJ/mol/nm^3 -> MPa.
PA_S = PASCAL_PER_KJ_MOL_NM3 * 1e-12
MPA = PASCAL_PER_KJ_MOL_NM3 * 1e-6


def _integral(t, g, a, b):
    """Trapezoids of g over t restricted to [a, b], with g linear between the lags (ends interpolated)."""
    inside = (t > a) & (t < b)
    ts = np.concatenate([[a], t[inside], [b]])
    gs = np.concatenate([[np.interp(a, t, g)], g[inside], [np.interp(b, t, g)]])
    return float(np.trapezoid(gs, ts))


def first_lag_bias(fine: dict, coarse: dict) -> dict:
    """Per coarse interval resolved by the fine lags: the resolved integral, the coarse trapezoid and their difference.

    Intervals are kept from t = 0 while the fine run has a lag strictly inside them (its
    multiple-tau lags thin out with time, so later intervals are not resolved by it).
    """
    tf, gf, ef = (np.asarray(fine[k], float) for k in ("g_times_ps", "G", "G_error"))
    tc = np.asarray(coarse["g_times_ps"], float)
    rows = []
    for a, b in zip(tc[:-1], tc[1:]):
        if not np.any((tf > a) & (tf < b)):
            break
        resolved = _integral(tf, gf, a, b)
        trapezoid = 0.5 * (b - a) * (np.interp(a, tf, gf) + np.interp(b, tf, gf))
        bound = _integral(tf, ef, a, b) + 0.5 * (b - a) * (np.interp(a, tf, ef) + np.interp(b, tf, ef))
        rows.append({"from_ps": float(a), "to_ps": float(b), "resolved": resolved, "trapezoid": trapezoid,
                     "difference": trapezoid - resolved, "difference_bound": bound})
    eta_fine, eta_fine_err = fine["viscosity_kj_mol_nm3_ps"]
    total = sum(r["difference"] for r in rows)
    return {"intervals": rows, "difference_total": total, "difference_bound": sum(r["difference_bound"] for r in rows),
            "eta_fine": [eta_fine, eta_fine_err], "eta_coarse": list(coarse["viscosity_kj_mol_nm3_ps"]),
            "relative_to_eta_fine": total / eta_fine}


def same_trajectory(fine: dict, coarse: dict) -> bool:
    """The runs share seed, steps and dynamics when their D_cm and tau_d agree to rounding."""
    keys = ("d_cm_nm2_ps", "tau_d_ps")
    return fine["steps"] == coarse["steps"] and all(np.allclose(fine[k], coarse[k], rtol=1e-9, atol=0) for k in keys)


def plot(fine: dict, coarse: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for run, label, style in ((fine, f"every {fine['stress_interval']} step(s)", "-"),
                              (coarse, f"every {coarse['stress_interval']} steps", "o")):
        t, g, e = (np.asarray(run[k], float) for k in ("g_times_ps", "G", "G_error"))
        keep = t <= 20 * coarse["g_times_ps"][1]
        ax.errorbar(t[keep] / 1e3, g[keep] * MPA, yerr=e[keep] * MPA, fmt=style, ms=4, label=label)
    ax.set_xscale("symlog", linthresh=fine["g_times_ps"][1] / 1e3)
    ax.set_xlabel("t [ns]")
    ax.set_ylabel("G(t) [MPa]")
    ax.set_title(f"Nb = {fine['chain_length']}: the first lags of G(t)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> dict:
    parser = script_parser(__doc__, out_required=True, quick=None)  # it reads runs, it makes none: no quick mode
    parser.add_argument("--fine", type=Path, required=True, help="Nb<N>.json of the run with the short stress interval")
    parser.add_argument("--coarse", type=Path, required=True, help="Nb<N>.json of the same run with the long interval")
    args = parser.parse_args(argv)
    fine, coarse = (json.loads(p.read_text()) for p in (args.fine, args.coarse))
    for run, path in ((fine, args.fine), (coarse, args.coarse)):
        run["stress_interval"] = round(run["g_times_ps"][1] / run["dt_ps"])  # the correlator's first lag is one sample
        if fine["chain_length"] != run["chain_length"]:
            raise ValueError(f"{path} is Nb = {run['chain_length']}, not Nb = {fine['chain_length']}")
    if not fine["stress_interval"] < coarse["stress_interval"]:
        raise ValueError(f"--fine samples every {fine['stress_interval']} steps, --coarse every {coarse['stress_interval']}")
    result = first_lag_bias(fine, coarse)
    result["same_trajectory"] = same_trajectory(fine, coarse)
    result["stress_intervals"] = [fine["stress_interval"], coarse["stress_interval"]]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "quadrature.json").write_text(json.dumps(result, indent=1))
    plot(fine, coarse, args.out / "short_times.png")
    (ef, efe), (ec, ece) = result["eta_fine"], result["eta_coarse"]
    lines = ["# What the coarse stress sampling's first trapezoids add to eta_0", "",
             f"Command: `{command_line(__file__, argv)}`", "",
             f"Runs: `{args.fine}` (stress every {fine['stress_interval']} step(s)) and `{args.coarse}` (every "
             f"{coarse['stress_interval']} steps), Nb = {fine['chain_length']}, {fine['steps']} steps each; machines: "
             f"{fine['machine']} and {coarse['machine']}; CPU time {fine['cpu_s']:.0f} s and {coarse['cpu_s']:.0f} s. "
             + ("The same trajectory: D_cm and tau_d agree to rounding." if result["same_trajectory"] else
                "**Not the same trajectory** (D_cm or tau_d differ): the per-interval comparison below still uses "
                "one run's G only, but the two eta_0 differ by noise too."), "",
             "Per coarse interval, in kJ/mol/nm^3 ps: the fine run's integral over its own lags, one trapezoid through "
             "the fine run's G at the interval's ends, their difference, and a bound on its error (G's errors added "
             "as if fully correlated).", "",
             "| interval [ns] | resolved | one trapezoid | difference | error bound |", "|---|---|---|---|---|"]
    for r in result["intervals"]:
        lines.append(f"| {r['from_ps'] / 1e3:.3g}-{r['to_ps'] / 1e3:.3g} | {r['resolved']:.0f} | {r['trapezoid']:.0f} | "
                     f"{r['difference']:+.0f} | {r['difference_bound']:.0f} |")
    d, bound = result["difference_total"], result["difference_bound"]
    lines += ["", f"eta_0 with stress every {fine['stress_interval']} step(s): {ef * PA_S:.4g} +- {efe * PA_S:.2g} Pa s; "
              f"every {coarse['stress_interval']} steps: {ec * PA_S:.4g} +- {ece * PA_S:.2g} Pa s (each with its block error).",
              f"The coarse trapezoids over the resolved intervals add {d * PA_S:+.3g} Pa s (error bound {bound * PA_S:.2g}), "
              f"{100 * result['relative_to_eta_fine']:+.1f} % of the fine eta_0."]
    (args.out / "quadrature.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return result


if __name__ == "__main__":
    main()
