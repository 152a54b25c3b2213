"""Transport from trajectories: Einstein diffusion, mean-squared displacement, self-diffusion.

Plain floats in OpenMM's units (nm, ps, K, amu/ps); see ``statistics`` for the table.
"""

import math

import numpy as np

from .statistics import Estimate, _thermal_energy

MIN_FIT_POINTS = 3
"""Fewest MSD points in the fit window of :func:`self_diffusion`."""

_MSD_ATOMS_PER_CHUNK = 512  # atoms per MSD FFT batch: ~50 MB of memory per 1000 frames


# ----------------------------------------------------------------------------------------
# Diffusion
# ----------------------------------------------------------------------------------------


def einstein_diffusion(temperature_K, friction_amu_per_ps):
    """Einstein's self-diffusion coefficient of a free Brownian particle (eq 35).

    ``D = k_B T / zeta`` with k_B T = R T in kJ/mol; kJ/mol per amu/ps is exactly nm^2/ps.

    Parameters
    ----------
    temperature_K : float
        Temperature, K.
    friction_amu_per_ps : float
        Particle friction zeta, amu/ps: OpenMM's ``mass * gamma`` for a
        ``BrownianIntegrator`` with friction coefficient gamma (1/ps).

    Returns
    -------
    float
        D, nm^2/ps.
    """
    zeta = float(friction_amu_per_ps)
    if not (zeta > 0.0 and math.isfinite(zeta)):
        raise ValueError(f"friction_amu_per_ps must be positive, got {friction_amu_per_ps}")
    return _thermal_energy(temperature_K) / zeta


def _positions_and_interval(trajectory_or_positions, timestep_ps):
    """Return (positions float64 (n_frames, n_atoms, 3) nm, frame interval ps)."""
    xyz = getattr(trajectory_or_positions, "xyz", None)
    if xyz is not None:  # an mdtraj.Trajectory
        traj = trajectory_or_positions
        if timestep_ps is None:
            times = np.asarray(traj.time, dtype=np.float64)
            if times.size < 2:
                raise ValueError("trajectory needs at least 2 frames to define a time step")
            intervals = np.diff(times)
            timestep_ps = float(intervals.mean())
            if not np.allclose(intervals, timestep_ps, rtol=1e-4, atol=0.0):
                raise ValueError("trajectory frames are not evenly spaced in time (traj.time)")
        if traj.unitcell_lengths is not None and traj.n_frames > 1:
            # Wrapped positions never leave [0, L) and jump by about L when a particle
            # crosses a face; unwrapped ones leave the box. Both signs are needed: a
            # fast diffuser in a small box jumps far between frames without wrapping.
            jump = np.abs(np.diff(xyz, axis=0)).max()
            half_box = 0.5 * float(np.min(traj.unitcell_lengths))
            lengths = traj.unitcell_lengths[:, None, :]
            inside = bool(np.all((xyz >= 0.0) & (xyz <= lengths * (1.0 + 1e-6))))
            if jump > half_box and inside:
                raise ValueError(
                    f"a particle moved {jump:.3g} nm between frames, more than half the box "
                    f"({half_box:.3g} nm): positions look wrapped into the box. Save unwrapped "
                    "positions (e.g. DCDReporter(..., enforcePeriodicBox=False))."
                )
    else:
        xyz = trajectory_or_positions
    positions = np.asarray(xyz, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise ValueError(f"positions must have shape (n_frames, n_atoms, 3), got {positions.shape}")
    if positions.shape[0] < 2:
        raise ValueError(f"positions need at least 2 frames, got {positions.shape[0]}")
    if timestep_ps is None:
        raise ValueError("timestep_ps (time between frames, ps) is required for a numpy array")
    timestep_ps = float(timestep_ps)
    if not (timestep_ps > 0.0 and math.isfinite(timestep_ps)):
        raise ValueError(f"timestep_ps must be positive, got {timestep_ps}")
    return positions, timestep_ps


def _msd_per_particle(positions):
    """MSD of each particle averaged over time origins, shape (n_frames, n_atoms), nm^2.

    FFT algorithm (Kneller et al., Comput. Phys. Commun. 1995):
    ``MSD(m) = S1(m) - 2 S2(m)``, with S1 from running sums of |r|^2 and S2 the
    position autocorrelation sum_{i<N-m} r_i . r_(i+m) / (N - m), computed by FFT.
    """
    n_frames, n_atoms, _ = positions.shape
    remaining = (n_frames - np.arange(n_frames))[:, None]
    msd = np.empty((n_frames, n_atoms))
    for start in range(0, n_atoms, _MSD_ATOMS_PER_CHUNK):
        r = positions[:, start : start + _MSD_ATOMS_PER_CHUNK]
        r = r - r[0]  # per-particle shift: MSD unchanged, less cancellation
        d = np.sum(r**2, axis=2)
        cum = np.concatenate([np.zeros((1, d.shape[1])), np.cumsum(d, axis=0)])
        lags = np.arange(n_frames)
        s1 = (2.0 * cum[-1] - cum[lags] - (cum[-1] - cum[n_frames - lags])) / remaining
        spectrum = np.fft.rfft(r, n=2 * n_frames, axis=0)
        correlation = np.fft.irfft(spectrum * np.conj(spectrum), n=2 * n_frames, axis=0)
        s2 = correlation[:n_frames].sum(axis=2) / remaining
        msd[:, start : start + _MSD_ATOMS_PER_CHUNK] = s1 - 2.0 * s2
    msd[0] = 0.0
    return msd


def mean_squared_displacement(trajectory_or_positions, timestep_ps=None):
    """Mean-squared displacement averaged over particles and all time origins.

    ``MSD(m dt) = < |r_i(t + m dt) - r_i(t)|^2 >_(i, t)``, for lags m = 0..n_frames-1
    (the average at lag m uses n_frames - m origins, so long lags are noisy).

    Parameters
    ----------
    trajectory_or_positions : mdtraj.Trajectory or array_like, shape (n_frames, n_atoms, 3)
        UNWRAPPED positions, nm (``traj.xyz`` for a Trajectory). A Trajectory with unit
        cell information is checked for jumps of more than half a box between frames.
    timestep_ps : float, optional
        Time between frames (not the integration step), ps. Required for an array; for a
        Trajectory it defaults to the spacing of ``traj.time`` (ps).

    Returns
    -------
    lag_times : np.ndarray, shape (n_frames,)
        m * timestep_ps, ps.
    msd : np.ndarray, shape (n_frames,)
        MSD, nm^2.
    """
    positions, dt = _positions_and_interval(trajectory_or_positions, timestep_ps)
    msd = _msd_per_particle(positions).mean(axis=1)
    return np.arange(positions.shape[0]) * dt, msd


def self_diffusion(
    trajectory_or_positions,
    timestep_ps=None,
    *,
    fit_start_fraction=0.1,
    fit_end_fraction=0.5,
    n_groups=5,
):
    """Self-diffusion coefficient from the Einstein relation MSD = 6 D t + c (Fig 5).

    The MSD (:func:`mean_squared_displacement`) is fitted by least squares to
    ``6 D t + c`` over lag times from ``fit_start_fraction`` to ``fit_end_fraction`` of
    the trajectory length, skipping the short-time part and the noisy long lags. The error
    comes from splitting the particles into ``n_groups`` groups of consecutive indices,
    fitting each group's MSD: ``error = std(D_group, ddof=1) / sqrt(n_groups)``. It
    treats the groups as independent, which ignores collective (e.g. center-of-mass)
    motion.

    Parameters
    ----------
    trajectory_or_positions : mdtraj.Trajectory or array_like, shape (n_frames, n_atoms, 3)
        UNWRAPPED positions, nm.
    timestep_ps : float, optional
        Time between frames (not the integration step), ps. Required for an array; for a
        Trajectory it defaults to the spacing of ``traj.time`` (ps).
    fit_start_fraction, fit_end_fraction : float
        Fit window, as fractions (0 <= start < end <= 1) of the trajectory length
        (n_frames - 1) * timestep_ps.
    n_groups : int
        Number of particle groups for the error bar (2 <= n_groups <= n_atoms).

    Returns
    -------
    Estimate
        D and its standard error, nm^2/ps. ``.ratio_to(einstein_diffusion(T, zeta))`` gives
        C_zeta = D_sim/D_Einstein (eqs 39-41).
    """
    if not 0.0 <= fit_start_fraction < fit_end_fraction <= 1.0:
        raise ValueError(
            "need 0 <= fit_start_fraction < fit_end_fraction <= 1, got "
            f"{fit_start_fraction} and {fit_end_fraction}"
        )
    positions, dt = _positions_and_interval(trajectory_or_positions, timestep_ps)
    n_frames, n_atoms, _ = positions.shape
    n_groups = int(n_groups)
    if not 2 <= n_groups <= n_atoms:
        raise ValueError(f"n_groups must be between 2 and n_atoms ({n_atoms}), got {n_groups}")

    lag_times = np.arange(n_frames) * dt
    duration = lag_times[-1]
    in_window = (lag_times >= fit_start_fraction * duration) & (
        lag_times <= fit_end_fraction * duration
    )
    if np.count_nonzero(in_window) < MIN_FIT_POINTS:
        raise ValueError(
            f"fit window holds {np.count_nonzero(in_window)} MSD points, need at least "
            f"{MIN_FIT_POINTS}: use more frames or a wider window"
        )

    msd = _msd_per_particle(positions)
    groups = np.array_split(np.arange(n_atoms), n_groups)
    curves = np.column_stack([msd.mean(axis=1)] + [msd[:, group].mean(axis=1) for group in groups])
    design = np.column_stack([lag_times[in_window], np.ones(np.count_nonzero(in_window))])
    coefficients, *_ = np.linalg.lstsq(design, curves[in_window], rcond=None)
    d_all, d_groups = coefficients[0, 0] / 6.0, coefficients[0, 1:] / 6.0
    return Estimate(d_all, d_groups.std(ddof=1) / math.sqrt(n_groups))


