"""Slip-springs (openmm_kernelbd/forces/slip_springs.py, docs/theory-slip-springs.md).

The kMC's move probabilities against a loop written from the theory document's rules; the
one-spring kernel keeps z exp(-F/kT) on every pair exactly (detailed balance, cap included);
the sampled springs against that kernel propagated exactly (chi-square on Poisson counts);
the number against the activity; the force against finite differences; the pressure against
-dE/dV on both backends; the runner's hops and a bit-for-bit resume from a checkpoint.
"""

import math

import numpy as np
import openmm.unit as u
import pytest
from scipy.stats import chi2

from openmm_kernelbd import BrownianDynamics, KernelBDModel, SlipSprings, StabilityGuard, critical_timestep, run, slip_spring_pairs
from openmm_kernelbd.forces import slip_springs as ss
from openmm_kernelbd.pressure import pressure_by_volume_scaling, pressure_tensor
from openmm_kernelbd.running.checkpoint import load_checkpoint, terms_path
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.terms import TermNotSupported, build_of

#: A p-value below this fails a chi-square test: one false failure in 10^4 runs.
FALSE_ALARM = 1e-4

# A tiny frozen system for the kMC: 3 chains of 4 beads in a 3 nm box, a^2 = 1 nm^2, R_att = 1.2 nm.
CHAIN, N_BEADS, BOX, A2, R_ATT = 4, 12, np.array([3.0, 3.0, 3.0]), 1.0, 1.2


def _positions(seed=5):
    rng = np.random.default_rng(seed)
    x = np.empty((N_BEADS, 3))
    for c in range(N_BEADS // CHAIN):
        x[c * CHAIN] = rng.uniform(0, 3, 3)
        for k in range(1, CHAIN):
            x[c * CHAIN + k] = x[c * CHAIN + k - 1] + rng.normal(0, 0.5, 3)
    return x


def _distance2(x, i, j):
    d = x[i] - x[j]
    d -= BOX * np.round(d / BOX)
    return float(d @ d)


def _minimum_image(d):
    return d - BOX * np.round(d / BOX)


def _state_of(i, j, d):
    """A spring's state: its beads and the image it joins them at, (i, j, n) with d = x_i - x_j + L n (i < j)."""
    return (int(i), int(j), *(int(v) for v in np.round((d - (_X[i] - _X[j])) / BOX))) if i < j else \
        (int(j), int(i), *(int(v) for v in np.round((-d - (_X[j] - _X[i])) / BOX)))


def _vector(state):
    i, j, *n = state
    return _X[i] - _X[j] + BOX * np.array(n)


def _twin_moves(x, state, q, intrachain=False, rule="authors"):
    """The moves of one spring, written from the theory document: [(new state or None for vacuum, probability)].

    A spring's vector is its own (it follows its image); a hop adds the bond its end steps along."""
    cap = math.log(1.0 / (4.0 * q))
    metropolis = rule == "metropolis"
    pair, d = state[:2], _vector(state)
    f_now = 1.5 * float(d @ d) / A2
    moves = []
    for end in (0, 1):
        bead, other = pair[end], pair[1 - end]
        for step in (-1, 1):
            target = bead + step
            if target // CHAIN != bead // CHAIN:  # off the chain's end: into vacuum
                if float(d @ d) < R_ATT**2:
                    moves.append((None, q if metropolis else q * math.exp(min(f_now, cap))))
                continue
            same_chain = target // CHAIN == other // CHAIN
            if target == other or (same_chain and not (intrachain and abs(target - other) >= 2)):
                continue
            bond = _minimum_image(x[target] - x[bead])
            dn = d + bond if end == 0 else d - bond  # d = x_pair0 - x_pair1
            f_new = 1.5 * float(dn @ dn) / A2
            new = _state_of(target, other, dn) if end == 0 else _state_of(other, target, dn)
            if metropolis:
                moves.append((new, q * min(1.0, math.exp(f_now - f_new))))
            else:
                moves.append((new, q * math.exp(f_now) * min(1.0, math.exp(cap - max(f_now, f_new)))))
    return moves


def _allowed_pairs():
    return [(i, j) for i in range(N_BEADS) for j in range(i + 1, N_BEADS) if i // CHAIN != j // CHAIN]


_X = _positions()


def _states(q):
    """Every state a spring can reach: made at the minimum image on a pair within R_att that has a chain end,
    then moved by hops (states no creation leads to are never occupied, so they are left out)."""
    ends = (0, CHAIN - 1)
    made = [(i, j) for i, j in _allowed_pairs() if _distance2(_X, i, j) < R_ATT**2 and (i % CHAIN in ends or j % CHAIN in ends)]
    frontier = [_state_of(i, j, _minimum_image(_X[i] - _X[j])) for i, j in made]
    seen = set(frontier)
    while frontier:
        state = frontier.pop()
        for new, _ in _twin_moves(_X, state, q):
            if new is not None and new not in seen:
                seen.add(new)
                frontier.append(new)
    return sorted(seen)


def _twin_kernel(x, q, z, rule="authors"):
    """One spring's transition matrix over its states (substochastic: the rest is destruction) and the
    creation means per state, from the twin."""
    states = _states(q)
    index = {p: k for k, p in enumerate(states)}
    kernel = np.zeros((len(states), len(states)))
    for k, state in enumerate(states):
        moves = _twin_moves(x, state, q, rule=rule)
        for new, prob in moves:
            if new is not None:
                kernel[k, index[new]] += prob
        kernel[k, k] += 1.0 - sum(prob for _, prob in moves)
    cap = math.log(1.0 / (4.0 * q))
    creation = np.zeros(len(states))
    for k, state in enumerate(states):
        i, j = state[:2]
        d = _vector(state)
        r2 = float(d @ d)
        if r2 < R_ATT**2 and np.allclose(d, _minimum_image(d)):  # made at the minimum image only
            ends = sum(b % CHAIN in (0, CHAIN - 1) for b in (i, j))  # created from either end that is a chain end
            f = 1.5 * r2 / A2
            creation[k] = ends * z * q * (math.exp(-f) if rule == "metropolis" else math.exp(min(0.0, cap - f)))
    boltzmann = z * np.exp(-1.5 * np.array([float(_vector(st) @ _vector(st)) for st in states]) / A2)
    return states, kernel, creation, boltzmann


@pytest.mark.parametrize("rule", ss.HOP_RULES)
def test_move_probabilities_match_the_twin(rule):
    x, q = _X, 0.05
    states = _states(q)
    assert any(not np.allclose(_vector(st), _minimum_image(_vector(st))) for st in states)  # springs beyond half the box
    pairs = np.array([st[:2] for st in states])
    reference = np.array([_vector(st) for st in states])
    targets, probabilities, capped, vectors = ss.move_probabilities(pairs, x, BOX, CHAIN, A2, R_ATT, False, q,
                                                                    math.log(1 / (4 * q)), rule, reference)
    assert capped.any() == (rule == "authors") and (probabilities.sum(axis=1) <= 1.0 + 1e-12).all()  # the cap acts here
    for k, state in enumerate(states):
        order = lambda m: (m[0] is not None, m[0] or (), m[1])  # noqa: E731
        got = sorted(((None if t[0] < 0 else _state_of(t[0], t[1], v), p) for t, v, p in zip(targets[k], vectors[k], probabilities[k])
                      if p > 0), key=order)
        expected = sorted(_twin_moves(x, state, q, rule=rule), key=order)
        assert [m[0] for m in got] == [m[0] for m in expected]
        np.testing.assert_allclose([m[1] for m in got], [m[1] for m in expected], rtol=1e-13)


@pytest.mark.parametrize("rule", ss.HOP_RULES)
def test_the_kernel_keeps_the_boltzmann_occupancy_exactly(rule):
    """Detailed balance, cap included: mu_p K_pq = mu_q K_qp and mu K + c = mu with mu = z exp(-F/kT)."""
    states, kernel, creation, mu = _twin_kernel(_X, 0.05, 0.7, rule)
    flux = mu[:, None] * kernel
    np.testing.assert_allclose(flux, flux.T, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(mu @ kernel + creation, mu, rtol=1e-12)
    # the module's creation means on every (chain end, bead) pair add up to the twin's
    x, n = _X, N_BEADS
    first = np.repeat(ss.chain_ends(n, CHAIN), n)
    second = np.tile(np.arange(n), 2 * n // CHAIN)
    means = ss.creation_means(first, second, x, BOX, CHAIN, A2, R_ATT, False, 0.7 * 0.05, math.log(5.0), rule)
    by_pair = np.zeros(len(states))
    for i, j, m in zip(first, second, means):
        if m > 0:
            by_pair[states.index(_state_of(i, j, _minimum_image(x[i] - x[j])))] += m
    np.testing.assert_allclose(by_pair, creation, rtol=1e-13)


class _Frozen:
    """A ``Springs`` on the tiny system without a Simulation (the kMC at fixed positions)."""

    def __new__(cls, z, seed, rule="authors"):
        springs = object.__new__(ss.Springs)
        springs.rule = rule
        springs.chain_length, springs.n_particles, springs.a2 = CHAIN, N_BEADS, A2
        springs.attempt_radius, springs.intrachain, springs.activity = R_ATT, False, z
        springs.pairs, springs.rng, springs.started = np.empty((0, 2), np.int64), np.random.default_rng(seed), True
        springs.reference = np.empty((0, 3))
        springs.counts = {"hops": 0, "created": 0, "destroyed": 0, "capped": 0}
        return springs


def _chi_square_p(observed, expected):
    """p-value of Poisson counts against their means, bins merged to means >= 5 (no constraint: dof = bins)."""
    order = np.argsort(expected)
    o, e, bins_o, bins_e = 0.0, 0.0, [], []
    for k in order:
        o, e = o + observed[k], e + expected[k]
        if e >= 5.0:
            bins_o.append(o), bins_e.append(e)
            o, e = 0.0, 0.0
    if e > 0:
        bins_o[-1] += o
        bins_e[-1] += e
    bins_o, bins_e = np.array(bins_o), np.array(bins_e)
    return chi2.sf(np.sum((bins_o - bins_e) ** 2 / bins_e), len(bins_e))


def _counts(springs, states):
    index = {p: k for k, p in enumerate(states)}
    counts = np.zeros(len(states))
    for (i, j), d in zip(springs.pairs, springs.reference):
        counts[index[_state_of(i, j, d)]] += 1
    return counts


@pytest.mark.parametrize("rule", ss.HOP_RULES)
def test_sampled_springs_follow_the_kernel_and_reach_the_activity(rule):
    """From no springs, the count on each pair after T kMC steps is Poisson with mean sum_{t<T} c K^t (the
    springs are independent); chi-square after 30 and T steps, and the total number within 4 sigma of its
    mean after T steps, by then within 1 % of z sum exp(-F/kT) (the exact kernel test shows it is the limit).
    T = 300 under the authors' rule, 1500 under Metropolis, whose destructions are slower (q, not q e^F)."""
    steps = 300 if rule == "authors" else 1500
    x, q, z = _X, 0.05, 600.0  # about 3500 springs: a 10 % error in the creation rate is 4 sigma
    pairs, kernel, creation, mu = _twin_kernel(x, q, z, rule)
    springs = _Frozen(z, seed=11, rule=rule)
    mean = np.zeros(len(pairs))
    for step in range(1, steps + 1):
        springs.kmc_step(x, BOX, q)
        mean = mean @ kernel + creation
        if step == 30:
            assert _chi_square_p(_counts(springs, pairs), mean) > FALSE_ALARM
    assert mean.sum() == pytest.approx(mu.sum(), rel=0.01)  # the number has relaxed to the activity's
    assert _chi_square_p(_counts(springs, pairs), mean) > FALSE_ALARM
    assert abs(len(springs.pairs) - mean.sum()) < 4.0 * math.sqrt(mean.sum())
    assert (springs.counts["capped"] > 0) == (rule == "authors") and springs.counts["destroyed"] > 0


def test_spring_forces_are_minus_the_gradient_across_the_boundary():
    x = _positions() % BOX
    pairs = np.array([(0, 5), (3, 8), (11, 2), (0, 5)])  # two springs on one pair count twice
    energy, forces = ss.spring_energy_and_forces(pairs, x, BOX, 7.0)
    h = 1e-6
    for k in (0, 3, 5, 11):
        for a in range(3):
            plus, minus = x.copy(), x.copy()
            plus[k, a] += h
            minus[k, a] -= h
            numeric = -(ss.spring_energy_and_forces(pairs, plus, BOX, 7.0)[0] - ss.spring_energy_and_forces(pairs, minus, BOX, 7.0)[0]) / (2 * h)
            assert forces[k, a] == pytest.approx(numeric, rel=1e-6, abs=1e-6)


# -- in a Simulation ---------------------------------------------------------------------------

N, NB, B = 240, 8, 2.0 * u.nanometer


def _simulation(platform="Reference", backend="customgb", term=None, seed=3):
    scene = hdpe_melt()
    term = term or SlipSprings(mean_square_length=4.0 * u.nanometer**2, hop_interval=5)
    model = KernelBDModel(scene.fluid, n_neighbors=32, slip_springs=term)
    dt = 0.1 * critical_timestep(model, BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction), bond_length=B)
    dynamics = BrownianDynamics(timestep=dt, friction=scene.friction)
    simulation = model.create_simulation(N, dynamics, platform=platform, backend=backend, chain_length=NB, bond_length=B, seed=seed)
    return model, dynamics, simulation


def test_slip_springs_need_chains_and_refuse_lammps(tmp_path):
    from openmm_kernelbd.export import lammps

    scene = hdpe_melt()
    model = KernelBDModel(scene.fluid, n_neighbors=32, slip_springs=SlipSprings())
    dynamics = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    with pytest.raises(ValueError, match="slip-springs .*needs chains: give chain_length= and bond_length="):
        model.create_simulation(N, dynamics, platform="Reference")
    with pytest.raises(ValueError, match="mean-square length must be positive and finite, got -1.0 nm"):
        SlipSprings(mean_square_length=-1.0 * u.nanometer**2)
    with pytest.raises(TypeError, match="mean_square_length"):
        SlipSprings(mean_square_length=4.0)
    _, dynamics, simulation = _simulation()
    with pytest.raises(TermNotSupported, match="write_lammps cannot honour the model's slip-springs"):
        lammps.write_lammps(simulation, build_of(simulation).model, dynamics, tmp_path)


@pytest.mark.parametrize("platform,backend", [("Reference", "customgb"), ("CPU", "numba")])
def test_the_pressure_counts_the_springs(platform, backend):
    model, _, simulation = _simulation(platform, backend)
    reference = pressure_by_volume_scaling(simulation.context, model)  # also starts the springs
    assert len(slip_spring_pairs(simulation)) > 20
    state = simulation.context.getState(getPositions=True)
    x = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
    build = build_of(simulation)
    assert np.trace(pressure_tensor(build, x, box)) / 3 == pytest.approx(reference, rel=1e-6, abs=1e-6)
    part = np.trace(build.term(SlipSprings).virial(build, x, box, model.cw)) / 3
    assert abs(part) > 1e3 * 1e-6 * abs(reference)  # a part the check above resolves


def test_the_number_of_springs_follows_the_activity():
    """The first draw is Poisson with mean z sum_p exp(-F_p/kT) over the allowed pairs (4 sigma), and z,
    set for M/(2 M_e) springs per chain in an ideal melt, gives that target on the random-walk start
    within IDEAL_TOLERANCE."""
    model, _, simulation = _simulation()
    simulation.context.getState(getEnergy=True)  # the first force call draws the springs
    state = simulation.context.getState(getPositions=True)
    x = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
    springs = ss.live_springs(simulation)
    i, j = np.triu_indices(N, 1)
    keep = i // NB != j // NB
    d = x[i[keep]] - x[j[keep]]
    d -= box * np.round(d / box)
    mean = springs.activity * float(np.sum(np.exp(-1.5 * np.einsum("pa,pa->p", d, d) / springs.a2)))
    assert abs(len(slip_spring_pairs(simulation)) - mean) < 4.0 * math.sqrt(mean)
    target = 0.5 * N * model.fluid.mass / build_of(simulation).term(SlipSprings).entanglement_mass
    assert mean == pytest.approx(target, rel=IDEAL_TOLERANCE)


#: The ideal-melt count of pairs misses the random-walk start's excluded close pairs
#: (chains.MIN_START_SEPARATION) and its finite-sample fluctuation of sum exp(-F) over 240 beads
#: (a few per cent, measured 1-2 %).
IDEAL_TOLERANCE = 0.05


def _run_from(simulation, model, dynamics, steps, **options):
    run(simulation, steps, StabilityGuard(model, dynamics, interval=20), progress=False, **options)
    state = simulation.context.getState(getPositions=True)
    return state.getPositions(asNumpy=True).value_in_unit(u.nanometer), slip_spring_pairs(simulation)


def test_resume_is_bit_for_bit_with_slip_springs(tmp_path):
    """Run 60 steps; rebuild, load the step-30 checkpoint and run 30: the same positions and springs to the bit."""
    model, dynamics, first = _simulation()
    path = tmp_path / "c.chk"
    _run_from(first, model, dynamics, 30, checkpoint=path, checkpoint_interval=30)
    assert terms_path(path).exists()
    positions, pairs = _run_from(first, model, dynamics, 30)
    springs = ss.live_springs(first)
    assert springs.counts["hops"] > 0 and springs.counts["created"] + springs.counts["destroyed"] > 0
    assert springs.nu == pytest.approx(model.fluid.kT / (dynamics.zeta * B.value_in_unit(u.nanometer) ** 2), rel=1e-12)  # kT/(zeta b^2)
    _, _, second = _simulation(term=model.term("slip_springs"), seed=99)  # other start and seed: all from the files
    assert load_checkpoint(second, path) == 30
    again_positions, again_pairs = _run_from(second, model, dynamics, 30)
    assert np.array_equal(pairs, again_pairs)
    assert np.array_equal(positions, again_positions)


def test_a_checkpoint_restores_the_springs_but_not_the_hop_rate(tmp_path):
    """The hop rate is the loading Simulation's own setting (here 100x lower), not the writer's: a checkpoint holds state."""
    model, dynamics, first = _simulation()
    path = tmp_path / "c.chk"
    _run_from(first, model, dynamics, 30, checkpoint=path, checkpoint_interval=30)
    written = ss.live_springs(first).hop_rate(first)
    slow = SlipSprings(mean_square_length=4.0 * u.nanometer**2, hop_interval=5, hop_rate=0.01 * written / u.picosecond)
    _, _, second = _simulation(term=slow, seed=99)
    assert load_checkpoint(second, path) == 30
    assert np.array_equal(slip_spring_pairs(second), slip_spring_pairs(first))
    assert ss.live_springs(second).hop_rate(second) == pytest.approx(0.01 * written, rel=1e-12)


def test_two_simulations_of_one_model_checkpoint_their_own_springs(tmp_path):
    """One term built into two live Systems: each checkpoint holds its own System's springs, not the last built."""
    model, dynamics, first = _simulation()
    _, _, second = _simulation(term=model.term("slip_springs"), seed=7)
    _run_from(second, model, dynamics, 20)
    path = tmp_path / "first.chk"
    _run_from(first, model, dynamics, 30, checkpoint=path, checkpoint_interval=30)
    assert not np.array_equal(slip_spring_pairs(first), slip_spring_pairs(second))
    _, _, third = _simulation(term=model.term("slip_springs"), seed=99)
    assert load_checkpoint(third, path) == 30
    assert np.array_equal(slip_spring_pairs(third), slip_spring_pairs(first))


def test_the_example_runs_quick(tmp_path):
    """examples/slip_spring_melt.py --quick: both runs, the statics table, the MSDs and the plot."""
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "examples" / "slip_spring_melt.py"
    spec = importlib.util.spec_from_file_location("slip_spring_melt", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    with pytest.warns(UserWarning):  # block averages of a smoke run are short, and say so
        module.main(["--quick", "--no-progress", "--out", str(tmp_path)])
    results = json.loads((tmp_path / "results.json").read_text())
    for name in ("without", "with slip-springs"):
        value, error = results["statics"][name]["ree2"]
        assert math.isfinite(value) and error > 0
    assert results["springs_per_chain"][0] > 0 and results["kmc_counts"]["hops"] > 0
    assert len(results["msd_ratio"]["g1"]) == 3 and (tmp_path / "trajectories.npz").exists()
    assert (tmp_path / "msd.png").stat().st_size > 0 and "| <R_ee^2> [nm^2] |" in (tmp_path / "results.md").read_text()


def test_the_reporter_writes_the_springs_beside_the_trajectory(tmp_path):
    model, dynamics, simulation = _simulation()
    path = tmp_path / "springs.txt"
    simulation.reporters.append(ss.SlipSpringReporter(str(path), 7))  # reports fall between kMC steps (every 5)
    run(simulation, 14, StabilityGuard(model, dynamics, interval=20), progress=False)
    rows = [line.split() for line in path.read_text().splitlines()[1:]]
    assert [int(r[0]) for r in rows] == [7, 14]
    assert np.array_equal(np.array(rows[-1][2:], dtype=int).reshape(-1, 2), slip_spring_pairs(simulation))
    assert int(rows[-1][1]) == len(slip_spring_pairs(simulation))


def test_too_long_a_kmc_interval_is_refused():
    model, dynamics, simulation = _simulation(term=SlipSprings(mean_square_length=4.0 * u.nanometer**2, hop_interval=5,
                                                               hop_rate=1.0 / u.nanosecond * 1e3))
    with pytest.raises(ValueError, match=r"hop probability per kMC step nu t = .* must be in \(0, 0.05\]: lower hop_interval"):
        run(simulation, 5, StabilityGuard(model, dynamics), progress=False)


def test_the_cost_benchmark_runs_quick(tmp_path):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    import bench_slip_springs

    result = bench_slip_springs.main(["--quick", "--output", str(tmp_path)])
    assert math.isfinite(result["cost"]) and result["force_ms"] > 0 and result["kmc_ms"] > 0
    assert "Slip-springs cost" in (tmp_path / "bench_slip_springs.md").read_text()


def test_an_unknown_hop_rule_is_refused_by_value():
    with pytest.raises(ValueError, match="'glauber'"):
        SlipSprings(hop_rule="glauber")
    assert "metropolis hops" in SlipSprings(hop_rule="metropolis").describe()


def test_a_spring_stretched_past_half_the_box_keeps_its_image():
    """x_0 - x_1 = 6 nm along x in a 10 nm box: the minimum image says -4 nm, the spring's own vector (+6, it was
    made at +4.9 and stretched) says +6; energy and forces follow the spring, and a spring made elsewhere the
    other way round follows its own. Without a reference (an old checkpoint) it is the minimum image."""
    box, k = np.array([10.0, 10.0, 10.0]), 2.0
    x = np.array([[8.0, 1.0, 1.0], [2.0, 1.0, 1.0]])
    pairs = np.array([[0, 1]])
    energy, forces = ss.spring_energy_and_forces(pairs, x, box, k, np.array([[4.9, 0.0, 0.0]]))
    assert energy == pytest.approx(0.5 * k * 36.0) and forces[0, 0] == pytest.approx(-k * 6.0)
    energy, forces = ss.spring_energy_and_forces(pairs, x, box, k, np.array([[-4.9, 0.0, 0.0]]))
    assert energy == pytest.approx(0.5 * k * 16.0) and forces[0, 0] == pytest.approx(k * 4.0)
    assert ss.spring_energy_and_forces(pairs, x, box, k, None)[0] == pytest.approx(0.5 * k * 16.0)
    # a kMC step follows the spring to its new vector and keeps the image through a hop
    springs = _Frozen(1e-9, seed=1)
    springs.chain_length = 1  # never mind the chains: no moves are possible, only the following
    springs.pairs, springs.reference = pairs.copy(), np.array([[4.9, 0.0, 0.0]])
    springs.kmc_step(x, box, 1e-6)
    np.testing.assert_allclose(springs.reference, [[6.0, 0.0, 0.0]])


def test_springs_follow_their_image_without_kmc_steps():
    """A run of plain evaluations (no runner, so no kMC step) moves one bead 1.5 box edges along x in steps of
    0.2 nm: every spring on it must come along (its vector grows by the bead's shift), not jump to the nearer
    image once the shift passes half an edge. Fails with the springs followed at kMC steps only (checked)."""
    model, _, simulation = _simulation()
    springs = model.slip_springs._springs_of(build_of(simulation))
    context = simulation.context
    context.getState(getEnergy=True)  # the first evaluation draws the springs
    assert len(springs.pairs) > 0
    box = np.diag(context.getState().getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
    x = context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(u.nanometer)
    edge = box[0]
    start = ss.spring_vectors(springs.pairs, springs.reference, x, box)
    bead = int(springs.pairs[0, 0])
    sign = (springs.pairs[:, 0] == bead).astype(float) - (springs.pairs[:, 1] == bead)
    steps = int(np.ceil(1.5 * edge / 0.2))
    for _ in range(steps):
        x[bead, 0] += 0.2
        context.setPositions(x * u.nanometer)
        context.getState(getEnergy=True)
    expected = start + np.outer(sign, [0.2 * steps, 0.0, 0.0])
    np.testing.assert_allclose(springs.reference, expected, atol=1e-9)
    energy, _ = ss.spring_energy_and_forces(springs.pairs, x, box, springs.k, springs.reference)
    assert energy == pytest.approx(0.5 * springs.k * float(np.einsum("pa,pa->", expected, expected)), rel=1e-12)
