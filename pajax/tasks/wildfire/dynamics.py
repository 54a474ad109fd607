"""The fire and the wind: one sub-step of the fire, a step's sub-steps, clearing, breaches
(package docstring, first paragraphs), and the keep-out zones they act on.

:class:`FireDynamics` is mixed into :class:`~pajax.tasks.wildfire.task.Wildfire` and reads
its settings (``height``, ``width``, ``stencil``, ``substeps``, ``burn_rate``, ...).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from pajax.checks import check_one_of
from pajax.tasks.wildfire.state import WildfireState, decode_cells, encode_cells
from pajax.types import Array, PRNGKey

__all__ = ["CLEAR_TIMINGS", "STENCILS", "FireDynamics", "stencil_mask"]

STENCILS = ("full", "authors")
CLEAR_TIMINGS = ("after", "before")


def stencil_mask(stencil: str) -> np.ndarray:
    """[5, 5] bool: the offsets ``(di, dj) = (r - 2, c - 2)`` of the ignition stencil."""
    check_one_of(stencil, "stencil", STENCILS)
    di, dj = np.meshgrid(np.arange(-2, 3), np.arange(-2, 3), indexing="ij")
    if stencil == "full":
        return (di != 0) | (dj != 0)
    return (di != dj) & (dj != 0)  # Julia's `ii != 0 | jj != 0` = `ii != (0 | jj) != 0`


class FireDynamics:
    """The fire's spread, the clearing of an action and the breaches of the keep-out zones."""

    @property
    def wind_process_var(self) -> float:
        """Variance the wind's random walk adds per component in one step."""
        return self.substeps * self.wind_step**2 / 3.0

    # ------------------------------------------------------------------ keep-out zones
    @functools.cached_property
    def zone_bounds(self) -> np.ndarray:
        """[4, 4] int: ``(row0, row1, col0, col1)`` (inclusive) of each keep-out zone."""
        k, h, w = self.zone_size, self.height, self.width
        return np.array([[0, k - 1, 0, k - 1], [0, k - 1, w - k, w - 1],
                         [h - k, h - 1, 0, k - 1], [h - k, h - 1, w - k, w - 1]])

    @functools.cached_property
    def zone_masks(self) -> np.ndarray:
        """[4, H, W] bool cells of each keep-out zone."""
        rows, cols = np.meshgrid(np.arange(self.height), np.arange(self.width), indexing="ij")
        r0, r1, c0, c1 = (self.zone_bounds[:, i, None, None] for i in range(4))
        return (rows >= r0) & (rows <= r1) & (cols >= c0) & (cols <= c1)

    @functools.cached_property
    def keepout(self) -> np.ndarray:
        """[H, W] bool cells inside any keep-out zone."""
        return self.zone_masks.any(axis=0)

    @functools.cached_property
    def zone_rings(self) -> np.ndarray:
        """[4, H, W] bool cells bordering each zone (Chebyshev distance 1, outside every zone)."""
        rows, cols = np.meshgrid(np.arange(self.height), np.arange(self.width), indexing="ij")
        r0, r1, c0, c1 = (self.zone_bounds[:, i, None, None] for i in range(4))
        near = (rows >= r0 - 1) & (rows <= r1 + 1) & (cols >= c0 - 1) & (cols <= c1 + 1)
        return near & ~self.keepout[None]

    def _stencil_base(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """[5, 5] ``mask / (di^2 + dj^2)`` and the signs of ``di`` and ``dj``."""
        di, dj = np.meshgrid(np.arange(-2, 3), np.arange(-2, 3), indexing="ij")
        mask = stencil_mask(self.stencil)
        dist2 = np.where(mask, di**2 + dj**2, 1)
        return np.where(mask, 1.0 / dist2, 0.0).astype(np.float32), np.sign(di), np.sign(dj)

    # ------------------------------------------------------------------ fire dynamics
    def stencil_weights(self, wind: Array) -> Array:
        """[5, 5] float32 ``max(0, 1 - sgn(di) w_0 - sgn(dj) w_1) / (di^2 + dj^2)`` on S."""
        base, sign_i, sign_j = self._stencil_base()
        factor = 1.0 - sign_i.astype(np.float32) * wind[0] - sign_j.astype(np.float32) * wind[1]
        return jnp.asarray(base) * jnp.maximum(factor, 0.0)

    def ignition_weight(self, burning: Array, wind: Array) -> Array:
        """[H, W] float32 ``W`` of every cell: the stencil as 24 (or 16) shifted adds."""
        h, w = self.height, self.width
        padded = jnp.pad(burning.astype(jnp.float32), 2)
        kernel = self.stencil_weights(wind)
        mask = stencil_mask(self.stencil)
        total = jnp.zeros((h, w), jnp.float32)
        for r in range(5):  # 25 static offsets, unrolled: no loop over cells
            for c in range(5):
                if mask[r, c]:
                    total = total + kernel[r, c] * padded[r : r + h, c : c + w]
        return total

    def fire_step(self, fuel: Array, burning: Array, wind: Array, uniforms: Array,
                  survival: Array) -> tuple[Array, Array, Array]:
        """One sub-step of the fire, given the step's uniforms (the wind is not moved).

        A fuelled non-burning cell ignites in this sub-step with probability
        ``p = min(1, W / burn_threshold)`` given that it has not ignited earlier in the
        step: its survival ``S <- S (1 - p)``, and it burns from now on once ``U >= S``
        (``U`` is the cell's uniform of the whole step, see :meth:`fire_uniforms`).

        Args:
          fuel: [H, W] uint8 fuel.
          burning: [H, W] bool.
          wind: [2] the wind of this sub-step.
          uniforms: [H, W] float32 in [0, 1), one per cell for the whole step.
          survival: [H, W] float32, 1 at the step's start.

        Returns:
          ``(fuel, burning, survival)`` after the sub-step.
        """
        weight = self.ignition_weight(burning, wind)
        survival = survival * jnp.maximum(1.0 - weight * jnp.float32(1.0 / self.burn_threshold), 0.0)
        rate = jnp.uint8(self.burn_rate)
        fuel = jnp.where(burning, fuel - jnp.minimum(fuel, rate), fuel)
        burning = (burning | (uniforms >= survival)) & (fuel > 0)
        return fuel, burning, survival

    def fire_uniforms(self, key: PRNGKey) -> Array:
        """[H, W] float32 uniforms in [0, 1) of one step's ignitions, one per cell.

        One uniform per cell and step, not one per sub-step: a cell ignites at the first
        sub-step ``t`` with ``U >= S_t``, ``S_t = prod_{s <= t} (1 - p_s)`` its survival.
        Given that it has not ignited by ``t - 1`` (``U < S_{t-1}``), ``U`` is uniform on
        ``[0, S_{t-1})``, so it ignites at ``t`` with probability ``1 - S_t / S_{t-1} =
        p_t``: the law of a fresh uniform per sub-step, with a fifth of the random bits
        (drawing them was most of a step's cost).
        """
        return jax.random.uniform(key, (self.height, self.width), jnp.float32)

    def fire_dynamics(self, fuel: Array, burning: Array, wind: Array, uniforms: Array,
                      wind_steps: Array) -> tuple[Array, Array, Array]:
        """``substeps`` sub-steps (a ``fori_loop``) given the step's uniforms.

        Args:
          fuel, burning: [H, W] maps.
          wind: [2] wind before the first sub-step.
          uniforms: [H, W] per-cell uniforms of the step (:meth:`fire_uniforms`).
          wind_steps: [S, 2] wind change after each sub-step.

        Returns:
          ``(fuel, burning, wind)`` after ``S`` sub-steps.
        """
        fuel, burning, wind, _ = self._substeps(fuel, burning, wind, uniforms,
                                                jnp.ones(uniforms.shape, jnp.float32), wind_steps)
        return fuel, burning, wind

    def _substeps(self, fuel, burning, wind, uniforms, survival, wind_steps):
        """:meth:`fire_dynamics` from a given survival map: ``(fuel, burning, wind, survival)``."""

        def body(t, carry):
            fuel, burning, wind, survival = carry
            fuel, burning, survival = self.fire_step(fuel, burning, wind, uniforms, survival)
            return fuel, burning, wind + wind_steps[t], survival

        init = (fuel, burning, jnp.asarray(wind, jnp.float32), survival)
        return jax.lax.fori_loop(0, wind_steps.shape[0], body, init)

    def clear_window(self, action: Array) -> Array:
        """[H, W] bool cells within ``clear_radius`` (Chebyshev) of the action's cell."""
        r, c = jnp.divmod(jnp.asarray(action, jnp.int32), self.width)
        rows = jnp.abs(jnp.arange(self.height) - r) <= self.clear_radius
        cols = jnp.abs(jnp.arange(self.width) - c) <= self.clear_radius
        return rows[:, None] & cols[None, :]

    def clear(self, fuel: Array, burning: Array, action: Array) -> Array:
        """Fuel after clearing around ``action``: keep-out cells are untouched, and so are
        burning cells unless ``clear_burning``."""
        cleared = self.clear_window(action) & ~jnp.asarray(self.keepout)
        if not self.clear_burning:
            cleared = cleared & ~burning
        return jnp.where(cleared, jnp.uint8(0), fuel)

    def _breach(self, burning: Array, counters: Array) -> tuple[Array, Array]:
        """``(reward, counters)`` after charging every live zone that holds fire."""
        held = jnp.stack([jnp.any(burning[r0 : r1 + 1, c0 : c1 + 1]) for r0, r1, c0, c1 in self.zone_bounds.tolist()])
        hit = held & (counters > 0)
        reward = -jnp.float32(self.breach_cost) * jnp.sum(jnp.where(hit, counters, 0)).astype(jnp.float32)
        return reward, jnp.where(hit, 0, counters)

    def _advance(self, key: PRNGKey, state: WildfireState, action: Array):
        """Dynamics of one step: ``(next_state, reward)``."""
        fire_key, wind_key = jax.random.split(key)
        fuel, burning = decode_cells(state.cells)
        if self.clear_timing == "before":
            fuel = self.clear(fuel, burning, action)
        uniforms = self.fire_uniforms(fire_key)
        wind_steps = jax.random.uniform(wind_key, (self.substeps, 2), jnp.float32,
                                        -self.wind_step, self.wind_step)
        fuel, burning, wind = self.fire_dynamics(fuel, burning, state.wind, uniforms, wind_steps)
        if self.clear_timing == "after":
            fuel = self.clear(fuel, burning, action)
        counters = jnp.maximum(state.counters - self.substeps, 0)
        reward, counters = self._breach(burning, counters)
        return WildfireState(cells=encode_cells(fuel, burning), wind=wind, counters=counters), reward
