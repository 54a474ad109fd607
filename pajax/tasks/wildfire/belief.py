"""The agent's belief: known maps and counters, a Gaussian over the wind, updated by a
Kalman filter (package docstring, "Belief").

:class:`WindBelief` is mixed into :class:`~pajax.tasks.wildfire.task.Wildfire`.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from pajax.beliefs.gaussian import GaussianBelief, kalman_update
from pajax.tasks.wildfire.state import WildfireState
from pajax.types import Array, PRNGKey

__all__ = ["WildfireBelief", "WindBelief"]


@chex.dataclass(frozen=True)
class WildfireBelief:
    """The agent's belief: known maps and counters, a Gaussian over the wind.

    Attributes:
      cells: [H, W] uint8 cell codes.
      counters: [4] int32.
      wind: Gaussian over the wind, mean [2], cov [2, 2].
    """

    cells: Array
    counters: Array
    wind: GaussianBelief


class WindBelief:
    """The initial belief, its update on a real observation, and states drawn from it."""

    def initial_belief(self, cells: Array, counters: Array) -> WildfireBelief:
        """The belief at the start: known maps, wind ``N(0, wind_init^2 / 3 I)``."""
        var = jnp.float32(max(self.wind_init**2 / 3.0, 1e-6))
        wind = GaussianBelief(mean=jnp.zeros(2, jnp.float32), cov=var * jnp.eye(2, dtype=jnp.float32))
        return WildfireBelief(cells=cells, counters=counters, wind=wind)

    def update_belief(self, belief: WildfireBelief, action: Array, obs: Array) -> WildfireBelief:
        """Maps and counters from ``obs``; the wind: random-walk prediction, Kalman update."""
        del action  # sigma comes with the observation
        seen = self.decode_obs(obs)
        eye = jnp.eye(2, dtype=jnp.float32)
        prior = GaussianBelief(belief.wind.mean, belief.wind.cov + jnp.float32(self.wind_process_var) * eye)
        wind = kalman_update(prior, eye, self.measurement_var(seen.noise_std) * eye, seen.wind)
        return WildfireBelief(cells=seen.cells, counters=seen.counters, wind=wind)

    def sample_state(self, key: PRNGKey, ctx: WildfireBelief) -> WildfireState:
        """The known maps and counters with a wind drawn from ``N(mean, cov)``."""
        cov = ctx.wind.cov
        a = jnp.sqrt(jnp.maximum(cov[0, 0], 0.0))
        b = jnp.where(a > 0, cov[1, 0] / jnp.where(a > 0, a, 1.0), 0.0)
        c = jnp.sqrt(jnp.maximum(cov[1, 1] - b * b, 0.0))
        z = jax.random.normal(key, (2,), jnp.float32)
        wind = ctx.wind.mean + jnp.stack([a * z[0], b * z[0] + c * z[1]])
        return WildfireState(cells=ctx.cells, wind=wind.astype(jnp.float32), counters=ctx.counters)
