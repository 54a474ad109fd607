"""The Expert baseline (the paper's): ring the live keep-out zone nearest the fire."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp

from pajax.tasks.wildfire.state import WildfireState, decode_cells
from pajax.types import Array

if TYPE_CHECKING:  # annotations only: the task imports this module
    from pajax.tasks.wildfire.belief import WildfireBelief
    from pajax.tasks.wildfire.task import Wildfire

__all__ = ["expert_action"]


def expert_action(problem: Wildfire, belief: WildfireBelief | WildfireState) -> Array:
    """The paper's Expert: ring the live keep-out zone nearest the fire, then the next.

    A zone is *pending* while its counter is not 0 and its border ring
    (:attr:`Wildfire.zone_rings`) still has a clearable cell (fuel, not burning), and
    *started* once a ring cell has no fuel. The Expert works on the pending zone nearest
    the fire (smallest distance from a zone cell to a burning cell; ties: lowest zone
    index), preferring started ones, so that it finishes a ring before it moves on (the
    paper: "until all the bordering cells have been cleared. It then moves to the next
    closest zone"), and clears that zone's clearable ring cell nearest the fire (ties:
    lowest cell index); an action on a ring cell also clears its ring neighbours. Once no
    zone is pending, it clears the fuelled valid cell nearest the fire; failing that, the
    first valid cell. A function of the belief only (no memory; it reads ``cells`` and
    ``counters``, so a state serves as well, as in ``rollout_policy="expert"``); ``[]`` int32.
    """
    fuel, burning = decode_cells(belief.cells)
    d_f, any_fire = problem.fire_distances(belief.cells)
    d_f = jnp.where(any_fire, d_f, 0.0)
    keepout = jnp.asarray(problem.keepout)
    clearable = (fuel > 0) & ~burning & ~keepout
    ring_cells = jnp.asarray(problem.zone_rings)  # [4, H, W]
    rings = ring_cells & clearable[None]
    zone_fire = jnp.min(jnp.where(jnp.asarray(problem.zone_masks), d_f[None], jnp.inf), axis=(1, 2))
    pending = (belief.counters > 0) & jnp.any(rings, axis=(1, 2))
    started = pending & jnp.any(ring_cells & (fuel == 0)[None], axis=(1, 2))
    first = jnp.where(jnp.any(started), started, pending)
    zone = jnp.argmin(jnp.where(first, zone_fire, jnp.inf))
    n = problem.num_cells
    ring_pick = jnp.argmin(jnp.where(rings[zone], d_f, jnp.inf).reshape(n))
    fallback = jnp.argmin(jnp.where(clearable, d_f, jnp.inf).reshape(n))
    first_valid = jnp.argmax((~burning & ~keepout).reshape(n))
    action = jnp.where(jnp.any(pending), ring_pick, jnp.where(jnp.any(clearable), fallback, first_valid))
    return action.astype(jnp.int32)


# A policy's function is written (and read back) by its public name, "module:qualname"
# (pajax.search.jsonform.function_name): the committed records name this one
# "pajax.tasks.wildfire:expert_action", as they did when the task was one module.
expert_action.__module__ = "pajax.tasks.wildfire"
