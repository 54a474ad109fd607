"""The two terms of the action score (paper eq. 1) for every action of one belief.

The score of action ``a`` in belief ``b`` is ``k(a, b; lam) = E_b[r(s, a)] + lam * I(b, a)``.
A problem returns the two terms for *all* ``A`` actions of one belief as a
:class:`ScoreTerms`. Term builders (one per belief family, paper section "Action Score
Function"):

* expected reward: :func:`expected_reward_finite` (weighted sum over a finite belief),
  :func:`expected_reward_linear` (``mu^T A(a) + c(a)``), :func:`expected_reward_gp`
  (the posterior mean at the action's cell, scaled and shifted per action kind);
* information gain: :func:`info_gain_finite` (exact ``H(b) - E_o[H(b')]``, nats),
  :func:`info_gain_linear_gaussian` (``Tr log Sigma_b - Tr log E[Sigma_b']``, the paper's
  form, no factor 1/2), :func:`info_gain_gp` (``Sigma_b[o_x] - sigma_o``).

:func:`normalize_terms` scales both terms to [-1, 1] (paper section 3.2) and
:func:`action_scores` gives the differentiable scores. Everything is written for one
belief and is jittable; vmap it over ``B`` beliefs at the call site. Bad input raises
``ValueError`` naming the argument when the value can be inspected (outside jit); inside
jit only shapes are checked.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pajax.checks import check, check_finite, is_concrete
from pajax.types import Array

__all__ = [
    "ScoreFeatures",
    "ScoreTerms",
    "action_scores",
    "expected_reward_finite",
    "expected_reward_gp",
    "expected_reward_linear",
    "info_gain_finite",
    "info_gain_gp",
    "info_gain_linear_gaussian",
    "normalize_features",
    "normalize_terms",
]


class ScoreTerms(NamedTuple):
    """The two terms of eq. 1 for every action of one belief.

    Attributes:
      reward: [A] expected immediate reward ``E_b[r(s, a)]``.
      info: [A] information-gain term ``I(b, a)``.
      valid: [A] bool, False for actions that are not available (never selected).
    """

    reward: Array
    info: Array
    valid: Array


class ScoreFeatures(NamedTuple):
    """Per-action features of one belief, the inputs of a learnable score.

    Attributes:
      values: ``{name: [A]}``, one entry per feature (the problem's
        ``score_feature_names``).
      valid: [A] bool, as in :class:`ScoreTerms`.
    """

    values: dict
    valid: Array


# --------------------------------------------------------------------------- validation
def _check_probs(probs, name: str, axis: int = -1) -> None:
    """Raises unless the concrete ``probs`` are non-negative and sum to one on ``axis``."""
    check_finite(probs, name)
    if not is_concrete(probs):
        return
    values = np.asarray(probs, np.float64)
    ok = not np.any(values < 0) and np.allclose(values.sum(axis), 1.0, atol=1e-3)
    check(ok, name, f"must be non-negative and sum to 1 along axis {axis}")


def _check_terms(terms: ScoreTerms, name: str = "terms") -> None:
    """Shape checks always; NaN/inf at valid actions when concrete."""
    reward, info, valid = terms
    shape = jnp.shape(reward)
    check(len(shape) == 1 and shape[0] > 0, f"{name}.reward", f"must be a non-empty [A] vector, got {shape}")
    check(
        jnp.shape(info) == shape and jnp.shape(valid) == shape,
        f"{name}.reward, {name}.info and {name}.valid",
        f"must have the same shape [A], got {shape}, {jnp.shape(info)}, {jnp.shape(valid)}",
    )
    check(jnp.result_type(valid) == jnp.bool_, f"{name}.valid", f"must be boolean, got {jnp.result_type(valid)}")
    check_finite(reward, f"{name}.reward", where=valid)
    check_finite(info, f"{name}.info", where=valid)


def _check_lambda(lam, name: str, vector: bool) -> None:
    """``lam`` must be a non-empty [L] vector (or a scalar), finite and non-negative."""
    shape = jnp.shape(lam)
    if vector:
        check(len(shape) == 1 and shape[0] > 0, name, f"must be a non-empty [L] vector, got shape {shape}")
    else:
        check(len(shape) == 0, name, f"must be a scalar, got shape {shape}")
    check_finite(lam, name)
    if is_concrete(lam):
        check(not np.any(np.asarray(lam) < 0), name, "must be non-negative (the paper's Lambda is non-negative)")


# --------------------------------------------------------------------------- reward terms
def expected_reward_finite(probs: Array, reward_table: Array) -> Array:
    """``E_b[r(s, a)] = sum_s b(s) r(s, a)`` for a finite belief.

    Args:
      probs: [S] belief probabilities.
      reward_table: [S, A] reward of each state and action.

    Returns:
      [A] expected reward.
    """
    check(jnp.ndim(probs) == 1 and jnp.ndim(reward_table) == 2, "probs", "must be [S] and reward_table [S, A]")
    check(jnp.shape(reward_table)[0] == jnp.shape(probs)[0], "reward_table",
          f"has {jnp.shape(reward_table)[0]} states, probs {jnp.shape(probs)[0]}")
    _check_probs(probs, "probs")
    check_finite(reward_table, "reward_table")
    return jnp.asarray(probs) @ jnp.asarray(reward_table)


def expected_reward_linear(mean: Array, a_matrix: Array, offset: Array) -> Array:
    """``E_b[s^T A(a) + c(a)] = mu^T A(a) + c(a)``: any belief with known mean.

    Args:
      mean: [D] belief mean ``mu``.
      a_matrix: [A, D] row ``a`` is ``A(a)``.
      offset: [A] ``c(a)``.

    Returns:
      [A] expected reward.
    """
    check(jnp.ndim(mean) == 1 and jnp.ndim(a_matrix) == 2 and jnp.ndim(offset) == 1, "mean",
          "must be [D], a_matrix [A, D] and offset [A]")
    check(jnp.shape(a_matrix)[1] == jnp.shape(mean)[0], "a_matrix", f"is {jnp.shape(a_matrix)}, mean {jnp.shape(mean)}")
    check(jnp.shape(offset)[0] == jnp.shape(a_matrix)[0], "offset",
          f"is {jnp.shape(offset)}, a_matrix {jnp.shape(a_matrix)}")
    check_finite(mean, "mean")
    return jnp.asarray(a_matrix) @ jnp.asarray(mean) + offset


def expected_reward_gp(
    mean: Array, action_cells: Array, action_offset: Array, action_weight: Array | None = None
) -> Array:
    """``weight(a) * mu[cell(a)] + offset(a)``: reward linear in the field at one cell.

    The sensor task's "place" actions have weight 1 and offset -1 (``mu - 1``), its
    "observe" actions weight 0 and offset 0.

    Args:
      mean: [N] posterior mean of the field.
      action_cells: [A] int, the cell each action reads.
      action_offset: [A] additive constant per action.
      action_weight: [A] multiplier of the mean per action (default 1).

    Returns:
      [A] expected reward.
    """
    check(jnp.ndim(mean) == 1 and jnp.ndim(action_cells) == 1, "mean", "must be [N] and action_cells [A]")
    check(jnp.shape(action_offset) == jnp.shape(action_cells), "action_offset",
          f"is {jnp.shape(action_offset)}, expected [A]")
    if action_weight is not None:
        check(jnp.shape(action_weight) == jnp.shape(action_cells), "action_weight",
              f"is {jnp.shape(action_weight)}, expected [A]")
    if is_concrete(action_cells):
        cells = np.asarray(action_cells)
        inside = not cells.size or (cells.min() >= 0 and cells.max() < jnp.shape(mean)[0])
        check(inside, "action_cells", f"must lie in [0, {jnp.shape(mean)[0]})")
    at_cells = jnp.asarray(mean)[action_cells]
    if action_weight is not None:
        at_cells = action_weight * at_cells
    return at_cells + action_offset


# --------------------------------------------------------------------------- info terms
def _entropy(p: Array, axis) -> Array:
    """Shannon entropy in nats, ``-sum p log p`` with ``0 log 0 = 0``."""
    return -jnp.sum(jax.scipy.special.xlogy(p, p), axis=axis)


def info_gain_finite(probs: Array, obs_model: Array) -> Array:
    """Exact expected entropy reduction ``H(b) - E_o[H(b' | o)]`` (nats) per action.

    Enumerates the observations: with joint ``p(s, o | a) = b(s) Z(o | s, a)`` this is
    ``H(b) - H(S, O) + H(O)``, the mutual information of state and observation.

    Args:
      probs: [S] belief probabilities.
      obs_model: [A, S, O] ``Z(o | s, a)``; each ``[a, s, :]`` sums to 1.

    Returns:
      [A] information gain, >= 0.
    """
    check(jnp.ndim(probs) == 1 and jnp.ndim(obs_model) == 3, "probs", "must be [S] and obs_model [A, S, O]")
    check(jnp.shape(obs_model)[1] == jnp.shape(probs)[0], "obs_model",
          f"is {jnp.shape(obs_model)}, probs {jnp.shape(probs)}")
    _check_probs(probs, "probs")
    _check_probs(obs_model, "obs_model")
    joint = probs[None, :, None] * obs_model  # [A, S, O]
    obs_marginal = jnp.sum(joint, axis=1)  # [A, O]
    return _entropy(probs, 0) - _entropy(joint, (1, 2)) + _entropy(obs_marginal, 1)


def _logdet_pd(matrix: Array) -> Array:
    """log|X| of symmetric positive-definite ``[..., M, M]`` via Cholesky."""
    chol = jnp.linalg.cholesky(matrix)
    return 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)


def info_gain_linear_gaussian(cov: Array, obs_matrix: Array, obs_cov: Array) -> Array:
    """``Tr log Sigma_b - Tr log E[Sigma_b']`` for ``o = H_a s + d_a + N(0, R_a)``.

    For a linear-Gaussian model ``E[Sigma_b'] = Sigma - Sigma H^T S^-1 H Sigma`` with
    ``S = H Sigma H^T + R`` (it does not depend on ``o``), and by the matrix determinant
    lemma the difference of log-determinants equals ``log|S| - log|R|``: two ``[M, M]``
    Cholesky factorisations per action instead of a ``[D, D]`` one, and no cancellation.
    This is the paper's form (twice the Gaussian entropy reduction).

    Args:
      cov: [D, D] belief covariance ``Sigma_b`` (positive definite).
      obs_matrix: [A, M, D] ``H_a``.
      obs_cov: [A, M, M] observation noise covariance ``R_a`` (positive definite).

    Returns:
      [A] information gain, >= 0.
    """
    check(jnp.ndim(cov) == 2 and jnp.ndim(obs_matrix) == 3 and jnp.ndim(obs_cov) == 3, "cov",
          "must be [D, D], obs_matrix [A, M, D] and obs_cov [A, M, M]")
    num_actions, obs_dim, state_dim = jnp.shape(obs_matrix)
    check(jnp.shape(cov) == (state_dim, state_dim), "cov", f"is {jnp.shape(cov)}, obs_matrix {jnp.shape(obs_matrix)}")
    check(jnp.shape(obs_cov) == (num_actions, obs_dim, obs_dim), "obs_cov",
          f"is {jnp.shape(obs_cov)}, expected [A, M, M]")
    check_finite(cov, "cov")
    check_finite(obs_cov, "obs_cov")
    innovation_cov = jnp.einsum("amd,de,ane->amn", obs_matrix, cov, obs_matrix) + obs_cov
    return _logdet_pd(innovation_cov) - _logdet_pd(obs_cov)


def info_gain_gp(var_at_action: Array, noise_std) -> Array:
    """``Sigma_b[o_x] - sigma_o``: the paper's GP information term.

    Args:
      var_at_action: [A] posterior (latent) variance at the cell each action observes.
      noise_std: [] or [A] observation noise standard deviation ``sigma_o``.

    Returns:
      [A] information term.
    """
    check(jnp.ndim(var_at_action) == 1, "var_at_action", f"must be [A], got {jnp.shape(var_at_action)}")
    check(jnp.ndim(noise_std) == 0 or jnp.shape(noise_std) == jnp.shape(var_at_action), "noise_std",
          f"must be [] or [A], got {jnp.shape(noise_std)}")
    check_finite(noise_std, "noise_std")
    return var_at_action - noise_std


# --------------------------------------------------------------------------- scores
def _min_max_scale(x: Array, valid: Array) -> Array:
    """``x`` scaled affinely so its valid entries span [-1, 1]; constant -> 0, invalid -> 0."""
    low = jnp.min(jnp.where(valid, x, jnp.inf))
    high = jnp.max(jnp.where(valid, x, -jnp.inf))
    spread = high - low
    varies = spread > 0
    safe_low = jnp.where(varies, low, 0.0)
    safe_spread = jnp.where(varies, spread, 1.0)
    scaled = 2.0 * (x - safe_low) / safe_spread - 1.0
    return jnp.where(valid & varies, scaled, 0.0)


def normalize_terms(terms: ScoreTerms) -> ScoreTerms:
    """Both terms min-max scaled to [-1, 1] over the valid actions (paper section 3.2).

    A term that is constant over the valid actions becomes 0 (no NaN); invalid entries
    become 0. Differentiable almost everywhere.

    Args:
      terms: the raw terms, [A] each.

    Returns:
      The scaled terms (same ``valid``).
    """
    _check_terms(terms)
    reward, info, valid = terms
    return ScoreTerms(_min_max_scale(reward, valid), _min_max_scale(info, valid), valid)


def normalize_features(values: Array, valid: Array) -> Array:
    """Each row of ``values`` [F, A] min-max scaled to [-1, 1] over the valid actions
    (as :func:`normalize_terms` does per term); invalid entries 0."""
    return jax.vmap(_min_max_scale, in_axes=(0, None))(values, valid)


def action_scores(terms: ScoreTerms, lam) -> Array:
    """``k(a, b; lam) = reward + lam * info`` for every action; masked actions ``-inf``.

    Args:
      terms: [A] terms.
      lam: [] weight of the information term, >= 0.

    Returns:
      [A] scores.
    """
    _check_terms(terms)
    _check_lambda(lam, "lam", vector=False)
    return jnp.where(terms.valid, terms.reward + lam * terms.info, -jnp.inf)
