"""Weighted particle belief: sampling frequencies, capacity, means, bad input."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from pajax.beliefs import particles as pt


def _chi_square_ok(counts, probs):
    keep = probs > 0
    assert counts[~keep].sum() == 0
    expected = probs[keep] * counts.sum()
    statistic = ((counts[keep] - expected) ** 2 / expected).sum()
    return statistic < stats.chi2.ppf(0.9999, keep.sum() - 1)


def _draw_counts(belief, draws=20_000):
    keys = jax.random.split(jax.random.key(0), draws)
    slots = np.asarray(jax.jit(jax.vmap(pt.sample_index, in_axes=(0, None)))(keys, belief))
    return np.bincount(slots, minlength=belief.capacity)


def test_sampling_frequencies_follow_weights():
    weights = np.array([0.5, 0.0, 2.0, 1.0, 0.25, 0.0], np.float32)
    belief = pt.empty_belief(jnp.zeros(2), capacity=8)
    for slot, w in enumerate(weights):
        belief = pt.insert(belief, jnp.full(2, float(slot)), w)
    counts = _draw_counts(belief)
    probs = np.zeros(8)
    probs[:6] = weights / weights.sum()
    assert _chi_square_ok(counts, probs)


def test_all_zero_weights_sample_uniformly_over_used_slots():
    belief = pt.empty_belief(jnp.int32(0), capacity=6)
    for s in range(4):
        belief = pt.insert(belief, jnp.int32(s), 0.0)
    counts = _draw_counts(belief)
    assert _chi_square_ok(counts, np.array([0.25] * 4 + [0.0, 0.0]))
    np.testing.assert_allclose(pt.weighted_mean(belief), 1.5, rtol=1e-6)


def test_weighted_mean_and_probs_match_numpy():
    rng = np.random.default_rng(1)
    states = rng.integers(0, 5, 30)
    weights = rng.uniform(0, 1, 30).astype(np.float32)
    belief = pt.empty_belief(jnp.int32(0), capacity=40)
    for s, w in zip(states, weights):
        belief = pt.insert(belief, jnp.int32(s), w)
    ref = np.bincount(states, weights=weights.astype(np.float64), minlength=5) / weights.sum()
    np.testing.assert_allclose(pt.probs(belief, 5), ref, rtol=1e-5)
    np.testing.assert_allclose(pt.weighted_mean(belief), (ref * np.arange(5)).sum(), rtol=1e-5)


def test_capacity_behaviour():
    belief = pt.from_particles(jnp.arange(3), jnp.ones(3))
    with pytest.raises(ValueError, match="full"):
        pt.insert(belief, jnp.int32(9), 1.0)
    dropped = jax.jit(pt.insert)(belief, jnp.int32(9), 1.0)  # inside jit: dropped
    chex.assert_trees_all_equal(dropped, belief)


def test_insert_compiles_once_and_batches():
    chex.clear_trace_counter()
    insert = jax.jit(chex.assert_max_traces(pt.insert, n=1))
    belief = pt.empty_belief({"x": jnp.zeros(2)}, capacity=4)
    for k in range(3):
        belief = insert(belief, {"x": jnp.full(2, float(k))}, jnp.float32(k + 1))
    assert int(belief.count) == 3
    np.testing.assert_allclose(pt.weighted_mean(belief)["x"], [(0 + 2 + 6) / 6.0] * 2, rtol=1e-6)


def test_bad_input_raises():
    belief = pt.empty_belief(jnp.int32(0), capacity=3)
    with pytest.raises(ValueError, match="weight"):
        pt.insert(belief, jnp.int32(1), -1.0)
    with pytest.raises(ValueError, match="weight"):
        pt.insert(belief, jnp.int32(1), jnp.nan)
    with pytest.raises(ValueError, match="empty"):
        pt.sample(jax.random.key(0), belief)
    with pytest.raises(ValueError, match="capacity"):
        pt.empty_belief(jnp.int32(0), capacity=0)
    with pytest.raises(ValueError, match="weights"):
        pt.from_particles(jnp.arange(3), jnp.ones(2))
    with pytest.raises(ValueError, match="state"):
        pt.insert(pt.empty_belief(jnp.zeros(2), 3), jnp.zeros(3), 1.0)
    full = pt.from_particles(jnp.array([0, 7]))
    with pytest.raises(ValueError, match="states"):
        pt.probs(full, 3)
