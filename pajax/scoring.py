"""Action scores (paper eq. 1) and SelectActions (paper Algorithm 2).

The score of action ``a`` in belief ``b`` is ``k(a, b; lam) = E_b[r(s, a)] + lam * I(b, a)``.
A problem returns the two terms for *all* ``A`` actions of one belief as a
:class:`ScoreTerms`; the functions here turn them into scores and selections. Everything is
written for one belief and is jittable; vmap it over ``B`` beliefs at the call site.

Term builders (one per belief family, paper section "Action Score Function"):

* expected reward: :func:`expected_reward_finite` (weighted sum over a finite belief),
  :func:`expected_reward_linear` (``mu^T A(a) + c(a)``), :func:`expected_reward_gp`
  (the posterior mean at the action's cell, scaled and shifted per action kind);
* information gain: :func:`info_gain_finite` (exact ``H(b) - E_o[H(b')]``, nats),
  :func:`info_gain_linear_gaussian` (``Tr log Sigma_b - Tr log E[Sigma_b']``, the paper's
  form, no factor 1/2), :func:`info_gain_gp` (``Sigma_b[o_x] - sigma_o``).

Selection (ties always go to the lowest action index; masked actions never win):

* :func:`select_subset`: the subset method, one distinct action per ``lam`` in order, with
  the chosen action removed before the next ``lam``. Exact (identical to the plain loop)
  but pruned, see the function's docstring.
* :func:`select_priority` / :func:`priority_order`: the prioritisation method (one
  ``lam``), the next ``k`` actions lazily or the whole order at once.
* :func:`soft_select`: a differentiable relaxation of :func:`select_subset`.

Missing picks (fewer valid actions than requested) are :data:`NO_ACTION` (``-1``). Bad input
raises ``ValueError`` naming the argument when the value can be inspected (outside jit);
inside jit only shapes are checked.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from pajax.types import Array

__all__ = [
    "NO_ACTION",
    "ScoreTerms",
    "action_scores",
    "expected_reward_finite",
    "expected_reward_gp",
    "expected_reward_linear",
    "info_gain_finite",
    "info_gain_gp",
    "info_gain_linear_gaussian",
    "normalize_terms",
    "priority_order",
    "select_priority",
    "select_subset",
    "select_subset_exact",
    "soft_select",
]

NO_ACTION = -1  # sentinel for "no valid action left"
_BIG_INDEX = np.iinfo(np.int32).max
_SLACK = 1e-5  # relative float slack of the pruning test (float32 eps is 1.2e-7)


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


# --------------------------------------------------------------------------- validation
def _is_concrete(*xs) -> bool:
    """True when none of ``xs`` is a tracer, i.e. values can be checked eagerly."""
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


def _check_finite(x, name: str, where=None) -> None:
    """Raises if the concrete ``x`` (optionally only at ``where``) has NaN or inf."""
    if not _is_concrete(x, where):
        return
    values = np.asarray(x)
    if where is not None:
        values = values[np.asarray(where, bool)]
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{name} contains NaN or inf")


def _check_probs(probs, name: str, axis: int = -1) -> None:
    """Raises unless the concrete ``probs`` are non-negative and sum to one on ``axis``."""
    _check_finite(probs, name)
    if not _is_concrete(probs):
        return
    values = np.asarray(probs, np.float64)
    if np.any(values < 0) or not np.allclose(values.sum(axis), 1.0, atol=1e-3):
        raise ValueError(f"{name} must be non-negative and sum to 1 along axis {axis}")


def _check_terms(terms: ScoreTerms, name: str = "terms") -> None:
    """Shape checks always; NaN/inf at valid actions when concrete."""
    reward, info, valid = terms
    if jnp.ndim(reward) != 1 or jnp.shape(reward)[0] == 0:
        raise ValueError(f"{name}.reward must be a non-empty [A] vector, got {jnp.shape(reward)}")
    if jnp.shape(info) != jnp.shape(reward) or jnp.shape(valid) != jnp.shape(reward):
        raise ValueError(
            f"{name}: reward, info and valid must have the same shape [A], got "
            f"{jnp.shape(reward)}, {jnp.shape(info)}, {jnp.shape(valid)}"
        )
    if jnp.result_type(valid) != jnp.bool_:
        raise ValueError(f"{name}.valid must be boolean, got {jnp.result_type(valid)}")
    _check_finite(reward, f"{name}.reward", where=valid)
    _check_finite(info, f"{name}.info", where=valid)


def _check_some_valid(terms: ScoreTerms, name: str = "terms") -> None:
    """Raises if every action is masked (only detectable outside jit)."""
    if _is_concrete(terms.valid) and not np.any(np.asarray(terms.valid)):
        raise ValueError(f"{name}.valid: every action is masked")


def _check_lambda(lam, name: str, vector: bool) -> None:
    """``lam`` must be a non-empty [L] vector (or a scalar), finite and non-negative."""
    if vector and (jnp.ndim(lam) != 1 or jnp.shape(lam)[0] == 0):
        raise ValueError(f"{name} must be a non-empty [L] vector, got shape {jnp.shape(lam)}")
    if not vector and jnp.ndim(lam) != 0:
        raise ValueError(f"{name} must be a scalar, got shape {jnp.shape(lam)}")
    _check_finite(lam, name)
    if _is_concrete(lam) and np.any(np.asarray(lam) < 0):
        raise ValueError(f"{name} must be non-negative (the paper's Lambda is non-negative)")


def _check_count(k, name: str) -> None:
    if not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"{name} must be a positive Python int, got {k!r}")


# --------------------------------------------------------------------------- reward terms
def expected_reward_finite(probs: Array, reward_table: Array) -> Array:
    """``E_b[r(s, a)] = sum_s b(s) r(s, a)`` for a finite belief.

    Args:
      probs: [S] belief probabilities.
      reward_table: [S, A] reward of each state and action.

    Returns:
      [A] expected reward.
    """
    if jnp.ndim(probs) != 1 or jnp.ndim(reward_table) != 2:
        raise ValueError("probs must be [S] and reward_table [S, A]")
    if jnp.shape(reward_table)[0] != jnp.shape(probs)[0]:
        raise ValueError(
            f"reward_table has {jnp.shape(reward_table)[0]} states, probs {jnp.shape(probs)[0]}"
        )
    _check_probs(probs, "probs")
    _check_finite(reward_table, "reward_table")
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
    if jnp.ndim(mean) != 1 or jnp.ndim(a_matrix) != 2 or jnp.ndim(offset) != 1:
        raise ValueError("mean must be [D], a_matrix [A, D] and offset [A]")
    if jnp.shape(a_matrix)[1] != jnp.shape(mean)[0]:
        raise ValueError(f"a_matrix is {jnp.shape(a_matrix)}, mean {jnp.shape(mean)}")
    if jnp.shape(offset)[0] != jnp.shape(a_matrix)[0]:
        raise ValueError(f"offset is {jnp.shape(offset)}, a_matrix {jnp.shape(a_matrix)}")
    _check_finite(mean, "mean")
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
    if jnp.ndim(mean) != 1 or jnp.ndim(action_cells) != 1:
        raise ValueError("mean must be [N] and action_cells [A]")
    if jnp.shape(action_offset) != jnp.shape(action_cells):
        raise ValueError(f"action_offset is {jnp.shape(action_offset)}, expected [A]")
    if action_weight is not None and jnp.shape(action_weight) != jnp.shape(action_cells):
        raise ValueError(f"action_weight is {jnp.shape(action_weight)}, expected [A]")
    if _is_concrete(action_cells):
        cells = np.asarray(action_cells)
        if cells.size and (cells.min() < 0 or cells.max() >= jnp.shape(mean)[0]):
            raise ValueError(f"action_cells must lie in [0, {jnp.shape(mean)[0]})")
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
    if jnp.ndim(probs) != 1 or jnp.ndim(obs_model) != 3:
        raise ValueError("probs must be [S] and obs_model [A, S, O]")
    if jnp.shape(obs_model)[1] != jnp.shape(probs)[0]:
        raise ValueError(f"obs_model is {jnp.shape(obs_model)}, probs {jnp.shape(probs)}")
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
    if jnp.ndim(cov) != 2 or jnp.ndim(obs_matrix) != 3 or jnp.ndim(obs_cov) != 3:
        raise ValueError("cov must be [D, D], obs_matrix [A, M, D] and obs_cov [A, M, M]")
    num_actions, obs_dim, state_dim = jnp.shape(obs_matrix)
    if jnp.shape(cov) != (state_dim, state_dim):
        raise ValueError(f"cov is {jnp.shape(cov)}, obs_matrix {jnp.shape(obs_matrix)}")
    if jnp.shape(obs_cov) != (num_actions, obs_dim, obs_dim):
        raise ValueError(f"obs_cov is {jnp.shape(obs_cov)}, expected [A, M, M]")
    _check_finite(cov, "cov")
    _check_finite(obs_cov, "obs_cov")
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
    if jnp.ndim(var_at_action) != 1:
        raise ValueError(f"var_at_action must be [A], got {jnp.shape(var_at_action)}")
    if jnp.ndim(noise_std) not in (0, 1) or (
        jnp.ndim(noise_std) == 1 and jnp.shape(noise_std) != jnp.shape(var_at_action)
    ):
        raise ValueError(f"noise_std must be [] or [A], got {jnp.shape(noise_std)}")
    _check_finite(noise_std, "noise_std")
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


def _score_matrix(reward: Array, info: Array, valid: Array, lambdas: Array) -> Array:
    """[L, M] scores ``reward + lam_j * info`` (masked -> -inf), the one formula used."""
    return jnp.where(valid[None, :], reward[None, :] + lambdas[:, None] * info[None, :], -jnp.inf)


# --------------------------------------------------------------------------- selection
def _greedy_subset(
    reward: Array, info: Array, valid: Array, index: Array, lambdas: Array, unroll: int = 1
) -> tuple[Array, Array]:
    """Algorithm 2 (subset method) over M actions with original ids ``index`` [M].

    Each step is a fused max and a min-index reduction (cheaper than ``argmax`` on CPU);
    ties go to the smallest original id. Returns picks [L] int32 (``NO_ACTION`` when
    exhausted) and the winning scores [L] (``-inf`` when exhausted).
    """
    scores = _score_matrix(reward, info, valid, lambdas)

    def step(removed, row):
        row = jnp.where(removed, -jnp.inf, row)
        best = jnp.max(row)
        found = best > -jnp.inf
        pick = jnp.min(jnp.where(found & (row == best), index, _BIG_INDEX))
        return removed | (index == pick), (jnp.where(found, pick, NO_ACTION), best)

    _, (picks, best) = lax.scan(step, jnp.zeros(index.shape, bool), scores, unroll=unroll)
    return picks.astype(jnp.int32), best


def select_subset_exact(terms: ScoreTerms, lambdas: Array) -> Array:
    """Algorithm 2 by the plain loop over all ``A`` actions (no pruning). ~L passes over A.

    Args:
      terms: [A] terms.
      lambdas: [L] non-negative weights, in order.

    Returns:
      [L] int32 distinct actions (``NO_ACTION`` once the valid actions run out).
    """
    _check_terms(terms)
    _check_lambda(lambdas, "lambdas", vector=True)
    _check_some_valid(terms)
    reward, info, valid = terms
    index = jnp.arange(reward.shape[0], dtype=jnp.int32)
    return _greedy_subset(reward, info, valid, index, jnp.asarray(lambdas, reward.dtype))[0]


def _valid_range(x: Array, valid: Array) -> tuple[Array, Array]:
    """(min, max) of ``x`` over ``valid``; (0, 1) when nothing is valid."""
    low = jnp.min(jnp.where(valid, x, jnp.inf))
    high = jnp.max(jnp.where(valid, x, -jnp.inf))
    some = high >= low
    return jnp.where(some, low, 0.0), jnp.where(some, high, 1.0)


def _envelope_lines(
    lambdas: Array, thresholds: Array, low: Array, high: Array, num_chords: int
) -> tuple[Array, Array]:
    """Lines whose max bounds ``h(x) = max_j (lam_j x - t_j)`` from above for every ``x``.

    ``h`` is convex. On each of ``num_chords`` intervals between knots spread over
    ``[low, high]`` a line with the chord's slope is lifted to lie on or above ``h`` at both
    knots, hence above ``h`` on the interval; beyond the outer knots ``h`` grows with slope
    at most ``max lam`` (right) and decreases with slope at least ``min lam`` (left), which
    two more lines cover. Returns slopes and intercepts, [num_chords + 2] each.
    """
    width = jnp.where(high > low, high - low, 1.0)
    knots = low + width * jnp.linspace(0.0, 1.0, num_chords + 1, dtype=lambdas.dtype)
    envelope = jnp.max(lambdas[None, :] * knots[:, None] - thresholds[None, :], axis=1)
    lam_low, lam_high = jnp.min(lambdas), jnp.max(lambdas)
    chord = (envelope[1:] - envelope[:-1]) / (knots[1:] - knots[:-1])
    slopes = jnp.clip(chord, lam_low, lam_high)
    intercepts = jnp.maximum(envelope[:-1] - slopes * knots[:-1], envelope[1:] - slopes * knots[1:])
    end_slopes = jnp.stack([lam_low, lam_high])
    end_intercepts = jnp.stack(
        [envelope[0] - lam_low * knots[0], envelope[-1] - lam_high * knots[-1]]
    )
    return jnp.concatenate([slopes, end_slopes]), jnp.concatenate([intercepts, end_intercepts])


def _max_of_lines(x: Array, slopes: Array, intercepts: Array) -> Array:
    """[A] ``max_g (slopes[g] * x + intercepts[g])``, unrolled so XLA fuses one pass."""
    out = slopes[0] * x + intercepts[0]
    for g in range(1, slopes.shape[0]):
        out = jnp.maximum(out, slopes[g] * x + intercepts[g])
    return out


def _candidate_pool(
    terms: ScoreTerms, lambdas: Array, pool_size: int, stride: int, num_chords: int
) -> Array:
    """[pool_size] ids of the actions most likely to be picked (a heuristic, not a bound).

    Approximates each ``lam_j``'s best score on every ``stride``-th action, ranks all
    actions by the envelope bound on ``max_j (score_j(a) - best_j)`` and keeps the top
    ``pool_size`` (``lax.top_k``, a partial sort).
    """
    reward, info, valid = terms
    sub_valid = valid[::stride]
    sub_best = jnp.max(_score_matrix(reward[::stride], info[::stride], sub_valid, lambdas), 1)
    sub_best = jnp.where(jnp.isfinite(sub_best), sub_best, 0.0)
    low, high = _valid_range(info[::stride], sub_valid)
    slopes, intercepts = _envelope_lines(lambdas, sub_best, low, high, num_chords)
    proxy = jnp.where(valid, reward + _max_of_lines(info, slopes, intercepts), -jnp.inf)
    return lax.top_k(proxy, pool_size)[1]


def _envelope_violation(
    terms: ScoreTerms, outside: Array, lambdas: Array, best: Array, low, high, num_chords: int
) -> Array:
    """[] bool: some valid action outside the pool may reach a pick's score (cheap test).

    Sound: False guarantees ``score_j(a) < best_j`` for every ``j`` and every valid ``a``
    outside the pool (an envelope upper bound with a relative float slack).
    """
    reward, info, valid = terms
    finite = jnp.isfinite(best)
    thresholds = jnp.where(finite, best, 0.0)
    slopes, intercepts = _envelope_lines(lambdas, thresholds, low, high, num_chords)
    lam_abs = jnp.max(jnp.abs(lambdas))
    scale = jnp.max(jnp.abs(intercepts)) + jnp.max(jnp.abs(thresholds))
    margin = reward + _max_of_lines(info, slopes, intercepts)
    slack = _SLACK * (jnp.abs(reward) + lam_abs * jnp.abs(info) + scale)
    candidates = valid & outside
    return jnp.any(candidates & ((margin >= -slack) | ~jnp.all(finite)))


def _exact_violation(
    terms: ScoreTerms, outside: Array, lambdas: Array, picks: Array, best: Array
) -> Array:
    """[] bool: some action outside the pool beats a pick (same score, lower id counts)."""
    reward, info, valid = terms
    scores = _score_matrix(reward, info, valid, lambdas)  # [L, A]
    index = jnp.arange(reward.shape[0], dtype=jnp.int32)
    beats = (scores > best[:, None]) | (
        (scores == best[:, None]) & (index[None, :] < picks[:, None]) & valid[None, :]
    )
    return jnp.any(beats & outside[None, :])


def _run_if(flag: Array, fn, default):
    """``fn()`` if ``flag`` else ``default``, as a 0-or-1-trip ``while_loop``.

    Unlike ``lax.cond`` (which ``vmap`` turns into computing both branches), a batched
    ``while_loop`` runs the body only when some batch member needs it.
    """
    _, out = lax.while_loop(lambda c: c[0], lambda c: (jnp.zeros((), bool), fn()), (flag, default))
    return out


def select_subset(
    terms: ScoreTerms,
    lambdas: Array,
    *,
    pool_size: int = 128,
    num_chords: int = 8,
    stride: int = 32,
) -> Array:
    """SelectActions, subset method (Algorithm 2): for each ``lam_j`` in order, the best
    remaining action, removed once chosen.

    Output is identical to the plain loop (:func:`select_subset_exact`), ties going to the
    lowest index, but computed by pruning:

    1. a candidate pool: the ``pool_size`` actions ranked highest by a cheap proxy (one
       fused pass and a ``lax.top_k``);
    2. the exact loop on the pool, giving picks ``p_j`` with scores ``t_j``;
    3. a proof that no action outside the pool beats any ``p_j`` for its ``lam_j``, which
       makes the pool's answer the global one (induction over ``j``). A cheap sound test
       (``max_j (score_j(a) - t_j) < 0`` bounded by a few lines of the convex envelope)
       settles it in one fused pass; when it cannot (ties with outside actions, near
       ties, or a poor pool) the exact ``[L, A]`` comparison decides, and if an outside
       action really wins the full loop runs. Both are 0-or-1-trip ``while_loop``s, so
       under ``vmap`` they cost only when some batch member needs them.

    Args:
      terms: [A] terms (e.g. from :func:`normalize_terms`).
      lambdas: [L] non-negative weights, in order; ``L = 1`` gives the single best action.
      pool_size: static candidate-pool size (the fast path handles up to this many
        relevant actions). When ``A <= pool_size`` the plain loop is used.
      num_chords: static number of envelope pieces of the cheap test.
      stride: static subsampling step of the proxy's per-``lam`` best score.

    Returns:
      [L] int32 distinct valid actions; ``NO_ACTION`` (-1) for the picks after the valid
      actions run out. Every action masked raises ``ValueError`` outside jit.
    """
    _check_terms(terms)
    _check_lambda(lambdas, "lambdas", vector=True)
    _check_some_valid(terms)
    for name, value in (("pool_size", pool_size), ("num_chords", num_chords), ("stride", stride)):
        _check_count(value, name)
    reward, info, valid = terms
    num_actions = reward.shape[0]
    lambdas = jnp.asarray(lambdas, reward.dtype)
    index = jnp.arange(num_actions, dtype=jnp.int32)
    if num_actions <= pool_size:
        return _greedy_subset(reward, info, valid, index, lambdas)[0]

    pool = _candidate_pool(terms, lambdas, pool_size, stride, num_chords)
    pool_valid = valid[pool]
    picks, best = _greedy_subset(reward[pool], info[pool], pool_valid, pool, lambdas, unroll=4)
    outside = jnp.ones(num_actions, bool).at[pool].set(False)
    sub_low, sub_high = _valid_range(info[::stride], valid[::stride])
    pool_low, pool_high = _valid_range(info[pool], pool_valid)
    low, high = jnp.minimum(sub_low, pool_low), jnp.maximum(sub_high, pool_high)
    maybe = _envelope_violation(terms, outside, lambdas, best, low, high, num_chords)
    wrong = _run_if(
        maybe, lambda: _exact_violation(terms, outside, lambdas, picks, best), jnp.zeros((), bool)
    )
    return _run_if(wrong, lambda: _greedy_subset(reward, info, valid, index, lambdas)[0], picks)


def select_priority(terms: ScoreTerms, lam, k: int, exclude: Array | None = None) -> Array:
    """The prioritisation method, lazily: the ``k`` best actions not yet taken, in order.

    Call it again with the actions already added in ``exclude`` to get the next ``k``
    (the concatenation equals :func:`priority_order`). One ``lax.top_k`` (a partial sort,
    ~O(A) for small ``k``), so much cheaper than the full order.

    Args:
      terms: [A] terms.
      lam: [] non-negative weight.
      k: static number of actions to return.
      exclude: [A] bool, actions to skip (already added), or None.

    Returns:
      [k] int32 actions by decreasing score (ties: lower index first), ``NO_ACTION`` after
      the available actions run out.
    """
    _check_terms(terms)
    _check_lambda(lam, "lam", vector=False)
    _check_count(k, "k")
    if exclude is not None and jnp.shape(exclude) != jnp.shape(terms.valid):
        raise ValueError(f"exclude must be [A] like terms.valid, got {jnp.shape(exclude)}")
    available = terms.valid if exclude is None else terms.valid & ~exclude
    if _is_concrete(available) and not np.any(np.asarray(available)):
        raise ValueError("terms.valid (minus exclude): every action is masked")
    scores = jnp.where(available, terms.reward + lam * terms.info, -jnp.inf)
    take = min(k, scores.shape[0])
    values, order = lax.top_k(scores, take)
    order = jnp.where(values > -jnp.inf, order, NO_ACTION).astype(jnp.int32)
    return jnp.pad(order, (0, k - take), constant_values=NO_ACTION)


def priority_order(terms: ScoreTerms, lam) -> Array:
    """The prioritisation method's full order of actions (Algorithm 2, ``|Lambda| = 1``).

    A stable sort of all ``A`` scores: O(A log A), ~ms for 20k actions on CPU. Prefer
    :func:`select_priority` in the search.

    Args:
      terms: [A] terms.
      lam: [] non-negative weight.

    Returns:
      [A] int32 actions by decreasing score (ties: lower index first); the masked actions'
      slots at the end are ``NO_ACTION``.
    """
    _check_terms(terms)
    _check_lambda(lam, "lam", vector=False)
    _check_some_valid(terms)
    scores = jnp.where(terms.valid, terms.reward + lam * terms.info, -jnp.inf)
    order = jnp.argsort(-scores, stable=True).astype(jnp.int32)
    return jnp.where(terms.valid[order], order, NO_ACTION)


def soft_select(terms: ScoreTerms, lambdas: Array, temperature) -> Array:
    """Differentiable relaxation of :func:`select_subset`: [L, A] selection probabilities.

    Row ``j`` is ``softmax(score_j / temperature + log keep_j)`` over the valid actions,
    where ``keep_0 = 1`` and ``keep_{j+1} = keep_j * (1 - row_j)``: each pick softly
    removes what it took. As ``temperature -> 0`` row ``j`` tends to the one-hot of the
    ``j``-th hard pick (when the maximum is unique). Rows sum to 1; masked actions get 0.

    Args:
      terms: [A] terms.
      lambdas: [L] non-negative weights, in order.
      temperature: [] > 0.

    Returns:
      [L, A] probabilities.
    """
    _check_terms(terms)
    _check_lambda(lambdas, "lambdas", vector=True)
    _check_some_valid(terms)
    if jnp.ndim(temperature) != 0:
        raise ValueError(f"temperature must be a scalar, got shape {jnp.shape(temperature)}")
    if _is_concrete(temperature) and not float(temperature) > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    reward, info, valid = terms

    def step(keep, lam):
        left = valid & (keep > 0)
        log_keep = jnp.log(jnp.where(left, keep, 1.0))
        logits = jnp.where(left, (reward + lam * info) / temperature + log_keep, -jnp.inf)
        any_left = jnp.any(left)
        row = jax.nn.softmax(jnp.where(any_left, logits, 0.0))
        row = jnp.where(any_left & left, row, 0.0)
        return keep * (1.0 - row), row

    _, rows = lax.scan(step, valid.astype(jnp.result_type(reward, float)), lambdas)
    return rows
