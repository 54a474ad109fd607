"""Gradient estimators of the expected episode return J(theta) = E[R | theta] (NumPy, host).

* :func:`reinforce`: the score-function estimator over the selection log-probabilities the
  searches recorded, ``g = mean_i (R_i - b_i) grad log p_i`` with the leave-one-out
  baseline ``b_i = mean_{j != i} R_j`` (or per step t, the return from t on against the
  grad log p of step t's draws); unbiased: ``b_i`` does not depend on episode i;
  it equals the batch-mean baseline times ``B / (B - 1)``, the correction without which
  the batch mean biases the estimate by the factor ``(B - 1) / B``.
* :func:`evolution_strategies`: antithetic Gaussian perturbations, ``g = mean_j
  (R(theta + sigma eps_j) - R(theta - sigma eps_j)) eps_j / (2 sigma)``, an unbiased
  estimate of the gradient of the smoothed objective ``E_eps J(theta + sigma eps)``;
  the two sides of a pair run the same seeds (common random numbers).

Both return an :class:`Estimate` whose ``se`` is the per-coordinate standard error of the
mean of the per-episode (per-pair) terms.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pajax.checks import check, check_positive_float

__all__ = ["Estimate", "evolution_strategies", "mean_se", "reinforce"]


class Estimate(NamedTuple):
    """One gradient estimate.

    Attributes:
        grad: [D] the estimate of dJ/dtheta (an ascent direction).
        se: [D] its standard error per coordinate.
        mean_return, se_return: the mean and standard error of the episode returns used.
        episodes: how many episodes it used.
    """

    grad: np.ndarray
    se: np.ndarray
    mean_return: float
    se_return: float
    episodes: int


def mean_se(terms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error over the leading axis: [n, ...] -> ([...], [...])."""
    return terms.mean(axis=0), terms.std(axis=0, ddof=1) / np.sqrt(terms.shape[0])


def _returns_se(returns: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of all the returns, as floats."""
    mean, se = mean_se(returns.reshape(-1))
    return float(mean), float(se)


def reinforce(returns, score_grads) -> Estimate:
    """The score-function estimate with the leave-one-out baseline.

    ``g = mean_i sum_t (G_it - b_it) g_it`` with ``b_it = mean_{j != i} G_jt``: per step t
    the return from t on (``G_it``, 0 past an episode's end) and the grad log p of step t's
    draws (``g_it``). A draw at step t cannot change the rewards before t, so this
    "reward-to-go" form is unbiased; T = 1 with the whole return and every draw is the
    plain estimator.

    Args:
        returns: [B, T] returns-to-go, or [B] whole returns (B >= 2).
        score_grads: [B, T, D] per-step ``sum grad_theta log p``, or [B, D].
    """
    returns = np.asarray(returns, np.float64)
    grads = np.asarray(score_grads, np.float64)
    if returns.ndim == 1:
        returns, grads = returns[:, None], grads[:, None]
    check(returns.ndim == 2 and returns.shape[0] >= 2, "returns",
          f"must be [B] or [B, T] with B >= 2, got {returns.shape}")
    check(grads.ndim == 3 and grads.shape[:2] == returns.shape, "score_grads",
          f"must be [{', '.join(map(str, returns.shape))}, D], got {grads.shape}")
    check(bool(np.all(np.isfinite(returns))) and bool(np.all(np.isfinite(grads))), "returns",
          "and score_grads must be finite")
    count = returns.shape[0]
    baseline = (returns.sum(axis=0) - returns) / (count - 1)
    grad, se = mean_se(((returns - baseline)[:, :, None] * grads).sum(axis=1))
    return Estimate(grad, se, *_returns_se(returns[:, 0]), count)


def evolution_strategies(returns_plus, returns_minus, noise, sigma: float) -> Estimate:
    """The antithetic ES estimate.

    Args:
        returns_plus, returns_minus: [P, m] returns at ``theta +- sigma noise[j]`` (P >= 2
            pairs, m episodes each, the same seeds on both sides).
        noise: [P, D] the standard normal directions.
        sigma: the perturbation scale (> 0).
    """
    plus = np.asarray(returns_plus, np.float64)
    minus = np.asarray(returns_minus, np.float64)
    noise = np.asarray(noise, np.float64)
    sigma = check_positive_float(sigma, "sigma")
    check(plus.ndim == 2 and plus.shape[0] >= 2 and plus.shape == minus.shape, "returns_plus",
          f"and returns_minus must be [P, m] with P >= 2, got {plus.shape} and {minus.shape}")
    check(noise.ndim == 2 and noise.shape[0] == plus.shape[0], "noise",
          f"must be [{plus.shape[0]}, D], got {noise.shape}")
    check(bool(np.all(np.isfinite(plus))) and bool(np.all(np.isfinite(minus))), "returns_plus",
          "and returns_minus must be finite")
    diff = plus.mean(axis=1) - minus.mean(axis=1)
    grad, se = mean_se(diff[:, None] * noise / (2.0 * sigma))
    return Estimate(grad, se, *_returns_se(np.concatenate([plus, minus])), plus.size + minus.size)
