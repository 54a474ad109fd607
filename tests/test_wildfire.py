"""The wildfire task against slow, obviously correct NumPy references and Monte Carlo.

References are written independently of ``pajax/tasks/wildfire/``: the fire sub-step is
a loop over cells and offsets (the authors' stencil as the literal Julia expression
``ii != 0 | jj != 0``), distances are brute-force minima over cells, the Kalman filter is
the float64 information form, and observations are decoded from their bytes with NumPy.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import matplotlib.image as mpimg
import numpy as np
import pytest

from experiments import figure2
from pajax.beliefs.gaussian import GaussianBelief
from pajax.episodes import run_episodes
from pajax.experiment.registry import planner_names
from pajax.experiment.wildfire_config import BUDGETS, make_planner, make_problem
from pajax.problems.base import Problem
from pajax.search import SubsetSelection, plan
from pajax.tasks.wildfire import (
    Wildfire,
    WildfireBelief,
    WildfireState,
    decode_cells,
    encode_cells,
    episode_loss,
    expert_action,
)

SMALL = {"height": 16, "width": 16, "zone_size": 3, "fire_size": 2, "noise_range": 8.0}


@functools.cache
def _jit(problem, method: str, batched: bool = False):
    """``problem.<method>`` jitted (and vmapped over every argument), shared by the tests."""
    fn = getattr(problem, method)
    return jax.jit(jax.vmap(fn) if batched else fn)


@pytest.fixture(scope="module")
def small():
    return Wildfire(**SMALL)


@pytest.fixture(scope="module")
def default():
    return Wildfire()


# --------------------------------------------------------------------------- references
def _np_uses(stencil, di, dj):
    if stencil == "full":
        return (di, dj) != (0, 0)
    # Julia: `ii != 0 | jj != 0` with `|` binding tighter: the chained `ii != (0|jj) != 0`.
    return di != (0 | dj) and (0 | dj) != 0


def _np_weight(burning, wind, stencil):
    h, w = burning.shape
    out = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            total = 0.0
            for di in range(-2, 3):
                for dj in range(-2, 3):
                    ii, jj = i + di, j + dj
                    if _np_uses(stencil, di, dj) and 0 <= ii < h and 0 <= jj < w and burning[ii, jj]:
                        factor = 1.0 - np.sign(di) * float(wind[0]) - np.sign(dj) * float(wind[1])
                        total += max(0.0, factor) / (di * di + dj * dj)
            out[i, j] = total
    return out


def _np_fire_step(fuel, burning, wind, uniforms, survival, stencil, threshold, rate):
    """(fuel, burning, survival, ambiguous) after one sub-step of the survival scheme: a
    fuelled cell burns once U >= S, S *= max(0, 1 - W / thr); ambiguous: |U - S| < 1e-5."""
    weight = _np_weight(burning, wind, stencil)
    survival = survival * np.maximum(1.0 - weight / threshold, 0.0)
    fuel = np.where(burning, np.maximum(fuel.astype(np.int64) - rate, 0), fuel)
    test = uniforms.astype(np.float64) - survival
    new_burning = (burning | (test >= 0)) & (fuel > 0)
    return fuel, new_burning, survival, (np.abs(test) < 1e-5) & ~burning & (fuel > 0)


def _np_weights_batch(burning, wind, stencil):
    """[n, H, W] ignition weights of [n, H, W] maps, by shifted sums (vectorised, float64)."""
    n, h, w = burning.shape
    padded = np.zeros((n, h + 4, w + 4))
    padded[:, 2:-2, 2:-2] = burning
    out = np.zeros((n, h, w))
    for di in range(-2, 3):
        for dj in range(-2, 3):
            if _np_uses(stencil, di, dj):
                factor = max(0.0, 1.0 - np.sign(di) * float(wind[0]) - np.sign(dj) * float(wind[1]))
                out += factor / (di * di + dj * dj) * padded[:, 2 + di:2 + di + h, 2 + dj:2 + dj + w]
    return out


def _np_fire_distance(burning):
    """[H, W] distance of every cell to the nearest burning cell (inf if none)."""
    h, w = burning.shape
    out = np.full((h, w), np.inf)
    for r, c in zip(*np.nonzero(burning)):
        rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
        out = np.minimum(out, np.hypot(rows - r, cols - c))
    return out


def _np_corner_zones(h, w, k):
    zones = np.zeros((4, h, w), bool)
    zones[0, :k, :k] = True
    zones[1, :k, w - k:] = True
    zones[2, h - k:, :k] = True
    zones[3, h - k:, w - k:] = True
    return zones


def _np_sigma(problem, distance):
    if problem.noise_direction == "paper":
        x = distance / problem.noise_range
    else:
        x = (problem.noise_range - distance) / problem.noise_range
    return problem.noise_floor + problem.noise_gain * min(max(x, 0.0), 1.0)


def _np_obs_wind(problem, obs):
    codes = np.frombuffer(np.asarray(obs, np.uint8)[:8].tobytes(), np.int32)
    return codes.astype(np.float64) * problem.obs_resolution


def _random_maps(rng, h, w, p_burn=0.2, p_empty=0.1):
    fuel = rng.integers(1, 20, (h, w)).astype(np.uint8)
    fuel[rng.random((h, w)) < p_empty] = 0
    fuel[rng.random((h, w)) < 0.05] = 1  # cells about to burn out
    burning = (rng.random((h, w)) < p_burn) & (fuel > 0)
    return fuel, burning


def _state(fuel, burning, wind, counters):
    return WildfireState(cells=encode_cells(jnp.asarray(fuel), jnp.asarray(burning)),
                         wind=jnp.asarray(wind, jnp.float32), counters=jnp.asarray(counters, jnp.int32))


# --------------------------------------------------------------------------- dynamics
@pytest.mark.parametrize("stencil", ["full", "authors"])
def test_fire_step_matches_numpy_loop(stencil):
    problem = Wildfire(**SMALL, stencil=stencil)
    step = jax.jit(problem.fire_step)
    rng = np.random.default_rng(0 if stencil == "full" else 1)
    ambiguous = 0
    for trial in range(4):
        fuel, burning = _random_maps(rng, 16, 16)
        wind = rng.uniform(-1.5, 1.5, 2).astype(np.float32)
        # Mid-step survivals (1 at a step's start) and uniforms below them, as in a step.
        survival = np.ones((16, 16), np.float32) if trial == 0 else rng.uniform(0.2, 1.0, (16, 16)).astype(np.float32)
        uniforms = (rng.random((16, 16)) * survival).astype(np.float32)
        got = step(jnp.asarray(fuel), jnp.asarray(burning), jnp.asarray(wind), jnp.asarray(uniforms),
                   jnp.asarray(survival))
        ref_fuel, ref_burning, ref_survival, amb = _np_fire_step(
            fuel, burning, wind, uniforms, survival.astype(np.float64), stencil, problem.burn_threshold,
            problem.burn_rate)
        np.testing.assert_array_equal(np.asarray(got[0]), ref_fuel)
        np.testing.assert_array_equal(np.asarray(got[1])[~amb], ref_burning[~amb])
        candidate = ~burning & (fuel > 0)
        np.testing.assert_allclose(np.asarray(got[2])[candidate], ref_survival[candidate], rtol=1e-5, atol=1e-6)
        assert ref_burning[candidate].any() and not ref_burning[candidate].all()
        np.testing.assert_allclose(np.asarray(problem.ignition_weight(jnp.asarray(burning), jnp.asarray(wind))),
                                   _np_weight(burning, wind, stencil), rtol=1e-5, atol=1e-5)
        ambiguous += amb.sum()
    assert ambiguous <= 2


def test_stencil_sizes_and_total_weight(default):
    """24 and 16 neighbours; windless total weights 9.1 and 5.35 (tasks.md 1a, 1b)."""
    for stencil, count, total in (("full", 24, 9.1), ("authors", 16, 5.35)):
        problem = Wildfire(stencil=stencil)
        kernel = np.asarray(problem.stencil_weights(jnp.zeros(2)))
        assert (kernel > 0).sum() == count
        assert kernel.sum() == pytest.approx(total, rel=1e-6)


def test_fire_dynamics_matches_iterated_numpy(small):
    rng = np.random.default_rng(2)
    fuel, burning = _random_maps(rng, 16, 16, p_burn=0.1)
    wind = np.array([0.3, -0.6], np.float32)
    uniforms = rng.random((16, 16)).astype(np.float32)
    wind_steps = rng.uniform(-0.025, 0.025, (5, 2)).astype(np.float32)
    got = jax.jit(small.fire_dynamics)(jnp.asarray(fuel), jnp.asarray(burning), jnp.asarray(wind),
                                       jnp.asarray(uniforms), jnp.asarray(wind_steps))
    ref_fuel, ref_burning, ref_wind, survival = fuel, burning, wind.astype(np.float64), np.ones((16, 16))
    for t in range(5):
        ref_fuel, ref_burning, survival, amb = _np_fire_step(
            ref_fuel, ref_burning, ref_wind.astype(np.float32), uniforms, survival, "full", 15.0, 1)
        assert not amb.any()
        ref_wind = ref_wind + wind_steps[t]
    assert ref_burning.sum() > burning.sum() + 10  # the fire spread
    np.testing.assert_array_equal(np.asarray(got[0]), ref_fuel)
    np.testing.assert_array_equal(np.asarray(got[1]), ref_burning)
    np.testing.assert_allclose(np.asarray(got[2]), ref_wind, atol=1e-6)


@pytest.mark.parametrize("stencil", ["full", "authors"])
def test_ignition_in_each_sub_step_has_the_stated_probability(stencil):
    """Given no ignition earlier in the step, a fuelled non-burning cell ignites in each
    sub-step with probability min(1, W / burn_threshold), with the task's own uniforms
    (one per cell and step) and sub-steps. The candidate cells are 4 apart, and every
    other cell burns throughout or has no fuel, so each candidate's W stays fixed."""
    problem = Wildfire(**SMALL, stencil=stencil)
    rng = np.random.default_rng(3)
    candidate = np.zeros((16, 16), bool)
    candidate[1::4, 1::4] = True
    burning = (rng.random((16, 16)) < 0.3) & ~candidate
    burning[11:16, 0:4] = False  # candidate (13, 1): no burning neighbour, W = 0
    burning[candidate] = False
    fuel = np.where(burning | candidate, 20, 0).astype(np.uint8)
    wind = np.array([0.4, -0.7], np.float32)
    n = 4000
    uniforms = jax.jit(jax.vmap(problem.fire_uniforms))(jax.random.split(jax.random.key(0), n))
    assert float(uniforms.min()) >= 0.0 and float(uniforms.max()) < 1.0

    def substeps(u):
        f, b, s = jnp.asarray(fuel), jnp.asarray(burning), jnp.ones((16, 16), jnp.float32)
        out = []
        for _ in range(problem.substeps):
            f, b, s = problem.fire_step(f, b, jnp.asarray(wind), u, s)
            out.append(b)
        return jnp.stack(out)

    lit = np.asarray(jax.jit(jax.vmap(substeps))(uniforms))  # [n, S, H, W]
    assert np.all(lit[:, :, burning]) and not np.any(lit[:, :, ~burning & ~candidate])
    p = np.minimum(1.0, _np_weight(burning, wind, stencil) / problem.burn_threshold)[candidate]
    assert (p == 0).sum() >= 1 and ((p > 0.05) & (p < 0.95)).sum() >= 10
    before = np.zeros((n, candidate.sum()), bool)
    for t in range(problem.substeps):
        now = lit[:, t][:, candidate]
        assert np.all(now >= before)  # a burning candidate keeps burning
        at_risk = (~before).sum(axis=0)
        freq = (now & ~before).sum(axis=0) / np.maximum(at_risk, 1)
        assert np.all(freq[p == 0] == 0) and np.all(freq[(p == 1) & (at_risk > 0)] == 1)
        mid = (p > 0) & (p < 1) & (at_risk > 200)
        z = (freq[mid] - p[mid]) / np.sqrt(p[mid] * (1 - p[mid]) / at_risk[mid])
        assert np.abs(z).max() < 5.0
        before = now
    # The step's uniforms are independent across cells: correlation of two cells ~ 0.
    u = np.asarray(uniforms, np.float64).reshape(n, -1)
    assert abs(np.corrcoef(u[:, 0], u[:, 1])[0, 1]) < 0.07
    assert abs(u.mean() - 0.5) < 0.002 and abs(u.var() - 1 / 12) < 0.001


@pytest.mark.parametrize("stencil", ["full", pytest.param("authors", marks=pytest.mark.slow)])
def test_one_step_of_spread_has_the_law_of_fresh_uniforms_per_sub_step(stencil):
    """One step (five sub-steps, the fire spreading within it) with one uniform per cell
    against a NumPy simulation with a fresh uniform per cell and sub-step: the burning
    frequency of every cell agrees (two-sample z-scores)."""
    problem = Wildfire(**SMALL, stencil=stencil)
    rng = np.random.default_rng(4)
    fuel, burning = _random_maps(rng, 16, 16, p_burn=0.0, p_empty=0.1)
    burning[6:9, 6:9] = fuel[6:9, 6:9] > 0
    wind = np.array([0.5, 0.3], np.float32)
    wind_steps = rng.uniform(-0.025, 0.025, (problem.substeps, 2)).astype(np.float32)
    n = 3000

    def one_step(key):
        return problem.fire_dynamics(jnp.asarray(fuel), jnp.asarray(burning), jnp.asarray(wind),
                                     problem.fire_uniforms(key), jnp.asarray(wind_steps))[1]

    got = np.asarray(jax.jit(jax.vmap(one_step))(jax.random.split(jax.random.key(1), n)), np.float64).mean(0)
    # Reference: the model as stated, a fresh uniform per cell and sub-step (float64).
    assert np.allclose(_np_weights_batch(burning[None], wind, stencil)[0], _np_weight(burning, wind, stencil))
    ref_fuel = np.broadcast_to(fuel.astype(np.int64), (n, 16, 16)).copy()
    ref_burning = np.broadcast_to(burning, (n, 16, 16)).copy()
    ref_wind = wind.astype(np.float64)
    for t in range(problem.substeps):
        weight = _np_weights_batch(ref_burning, ref_wind, stencil)
        ref_fuel = np.where(ref_burning, np.maximum(ref_fuel - 1, 0), ref_fuel)
        ignite = rng.random((n, 16, 16)) * problem.burn_threshold < weight
        ref_burning = (ref_burning | ignite) & (ref_fuel > 0)
        ref_wind = ref_wind + wind_steps[t]
    ref = ref_burning.mean(0)
    pooled = (got + ref) / 2
    mid = (pooled > 0.02) & (pooled < 0.98)
    assert mid.sum() >= 30
    z = (got - ref)[mid] / np.sqrt(pooled[mid] * (1 - pooled[mid]) * 2 / n)
    assert np.abs(z).max() < 5.0
    np.testing.assert_array_equal(got[~mid & (pooled <= 0.02)] < 0.02, True)


@pytest.mark.parametrize("clear_burning", [True, False])
def test_clearing_skips_keepout_cells_and_burning_ones_only_if_asked(clear_burning):
    problem = Wildfire(**SMALL, clear_burning=clear_burning)
    fuel = np.full((16, 16), 9, np.uint8)
    burning = np.zeros((16, 16), bool)
    burning[3, 4] = True  # inside the window of (3, 3), outside the zone
    keepout = _np_corner_zones(16, 16, 3).any(0)
    for action in (3 * 16 + 3, 0 * 16 + 15, 15 * 16 + 8, 7 * 16 + 7):
        got = np.asarray(problem.clear(jnp.asarray(fuel), jnp.asarray(burning), jnp.int32(action)))
        r, c = divmod(action, 16)
        expected = fuel.copy()
        for i in range(max(r - 1, 0), min(r + 2, 16)):
            for j in range(max(c - 1, 0), min(c + 2, 16)):
                if not keepout[i, j] and (clear_burning or not burning[i, j]):
                    expected[i, j] = 0
        np.testing.assert_array_equal(got, expected)
    cleared = np.asarray(problem.clear(jnp.asarray(fuel), jnp.asarray(burning), jnp.int32(3 * 16 + 3)))
    assert cleared[2, 2] == 9 and cleared[3, 4] == (0 if clear_burning else 9)


def test_a_cleared_burning_cell_goes_out_at_the_next_substep():
    """The paper's clearing (the default): a burning cell in the window loses its fuel and
    stops burning one sub-step later; with clear_burning=False it keeps burning."""
    out = {}
    for clear_burning in (True, False):
        problem = Wildfire(**SMALL, burn_threshold=1e9, clear_burning=clear_burning)
        fuel = np.full((16, 16), 12, np.uint8)
        burning = np.zeros((16, 16), bool)
        burning[8, 8] = True
        state = _state(fuel, burning, [0.0, 0.0], [100] * 4)
        step = _jit(problem, "env_step")
        first = step(jax.random.key(0), state, jnp.int32(8 * 16 + 9))  # window holds (8, 8)
        fuel1, burning1 = map(np.asarray, decode_cells(first.env_state.cells))
        assert burning1[8, 8]  # still flagged right after the clearing (flags change in sub-steps)
        assert fuel1[8, 8] == (0 if clear_burning else 12 - 5)
        second = step(jax.random.key(1), first.env_state, jnp.int32(2 * 16 + 8))  # far away
        out[clear_burning] = np.asarray(decode_cells(second.env_state.cells)[1])[8, 8]
    assert out == {True: False, False: True}


@pytest.mark.parametrize("timing", ["after", "before"])
def test_step_clears_and_burns_without_spread(timing):
    """No spread (huge threshold): burning cells lose substeps * rate fuel; the action's
    window is cleared except keep-out and burning cells (clear_burning=False); the fire
    never moves."""
    problem = Wildfire(**SMALL, burn_threshold=1e9, clear_timing=timing, clear_burning=False)
    fuel = np.full((16, 16), 12, np.uint8)
    burning = np.zeros((16, 16), bool)
    burning[8, 8] = burning[8, 9] = True
    fuel[8, 9] = 3  # burns out during the step
    state = _state(fuel, burning, [0.2, 0.1], [100] * 4)
    out = _jit(problem, "env_step")(jax.random.key(0), state, jnp.int32(8 * 16 + 8 + 16))  # (9, 8)
    got_fuel, got_burning = map(np.asarray, decode_cells(out.env_state.cells))
    expected_burning = np.zeros((16, 16), bool)
    expected_burning[8, 8] = True
    np.testing.assert_array_equal(got_burning, expected_burning)
    expected = fuel.copy()
    expected[8, 8], expected[8, 9] = 12 - 5, 0
    window = np.zeros((16, 16), bool)
    window[8:11, 7:10] = True
    # (8, 8) burns throughout, so neither timing clears it; (8, 9) burns out either way.
    expected[window & ~expected_burning] = 0
    np.testing.assert_array_equal(got_fuel, expected)


# --------------------------------------------------------------------------- counters, loss
def test_counters_breaches_and_loss_on_a_hand_built_state():
    problem = Wildfire(**SMALL, burn_threshold=1e9)
    zones = _np_corner_zones(16, 16, 3)
    fuel = np.full((16, 16), 20, np.uint8)
    burning = np.zeros((16, 16), bool)
    burning[1, 14] = True  # zone 1 (top-right), counter 40 -> 35 -> breached: -350
    burning[14, 1] = True  # zone 2, counter 3 -> 0 at this step: no cost
    burning[15, 15] = True  # zone 3, counter already 0: no cost
    assert zones[1, 1, 14] and zones[2, 14, 1] and zones[3, 15, 15]
    state = _state(fuel, burning, [0.0, 0.0], [100, 40, 3, 0])
    step = _jit(problem, "env_step")
    out = step(jax.random.key(0), state, jnp.int32(8 * 16 + 8))
    assert float(out.reward) == -10.0 * 35
    np.testing.assert_array_equal(np.asarray(out.env_state.counters), [95, 0, 0, 0])
    assert not bool(out.done)
    rewards = [float(out.reward)]
    state = out.env_state
    for t in range(1, 30):
        out = step(jax.random.key(t), state, jnp.int32(8 * 16 + 8))
        rewards.append(float(out.reward))
        state = out.env_state
        if bool(out.done):
            break
    assert len(rewards) == 20  # zone 0 counts 95 -> 0 in 19 more steps of 5 sub-steps
    assert rewards[1:] == [0.0] * 19
    assert episode_loss(rewards) == 350.0
    assert bool(problem.is_terminal(None, state))
    # A zone breached with its full counter costs 10 * (counter - substeps).
    burning[1, 1] = True
    out = step(jax.random.key(0), _state(fuel, burning, [0.0, 0.0], [100, 0, 0, 0]), jnp.int32(8 * 16 + 8))
    assert float(out.reward) == -950.0 and bool(out.done)
    assert problem.max_episode_steps == 20 == math.ceil(100 / 5)


def test_reset_fuel_fire_wind_and_belief(default):
    env, belief = _jit(default, "reset")(jax.random.key(5))
    fuel, burning = map(np.asarray, decode_cells(env.cells))
    assert fuel.dtype == np.uint8 and fuel.max() <= 25
    # Rounded N(18, 1.5): mean 18, variance 1.5^2 + 1/12.
    assert abs(fuel.mean() - 18.0) < 4 * 1.5 / 40
    assert abs(fuel.var() - (1.5**2 + 1 / 12)) < 0.3
    expected = np.zeros((40, 40), bool)
    expected[18:22, 18:22] = True  # authors: rows and cols 19:22 (1-based)
    np.testing.assert_array_equal(burning, expected)
    assert np.all(np.abs(np.asarray(env.wind)) <= 1.0)
    np.testing.assert_array_equal(np.asarray(env.counters), [100] * 4)
    # int32, not weakly typed: a weak leaf would give every jitted consumer of the state a
    # second signature (and a second compilation) once env_step returns strong int32 counters
    assert env.counters.dtype == jnp.int32 and not env.counters.weak_type
    np.testing.assert_array_equal(np.asarray(belief.cells), np.asarray(env.cells))
    np.testing.assert_allclose(np.asarray(belief.wind.cov), np.eye(2) / 3.0, rtol=1e-6)


# --------------------------------------------------------------------------- observations
@pytest.mark.parametrize("direction", ["paper", "authors"])
def test_obs_weight_is_the_gaussian_density_of_the_measurement(direction):
    problem = Wildfire(**SMALL, noise_direction=direction)
    rng = np.random.default_rng(6)
    fuel, burning = _random_maps(rng, 16, 16, p_burn=0.03)
    burning[8, 8] = True
    fuel[8, 8] = 10
    state = _state(fuel, burning, [0.5, -0.2], [100] * 4)
    _, belief = _jit(problem, "reset")(jax.random.key(0))
    step, weight = _jit(problem, "step"), _jit(problem, "obs_weight")
    for action in (7 * 16 + 7, 5 * 16 + 12, 12 * 16 + 3):
        out = step(jax.random.key(action), belief, state, jnp.int32(action))
        r, c = divmod(action, 16)
        distance = _np_fire_distance(burning)[r, c]
        sigma = _np_sigma(problem, distance)
        var = sigma**2 + problem.obs_resolution**2 / 12
        header = np.frombuffer(np.asarray(out.obs)[:28].tobytes(), np.int32)
        assert header[2:3].view(np.float32)[0] == pytest.approx(sigma, rel=1e-6)
        measured = _np_obs_wind(problem, out.obs)
        assert problem.obs_key(np.asarray(out.obs)) == tuple(int(x) for x in header[:2])
        for shift in (0.0, 0.07):
            wind = np.asarray(out.state.wind, np.float64) + shift
            other = out.state.replace(wind=jnp.asarray(wind, jnp.float32))
            density = math.exp(-0.5 * np.sum((measured - wind) ** 2) / var) / (2 * math.pi * var)
            got = float(weight(belief, state, jnp.int32(action), other, out.obs))
            assert got == pytest.approx(density, rel=1e-4)


def test_measurement_noise_monte_carlo(small):
    """Measured minus true wind: mean 0, variance sigma^2 + res^2 / 12 per component."""
    fuel = np.full((16, 16), 10, np.uint8)
    burning = np.zeros((16, 16), bool)
    burning[8, 8] = True
    state = _state(fuel, burning, [0.1, 0.3], [100] * 4)
    _, belief = _jit(small, "reset")(jax.random.key(0))
    action = 8 * 16 + 12  # distance 4: sigma = 0.1 + 4 / 8 = 0.6 ("paper", noise_range 8)
    n = 3000
    # belief and state as arguments, not constants of the program (XLA would fold them, slowly)
    out = jax.jit(jax.vmap(small.step, in_axes=(0, None, None, None)))(
        jax.random.split(jax.random.key(1), n), belief, state, jnp.int32(action))
    obs = np.asarray(out.obs)
    measured = np.stack([_np_obs_wind(small, o) for o in obs])
    err = measured - np.asarray(out.state.wind, np.float64)
    var = 0.6**2 + small.obs_resolution**2 / 12
    assert np.all(np.abs(err.mean(0)) < 4 * math.sqrt(var / n))
    assert np.all(np.abs(err.var(0) / var - 1) < 4 * math.sqrt(2 / n))
    # The walk: 5 sub-steps of U(-0.025, 0.025) per component.
    walk = np.asarray(out.state.wind, np.float64) - [0.1, 0.3]
    assert np.all(np.abs(walk) <= 5 * 0.025 + 1e-6)
    assert np.all(np.abs(walk.var(0) / small.wind_process_var - 1) < 0.15)


@pytest.mark.parametrize("direction", ["paper", pytest.param("authors", marks=pytest.mark.slow)])
def test_kalman_wind_belief_is_calibrated_over_long_runs(direction):
    """Squared Mahalanobis error of the wind belief: mean 2 (chi-square, 2 dof), over whole
    episodes of random valid actions; the fuel never rises on the way.

    Errors are correlated within an episode, so the tolerance is 4 standard errors of the
    mean over independent episodes (of their per-episode means, and of the last step).
    """
    problem = Wildfire(**SMALL, noise_direction=direction)
    n = 1024
    env, belief = _jit(problem, "reset", True)(jax.random.split(jax.random.key(7), n))
    step, update = _jit(problem, "env_step", True), _jit(problem, "update_belief", True)
    act = jax.jit(jax.vmap(lambda k, s: problem.rollout_action(k, None, s)))
    assert int(decode_cells(env.cells)[0].max()) <= problem.fuel_max
    nees = []
    for t in range(problem.max_episode_steps):
        actions = act(jax.random.split(jax.random.key(1000 + t), n), env)
        out = step(jax.random.split(jax.random.key(t), n), env, actions)
        before = np.asarray(decode_cells(env.cells)[0])
        belief, env = update(belief, actions, out.obs), out.env_state
        # Fuel only falls (uint8: an underflow would wrap up), burning cells hold fuel but
        # for those the clearing just emptied (they go out at the next sub-step).
        fuel, burning = map(np.asarray, decode_cells(env.cells))
        rows, cols = np.divmod(np.asarray(actions), 16)
        grid_r, grid_c = np.meshgrid(np.arange(16), np.arange(16), indexing="ij")
        window = (np.abs(grid_r[None] - rows[:, None, None]) <= 1) & (np.abs(grid_c[None] - cols[:, None, None]) <= 1)
        assert np.all(fuel <= before) and np.all(fuel[burning & ~window] > 0)
        err = np.asarray(env.wind, np.float64) - np.asarray(belief.wind.mean, np.float64)
        cov = np.asarray(belief.wind.cov, np.float64)
        nees.append(np.einsum("bi,bij,bj->b", err, np.linalg.inv(cov), err))
    nees = np.asarray(nees)  # [T, n]
    for sample in (nees.mean(axis=0), nees[-1]):
        se = sample.std() / np.sqrt(n)
        assert abs(sample.mean() - 2.0) < 4 * se
        assert se < 0.07  # the test has power: a filter off by 10% in variance fails


def test_update_belief_matches_a_numpy_kalman_filter(small):
    env, belief = _jit(small, "reset")(jax.random.key(8))
    step, update = _jit(small, "env_step"), _jit(small, "update_belief")
    mean, cov = np.zeros(2), np.eye(2) / 3.0
    for t, action in enumerate((5 * 16 + 5, 10 * 16 + 4, 2 * 16 + 9)):
        _, burning = decode_cells(env.cells)
        r, c = divmod(action, 16)
        sigma = _np_sigma(small, _np_fire_distance(np.asarray(burning))[r, c])
        out = step(jax.random.key(t), env, jnp.int32(action))
        belief, env = update(belief, jnp.int32(action), out.obs), out.env_state
        prior = cov + 5 * 0.025**2 / 3 * np.eye(2)
        r_cov = (sigma**2 + 0.01**2 / 12) * np.eye(2)
        cov = np.linalg.inv(np.linalg.inv(prior) + np.linalg.inv(r_cov))
        mean = cov @ (np.linalg.inv(prior) @ mean + np.linalg.inv(r_cov) @ _np_obs_wind(small, out.obs))
        np.testing.assert_allclose(np.asarray(belief.wind.mean), mean, atol=1e-5)
        np.testing.assert_allclose(np.asarray(belief.wind.cov), cov, rtol=1e-5)
        np.testing.assert_array_equal(np.asarray(belief.cells), np.asarray(env.cells))
        np.testing.assert_array_equal(np.asarray(belief.counters), np.asarray(env.counters))


def test_sample_state_draws_the_wind_from_the_belief(small):
    _, belief = _jit(small, "reset")(jax.random.key(0))
    cov = np.array([[0.09, 0.03], [0.03, 0.04]])
    belief = belief.replace(wind=GaussianBelief(jnp.asarray([0.3, -0.5], jnp.float32),
                                                jnp.asarray(cov, jnp.float32)))
    n = 20000
    states = jax.jit(jax.vmap(small.sample_state, in_axes=(0, None)))(jax.random.split(jax.random.key(1), n), belief)
    wind = np.asarray(states.wind, np.float64)
    assert np.all(np.abs(wind.mean(0) - [0.3, -0.5]) < 4 * np.sqrt(np.diag(cov) / n))
    np.testing.assert_allclose(np.cov(wind.T), cov, atol=0.004)
    assert np.all(np.asarray(states.cells) == np.asarray(belief.cells)[None])


def _np_rollout(problem, state, noise, steps, policy=None):
    """(return, ambiguous) of a rollout given its draws (float64 NumPy, written from the
    docstring of Wildfire.rollout_given): step t clears around the (bits[t] mod n)-th of
    the n valid cells (or ``policy(fuel, burning, counters)``'s cell), each cell keeps its
    uniform and survival across steps."""
    h, w = problem.height, problem.width
    zones = _np_corner_zones(h, w, problem.zone_size)
    keepout = zones.any(0)
    fuel, burning = (np.asarray(x) for x in decode_cells(state.cells))
    fuel = fuel.astype(np.int64)
    wind = np.asarray(state.wind, np.float64)
    counters = np.asarray(state.counters, np.int64).copy()
    bits, wind_steps = np.asarray(noise.action_bits), np.asarray(noise.wind_steps, np.float64)
    uniforms, survival = np.asarray(noise.uniforms, np.float64), np.ones((h, w))
    rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    ret, disc, ambiguous = 0.0, 1.0, False
    for t in range(min(steps, len(bits))):
        if not counters.any():
            break
        valid = np.flatnonzero(~burning & ~keepout)
        cell = valid[int(bits[t]) % len(valid)] if policy is None else policy(fuel, burning, counters)
        r, c = divmod(int(cell), w)
        window = (np.abs(rows - r) <= problem.clear_radius) & (np.abs(cols - c) <= problem.clear_radius)
        window &= ~keepout
        if problem.clear_timing == "before":
            fuel[window & (problem.clear_burning | ~burning)] = 0
        for sub in range(problem.substeps):
            weight = _np_weights_batch(burning[None], wind, problem.stencil)[0]
            survival = survival * np.maximum(1.0 - weight / problem.burn_threshold, 0.0)
            fuel = np.where(burning, np.maximum(fuel - problem.burn_rate, 0), fuel)
            candidate = ~burning & (fuel > 0)
            ambiguous |= bool(np.any(candidate & (np.abs(uniforms - survival) < 1e-5)))
            burning = (burning | (uniforms >= survival)) & (fuel > 0)
            wind = wind + wind_steps[t, sub]
        if problem.clear_timing == "after":
            fuel[window & (problem.clear_burning | ~burning)] = 0
        counters = np.maximum(counters - problem.substeps, 0)
        hit = (zones & burning[None]).any(axis=(1, 2)) & (counters > 0)
        ret += disc * -problem.breach_cost * counters[hit].sum()
        counters[hit] = 0
        disc *= problem.gamma
    return ret, ambiguous


@pytest.mark.parametrize("timing,clear_burning", [("after", True), pytest.param("after", False, marks=pytest.mark.slow),
                                                  pytest.param("before", True, marks=pytest.mark.slow)])
def test_rollout_given_its_draws_matches_a_numpy_rollout(timing, clear_burning):
    problem = Wildfire(**SMALL, clear_timing=timing, clear_burning=clear_burning)
    env, belief = _jit(problem, "reset")(jax.random.key(9))
    state = _jit(problem, "step")(jax.random.key(1), belief, env, jnp.int32(40)).state
    late = state.replace(counters=jnp.asarray([100, 0, 35, 5], jnp.int32))
    noise_of = jax.jit(problem.rollout_noise, static_argnums=1)
    given = jax.jit(problem.rollout_given)
    checked = 0
    for i, (start, steps) in enumerate([(state, 19), (state, 19), (state, 3), (state, 0), (late, 7), (late, 19),
                                        (state, 19), (late, 19)]):
        noise = noise_of(jax.random.key(100 + i), 19)
        got = float(given(noise, start, jnp.int32(steps)))
        ref, ambiguous = _np_rollout(problem, start, noise, steps)
        if ambiguous:
            continue
        checked += 1
        assert got == pytest.approx(ref, rel=1e-5, abs=1e-3), (i, got, ref)
        if steps == 0:
            assert got == 0.0
    assert checked >= 6
    # The rollout ends at a terminal state: zero counters give 0 whatever the steps.
    noise = noise_of(jax.random.key(0), 19)
    assert float(given(noise, state.replace(counters=jnp.zeros(4, jnp.int32)), jnp.int32(19))) == 0.0


def test_expert_rollout_follows_the_expert():
    """rollout_policy="expert": each rollout step clears where expert_action (tested on
    hand-built states below) points on the rollout's own maps and counters; the rest of
    the rollout is the NumPy reference's."""
    problem = Wildfire(**SMALL, rollout_policy="expert")
    expert = jax.jit(lambda cells, counters: expert_action(problem, WildfireState(
        cells=cells, wind=jnp.zeros(2, jnp.float32), counters=counters)))

    def policy(fuel, burning, counters):
        cells = encode_cells(jnp.asarray(fuel, jnp.uint8), jnp.asarray(burning))
        return int(expert(cells, jnp.asarray(counters, jnp.int32)))

    env, belief = _jit(problem, "reset")(jax.random.key(9))
    state = _jit(problem, "step")(jax.random.key(1), belief, env, jnp.int32(40)).state
    noise_of = jax.jit(problem.rollout_noise, static_argnums=1)
    given = jax.jit(problem.rollout_given)
    checked, differs = 0, 0
    for i in range(6):
        noise = noise_of(jax.random.key(200 + i), 19)
        ref, ambiguous = _np_rollout(problem, state, noise, 19, policy)
        rand, _ = _np_rollout(problem, state, noise, 19)
        if ambiguous:
            continue
        checked += 1
        differs += rand != pytest.approx(ref, abs=1e-3)
        assert float(given(noise, state, jnp.int32(19))) == pytest.approx(ref, rel=1e-5, abs=1e-3), i
    assert checked >= 4 and differs >= 1  # the Expert's rollouts are not the random ones


def test_obs_key_resolution_rerounds_the_wind_codes(default):
    coarse = Wildfire(obs_key_resolution=0.25)
    cells = jnp.zeros((40, 40), jnp.uint8)
    obs = np.asarray(default.encode_obs(jnp.asarray([37, -13], jnp.int32), jnp.float32(0.3),
                                        jnp.zeros(4, jnp.int32), cells))
    assert default.obs_key(obs) == (37, -13)
    assert coarse.obs_key(obs) == (1, -1)  # 0.37 / 0.25 = 1.48, -0.13 / 0.25 = -0.52
    with pytest.raises(ValueError, match="obs_key_resolution"):
        Wildfire(obs_key_resolution=0.001)
    with pytest.raises(ValueError, match="rollout_policy"):
        Wildfire(rollout_policy="greedy")


def test_encode_obs_round_trips_and_stores_sigma_as_float32(default):
    """sigma's float32 bits go into the header whatever its type (an int 2 is 2.0, not
    the int32 bits 2); codes, counters and cells come back as given."""
    cells = jnp.asarray(np.arange(1600).reshape(40, 40) % 200, jnp.uint8)
    codes, counters = jnp.asarray([37, -13], jnp.int32), jnp.asarray([5, 0, 7, 100], jnp.int32)
    for sigma in (2, 0.3, np.float64(0.3), np.float16(0.5), jnp.float32(0.3)):
        got = default.decode_obs(default.encode_obs(codes, sigma, counters, cells))
        assert np.asarray(got.noise_std).dtype == np.float32
        assert float(got.noise_std) == float(np.float32(sigma)), sigma
        np.testing.assert_array_equal(got.codes, codes)
        np.testing.assert_array_equal(got.counters, counters)
        np.testing.assert_array_equal(got.cells, cells)


def test_rollout_has_the_law_of_the_generic_rollout(small):
    """The override's return against Problem.rollout's (a scan of ``step``, a fresh
    uniform per cell and sub-step): the same mean and spread (Monte Carlo)."""
    env, belief = _jit(small, "reset")(jax.random.key(9))
    state = _jit(small, "step")(jax.random.key(1), belief, env, jnp.int32(40)).state
    n = 1500
    # belief and state as arguments, not constants of the program (XLA would fold them, slowly)
    fast = np.asarray(jax.jit(jax.vmap(lambda k, b, s: small.rollout(k, b, s, 19, 19), in_axes=(0, None, None)))(
        jax.random.split(jax.random.key(2), n), belief, state), np.float64)
    slow = np.asarray(jax.jit(jax.vmap(lambda k, b, s: Problem.rollout(small, k, b, s, 19, 19),
                                       in_axes=(0, None, None)))(
        jax.random.split(jax.random.key(3), n), belief, state), np.float64)
    assert fast.std() > 100 and slow.std() > 100  # the returns vary: the test has power
    z = (fast.mean() - slow.mean()) / np.sqrt(fast.var() / n + slow.var() / n)
    assert abs(z) < 4.5
    assert abs(np.log(fast.std() / slow.std())) < 0.15


def test_rollout_action_is_uniform_over_valid_actions(small):
    env, belief = _jit(small, "reset")(jax.random.key(3))
    state = _jit(small, "step")(jax.random.key(1), belief, env, jnp.int32(40)).state
    _, burning = map(np.asarray, decode_cells(state.cells))
    valid = (~burning & ~_np_corner_zones(16, 16, 3).any(0)).ravel()
    np.testing.assert_array_equal(np.asarray(small.valid_actions(belief, state)), valid)
    actions = np.asarray(jax.jit(jax.vmap(small.rollout_action, in_axes=(0, None, None)))(
        jax.random.split(jax.random.key(4), 40000), belief, state))
    assert valid[actions].all()
    counts = np.bincount(actions, minlength=256)[valid]
    expected = len(actions) / valid.sum()
    chi2 = ((counts - expected) ** 2 / expected).sum()
    dof = valid.sum() - 1
    assert chi2 < dof + 5 * np.sqrt(2 * dof)


# --------------------------------------------------------------------------- scores
@pytest.mark.parametrize("direction", ["paper", "authors"])
def test_score_terms_against_numpy(direction):
    problem = Wildfire(**SMALL, noise_direction=direction, theta=-1.0, beta=-0.5)
    rng = np.random.default_rng(10)
    fuel, burning = _random_maps(rng, 16, 16, p_burn=0.04, p_empty=0.3)
    root = rng.standard_normal((2, 2))
    cov = root @ root.T * 0.05 + 0.01 * np.eye(2)
    counters = np.array([100, 0, 35, 5])
    node = WildfireBelief(cells=encode_cells(jnp.asarray(fuel), jnp.asarray(burning)),
                          counters=jnp.asarray(counters, jnp.int32),
                          wind=GaussianBelief(jnp.zeros(2, jnp.float32), jnp.asarray(cov, jnp.float32)))
    terms = jax.jit(problem.score_terms)(node, node)
    zones = _np_corner_zones(16, 16, 3)
    d_f = _np_fire_distance(burning)
    rows, cols = np.meshgrid(np.arange(16), np.arange(16), indexing="ij")
    d_k = np.full((16, 16), np.inf)
    for k in np.flatnonzero(counters > 0):
        for r, c in zip(*np.nonzero(zones[k])):
            d_k = np.minimum(d_k, np.hypot(rows - r, cols - c))
    np.testing.assert_allclose(np.asarray(terms.reward), (-1.0 * d_f - 0.5 * d_k).ravel(), rtol=1e-5, atol=1e-5)
    prior = cov + 5 * 0.025**2 / 3 * np.eye(2)
    info = np.zeros((16, 16))
    for r in range(16):
        for c in range(16):
            v = _np_sigma(problem, d_f[r, c]) ** 2 + 0.01**2 / 12
            post = np.linalg.inv(np.linalg.inv(prior) + np.eye(2) / v)
            info[r, c] = np.linalg.slogdet(prior)[1] - np.linalg.slogdet(post)[1]
    np.testing.assert_allclose(np.asarray(terms.info), info.ravel(), rtol=1e-4, atol=1e-5)
    keepout = zones.any(0)
    clearable = (fuel > 0) & ~keepout  # a burning cell's fuel is cleared too (the default)
    useful = np.zeros((16, 16), bool)
    for r in range(16):
        for c in range(16):
            useful[r, c] = clearable[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2].any()
    np.testing.assert_array_equal(np.asarray(terms.valid), (~burning & ~keepout & useful).ravel())
    # Nearer the fire and nearer a live zone score higher.
    assert problem.theta < 0 and Wildfire().theta < 0 and Wildfire().beta < 0


def _julia_round(x: float) -> int:
    """Julia's ``round``: to the nearest integer, half to even (independent of Python's)."""
    lo = math.floor(x)
    if x - lo != 0.5:
        return int(math.floor(x + 0.5))
    return lo if lo % 2 == 0 else lo + 1


@pytest.mark.parametrize("grid,zone", [(40, 5), (16, 3), (20, 4)])
def test_authors_score_terms_against_a_loop_over_their_action_values(grid, zone):
    """score_form="authors" against a float64 loop written from the authors' code
    (wildfirepomdp.jl: KeepOutAreas' mids in their quadrant order, dist_to_keepouts,
    dist_to_fire, the grid_dim penalty of fuel-less cells, actions(p, b)), 1-based as
    there and mapped to this task's zones (I bottom-left, II top-left, III top-right,
    IV bottom-right)."""
    problem = Wildfire(height=grid, width=grid, zone_size=zone, fire_size=2, score_form="authors")
    rng = np.random.default_rng(grid)
    fuel, burning = _random_maps(rng, grid, grid, p_burn=0.03, p_empty=0.2)
    counters = np.array([100, 0, 35, 5])  # this task's order: top-left, top-right, bottom-left, bottom-right
    node = WildfireBelief(cells=encode_cells(jnp.asarray(fuel), jnp.asarray(burning)),
                          counters=jnp.asarray(counters, jnp.int32),
                          wind=GaussianBelief(jnp.zeros(2, jnp.float32), 0.1 * jnp.eye(2, dtype=jnp.float32)))
    terms = jax.jit(problem.score_terms)(node, node)
    m = _julia_round(zone / 2)
    mids = [(grid - m, m), (m, m), (m, grid - m), (grid - m, grid - m)]  # quadrants I..IV, 1-based
    quadrant_counter = [counters[2], counters[0], counters[1], counters[3]]
    zones = _np_corner_zones(grid, grid, zone).any(0)
    fires = [(r + 1, c + 1) for r, c in zip(*np.nonzero(burning))]
    mu, sig = np.zeros((grid, grid)), np.zeros((grid, grid))
    for r in range(1, grid + 1):
        for c in range(1, grid + 1):
            d_k = min((math.hypot(r - a, c - b) for (a, b), n in zip(mids, quadrant_counter) if n != 0),
                      default=math.inf)
            d_f = min(math.hypot(r - a, c - b) for a, b in fires)
            empty = fuel[r - 1, c - 1] <= 0
            mu[r - 1, c - 1] = -d_k - grid * empty
            sig[r - 1, c - 1] = -d_f - grid * empty
    valid = ~burning & ~zones
    np.testing.assert_array_equal(np.asarray(terms.valid), valid.ravel())
    np.testing.assert_allclose(np.asarray(terms.reward)[valid.ravel()], mu[valid], rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(np.asarray(terms.info)[valid.ravel()], sig[valid], rtol=1e-6, atol=1e-5)
    assert (fuel[valid] == 0).any()  # the penalty is exercised


def test_fire_distances_match_brute_force(default):
    rng = np.random.default_rng(11)
    fuel, burning = _random_maps(rng, 40, 40, p_burn=0.01)
    got, any_fire = jax.jit(default.fire_distances)(encode_cells(jnp.asarray(fuel), jnp.asarray(burning)))
    np.testing.assert_allclose(np.asarray(got), _np_fire_distance(burning), rtol=1e-6)
    assert bool(any_fire)
    action = 123
    assert float(default.distance_to_fire(encode_cells(jnp.asarray(fuel), jnp.asarray(burning)), action)) == \
        pytest.approx(_np_fire_distance(burning).ravel()[action], rel=1e-6)


# --------------------------------------------------------------------------- expert
def test_expert_rings_the_zone_nearest_the_fire_then_the_next():
    problem = Wildfire(height=20, width=20, zone_size=3, fire_size=2)
    fuel = np.full((20, 20), 10, np.uint8)
    burning = np.zeros((20, 20), bool)
    burning[12, 12] = True
    belief = WildfireBelief(cells=encode_cells(jnp.asarray(fuel), jnp.asarray(burning)),
                            counters=jnp.full(4, 100, jnp.int32),
                            wind=GaussianBelief(jnp.zeros(2), jnp.eye(2)))
    expert = jax.jit(lambda b: expert_action(problem, b))
    clear = jax.jit(problem.clear)

    def act(belief):
        a = int(expert(belief))
        f, b = decode_cells(belief.cells)
        return a, belief.replace(cells=encode_cells(clear(f, b, jnp.int32(a)), b))

    # Zone 3 (bottom-right, rows/cols 17-19) is nearest; its ring cell nearest the fire is
    # (16, 16); then (16, 18) and (18, 16) tie at sqrt(52): the lower index first.
    sequence = []
    for _ in range(4):
        a, belief = act(belief)
        sequence.append(a)
    # Zone 3 ringed; zones 1 and 2 tie at sqrt(125): zone 1 (top-right), its ring cell (3, 16).
    assert sequence == [16 * 20 + 16, 16 * 20 + 18, 18 * 20 + 16, 3 * 20 + 16]
    # A started ring is finished first, even when the fire is nearer another zone.
    high = jnp.asarray(np.roll(burning, -8, 0))  # fire at (4, 12): zone 1 is nearest (sqrt 29)
    assert int(expert(belief.replace(cells=encode_cells(jnp.asarray(fuel), high)))) == 3 * 20 + 16
    f = fuel.copy()
    f[16, 16] = 0  # zone 3's ring started
    started = belief.replace(cells=encode_cells(jnp.asarray(f), high))
    assert int(expert(started)) == 16 * 20 + 17  # zone 3's clearable ring cell nearest (4, 12)
    # A ring cell with 1 unit of fuel left is still clearable (fuel > 0).
    low = fuel.copy()
    low[16, 16] = 1
    fire = encode_cells(jnp.asarray(low), jnp.asarray(burning))
    assert int(expert(belief.replace(cells=fire, counters=jnp.full(4, 100, jnp.int32)))) == 16 * 20 + 16
    # A zone whose counter is 0 is skipped.
    fresh = belief.replace(cells=encode_cells(jnp.asarray(fuel), jnp.asarray(burning)),
                           counters=jnp.asarray([100, 100, 100, 0], jnp.int32))
    assert int(expert(fresh)) == 3 * 20 + 16
    # Every ring done: the fuelled valid cell nearest the fire, lowest index on ties.
    f, b = decode_cells(fresh.cells)
    rings = np.asarray(problem.zone_rings).any(0)
    done = fresh.replace(cells=encode_cells(jnp.where(jnp.asarray(rings), jnp.uint8(0), f), b))
    assert int(expert(done)) == 11 * 20 + 12


# --------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "field, value",
    [
        ("zone_size", 21),  # corner zones overlap on 40 x 40
        ("zone_size", 41),  # grid smaller than a zone
        ("noise_floor", -0.1),
        ("noise_floor", 0.0),
        ("noise_gain", -1.0),
        ("noise_range", 0.0),
        ("substeps", 0),
        ("substeps", 2.5),
        ("stencil", "julia"),
        ("noise_direction", "up"),
        ("clear_timing", "never"),
        ("fire_size", 38),  # reaches the keep-out zones
        ("fuel_max", 200),
        ("fuel_mean", 30.0),
        ("burn_rate", 0),
        ("burn_threshold", 0.0),
        ("gamma", 0.0),
        ("wind_step", -0.01),
        ("obs_resolution", 0.0),
        ("clear_radius", -1),
        ("theta", math.inf),
        ("height", 0),
    ],
)
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError) as err:
        Wildfire(**{field: value})
    assert str(err.value).startswith(field)


def test_config_defaults_and_planners():
    assert make_problem() == Wildfire()
    assert make_problem(stencil="authors").stencil == "authors"
    with pytest.raises(ValueError, match="unknown"):
        make_problem(grid=40)
    pa = make_planner("pa_pomcpow", 100)
    np.testing.assert_allclose(pa.lambdas, 0.5 + 0.1 * np.arange(11))
    assert len(pa.lambdas) == 11 and pa.max_depth == 20 and isinstance(pa.selection, SubsetSelection)
    assert BUDGETS == (100, 250, 500)
    assert set(planner_names("wildfire")) == {"pa_pomcpow", "pomcpow", "pomcp", "expert"}
    assert pa.depth(Wildfire().discount) == 20


def test_table2_specs_are_the_papers_grid():
    """The committed Table 2 specs: the paper's planners and budgets on the default task,
    seeds 0-99, through the generic runner; every point passes the runner's validation."""
    import pathlib

    from pajax import sweep

    root = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "specs"
    main = sweep.load_spec(root / "table2.json")
    expert = sweep.load_spec(root / "table2_expert.json")
    for spec in (main, expert):
        assert spec.runner == "pajax.experiment.runner:run" and spec.tasks == ({"name": "wildfire"},)
        assert spec.seeds == range(100)
        sweep.check_points(spec, sweep.grid_points(spec))
    assert [p["name"] for p in main.planners] == ["pa_pomcpow", "pomcpow", "pomcp"]
    results = root.parents[1] / "results" / "table2"  # relative outputs: the repository's results/
    assert main.budgets == BUDGETS and main.batch_size == 32 and main.output == str(results / "table2.jsonl")
    assert [p["name"] for p in expert.planners] == ["expert"] and expert.budgets == (1,)
    assert expert.output.startswith(f"{results}/")


# --------------------------------------------------------------------------- smoke
# the 12 x 12 task of tests/test_determinism.py with longer-lived zones (3 steps, not 1): the
# counters are state, so its episode step is the determinism runs' compiled env_step
TINY = {"height": 12, "width": 12, "zone_size": 3, "fire_size": 2, "counter_init": 15}


@pytest.mark.parametrize("name", ["pa_pomcpow", "pomcpow", "pomcp"])
def test_planners_return_valid_actions(name):
    # the task, budget and batch size of tests/test_determinism.py: its compiled search
    from test_determinism import BUDGET, TASKS

    problem = make_problem(**{k: v for k, v in TASKS["wildfire"].items() if k != "name"})
    keys = jax.random.split(jax.random.key(0), 2)
    _, belief = _jit(problem, "reset", True)(keys)
    actions, stats = plan(problem, make_planner(name, BUDGET), keys, belief)
    valid = np.asarray(jax.vmap(problem.root_valid_actions)(belief))
    assert actions.shape == (2,) and all(valid[b, actions[b]] for b in range(2))
    assert all(s is not None for s in stats)


def test_expert_finishes_episodes():
    problem = make_problem(**TINY)
    records = run_episodes(problem, make_planner("expert", 1), [0, 1], max_steps=problem.max_episode_steps + 5)
    assert problem.max_episode_steps == 3
    for rec in records:
        assert 1 <= rec.steps <= 3
        assert episode_loss(rec.rewards) == -rec.total_reward >= 0


def test_figure2_writes_a_png(tmp_path):
    out = tmp_path / "fig2.png"
    figure2.main(figure2.Config(out=str(out), grid=16, steps=2))
    image = mpimg.imread(out)
    assert image.ndim == 3 and image.shape[1] > image.shape[0] > 100


def test_the_authors_preset_builds_their_score_and_selection():
    from pajax.experiment.registry import build
    from pajax.search.selection import SubsetSelection, TieBreak, next_uniform

    _, problem, planner = build({"name": "wildfire", "preset": "authors"}, {"name": "pa_pomcpow"}, 100)
    assert problem.score_form == "authors" and problem.clear_burning
    assert planner.normalize is False and planner.next is next_uniform
    assert planner.selection == SubsetSelection(tie_break=TieBreak.INDEX)
    assert planner.lambdas == tuple(round(0.5 + 0.1 * i, 1) for i in range(11)) and planner.max_depth == 20
    _, paper, pa = build({"name": "wildfire"}, {"name": "pa_pomcpow"}, 100)
    assert paper.score_form == "paper" and pa.normalize is True and pa.next is not next_uniform
    with pytest.raises(ValueError, match="task.preset"):
        build({"name": "wildfire", "preset": "nope"}, {"name": "pa_pomcpow"}, 100)


@pytest.mark.parametrize("form", ["paper", "authors"])
def test_expert_candidate_is_the_first_pick_and_leaves_the_rest_of_the_subset(form):
    """expert_candidate=True: the subset method's first pick is expert_action; with the
    unnormalised authors' terms the other picks are the subset of the remaining actions."""
    from pajax import scoring

    base = Wildfire(**SMALL, score_form=form)
    lifted = Wildfire(**SMALL, score_form=form, expert_candidate=True)
    lambdas = jnp.asarray([0.5, 0.75, 1.0, 1.25, 1.5], jnp.float32)
    select = jax.jit(scoring.select_subset)
    moved = 0
    for seed in range(6):
        rng = np.random.default_rng(seed)
        fuel, burning = _random_maps(rng, 16, 16, p_burn=0.04, p_empty=0.2)
        node = WildfireBelief(cells=encode_cells(jnp.asarray(fuel), jnp.asarray(burning)),
                              counters=jnp.asarray(rng.choice([0, 60, 100], 4), jnp.int32).at[seed % 4].set(100),
                              wind=GaussianBelief(jnp.zeros(2, jnp.float32), 0.1 * jnp.eye(2, dtype=jnp.float32)))
        expert = int(expert_action(base, node))
        plain = base.score_terms(node, node)
        picks = np.asarray(select(lifted.score_terms(node, node), lambdas))
        assert picks[0] == expert and len(set(picks.tolist())) == len(picks)
        if form == "authors":
            rest = plain._replace(valid=plain.valid.at[expert].set(False))
            np.testing.assert_array_equal(picks[1:], np.asarray(select(rest, lambdas[1:])))
        moved += int(np.asarray(select(plain, lambdas))[0] != expert)
    assert moved >= 2  # the test has power: without the option the Expert's action is often not first
    with pytest.raises(ValueError, match="expert_candidate"):
        lifted.score_features(node, node)


def test_the_recommended_preset_is_the_authors_with_expert_leaves_and_candidate():
    from pajax.experiment.registry import build

    for name in ("pa_pomcpow", "pomcpow", "pomcp"):
        _, problem, planner = build({"name": "wildfire", "preset": "recommended"}, {"name": name}, 100)
        _, _, authors = build({"name": "wildfire", "preset": "authors"}, {"name": name}, 100)
        assert problem.score_form == "authors" and problem.rollout_policy == "expert" and problem.expert_candidate
        assert planner.c == 300.0 and dataclasses.replace(planner, c=authors.c) == authors
