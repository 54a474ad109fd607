"""Gaussian belief with a Kalman update for linear-Gaussian observations.

The observation model of action ``a`` is ``o = H s + d + N(0, R)`` where ``H`` [M, D],
``d`` [M] and ``R`` [M, M] may all depend on the action. The posterior covariance does not
depend on the observation value, so the expected posterior covariance of an action (the
paper's ``E[Sigma_b']``) is the posterior covariance itself.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax.scipy.linalg import cho_factor, cho_solve

from pajax.checks import check, check_finite
from pajax.types import Array

__all__ = ["GaussianBelief", "expected_posterior_cov", "kalman_update"]


class GaussianBelief(NamedTuple):
    """A Gaussian belief ``N(mean, cov)``.

    Attributes:
      mean: [D] mean.
      cov: [D, D] covariance, symmetric positive semi-definite.
    """

    mean: Array
    cov: Array


def _check_model(belief: GaussianBelief, obs_matrix, obs_cov) -> None:
    """Shape checks always; NaN checks when the values are concrete."""
    mean, cov = belief
    check(jnp.ndim(mean) == 1 and jnp.shape(cov) == (jnp.shape(mean)[0],) * 2, "belief.mean, belief.cov",
          f"must be [D] and [D, D], got {jnp.shape(mean)}, {jnp.shape(cov)}")
    check(jnp.ndim(obs_matrix) == 2 and jnp.shape(obs_matrix)[1] == jnp.shape(mean)[0], "obs_matrix",
          f"must be [M, D], got {jnp.shape(obs_matrix)}")
    obs_dim = jnp.shape(obs_matrix)[0]
    check(jnp.shape(obs_cov) == (obs_dim, obs_dim), "obs_cov",
          f"must be [M, M] = {(obs_dim, obs_dim)}, got {jnp.shape(obs_cov)}")
    for name, value in (("belief.mean", mean), ("belief.cov", cov), ("obs_matrix", obs_matrix),
                        ("obs_cov", obs_cov)):
        check_finite(value, name)


def _gain_and_cov(cov: Array, obs_matrix: Array, obs_cov: Array) -> tuple[Array, Array]:
    """Kalman gain [D, M] and the Joseph-form posterior covariance [D, D]."""
    cross = cov @ obs_matrix.T  # [D, M]
    innovation_cov = obs_matrix @ cross + obs_cov  # [M, M]
    innovation_cov = 0.5 * (innovation_cov + innovation_cov.T)
    gain = cho_solve(cho_factor(innovation_cov, lower=True), cross.T).T  # [D, M]
    keep = jnp.eye(cov.shape[0], dtype=cov.dtype) - gain @ obs_matrix
    post = keep @ cov @ keep.T + gain @ obs_cov @ gain.T
    return gain, 0.5 * (post + post.T)


def kalman_update(
    belief: GaussianBelief, obs_matrix: Array, obs_cov: Array, obs: Array, obs_offset=None
) -> GaussianBelief:
    """Conditions ``belief`` on ``obs = H s + d + N(0, R)`` (Joseph form, stays PSD).

    Args:
      belief: prior, [D] and [D, D].
      obs_matrix: [M, D] ``H``.
      obs_cov: [M, M] ``R``, positive definite.
      obs: [M] observed value.
      obs_offset: [M] ``d`` (default 0).

    Returns:
      The posterior belief.
    """
    _check_model(belief, obs_matrix, obs_cov)
    check(jnp.shape(obs) == (jnp.shape(obs_matrix)[0],), "obs", f"must be [M], got {jnp.shape(obs)}")
    if obs_offset is not None:
        check(jnp.shape(obs_offset) == jnp.shape(obs), "obs_offset", f"must be [M], got {jnp.shape(obs_offset)}")
    check_finite(obs, "obs")
    mean, cov = belief
    gain, post_cov = _gain_and_cov(cov, obs_matrix, obs_cov)
    predicted = obs_matrix @ mean if obs_offset is None else obs_matrix @ mean + obs_offset
    return GaussianBelief(mean + gain @ (obs - predicted), post_cov)


def expected_posterior_cov(belief: GaussianBelief, obs_matrix: Array, obs_cov: Array) -> Array:
    """``E_o[Sigma_b']`` of observing with ``(H, R)``; exact, independent of ``o``.

    Args:
      belief: prior, [D] and [D, D].
      obs_matrix: [M, D] ``H``.
      obs_cov: [M, M] ``R``.

    Returns:
      [D, D] expected posterior covariance.
    """
    _check_model(belief, obs_matrix, obs_cov)
    return _gain_and_cov(belief.cov, obs_matrix, obs_cov)[1]
