"""G(t) of one chain length at several hop barriers, over one fixed window, against the springs' network.

Reads the ``Nb<N>.json`` of ``examples/entangled_melt.py`` runs that differ only in
``--hop-barrier`` (one folder each; A_0 is read from each run's own command). For each
it gives the kMC traffic (hops and renewals per spring and step), G(t) over the same
lags ``--window`` [ns] (the mean, each half's mean and the slope between the halves,
as in the example's plateau table, whose window moves with tau_d), and the modulus
xi kT/V that the springs would give as a phantom network if they neither slid nor were
renewed (``entangled_melt.phantom_network_modulus``)::

    python examples/hop_barrier_plateau.py --chain-length 40 --out docs/rheology/entangled/minimum_image \\
        docs/rheology/entangled/minimum_image docs/rheology/entangled/minimum_image/hop_barrier_2.3 \\
        docs/rheology/entangled/minimum_image/hop_barrier_4.6 docs/rheology/entangled/minimum_image/hop_barrier_6.9

Writes ``hop_barrier_plateau.md``, ``.json`` and ``.png`` to ``--out``.
"""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import entangled_melt  # noqa: E402

from openmm_kernelbd.scripting import command_line, script_parser  # noqa: E402


def hop_barrier(run: dict) -> float:
    """A_0 [kT] of a run, from its command (0 without ``--hop-barrier``)."""
    found = re.search(r"--hop-barrier[ =]([0-9.eE+-]+)", run.get("command", ""))
    return float(found.group(1)) if found else 0.0


def pair(estimate) -> list[float]:
    """[value, error] of an Estimate (what the JSON holds)."""
    return [estimate.value, estimate.error]


def compare(runs: list[dict], window_ns) -> list[dict]:
    """One row per run: A_0, kMC traffic, G over the window (mean, halves, slope) and the network modulus."""
    rows = []
    for r in sorted(runs, key=hop_barrier):
        t = np.array(r["g_times_ps"]) / 1e3
        inside = (t >= window_ns[0]) & (t <= window_ns[1])
        if inside.sum() < 4:
            raise ValueError(f"fewer than four lags of G(t) inside {window_ns} ns")
        springs = r["springs_per_chain"][0] * r["chains"]
        per_spring_step = 1.0 / (springs * r["steps"])
        counts = r["kmc_counts"]
        stats = entangled_melt.window_statistics(r, inside)
        network = entangled_melt.phantom_network_modulus(r)
        late = stats["G_halves"][1]
        rows.append({
            "hop_barrier_kT": hop_barrier(r), "chain_length": r["chain_length"],
            "hops_per_spring_step": counts["hops"] * per_spring_step,
            "renewals_per_spring_step": 0.5 * (counts["created"] + counts["destroyed"]) * per_spring_step,
            "springs_per_chain": r["springs_per_chain"], "d_cm_over_rouse": [r["d_cm_nm2_ps"][0] / r["d_rouse_nm2_ps"],
                                                                            r["d_cm_nm2_ps"][1] / r["d_rouse_nm2_ps"]],
            "g3_slope": entangled_melt.g3_fit_slope(r),
            "run_ns": r["steps"] * r["dt_ps"] / 1e3, "G": pair(stats["G"]), "G_halves": [pair(h) for h in stats["G_halves"]],
            "slope": None if stats["slope"] is None else pair(stats["slope"]), "rouse_slope": stats["rouse_slope"],
            "window_ns": [stats["from_ns"], stats["to_ns"]], "network_MPa": pair(network),
            "late_minus_network_sigma": (late.value - network.value) / math.hypot(late.error, network.error),
        })  # fmt: skip
    return rows


def plot(path: Path, runs: list[dict], rows: list[dict]) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for r, row in zip(sorted(runs, key=hop_barrier), rows):
        t = np.array(r["g_times_ps"]) / 1e3
        g, e = np.array(r["G"]) * entangled_melt.MPA, np.array(r["G_error"]) * entangled_melt.MPA
        keep = (t > 0) & (g > 0)
        line = ax.errorbar(t[keep], g[keep], yerr=e[keep], fmt="o-", ms=2.5, lw=0.8, capsize=0,
                           label=f"A_0 = {row['hop_barrier_kT']:.3g} kT")
        ax.axhline(row["network_MPa"][0], ls="--", lw=0.8, color=line[0].get_color())
    first = sorted(runs, key=hop_barrier)[0]
    t = np.array(first["g_times_ps"]) / 1e3
    ax.plot(t[t > 0], np.array(first["G_rouse"])[t > 0] * entangled_melt.MPA, "k:", lw=1, label="Rouse chains")
    ax.axvspan(*rows[0]["window_ns"], color="0.9", zorder=0)
    ax.set(xscale="log", yscale="log", xlabel="t [ns]", ylabel="G(t) [MPa]", ylim=(0.05, 10),
           title=f"Nb = {rows[0]['chain_length']}: G(t) by hop barrier; dashed: springs' phantom network")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown(rows, command) -> str:
    lines = [
        f"# G(t) at Nb = {rows[0]['chain_length']} by hop barrier, over one window, against the springs' network", "",
        f"Made by `{command}` from the runs' `Nb{rows[0]['chain_length']}.json` (each run's command, machine and CPU time"
        " are in its folder's results.md).", "",
        f"Window {rows[0]['window_ns'][0]:.3g}-{rows[0]['window_ns'][1]:.3g} ns for every run. G: its mean over the window and"
        " over each half (errors: the mean of the lags' errors, an upper bound); slope: ln(G_2/G_1)/ln(t_2/t_1) between"
        " the halves (a plateau 0); network: xi kT/V, the springs' phantom-network modulus if they neither slid nor were"
        " renewed; last column: (G_2 - network)/error. D_cm is the diffusion coefficient only where g3's log-slope over"
        " its lags is near 1 (entangled_melt.DIFFUSIVE_G3_SLOPE); below, g3 is still sub-diffusive.", "",
        "| A_0 [kT] | run [us] | hops per spring per step | renewals per spring per step | D_cm/D_Rouse | g3's slope | G [MPa] | G_1 [MPa] | G_2 [MPa] "
        "| slope | Rouse's slope | network [MPa] | (G_2 - network)/error |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        (g1, e1), (g2, e2) = row["G_halves"]
        slope = "" if row["slope"] is None else f"{row['slope'][0]:.2f} +- {row['slope'][1]:.2f}"
        lines.append(
            f"| {row['hop_barrier_kT']:.3g} | {row['run_ns'] / 1e3:.3g} | {row['hops_per_spring_step']:.3g} | "
            f"{row['renewals_per_spring_step']:.2g} | {row['d_cm_over_rouse'][0]:.3f} +- {row['d_cm_over_rouse'][1]:.3f} | {row['g3_slope']:.2f} | "
            f"{row['G'][0]:.3g} +- {row['G'][1]:.2g} | {g1:.3g} +- {e1:.2g} | {g2:.3g} +- {e2:.2g} | {slope} | "
            f"{row['rouse_slope']:.2f} | {row['network_MPa'][0]:.3g} +- {row['network_MPa'][1]:.1g} | {row['late_minus_network_sigma']:.1f} |"
        )
    return "\n".join(lines) + "\n\n![G(t) by hop barrier](hop_barrier_plateau.png)\n"


def main(argv=None) -> int:
    parser = script_parser(__doc__, out_required=True, quick=None)  # it reads runs, it makes none: no quick mode
    parser.add_argument("folders", type=Path, nargs="+", help="entangled_melt.py output folders, one per hop barrier")
    parser.add_argument("--chain-length", type=int, default=40)
    parser.add_argument("--window", type=float, nargs=2, default=[4.75, 380.0], help="lags averaged [ns]")
    args = parser.parse_args(argv)
    runs = [json.loads((folder / f"Nb{args.chain_length}.json").read_text()) for folder in args.folders]
    rows = compare(runs, args.window)
    args.out.mkdir(parents=True, exist_ok=True)
    command = command_line(__file__, argv)
    (args.out / "hop_barrier_plateau.md").write_text(markdown(rows, command))
    (args.out / "hop_barrier_plateau.json").write_text(json.dumps({"command": command, "rows": rows}, indent=1))
    plot(args.out / "hop_barrier_plateau.png", runs, rows)
    print(markdown(rows, command))
    return 0


if __name__ == "__main__":
    sys.exit(main())
