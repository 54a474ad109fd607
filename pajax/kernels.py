"""Stationary covariance kernels and their grid offset tables.

Three isotropic kernels of the distance ``r = |x1 - x2|``:

* ``exponential``: ``sigma^2 exp(-r / ell)``, the paper's "linear-exponential"
  (Matern-1/2, Ornstein-Uhlenbeck).
* ``squared_exponential``: ``sigma^2 exp(-r^2 / (2 ell^2))``.
* ``authors``: ``sigma^2 exp(-r^2 / ell)``, what the authors' ``LEIso`` computed (it
  received the squared distance); a squared exponential with ``ell_SE = sqrt(ell / 2)``.

A kernel is defined on one pair of points and vmapped to matrices (:func:`gram`). On a
grid a stationary kernel depends only on the offset between two cells, so
:func:`offset_table` evaluates it once per offset and :func:`kernel_row` slices the
covariance of one cell with every cell out of that table (no ``exp`` in the hot path).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from pajax.checks import check, check_one_of, check_positive_int
from pajax.types import Array

__all__ = [
    "KERNEL_NAMES",
    "KernelFn",
    "KernelParams",
    "authors_kernel",
    "exponential",
    "get_kernel",
    "gram",
    "grid_coords",
    "kernel_row",
    "offset_table",
    "squared_exponential",
]


class KernelParams(NamedTuple):
    """Kernel hyperparameters (a differentiable pytree).

    Attributes:
      variance: [] signal variance ``sigma^2`` (the kernel's value at r = 0).
      length_scale: [] length scale ``ell`` (in grid cells for grid kernels).
    """

    variance: Array
    length_scale: Array


KernelFn = Callable[[Array, Array, KernelParams], Array]


def _squared_distance(x1: Array, x2: Array) -> Array:
    """Squared Euclidean distance of two points [D] -> []."""
    diff = jnp.asarray(x1) - jnp.asarray(x2)
    return jnp.sum(diff * diff)


def _safe_distance(x1: Array, x2: Array) -> Array:
    """Euclidean distance [D], [D] -> [] whose gradient is 0 (not NaN) at r = 0."""
    sq = _squared_distance(x1, x2)
    positive = sq > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def exponential(x1: Array, x2: Array, params: KernelParams) -> Array:
    """Exponential kernel ``sigma^2 exp(-r / ell)`` of two points [D] -> []."""
    return params.variance * jnp.exp(-_safe_distance(x1, x2) / params.length_scale)


def squared_exponential(x1: Array, x2: Array, params: KernelParams) -> Array:
    """Squared-exponential kernel ``sigma^2 exp(-r^2 / (2 ell^2))`` [D], [D] -> []."""
    scaled = _squared_distance(x1, x2) / (2.0 * params.length_scale**2)
    return params.variance * jnp.exp(-scaled)


def authors_kernel(x1: Array, x2: Array, params: KernelParams) -> Array:
    """Authors' LEIso as run, ``sigma^2 exp(-r^2 / ell)``: [D], [D] -> []."""
    return params.variance * jnp.exp(-_squared_distance(x1, x2) / params.length_scale)


_KERNELS: dict[str, KernelFn] = {
    "exponential": exponential,
    "squared_exponential": squared_exponential,
    "authors": authors_kernel,
}
KERNEL_NAMES = tuple(_KERNELS)


def get_kernel(name: str) -> KernelFn:
    """Returns the kernel function called ``name`` (one of :data:`KERNEL_NAMES`)."""
    return _KERNELS[check_one_of(name, "kernel", KERNEL_NAMES)]


def gram(kernel_fn: KernelFn, params: KernelParams, x1: Array, x2: Array) -> Array:
    """Kernel matrix between two point sets.

    Args:
      kernel_fn: a single-pair kernel such as :func:`exponential`.
      params: kernel hyperparameters.
      x1: [n, D] points.
      x2: [m, D] points.

    Returns:
      [n, m] matrix ``K[a, b] = kernel_fn(x1[a], x2[b], params)``.
    """
    x1, x2 = jnp.asarray(x1), jnp.asarray(x2)
    check(x1.ndim == 2 and x2.ndim == 2 and x1.shape[1] == x2.shape[1], "x1, x2",
          f"must be [n, D] and [m, D] point sets, got {x1.shape} and {x2.shape}")
    row = jax.vmap(kernel_fn, in_axes=(None, 0, None))
    return jax.vmap(row, in_axes=(0, None, None))(x1, x2, params)


def _check_grid_size(height: int, width: int) -> None:
    check_positive_int(height, "height")
    check_positive_int(width, "width")


def grid_coords(height: int, width: int) -> Array:
    """Row-major coordinates of an H x W grid: cell ``i * W + j`` -> (i, j), [N, 2]."""
    _check_grid_size(height, width)
    rows, cols = jnp.meshgrid(jnp.arange(height), jnp.arange(width), indexing="ij")
    return jnp.stack([rows.ravel(), cols.ravel()], axis=-1).astype(jnp.float32)


def offset_table(
    kernel_fn: KernelFn, params: KernelParams, height: int, width: int
) -> Array:
    """The kernel as a function of the offset between two cells of an H x W grid.

    Args:
      kernel_fn: a single-pair kernel.
      params: kernel hyperparameters.
      height: H, number of grid rows.
      width: W, number of grid columns.

    Returns:
      [2H-1, 2W-1] table ``T[di + H - 1, dj + W - 1] = k((0, 0), (di, dj))``.
    """
    _check_grid_size(height, width)
    di = jnp.arange(-(height - 1), height, dtype=jnp.float32)
    dj = jnp.arange(-(width - 1), width, dtype=jnp.float32)
    offsets = jnp.stack(jnp.meshgrid(di, dj, indexing="ij"), axis=-1).reshape(-1, 2)
    origin = jnp.zeros((1, 2), jnp.float32)
    return gram(kernel_fn, params, offsets, origin).reshape(
        2 * height - 1, 2 * width - 1
    )


def kernel_row(table: Array, cell: Array, height: int, width: int) -> Array:
    """Covariance of one cell with every cell of the grid, sliced from the offset table.

    Args:
      table: [2H-1, 2W-1] offset table from :func:`offset_table`.
      cell: [] int row-major cell index ``i * W + j``.
      height: H.
      width: W.

    Returns:
      [N] row ``k(cell, c)`` for every cell ``c``, N = H * W.
    """
    check(table.shape == (2 * height - 1, 2 * width - 1), "table",
          f"must have shape {(2 * height - 1, 2 * width - 1)} for a {height} x {width} grid, got {table.shape}")
    i, j = jnp.divmod(jnp.asarray(cell, jnp.int32), width)
    block = jax.lax.dynamic_slice(
        table, (height - 1 - i, width - 1 - j), (height, width)
    )
    return block.reshape(height * width)
