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

Selection (ties go to the lowest action index, or rank; masked actions never win):

* :func:`select_subset`: the subset method, one distinct action per ``lam`` in order, with
  the chosen action removed before the next ``lam``. Exact (identical to the plain loop)
  but pruned, see the function's docstring. :func:`select_subset_exact` is the plain
  loop; :func:`select_subset_ranked` the plain loop with ties going to the lowest of
  given ranks (a random tie-break without reordering the terms).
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
    "select_subset_ranked",
    "soft_select",
]

NO_ACTION = -1  # sentinel for "no valid action left"
_BIG_INDEX = np.iinfo(np.int32).max
_DIRECT_FACTOR = 4  # select_subset runs the plain loop when A <= 4 * pool_size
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


def _rounded_product(lam: Array, info: Array) -> Array:
    """``lam * info`` rounded to its dtype before any addition.

    XLA's CPU backend contracts ``reward + lam * info`` into a fused multiply-add in some
    kernels (elementwise loops) and not in others (fused reductions), so the "same"
    score can differ by an ulp between two kernels. Selection compares scores computed
    in different kernels for exact equality (ties), so every selection score goes
    through here: the product's bits pass an integer xor with a runtime zero
    (``lam < 0`` is always False after validation), which the compiler cannot see
    through. The result is the NumPy float formula ``reward + lam * info``, bit for bit.
    Not differentiable (bit casts); :func:`action_scores` is the differentiable form.
    """
    product = lam * info
    int_type = {2: jnp.int16, 4: jnp.int32, 8: jnp.int64}[product.dtype.itemsize]
    guard = (lam < 0).astype(int_type)
    return lax.bitcast_convert_type(lax.bitcast_convert_type(product, int_type) ^ guard, product.dtype)


def _selection_scores(reward: Array, info: Array, lam: Array) -> Array:
    """``reward + lam * info`` with NumPy's rounding (see :func:`_rounded_product`)."""
    return reward + _rounded_product(lam, info)


# --------------------------------------------------------------------------- selection
_UNROLL_LIMIT = 32  # longest Lambda run as straight-line steps; longer ones use a scan


def _greedy_step(reward, info, valid, index, removed, lam):
    """One step of Algorithm 2: best remaining action for ``lam`` (ties: lowest id).

    The score row is recomputed inside the two fused reductions (a max, then the min
    id at the max) rather than read from an [L, M] matrix: cheaper on CPU, and under
    ``vmap`` it is one pass over the batch.
    """
    row = jnp.where(valid & ~removed, _selection_scores(reward, info, lam), -jnp.inf)
    best = jnp.max(row)
    found = best > -jnp.inf
    pick = jnp.min(jnp.where(found & (row == best), index, _BIG_INDEX))
    return removed | (index == pick), jnp.where(found, pick, NO_ACTION), best


def _greedy_subset(
    reward: Array, info: Array, valid: Array, index: Array, lambdas: Array
) -> tuple[Array, Array]:
    """Algorithm 2 (subset method) over M actions with original ids ``index`` [M].

    Returns picks [L] int32 (``NO_ACTION`` when exhausted) and the winning scores [L]
    (``-inf`` when exhausted). Straight-line steps for ``L <= 32``, a scan otherwise.
    """
    removed = jnp.zeros(index.shape, bool)
    if lambdas.shape[0] > _UNROLL_LIMIT:

        def step(removed, lam):
            removed, pick, best = _greedy_step(reward, info, valid, index, removed, lam)
            return removed, (pick, best)

        _, (picks, best) = lax.scan(step, removed, lambdas)
        return picks.astype(jnp.int32), best
    picks, best = [], []
    for j in range(lambdas.shape[0]):
        removed, pick, score = _greedy_step(reward, info, valid, index, removed, lambdas[j])
        picks.append(pick)
        best.append(score)
    return jnp.stack(picks).astype(jnp.int32), jnp.stack(best)


def select_subset_exact(terms: ScoreTerms, lambdas: Array) -> Array:
    """Algorithm 2 by the plain loop over all ``A`` actions (no pruning). ~L passes over A.

    Args:
      terms: [A] terms.
      lambdas: [L] non-negative weights, in order.

    Returns:
      [L] int32 distinct actions (``NO_ACTION`` once the valid actions run out).
    """
    ids = jnp.arange(jnp.shape(terms.reward)[0], dtype=jnp.int32)
    return select_subset_ranked(terms, lambdas, ids)  # ranks = ids: ties to the lowest id


def select_subset_ranked(terms: ScoreTerms, lambdas: Array, ranks: Array) -> Array:
    """Algorithm 2 by the plain loop, exact ties going to the lowest rank: [L] int32 ranks.

    The same loop as :func:`select_subset_exact`, with ``ranks`` in place of the action
    ids: a random permutation of the ids breaks ties at random without reordering the
    terms (no gather over the ``A`` actions). The picks come back as ranks; map them to
    actions with the inverse permutation.

    Args:
      terms: [A] terms.
      lambdas: [L] non-negative weights, in order.
      ranks: [A] distinct non-negative int32 ranks of the actions.

    Returns:
      [L] int32 ranks of the picks (``NO_ACTION`` once the valid actions run out).
    """
    _check_terms(terms)
    _check_lambda(lambdas, "lambdas", vector=True)
    _check_some_valid(terms)
    if jnp.shape(ranks) != jnp.shape(terms.reward):
        raise ValueError(f"ranks: expected shape {jnp.shape(terms.reward)}, got {jnp.shape(ranks)}")
    reward, info, valid = terms
    lambdas = jnp.asarray(lambdas, reward.dtype)
    return _greedy_subset(reward, info, valid, jnp.asarray(ranks, jnp.int32), lambdas)[0]


def _run_if(flag: Array, fn, default):
    """``fn()`` if ``flag`` else ``default``, as a 0-or-1-trip ``while_loop``.

    Unlike ``lax.cond`` (which ``vmap`` turns into computing both branches), a batched
    ``while_loop`` runs the body only when some batch member needs it.
    """
    _, out = lax.while_loop(lambda c: c[0], lambda c: (jnp.zeros((), bool), fn()), (flag, default))
    return out


# --------------------------------------------------------------------------- block bounds
class _BlockStats(NamedTuple):
    """Per-block summaries of the valid actions, blocks of ``W`` consecutive ids.

    Attributes:
      some: [nb] bool, the block has a valid action.
      reward_max: [nb] max reward (``-inf`` when empty).
      info_max: [nb] max info (0 when empty).
      hull: [S, nb] ``max_a (reward_a + mu_s * info_a)``, the block's best score at each
        support weight ``mu_s`` (``-inf`` when empty): exact, the same float formula.
    """

    some: Array
    reward_max: Array
    info_max: Array
    hull: Array


def _blocked(x: Array, block_size: int, fill) -> Array:
    """[A] -> [nb, W], padded at the end with ``fill``."""
    pad = -x.shape[0] % block_size
    if pad:
        x = jnp.concatenate([x, jnp.full((pad,), fill, x.dtype)])
    return x.reshape(-1, block_size)


def _block_stats(terms: ScoreTerms, supports: Array, block_size: int) -> _BlockStats:
    """One fused pass over the ``A`` actions: box corner and support maxima per block."""
    reward, info, valid = terms
    valid = _blocked(valid, block_size, False)
    reward = jnp.where(valid, _blocked(reward, block_size, 0.0), -jnp.inf)
    info = jnp.where(valid, _blocked(info, block_size, 0.0), 0.0)
    some = jnp.any(valid, axis=1)
    info_max = jnp.where(some, jnp.max(jnp.where(valid, info, -jnp.inf), axis=1), 0.0)
    hull = jnp.max(_selection_scores(reward[None], info[None], supports[:, None, None]), axis=2)
    return _BlockStats(some, jnp.max(reward, axis=1), info_max, hull)


class _SupportLayout(NamedTuple):
    """Static (NumPy) bookkeeping of where each ``lam_j`` sits among the supports.

    Attributes:
      positions: [S] positions in ``lambdas`` with exact block maxima (first and last
        always included).
      is_support: [L] bool.
      left: [L] index (into the supports) of the nearest support at or before ``j``.
      right: [L] index of the nearest support after ``j`` (``left`` at a support).
      frac: [L] ``j``'s fractional position between ``left`` and ``right``.
    """

    positions: np.ndarray
    is_support: np.ndarray
    left: np.ndarray
    right: np.ndarray
    frac: np.ndarray


def _support_layout(num_lambdas: int, num_supports: int) -> _SupportLayout:
    """The static layout for ``L`` weights and (up to) ``num_supports`` supports."""
    spread = np.linspace(0, num_lambdas - 1, max(min(num_supports, num_lambdas), 2))
    positions = np.unique(np.round(spread).astype(np.int32))
    j = np.arange(num_lambdas)
    left = np.searchsorted(positions, j, side="right") - 1
    is_support = positions[left] == j
    right = np.where(is_support, left, np.minimum(left + 1, len(positions) - 1))
    span = np.maximum(positions[right] - positions[left], 1)
    frac = ((j - positions[left]) / span).astype(np.float32)
    return _SupportLayout(positions, is_support, left, right, frac)


def _block_bounds(
    stats: _BlockStats, lambdas: Array, layout: _SupportLayout
) -> tuple[Array, Array]:
    """[L, nb] bounds on every block's best score for every ``lam_j``.

    Returns ``(upper, exact)``, both upper bounds. ``exact`` is float-exact, so it may
    be compared with equality (ties): the box corner ``reward_max + lam_j * info_max``
    (float rounding is monotone) or, at a support, the block maximum itself. ``upper``
    is tighter: a block's best score is convex in ``lam``, so between two supports it
    lies under their chord (plus a relative float slack); where ``lam_j`` is not between
    its neighbouring supports (unsorted ``lambdas``) it is the box corner. Empty blocks
    are ``-inf`` in both.
    """
    supports = lambdas[layout.positions]
    box = _selection_scores(stats.reward_max[None, :], stats.info_max[None, :], lambdas[:, None])
    hull_left, hull_right = stats.hull[layout.left], stats.hull[layout.right]
    mu_left, mu_right = supports[layout.left], supports[layout.right]
    differ = mu_left != mu_right
    weight = (lambdas - mu_left) / jnp.where(differ, mu_right - mu_left, 1.0)
    inside = differ & (jnp.minimum(mu_left, mu_right) <= lambdas)
    inside &= lambdas <= jnp.maximum(mu_left, mu_right)
    finite_hull = jnp.where(stats.some[None, :], jnp.abs(stats.hull), 0.0)
    scale = jnp.max(finite_hull) + jnp.max(lambdas) * jnp.max(jnp.abs(stats.info_max))
    chord = hull_left + weight[:, None] * (hull_right - hull_left) + _SLACK * scale
    chord = jnp.where(inside[:, None] & stats.some[None, :], chord, jnp.inf)
    support = layout.is_support[:, None]
    upper = jnp.where(support, hull_left, jnp.minimum(chord, box))
    return upper, jnp.where(support, hull_left, box)


def _first_thresholds(stats: _BlockStats, layout: _SupportLayout, num_lambdas: int) -> Array:
    """[L] guesses of each pick's score, to rank blocks before any pick is known.

    At a support the ``(j+1)``-th largest block maximum (the ``j``-th pick is at least
    that good); between supports the linear interpolation of the neighbours' values.
    """
    depth = min(num_lambdas, stats.hull.shape[1])
    order_stats = lax.top_k(stats.hull, depth)[0]  # [S, depth]
    rank = np.minimum(np.arange(num_lambdas), depth - 1)
    at_left, at_right = order_stats[layout.left, rank], order_stats[layout.right, rank]
    return at_left + layout.frac * (at_right - at_left)


def _cleared(upper: Array, exact: Array, picks: Array, best: Array, block_size: int) -> Array:
    """[L, nb] bool: no action of the block can beat pick ``p_j`` (score ``t_j``).

    An action beats ``p_j`` for ``lam_j`` if its score is higher, or equal with a lower
    id. A block is cleared when ``upper < t_j``, or ``exact < t_j``, or ``exact == t_j``
    and its first id is after ``p_j``.
    """
    start = jnp.arange(upper.shape[1], dtype=jnp.int32) * block_size
    t = best[:, None]
    return (upper < t) | (exact < t) | ((exact == t) & (start[None, :] > picks[:, None]))


def _block_priority(
    upper: Array, exact: Array, some: Array, picks: Array, best: Array, block_size: int
) -> Array:
    """[nb] ranking of the blocks for the next pool: blocks that may beat a pick first.

    Blocks not cleared (see :func:`_cleared`) rank by ``max_j (upper_j - t_j) >= 0``;
    cleared ones by the same gap mapped below -1, so exact ties after a pick never
    crowd out a block that is needed.
    """
    known = best > -jnp.inf
    gap = jnp.where(known[:, None], upper - jnp.where(known, best, 0.0)[:, None], jnp.inf)
    open_gap = jnp.where(_cleared(upper, exact, picks, best, block_size), -jnp.inf, gap)
    needed = jnp.max(open_gap, axis=0)
    priority = jnp.where(needed > -jnp.inf, needed, jnp.minimum(jnp.max(gap, axis=0), 0.0) - 1.0)
    return jnp.where(some, priority, -jnp.inf)


def _pool_actions(blocks: Array, block_size: int, num_actions: int) -> tuple[Array, Array]:
    """Action ids [K * W] of ``blocks`` [K] and whether each exists (the last block pads)."""
    ids = blocks[:, None] * block_size + jnp.arange(block_size, dtype=jnp.int32)[None, :]
    ids = ids.reshape(-1)
    exists = ids < num_actions
    return jnp.where(exists, ids, 0), exists


def _pool_round(terms: ScoreTerms, lambdas: Array, blocks: Array, block_size: int):
    """Algorithm 2 on the actions of ``blocks``: picks [L] and their scores [L]."""
    reward, info, valid = terms
    ids, exists = _pool_actions(blocks, block_size, reward.shape[0])
    return _greedy_subset(reward[ids], info[ids], valid[ids] & exists, ids, lambdas)


def _outside_may_win(
    upper: Array, exact: Array, picks: Array, best: Array, pooled: Array, block_size: int
) -> Array:
    """[] bool: some block outside the pool is not cleared for some pick."""
    cleared = _cleared(upper, exact, picks, best, block_size)
    return jnp.any(~cleared & ~pooled[None, :])


def select_subset(
    terms: ScoreTerms,
    lambdas: Array,
    *,
    pool_size: int = 768,
    block_size: int = 32,
    num_supports: int = 4,
    rounds: int = 2,
    max_rounds: int = 4,
) -> Array:
    """SelectActions, subset method (Algorithm 2): for each ``lam_j`` in order, the best
    remaining action, removed once chosen.

    Output is identical to the plain loop (:func:`select_subset_exact`), ties going to the
    lowest index, but computed by pruning. Actions are grouped in blocks of
    ``block_size`` consecutive ids:

    1. one fused pass gives per block the box corner (max reward, max info) and the exact
       block maximum at ``num_supports`` of the ``lam`` values; from these, [L, nb]
       upper bounds on every block's best score for every ``lam_j`` (the box corner is
       float-exact; chords between supports carry a relative float slack);
    2. ``rounds`` times: rank the blocks by how far their bound exceeds each pick's score
       (first round: guessed from order statistics of the support maxima; later rounds:
       the previous round's picks), take the top ``pool_size // block_size`` blocks and
       run the exact loop on their actions;
    3. proof: every block outside the last pool is cleared for every ``j`` (bound below
       ``t_j``, or exactly tied and starting after ``p_j``), which makes the pool's answer
       the global one (induction over ``j``). Exact ties, such as thousands of equal
       (reward, info) pairs, are cleared by the float-exact bounds. Otherwise the full
       loop runs: a 0-or-1-trip ``while_loop``, so under ``vmap`` it costs only when some
       batch member needs it (rare on GP-like terms; see the scoring benchmark).

    Nothing else depends on the data, so under ``vmap`` every batch member does the same
    fixed work.

    Args:
      terms: [A] terms (e.g. from :func:`normalize_terms`).
      lambdas: [L] non-negative weights, in order (any order is exact; ascending is
        fastest); ``L = 1`` gives the single best action.
      pool_size: static number of actions the exact loop sees per round. When
        ``A <= 4 * pool_size`` the plain loop is used (it is faster there).
      block_size: static block width (clipped to ``pool_size``).
      num_supports: static number of ``lam`` values with exact block maxima.
      rounds: static number of pool rounds.

    Returns:
      [L] int32 distinct valid actions; ``NO_ACTION`` (-1) for the picks after the valid
      actions run out. Every action masked raises ``ValueError`` outside jit.
    """
    _check_terms(terms)
    _check_lambda(lambdas, "lambdas", vector=True)
    _check_some_valid(terms)
    for name, value in (
        ("pool_size", pool_size),
        ("block_size", block_size),
        ("num_supports", num_supports),
        ("rounds", rounds),
        ("max_rounds", max_rounds),
    ):
        _check_count(value, name)
    reward, info, valid = terms
    num_actions = reward.shape[0]
    lambdas = jnp.asarray(lambdas, reward.dtype)
    index = jnp.arange(num_actions, dtype=jnp.int32)
    if num_actions <= _DIRECT_FACTOR * pool_size:
        return _greedy_subset(reward, info, valid, index, lambdas)[0]

    block_size = min(block_size, pool_size)
    num_pooled = pool_size // block_size
    layout = _support_layout(lambdas.shape[0], num_supports)
    stats = _block_stats(terms, lambdas[layout.positions], block_size)
    upper, exact = _block_bounds(stats, lambdas, layout)
    thresholds = _first_thresholds(stats, layout, lambdas.shape[0])
    def pool_round(picks, best):
        priority = _block_priority(upper, exact, stats.some, picks, best, block_size)
        blocks = lax.top_k(priority, min(num_pooled, priority.shape[0]))[1]
        picks, best = _pool_round(terms, lambdas, blocks, block_size)
        pooled = jnp.zeros(upper.shape[1], bool).at[blocks].set(True)
        return picks, best, _outside_may_win(upper, exact, picks, best, pooled, block_size)

    no_ties = jnp.full(lambdas.shape, _BIG_INDEX, jnp.int32)  # guesses clear no ties
    picks, best, wrong = pool_round(no_ties, thresholds)
    for _ in range(rounds - 1):
        picks, best, wrong = pool_round(picks, best)

    def another_round(state):
        count, picks, best, _ = state
        return (count + 1, *pool_round(picks, best))

    _, picks, _, wrong = lax.while_loop(
        lambda state: state[3] & (state[0] < max_rounds),
        another_round,
        (jnp.int32(rounds), picks, best, wrong),
    )
    return _run_if(wrong, lambda: _greedy_subset(reward, info, valid, index, lambdas)[0], picks)


def _top_k_in_order(scores: Array, k: int) -> Array:
    """[k] ids of the ``k`` largest ``scores`` (ties: lower id first), ``NO_ACTION`` for
    ``-inf``. ``lax.top_k`` keeps the lower position first among equal values."""
    take = min(k, scores.shape[0])
    values, order = lax.top_k(scores, take)
    order = jnp.where(values > -jnp.inf, order, NO_ACTION).astype(jnp.int32)
    return jnp.pad(order, (0, k - take), constant_values=NO_ACTION)


def select_priority(
    terms: ScoreTerms, lam, k: int, exclude: Array | None = None, *, block_size: int = 32
) -> Array:
    """The prioritisation method, lazily: the ``k`` best actions not yet taken, in order.

    Call it again with the actions already added in ``exclude`` to get the next ``k``
    (the concatenation equals :func:`priority_order`). Exact and sort-free: the ``k``
    best actions lie in the ``k`` blocks (of ``block_size`` consecutive ids) with the
    best block maxima, ties to the lower block (each better block holds a better action),
    so one pass of block maxima, a ``lax.top_k`` over the blocks and one over the
    ``k * block_size`` gathered actions (kept in id order, so ties go to the lower id).

    Args:
      terms: [A] terms.
      lam: [] non-negative weight.
      k: static number of actions to return.
      exclude: [A] bool, actions to skip (already added), or None.
      block_size: static block width; ``A <= 4 * k * block_size`` scores directly.

    Returns:
      [k] int32 actions by decreasing score (ties: lower index first), ``NO_ACTION`` after
      the available actions run out.
    """
    _check_terms(terms)
    _check_lambda(lam, "lam", vector=False)
    _check_count(k, "k")
    _check_count(block_size, "block_size")
    if exclude is not None and jnp.shape(exclude) != jnp.shape(terms.valid):
        raise ValueError(f"exclude must be [A] like terms.valid, got {jnp.shape(exclude)}")
    available = terms.valid if exclude is None else terms.valid & ~exclude
    if _is_concrete(available) and not np.any(np.asarray(available)):
        raise ValueError("terms.valid (minus exclude): every action is masked")
    lam = jnp.asarray(lam, terms.reward.dtype)
    scores = jnp.where(available, _selection_scores(terms.reward, terms.info, lam), -jnp.inf)
    num_actions = scores.shape[0]
    if num_actions <= 4 * k * block_size:
        return _top_k_in_order(scores, k)
    block_max = jnp.max(_blocked(scores, block_size, -jnp.inf), axis=1)
    blocks = jnp.sort(lax.top_k(block_max, k)[1])  # id order among the candidates
    ids, exists = _pool_actions(blocks, block_size, num_actions)
    picks = _top_k_in_order(jnp.where(exists, scores[ids], -jnp.inf), k)
    return jnp.where(picks >= 0, ids[jnp.maximum(picks, 0)], NO_ACTION)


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
    scores = _selection_scores(terms.reward, terms.info, jnp.asarray(lam, terms.reward.dtype))
    scores = jnp.where(terms.valid, scores, -jnp.inf)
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
