"""What a run measured against what the EoS and Einstein say: ratios and a figure.

Reads the files a run wrote (``KernelStateReporter`` CSV, unwrapped DCD) and
compares:

- ``n_sim/n_eos``: box number density N/V, equilibration cut, block error;
- ``kappa_sim/kappa_eos``: NPT volume fluctuations against the EoS total
  compressibility at n_eos (NPT only);
- ``D_sim/D_Einstein``: MSD slope against kT/zeta.
"""

from __future__ import annotations

from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mdtraj  # noqa: E402
import numpy as np  # noqa: E402

from . import analysis  # noqa: E402
from .analysis import Estimate  # noqa: E402


@dataclass(frozen=True)
class RunSummary:
    density_ratio: Estimate
    compressibility_ratio: Estimate | None
    diffusion_ratio: Estimate | None

    def lines(self) -> list[str]:
        out = [f"n_sim/n_eos             = {self.density_ratio}"]
        if self.compressibility_ratio is not None:
            out.append(f"kappa_sim/kappa_eos     = {self.compressibility_ratio}   (NPT volume fluctuations)")
        if self.diffusion_ratio is not None:
            out.append(f"D_sim/D_Einstein        = {self.diffusion_ratio}")
        return out


def read_state(path) -> dict[str, np.ndarray]:
    """The columns of a ``KernelStateReporter`` CSV as float arrays."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.atleast_1d(data[name]) for name in data.dtype.names}


def summarize(model, dynamics, n_particles: int, n_eos: float, state_csv, dcd, frame_interval: int, png, *, npt: bool) -> RunSummary:
    """Ratios of a finished run, and a figure written to ``png``.

    ``n_eos`` [nm^-3] is the EoS density of the run's state point;
    ``frame_interval`` the steps between DCD frames (mdtraj does not read
    OpenMM's DCD time stamps in ps, so the frame spacing is given here).
    """
    state = read_state(state_csv)
    number_density = n_particles / state["volume_nm3"]
    density = analysis.equilibrium_density(number_density)
    kappa_ratio = None
    if npt:
        kappa_eos = 1.0 / float(model.fluid.inverse_compressibility(n_eos))
        kappa = analysis.compressibility_from_volume_fluctuations(state["volume_nm3"], model.fluid.kelvin)
        kappa_ratio = kappa.ratio_to(kappa_eos)
    box = (state["volume_nm3"][0]) ** (1 / 3)
    topology = mdtraj.Topology.from_openmm(model.create_topology(n_particles, box * model.cutoff.unit))
    trajectory = mdtraj.load_dcd(str(dcd), top=topology)
    d_einstein = analysis.einstein_diffusion(model.fluid.kelvin, dynamics.zeta)
    frame_ps = frame_interval * dynamics.dt
    lags, msd = analysis.mean_squared_displacement(trajectory, frame_ps)
    diffusion = analysis.self_diffusion(trajectory, frame_ps) if len(lags) >= 10 else None
    summary = RunSummary(
        density.ratio_to(n_eos),
        kappa_ratio,
        None if diffusion is None else diffusion.ratio_to(d_einstein),
    )
    _plot(state, number_density, n_eos, lags, msd, d_einstein, png)
    return summary


def _plot(state, number_density, n_eos, lags, msd, d_einstein, png) -> None:
    time_ns = state["time_ps"] / 1000.0
    figure, (top, middle, bottom) = plt.subplots(3, 1, figsize=(7, 9), constrained_layout=True)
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
    plt.close(figure)
