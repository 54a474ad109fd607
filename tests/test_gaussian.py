"""Gaussian belief: Kalman update vs float64 NumPy, E[Sigma'] vs Monte Carlo."""

import re

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pajax.beliefs.gaussian import GaussianBelief, expected_posterior_cov, kalman_update


def _random_model(rng, state_dim=3, obs_dim=2):
    root = rng.standard_normal((state_dim, state_dim))
    cov = root @ root.T + 0.5 * np.eye(state_dim)
    noise_root = rng.standard_normal((obs_dim, obs_dim))
    obs_cov = noise_root @ noise_root.T + 0.3 * np.eye(obs_dim)
    return (rng.standard_normal(state_dim), cov, rng.standard_normal((obs_dim, state_dim)),
            obs_cov, rng.standard_normal(obs_dim), rng.standard_normal(obs_dim))


def _numpy_kalman(mean, cov, h, r, obs, offset):
    """Textbook float64 update (information form, independent of the Joseph form)."""
    post_cov = np.linalg.inv(np.linalg.inv(cov) + h.T @ np.linalg.inv(r) @ h)
    post_mean = post_cov @ (np.linalg.inv(cov) @ mean + h.T @ np.linalg.inv(r) @ (obs - offset))
    return post_mean, post_cov


@pytest.mark.parametrize("seed", range(4))
def test_kalman_update_matches_numpy(seed):
    mean, cov, h, r, obs, offset = _random_model(np.random.default_rng(seed))
    belief = GaussianBelief(jnp.asarray(mean, jnp.float32), jnp.asarray(cov, jnp.float32))
    post = kalman_update(belief, jnp.asarray(h, jnp.float32), jnp.asarray(r, jnp.float32),
                         jnp.asarray(obs, jnp.float32), jnp.asarray(offset, jnp.float32))
    ref_mean, ref_cov = _numpy_kalman(mean, cov, h, r, obs, offset)
    np.testing.assert_allclose(post.mean, ref_mean, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(post.cov, ref_cov, rtol=1e-4, atol=1e-4)
    np.testing.assert_array_equal(post.cov, post.cov.T)
    assert np.linalg.eigvalsh(np.asarray(post.cov, np.float64)).min() > 0


def test_expected_posterior_cov_matches_monte_carlo():
    rng = np.random.default_rng(7)
    mean, cov, h, r, _, offset = _random_model(rng)
    draws = 40_000
    states = rng.multivariate_normal(mean, cov, size=draws)
    obs = states @ h.T + offset + rng.multivariate_normal(np.zeros(2), r, size=draws)
    belief = GaussianBelief(jnp.asarray(mean, jnp.float32), jnp.asarray(cov, jnp.float32))
    args = [jnp.asarray(x, jnp.float32) for x in (h, r)]
    update = jax.jit(jax.vmap(lambda o: kalman_update(belief, *args, o, jnp.asarray(offset,
                                                                                   jnp.float32)).mean))
    errors = states - np.asarray(update(jnp.asarray(obs, jnp.float32)), np.float64)
    empirical = errors.T @ errors / draws
    expected = np.asarray(expected_posterior_cov(belief, *args), np.float64)
    # standard error of a covariance entry: sqrt((S_ii S_jj + S_ij^2) / n)
    stderr = np.sqrt((np.outer(np.diag(expected), np.diag(expected)) + expected**2) / draws)
    assert np.all(np.abs(empirical - expected) < 5 * stderr + 1e-4)


def test_update_is_batched_like_looped_and_compiles_once():
    rng = np.random.default_rng(3)
    mean, cov, h, r, _, offset = _random_model(rng)
    belief = GaussianBelief(jnp.asarray(mean, jnp.float32), jnp.asarray(cov, jnp.float32))
    chex.clear_trace_counter()

    @jax.jit
    @chex.assert_max_traces(n=1)
    def update(o):
        return kalman_update(belief, jnp.asarray(h, jnp.float32), jnp.asarray(r, jnp.float32), o)

    obs = jnp.asarray(rng.standard_normal((5, 2)), jnp.float32)
    batched = jax.vmap(update)(obs)
    looped = [update(o) for o in obs]
    update(obs[0])
    chex.assert_trees_all_close(batched, jax.tree.map(lambda *x: jnp.stack(x), *looped),
                                rtol=1e-5, atol=1e-6)


def test_bad_input_raises():
    belief = GaussianBelief(jnp.zeros(2), jnp.eye(2))
    with pytest.raises(ValueError, match=re.escape("belief.mean, belief.cov must be [D] and [D, D], got (2,), (2, 3)")):
        kalman_update(GaussianBelief(jnp.zeros(2), jnp.ones((2, 3))), jnp.ones((1, 2)), jnp.eye(1), jnp.ones(1))
    with pytest.raises(ValueError, match="obs_matrix"):
        kalman_update(belief, jnp.ones((1, 3)), jnp.eye(1), jnp.ones(1))
    with pytest.raises(ValueError, match="obs_cov"):
        expected_posterior_cov(belief, jnp.ones((1, 2)), jnp.eye(2))
    with pytest.raises(ValueError, match="obs "):
        kalman_update(belief, jnp.ones((1, 2)), jnp.eye(1), jnp.ones(2))
    nan_mean = GaussianBelief(jnp.array([jnp.nan, 0.0]), jnp.eye(2))
    nan_cov = GaussianBelief(jnp.zeros(2), jnp.array([[1.0, jnp.nan], [jnp.nan, 1.0]]))
    h, r = jnp.ones((1, 2)), jnp.eye(1)
    for name, args in (("belief.mean", (nan_mean, h, r)), ("belief.cov", (nan_cov, h, r)),
                       ("obs_matrix", (belief, h.at[0, 0].set(jnp.inf), r)), ("obs_cov", (belief, h, r * jnp.nan))):
        with pytest.raises(ValueError, match=f"^{re.escape(name)} contains NaN or inf$"):  # the whole message
            kalman_update(*args, jnp.ones(1))
