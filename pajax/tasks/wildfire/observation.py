"""The wind measurement and the observation codec (package docstring, "Observations").

An observation is one ``uint8`` array: a 28-byte header of seven int32 (the two wind
codes, the bits of ``sigma`` as float32, the four counters), then the ``H W`` cell codes.
:class:`WindMeasurement` is mixed into :class:`~pajax.tasks.wildfire.task.Wildfire`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pajax.tasks.wildfire.state import WildfireState, decode_cells
from pajax.types import Array, PRNGKey

__all__ = ["HEADER_BYTES", "NOISE_DIRECTIONS", "WildfireObs", "WindMeasurement"]

NOISE_DIRECTIONS = ("paper", "authors")
HEADER_BYTES = 28  # seven int32: wind codes [2], sigma bits, counters [4]


class WildfireObs(NamedTuple):
    """A decoded observation (:meth:`Wildfire.decode_obs`).

    Attributes:
      wind: [2] float32 measured wind (rounded to ``obs_resolution``).
      codes: [2] int32 the measurement in units of ``obs_resolution``.
      noise_std: [] float32 sigma of the measurement.
      counters: [4] int32.
      cells: [H, W] uint8 cell codes after the step.
    """

    wind: Array
    codes: Array
    noise_std: Array
    counters: Array
    cells: Array


class WindMeasurement:
    """The noisy wind measurement, its likelihood, and the bytes of an observation."""

    @property
    def obs_size(self) -> int:
        """Bytes of an observation: the header and one code per cell."""
        return HEADER_BYTES + self.num_cells

    # ------------------------------------------------------------------ measurement
    def distance_to_fire(self, cells: Array, action: Array) -> Array:
        """[] float32 Euclidean distance from the action's cell to the nearest burning cell
        (``inf`` if none burns)."""
        _, burning = decode_cells(cells)
        r, c = jnp.divmod(jnp.asarray(action, jnp.int32), self.width)
        dr = (jnp.arange(self.height) - r).astype(jnp.float32) ** 2
        dc = (jnp.arange(self.width) - c).astype(jnp.float32) ** 2
        d2 = jnp.min(jnp.where(burning, dr[:, None] + dc[None, :], jnp.inf))
        return jnp.sqrt(d2)

    def noise_std(self, distance: Array) -> Array:
        """sigma of the wind measurement at fire distance ``distance`` (see the module docstring)."""
        distance = jnp.asarray(distance, jnp.float32)
        if self.noise_direction == "paper":
            ramp = distance / self.noise_range
        else:
            ramp = (self.noise_range - distance) / self.noise_range
        return jnp.float32(self.noise_floor) + jnp.float32(self.noise_gain) * jnp.clip(ramp, 0.0, 1.0)

    def measurement_var(self, noise_std: Array) -> Array:
        """Variance per component of the rounded measurement: ``sigma^2 + res^2 / 12``."""
        return jnp.square(noise_std) + jnp.float32(self.obs_resolution**2 / 12.0)

    def _measure(self, key: PRNGKey, wind: Array, noise_std: Array) -> Array:
        """[2] int32 codes of ``round((wind + sigma eps) / obs_resolution)``."""
        raw = wind + noise_std * jax.random.normal(key, (2,), jnp.float32)
        return jnp.round(raw / jnp.float32(self.obs_resolution)).astype(jnp.int32)

    def encode_obs(self, codes: Array, noise_std: Array, counters: Array, cells: Array) -> Array:
        """[obs_size] uint8: header (int32 codes [2], sigma bits, counters [4]), then cells."""
        sigma_bits = jax.lax.bitcast_convert_type(jnp.asarray(noise_std, jnp.float32), jnp.int32)
        header = jnp.concatenate([codes.astype(jnp.int32), sigma_bits[None], counters.astype(jnp.int32)])
        header = jax.lax.bitcast_convert_type(header, jnp.uint8).reshape(HEADER_BYTES)
        return jnp.concatenate([header, cells.reshape(self.num_cells).astype(jnp.uint8)])

    def decode_obs(self, obs: Array) -> WildfireObs:
        """The fields of an observation (see :meth:`encode_obs`)."""
        header = jax.lax.bitcast_convert_type(obs[:HEADER_BYTES].reshape(7, 4), jnp.int32)
        codes = header[:2]
        return WildfireObs(
            wind=codes.astype(jnp.float32) * jnp.float32(self.obs_resolution),
            codes=codes,
            noise_std=jax.lax.bitcast_convert_type(header[2], jnp.float32),
            counters=header[3:],
            cells=obs[HEADER_BYTES:].reshape(self.height, self.width),
        )

    def obs_weight(self, ctx, state: WildfireState, action: Array, next_state: WildfireState,
                   obs: Array) -> Array:
        """Gaussian density of the measured wind under ``next_state``'s wind, with the
        sigma of ``(state, action)``: ``N(o_w; w', v I)``, ``v`` = :meth:`measurement_var`."""
        measured = self.decode_obs(obs).wind
        var = self.measurement_var(self.noise_std(self.distance_to_fire(state.cells, action)))
        err2 = jnp.sum(jnp.square(measured - next_state.wind))
        return jnp.exp(-0.5 * err2 / var) / (2.0 * jnp.pi * var)

    def obs_key(self, obs: np.ndarray) -> tuple[int, int]:
        """The two wind codes (measurement / obs_resolution, or re-rounded to
        ``obs_key_resolution``): the tree branches on the wind only."""
        header = np.frombuffer(np.ascontiguousarray(np.asarray(obs, np.uint8)[:8]).tobytes(), np.int32)
        if self.obs_key_resolution is None:
            return int(header[0]), int(header[1])
        scale = self.obs_resolution / self.obs_key_resolution
        return tuple(int(k) for k in np.round(header.astype(np.float64) * scale))
