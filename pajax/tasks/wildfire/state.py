"""The wildfire state and its cell codes (package docstring, "State encoding").

The maps are one ``uint8`` code per cell: fuel in bits 0-6 (at most 127) and the burning
flag in bit 7; a state is the codes, the wind and the four keep-out counters.
"""

from __future__ import annotations

import chex
import jax.numpy as jnp
import numpy as np

from pajax.types import Array

__all__ = ["NUM_ZONES", "WildfireState", "decode_cells", "encode_cells", "episode_loss"]

NUM_ZONES = 4
_BURN_BIT = 128
_FUEL_MASK = 127


# ----------------------------------------------------------------------------- encoding
def encode_cells(fuel: Array, burning: Array) -> Array:
    """One uint8 code per cell: ``fuel`` (0..127) in bits 0-6, ``burning`` in bit 7."""
    return (fuel.astype(jnp.uint8) & _FUEL_MASK) | (burning.astype(jnp.uint8) << 7)


def decode_cells(cells: Array) -> tuple[Array, Array]:
    """``(fuel uint8, burning bool)`` of cell codes (any shape)."""
    return cells & jnp.uint8(_FUEL_MASK), cells >= _BURN_BIT


def episode_loss(rewards) -> float:
    """The paper's loss of an episode: minus its undiscounted total reward (>= 0)."""
    return 0.0 - float(np.sum(np.asarray(rewards, np.float64)))  # 0.0, not -0.0, without breaches


@chex.dataclass(frozen=True)
class WildfireState:
    """A full state (true environment and simulations alike).

    Attributes:
      cells: [H, W] uint8 cell codes (fuel and burning flag, :func:`encode_cells`).
      wind: [2] float32 (row, column) wind.
      counters: [4] int32 keep-out counters.
    """

    cells: Array
    wind: Array
    counters: Array
