"""Grid helpers shared by the grid tasks (row-major cells, ``c = i * W + j``)."""

from __future__ import annotations

import jax.numpy as jnp

from pajax.types import Array

__all__ = ["distance_to"]

_FAR = 1e9  # squared distance standing for "no marked cell"


def distance_to(marked: Array) -> tuple[Array, Array]:
    """``(d [H, W], any [])``: the exact Euclidean distance of every cell to the nearest
    ``marked`` ([H, W] bool) cell, by the separable two-pass transform (O(H W (H + W)));
    where no cell is marked, ``d`` is ``sqrt(1e9)``-sized and ``any`` False."""
    height, width = marked.shape
    rows = jnp.arange(height, dtype=jnp.float32)
    cols = jnp.arange(width, dtype=jnp.float32)
    drow2 = jnp.square(rows[:, None] - rows[None, :])  # [i, i']
    dcol2 = jnp.square(cols[:, None] - cols[None, :])  # [j, j']
    # Pass 1: g[i, j'] = min over marked (i', j') of (i - i')^2.
    g = jnp.min(jnp.where(marked[None, :, :], drow2[:, :, None], _FAR), axis=1)
    # Pass 2: d2[i, j] = min over j' of g[i, j'] + (j - j')^2.
    d2 = jnp.min(g[:, None, :] + dcol2[None, :, :], axis=2)
    return jnp.sqrt(d2), jnp.any(marked)
