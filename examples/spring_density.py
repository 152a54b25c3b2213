"""How the spring density sets the modulus: G(t) over one fixed window against springs per chain.

Reads the ``Nb<N>.json`` of ``examples/entangled_melt.py`` runs that differ only in
``--entanglement-mass`` (one folder each), averages each run's G(t) over the same
lags (``--window``, ns; the same for every run, unlike the example's plateau window,
which starts at 3 tau_e and so moves with M_e), and fits G = g0 + g1 x (springs per
chain) by weighted least squares. It then gives the entanglement mass whose springs
would make that G equal a target modulus (``--target``, MPa; default polyethylene's
2.6, recalled from Fetters et al. 1994), with its error from the fit. G over a window
is not a plateau (the example's table gives its slope): this calibrates the level only::

    python examples/spring_density.py --chain-length 20 --out docs/rheology/entangled \\
        docs/rheology/entangled docs/rheology/entangled/entanglement_mass_414 \\
        docs/rheology/entangled/entanglement_mass_276 docs/rheology/entangled/entanglement_mass_207

Writes ``spring_density.md`` and ``spring_density.json`` to ``--out``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from openmm_kernelbd.scripting import command_line, script_parser

#: kJ/mol/nm^3 -> MPa.
MPA = 1.6605


def window_mean(run: dict, window_ns) -> tuple[float, float]:
    """G [MPa] averaged over the lags inside ``window_ns``, and the mean of their errors (an upper bound)."""
    t = np.array(run["g_times_ps"]) / 1e3
    inside = (t >= window_ns[0]) & (t <= window_ns[1])
    if inside.sum() < 2:
        raise ValueError(f"fewer than two lags of G(t) inside {window_ns} ns")
    return float(np.mean(run["G"], where=inside) * MPA), float(np.mean(run["G_error"], where=inside) * MPA)


def calibrate(runs: list[dict], window_ns, target_mpa: float) -> dict:
    """The linear fit of the window's G against springs per chain, and the entanglement mass reaching the target."""
    springs = np.array([r["springs_per_chain"][0] for r in runs])
    g, e = np.array([window_mean(r, window_ns) for r in runs]).T
    a = np.vstack([np.ones_like(springs), springs]).T
    w = 1.0 / e**2
    cov = np.linalg.inv(a.T @ (a * w[:, None]))
    g0, g1 = cov @ (a.T @ (w * g))
    # springs per chain = M/(2 M_e) on average: the target's springs per chain s* = (target - g0)/g1
    s_star = (target_mpa - g0) / g1
    gradient = np.array([-1.0 / g1, -(target_mpa - g0) / g1**2])  # d s*/d(g0, g1)
    s_err = float(math.sqrt(gradient @ cov @ gradient))
    chain_mass = runs[0]["molar_mass"]
    m_e = chain_mass / (2.0 * s_star)
    return {"window_ns": list(window_ns), "springs_per_chain": springs.tolist(), "G_MPa": g.tolist(), "G_error_MPa": e.tolist(),
            "entanglement_mass_input": [chain_mass / (2 * r["target_springs_per_chain"]) for r in runs],
            "intercept_MPa": [float(g0), float(math.sqrt(cov[0, 0]))], "slope_MPa_per_spring": [float(g1), float(math.sqrt(cov[1, 1]))],
            "target_MPa": target_mpa, "springs_per_chain_at_target": [float(s_star), s_err],
            "entanglement_mass_at_target": [float(m_e), float(m_e * s_err / s_star)], "chain_mass": chain_mass}


def main(argv=None) -> dict:
    parser = script_parser(__doc__, out_required=True, quick=None)  # it reads runs, it makes none: no quick mode
    parser.add_argument("folders", type=Path, nargs="+", help="entangled_melt.py output folders, one per spring density")
    parser.add_argument("--chain-length", type=int, default=20)
    parser.add_argument("--window", type=float, nargs=2, default=[4.75, 50.0], help="lags of G(t) averaged, ns")
    parser.add_argument("--target", type=float, default=2.6, help="the modulus to reach, MPa")
    args = parser.parse_args(argv)
    runs = [json.loads((folder / f"Nb{args.chain_length}.json").read_text()) for folder in args.folders]
    result = calibrate(runs, args.window, args.target)
    result["folders"] = [str(f) for f in args.folders]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "spring_density.json").write_text(json.dumps(result, indent=1))
    command = command_line(__file__, argv)
    lines = ["# The spring density against the modulus", "", f"Command: `{command}`", "",
             f"Runs: `examples/entangled_melt.py` at Nb = {args.chain_length} (M = {result['chain_mass']:.0f} g/mol), "
             "the same melt, time step fraction (0.1 of dt_crit, which the springs lower slightly) and seed, differing in "
             "`--entanglement-mass` and maybe in run length (each folder's results.md has its command, machine and CPU "
             "time). G(t) averaged over the same lags "
             f"{args.window[0]:g}-{args.window[1]:g} ns for every run (error: the mean of the lags' errors, an upper bound).", "",
             "| folder | M_e input [g/mol] | springs per chain | run [tau_1] | G [MPa] |", "|---|---|---|---|---|"]
    for folder, run, m_e, s, g, e in zip(args.folders, runs, result["entanglement_mass_input"], result["springs_per_chain"],
                                         result["G_MPa"], result["G_error_MPa"]):
        lines.append(f"| `{folder}` | {m_e:.0f} | {s:.2f} | {run['steps'] * run['dt_ps'] / run['tau1_ps']:.1f} | "
                     f"{g:.2f} +- {e:.2f} |")
    (g0, g0e), (g1, g1e) = result["intercept_MPa"], result["slope_MPa_per_spring"]
    (s, se), (m, me) = result["springs_per_chain_at_target"], result["entanglement_mass_at_target"]
    lines += ["", f"Weighted linear fit: G = ({g0:.2f} +- {g0e:.2f}) + ({g1:.3f} +- {g1e:.3f}) MPa x springs per chain.", "",
              f"G = {args.target:g} MPa needs {s:.1f} +- {se:.1f} springs per chain, i.e. `SlipSprings(entanglement_mass="
              f"{m:.0f} +- {me:.0f} g/mol)` at this chain length and window (the springs sit at M/(2 M_e) per chain). "
              "This matches the level of G over the window, not a plateau, and holds for these lags only."]
    (args.out / "spring_density.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return result


if __name__ == "__main__":
    main()
