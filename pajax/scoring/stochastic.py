"""Stochastic SelectActions: E(h) drawn without replacement, with exact log-probabilities.

Plackett–Luce over logits ``l = score / tau`` (the valid actions only): the first pick is
``a_1`` with probability ``softmax(l)[a_1]``, the next one from the softmax over the
remaining valid actions, and so on. Drawing it is Gumbel-top-k: perturb every logit by an
independent standard Gumbel and take the ``k`` largest (Kool, van Hoof & Welling 2019,
"Stochastic beams and where to find them"); the order of the top ``k`` is the order of
the picks.

* :func:`gumbel_top_k`: the draw, ``[k]`` int32 (``NO_ACTION`` after the valid actions
  run out); exact top-k through :func:`pajax.scoring.select_priority` (no sort of all A).
* :func:`plackett_luce_log_prob`: ``log p(a_1, ..., a_m | l)``, exact and differentiable
  in ``l`` (one masked log-sum-exp per pick, no cancellation-prone running sums).

As ``tau -> 0`` the draw becomes the deterministic top-k by score (ties at random).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pajax.scoring.select import select_priority
from pajax.scoring.terms import ScoreTerms
from pajax.types import Array, PRNGKey

__all__ = ["gumbel_top_k", "plackett_luce_log_prob"]


def gumbel_top_k(key: PRNGKey, logits: Array, valid: Array, k: int) -> Array:
    """A Plackett–Luce draw of ``k`` distinct valid actions, in pick order.

    Args:
      key: a JAX key (consumed).
      logits: [A] finite where ``valid``.
      valid: [A] bool.
      k: static number of picks.

    Returns:
      [k] int32 actions; ``NO_ACTION`` once the valid actions run out.
    """
    gumbel = jax.random.gumbel(key, jnp.shape(logits), jnp.float32)
    perturbed = jnp.where(valid, jnp.asarray(logits, jnp.float32) + gumbel, 0.0)
    zeros = jnp.zeros_like(perturbed)
    return select_priority(ScoreTerms(perturbed, zeros, valid), jnp.float32(0.0), k)


def plackett_luce_log_prob(logits: Array, valid: Array, actions: Array, ok: Array) -> Array:
    """``log p(actions[ok] | logits)`` of an ordered draw without replacement: [].

    ``sum_j [l(a_j) - logsumexp_{a valid, not in a_1..a_{j-1}} l(a)]`` over the picks
    with ``ok`` (a prefix: the usable picks). Differentiable in ``logits``; invalid
    entries of ``logits`` must be finite (they get no gradient).

    Args:
      logits: [A].
      valid: [A] bool.
      actions: [K] int32 picks (any value where not ``ok``).
      ok: [K] bool.

    Returns:
      [] log-probability (0 for no usable pick).
    """
    num_actions = jnp.shape(logits)[0]
    safe = jnp.where(ok, actions, 0)
    one_hot = (safe[:, None] == jnp.arange(num_actions)[None, :]) & ok[:, None]  # [K, A]
    taken_before = jnp.cumsum(one_hot, axis=0) - one_hot  # picks 0..j-1
    # Rows past the usable picks normalise over every action (finite, no 0/0 gradient).
    remaining = (valid[None, :] & (taken_before == 0)) | ~ok[:, None]
    rows = jnp.broadcast_to(logits[None, :], remaining.shape)
    norm = jax.nn.logsumexp(rows, axis=1, where=remaining)
    picked = logits[safe]
    return jnp.sum(jnp.where(ok, picked - norm, 0.0))
