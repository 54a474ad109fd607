"""Weighted particle belief with a fixed capacity (finite problems, POMCPOW node beliefs).

A :class:`ParticleBelief` holds up to ``P`` particles: a pytree of states with leading axis
``P``, their weights and the number ``count`` in use. Slots ``>= count`` are ignored.
Sampling follows POMCPOW's ``CategoricalVector``: cumulative weights and a binary search.

Deliberate edge cases:

* every weight zero (but ``count > 0``): :func:`sample`, :func:`weighted_mean` and
  :func:`probs` treat the particles as equally weighted (POMCPOW silently returns the last
  item instead);
* empty belief (``count == 0``): ``ValueError`` outside jit; inside jit :func:`sample`
  returns slot 0 and the means/probabilities are 0;
* insertion into a full belief: ``ValueError`` outside jit; inside jit it is dropped
  (the belief is returned unchanged).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pajax.types import Array, PRNGKey, PyTree

__all__ = [
    "ParticleBelief",
    "empty_belief",
    "from_particles",
    "insert",
    "normalized_weights",
    "probs",
    "sample",
    "sample_index",
    "weighted_mean",
]


class ParticleBelief(NamedTuple):
    """Fixed-capacity weighted particles.

    Attributes:
      states: pytree of arrays with leading axis [P].
      weights: [P] non-negative weights (0 beyond ``count``).
      count: [] int32 number of particles in use.
    """

    states: PyTree
    weights: Array
    count: Array

    @property
    def capacity(self) -> int:
        return self.weights.shape[0]


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def empty_belief(state_like: PyTree, capacity: int) -> ParticleBelief:
    """A belief with room for ``capacity`` particles shaped like ``state_like``."""
    if not isinstance(capacity, (int, np.integer)) or capacity < 1:
        raise ValueError(f"capacity must be a positive int, got {capacity!r}")
    states = jax.tree.map(
        lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.result_type(x)), state_like
    )
    return ParticleBelief(states, jnp.zeros(capacity, jnp.float32), jnp.zeros((), jnp.int32))


def from_particles(states: PyTree, weights: Array | None = None) -> ParticleBelief:
    """A full belief from ``states`` (leading axis P) and ``weights`` [P] (default equal)."""
    leaves = jax.tree.leaves(states)
    if not leaves or any(jnp.ndim(x) < 1 for x in leaves):
        raise ValueError("states must be a pytree of arrays with a leading particle axis")
    size = jnp.shape(leaves[0])[0]
    if any(jnp.shape(x)[0] != size for x in leaves) or size == 0:
        raise ValueError("states: every leaf needs the same non-zero leading axis P")
    weights = jnp.ones(size, jnp.float32) if weights is None else jnp.asarray(weights)
    if jnp.shape(weights) != (size,):
        raise ValueError(f"weights must be [P] = [{size}], got {jnp.shape(weights)}")
    _check_weights(weights, "weights")
    return ParticleBelief(states, weights, jnp.asarray(size, jnp.int32))


def _check_weights(weights, name: str) -> None:
    if _concrete(weights):
        values = np.asarray(weights)
        if not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ValueError(f"{name} must be finite and non-negative")


def _check_not_empty(belief: ParticleBelief) -> None:
    if _concrete(belief.count) and int(belief.count) == 0:
        raise ValueError("belief is empty (count == 0)")


def insert(belief: ParticleBelief, state: PyTree, weight) -> ParticleBelief:
    """Appends ``state`` with ``weight`` (>= 0) in slot ``count``. O(1) per leaf.

    Args:
      belief: the belief (not full).
      state: pytree shaped like one particle.
      weight: [] non-negative weight.

    Returns:
      The belief with one more particle (unchanged when full inside jit).
    """
    if jnp.ndim(weight) != 0:
        raise ValueError(f"weight must be a scalar, got shape {jnp.shape(weight)}")
    _check_weights(weight, "weight")
    if _concrete(belief.count) and int(belief.count) >= belief.capacity:
        raise ValueError(f"belief is full (capacity {belief.capacity})")
    slot_shapes = jax.tree.map(lambda x: jnp.shape(x)[1:], belief.states)
    if jax.tree.map(jnp.shape, state) != slot_shapes:
        raise ValueError("state does not match the shape of the belief's particles")
    has_room = belief.count < belief.capacity
    slot = jnp.where(has_room, belief.count, belief.capacity)  # out of range -> dropped
    states = jax.tree.map(
        lambda xs, x: xs.at[slot].set(x, mode="drop"), belief.states, state
    )
    weights = belief.weights.at[slot].set(weight, mode="drop")
    return ParticleBelief(states, weights, belief.count + has_room.astype(jnp.int32))


def normalized_weights(belief: ParticleBelief) -> Array:
    """[P] weights summing to 1 over the used slots; all-zero weights -> uniform."""
    used = jnp.arange(belief.capacity) < belief.count
    weights = jnp.where(used, belief.weights, 0.0)
    total = jnp.sum(weights)
    uniform = used.astype(weights.dtype) / jnp.maximum(belief.count, 1)
    return jnp.where(total > 0, weights / jnp.where(total > 0, total, 1.0), uniform)


def sample_index(key: PRNGKey, belief: ParticleBelief) -> Array:
    """[] int32 slot drawn with probability proportional to its weight (key consumed).

    Cumulative weights and ``searchsorted``, as POMCPOW's ``CategoricalVector``.
    """
    _check_not_empty(belief)
    cdf = jnp.cumsum(normalized_weights(belief))
    u = jax.random.uniform(key, (), cdf.dtype) * cdf[-1]
    index = jnp.searchsorted(cdf, u, side="right")
    positive = normalized_weights(belief) > 0
    last = jnp.max(jnp.where(positive, jnp.arange(belief.capacity), 0))
    return jnp.minimum(index, last).astype(jnp.int32)


def sample(key: PRNGKey, belief: ParticleBelief) -> PyTree:
    """One state drawn by weight (key consumed)."""
    index = sample_index(key, belief)
    return jax.tree.map(lambda xs: xs[index], belief.states)


def weighted_mean(belief: ParticleBelief) -> PyTree:
    """Weighted mean of every state leaf (float), over the used slots."""
    _check_not_empty(belief)
    weights = normalized_weights(belief)
    return jax.tree.map(
        lambda xs: jnp.tensordot(weights, xs.astype(weights.dtype), axes=1), belief.states
    )


def probs(belief: ParticleBelief, num_states: int) -> Array:
    """[num_states] probability vector of a belief over integer states ``0..S-1``."""
    _check_not_empty(belief)
    states = belief.states
    if not isinstance(states, jax.Array | np.ndarray) or jnp.ndim(states) != 1 or not (
        jnp.issubdtype(jnp.result_type(states), jnp.integer)
    ):
        raise ValueError("belief.states must be a [P] integer array for probs")
    if not isinstance(num_states, (int, np.integer)) or num_states < 1:
        raise ValueError(f"num_states must be a positive int, got {num_states!r}")
    if _concrete(states):
        used = np.asarray(states)[: int(belief.count)]
        if used.size and (used.min() < 0 or used.max() >= num_states):
            raise ValueError(f"belief.states must lie in [0, {num_states})")
    return jax.ops.segment_sum(normalized_weights(belief), states, num_segments=num_states)
