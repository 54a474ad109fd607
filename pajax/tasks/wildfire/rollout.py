"""The fast rollout, the leaf estimate every planner uses (docs/architecture.md, "Tasks
and experiments"): every random draw made before a ``while_loop`` that stops at a
terminal state, and its uniformly random (or Expert) rollout policy.

:class:`FastRollout` is mixed into :class:`~pajax.tasks.wildfire.task.Wildfire`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from pajax.tasks.wildfire.expert import expert_action
from pajax.tasks.wildfire.state import WildfireState, decode_cells, encode_cells
from pajax.types import Array, PRNGKey

__all__ = ["ROLLOUT_POLICIES", "FastRollout", "RolloutNoise"]

ROLLOUT_POLICIES = ("random", "expert")


class RolloutNoise(NamedTuple):
    """Every random draw of one rollout (:meth:`Wildfire.rollout_noise`).

    Attributes:
      action_bits: [T] uint32, step t's action index among the valid cells (mod their number).
      wind_steps: [T, S, 2] float32 wind change after each sub-step of step t.
      uniforms: [H, W] float32 in [0, 1), one per cell for the whole rollout.
    """

    action_bits: Array
    wind_steps: Array
    uniforms: Array


class FastRollout:
    """The rollout policy's action and the rollout's discounted return."""

    def _kth_valid(self, burning: Array, k: Array) -> Array:
        """The ``k``-th valid cell in row-major order (``k`` below the number of valid cells).

        Two short prefix sums (over the H row counts, then over the W cells of the chosen
        row) instead of one over all H W cells, which took a third of a rollout step at
        40 x 40 on the CPU. With no valid cell (never in practice) it returns 0, a
        keep-out cell.
        """
        valid = (~burning & ~jnp.asarray(self.keepout)).astype(jnp.int32)  # [H, W]
        per_row = jnp.sum(valid, axis=1)
        below = jnp.cumsum(per_row)  # valid cells in rows 0..i
        row = jnp.argmax(below > k)
        col = jnp.argmax(jnp.cumsum(valid[row]) > k - (below[row] - per_row[row]))
        return (row * self.width + col).astype(jnp.int32)

    def _count_valid(self, burning: Array) -> Array:
        return jnp.sum((~burning & ~jnp.asarray(self.keepout)).astype(jnp.int32))

    def rollout_action(self, key: PRNGKey, ctx, state: WildfireState) -> Array:
        """A uniformly random valid action: the k-th valid cell, k uniform.

        Exact like the base class's Gumbel draw, without [H W] random numbers.
        """
        burning = decode_cells(state.cells)[1]
        k = jax.random.randint(key, (), 0, jnp.maximum(self._count_valid(burning), 1), jnp.int32)
        return self._kth_valid(burning, k)

    def rollout_noise(self, key: PRNGKey, max_steps: int) -> RolloutNoise:
        """Every random draw of a rollout of at most ``max_steps`` steps, drawn at once."""
        act_key, wind_key, fire_key = jax.random.split(key, 3)
        return RolloutNoise(
            action_bits=jax.random.bits(act_key, (max_steps,), jnp.uint32),
            wind_steps=jax.random.uniform(wind_key, (max_steps, self.substeps, 2), jnp.float32,
                                          -self.wind_step, self.wind_step),
            uniforms=self.fire_uniforms(fire_key),
        )

    def rollout_given(self, noise: RolloutNoise, state: WildfireState, steps: Array) -> Array:
        """The discounted return of the rollout policy (uniformly random valid actions, or
        the Expert's under ``rollout_policy="expert"``) from ``state`` for at most
        ``steps`` steps (fewer if it turns terminal), given the rollout's draws ``noise``.

        Step ``t``'s action is the ``(action_bits[t] mod n)``-th of the ``n`` valid cells
        (row-major; the modulo's bias is below ``n / 2^32``, 4e-7 at 40 x 40), its wind
        walk ``wind_steps[t]``. Each cell keeps one uniform for the whole rollout and
        carries its survival from step to step: :meth:`fire_uniforms` explains why that is
        the law of a fresh uniform per sub-step, and the argument does not care where a
        step ends (a cell that is cleared or burns out has no fuel and never ignites).
        """
        max_steps = noise.action_bits.shape[0]
        limit = jnp.minimum(jnp.asarray(steps, jnp.int32), max_steps)
        uniforms = noise.uniforms

        def cond(carry):
            t, counters = carry[0], carry[4]
            return (t < limit) & jnp.any(counters > 0)

        def body(carry):
            t, fuel, burning, wind, counters, survival, ret, disc = carry
            action = self._rollout_cell(noise.action_bits[t], fuel, burning, wind, counters)
            if self.clear_timing == "before":
                fuel = self.clear(fuel, burning, action)
            fuel, burning, wind, survival = self._substeps(fuel, burning, wind, uniforms, survival,
                                                           noise.wind_steps[t])
            if self.clear_timing == "after":
                fuel = self.clear(fuel, burning, action)
            reward, counters = self._breach(burning, jnp.maximum(counters - self.substeps, 0))
            return (t + 1, fuel, burning, wind, counters, survival, ret + disc * reward,
                    disc * jnp.float32(self.discount))

        fuel, burning = decode_cells(state.cells)
        init = (jnp.int32(0), fuel, burning, jnp.asarray(state.wind, jnp.float32), state.counters,
                jnp.ones(uniforms.shape, jnp.float32), jnp.float32(0.0), jnp.float32(1.0))
        return jax.lax.while_loop(cond, body, init)[6]

    def _rollout_cell(self, bits: Array, fuel: Array, burning: Array, wind: Array, counters: Array) -> Array:
        """One rollout step's action: the ``(bits mod n)``-th of the ``n`` valid cells, or
        the Expert's cell on the rollout's state (``rollout_policy="expert"``)."""
        if self.rollout_policy == "expert":
            return expert_action(self, WildfireState(cells=encode_cells(fuel, burning), wind=wind,
                                                     counters=counters))
        count = jnp.maximum(self._count_valid(burning), 1).astype(jnp.uint32)
        return self._kth_valid(burning, (bits % count).astype(jnp.int32))

    def rollout(self, key: PRNGKey, ctx, state: WildfireState, steps: Array, max_steps: int) -> Array:
        """:meth:`Problem.rollout`'s return, in law: :meth:`rollout_given` of
        :meth:`rollout_noise`.

        Cheaper than the base class's scan of :meth:`step`: a ``while_loop`` that stops as
        soon as the state is terminal (every episode is after at most
        ``ceil(max(counters) / substeps)`` steps) instead of masking the rest of a fixed
        ``max_steps`` scan, every random number drawn before the loop, no measurement
        (the return does not depend on it), the maps carried decoded, and one uniform
        per cell for the whole rollout.
        """
        del ctx
        return self.rollout_given(self.rollout_noise(key, max_steps), state, steps)
