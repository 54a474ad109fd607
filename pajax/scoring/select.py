"""SelectActions (paper Algorithm 2): the actions a node adds, from its :class:`ScoreTerms`.

Ties go to the lowest action index, or rank; masked actions never win:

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

from pajax.checks import check, check_positive_int, is_concrete
from pajax.scoring.terms import ScoreTerms, _check_lambda, _check_terms
from pajax.types import Array

__all__ = [
    "NO_ACTION",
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


# --------------------------------------------------------------------------- validation
def _check_some_valid(terms: ScoreTerms, name: str = "terms") -> None:
    """Raises if every action is masked (only detectable outside jit)."""
    if is_concrete(terms.valid):
        check(np.any(np.asarray(terms.valid)), f"{name}.valid", "has every action masked")


# ----------------------------------------------------------------- selection scores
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
    check(jnp.shape(ranks) == jnp.shape(terms.reward), "ranks",
          f"must have shape {jnp.shape(terms.reward)}, got {jnp.shape(ranks)}")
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
        check_positive_int(value, name)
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
    check_positive_int(k, "k")
    check_positive_int(block_size, "block_size")
    if exclude is not None:
        check(jnp.shape(exclude) == jnp.shape(terms.valid), "exclude",
              f"must be [A] like terms.valid, got {jnp.shape(exclude)}")
    available = terms.valid if exclude is None else terms.valid & ~exclude
    if is_concrete(available):
        check(np.any(np.asarray(available)), "terms.valid (minus exclude)", "has every action masked")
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

    A stable sort of all ``A`` scores: O(A log A), slow for many actions on the CPU.
    Prefer :func:`select_priority` in the search.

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
    check(jnp.ndim(temperature) == 0, "temperature", f"must be a scalar, got shape {jnp.shape(temperature)}")
    if is_concrete(temperature):
        check(float(temperature) > 0, "temperature", f"must be > 0, got {temperature}")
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
