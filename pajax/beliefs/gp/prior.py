"""The grid GP prior: a zero-mean stationary GP on an H x W grid, observed with noise.

Cells are row-major (``c = i * W + j``); an observation is ``y = f(c) + eps``,
``eps ~ N(0, sigma_n^2)``. The covariance is stored as an offset table
(:func:`pajax.kernels.offset_table`), so a kernel row is a slice and the covariance of
a few cells is a gather, never ``exp`` calls.

Numerical floor: every solve adds a jitter of ``JITTER * k(0)`` to the noise variance,
so noise 0 and repeated cells stay finite; the effective noise variance is
``sigma_n^2 + JITTER * sigma^2``.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from pajax.checks import check_positive_float
from pajax.kernels import KernelParams, get_kernel, offset_table
from pajax.types import Array

__all__ = ["JITTER", "GridGP", "grid_gp"]

JITTER = 1e-6  # relative to the prior variance k(0), added to the noise variance


# ----------------------------------------------------------------------------- prior


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["table"],
    meta_fields=["kernel", "length_scale", "variance", "noise_std"],
)
@dataclasses.dataclass(frozen=True)
class GridGP:
    """Zero-mean GP prior on an H x W grid, observed with Gaussian noise.

    The hyperparameters are static (hashable Python floats); only the offset table is
    an array leaf. Build it with :func:`grid_gp`.

    Attributes:
      table: [2H-1, 2W-1] kernel as a function of the cell offset.
      kernel: kernel name (see :data:`pajax.kernels.KERNEL_NAMES`).
      length_scale: kernel length scale, in cells.
      variance: signal variance ``sigma^2``.
      noise_std: observation noise standard deviation ``sigma_n``.
    """

    table: Array
    kernel: str
    length_scale: float
    variance: float
    noise_std: float

    @property
    def height(self) -> int:
        return (self.table.shape[0] + 1) // 2

    @property
    def width(self) -> int:
        return (self.table.shape[1] + 1) // 2

    @property
    def num_cells(self) -> int:
        return self.height * self.width

    @property
    def params(self) -> KernelParams:
        return KernelParams(jnp.float32(self.variance), jnp.float32(self.length_scale))

    @property
    def noise_var(self) -> float:
        return self.noise_std**2


def grid_gp(
    kernel: str,
    *,
    height: int,
    width: int,
    length_scale: float,
    variance: float = 1.0,
    noise_std: float,
) -> GridGP:
    """Builds the GP prior of an H x W grid.

    Args:
      kernel: "exponential", "squared_exponential" or "authors".
      height: H >= 1 grid rows.
      width: W >= 1 grid columns.
      length_scale: ell > 0, in cells.
      variance: signal variance > 0.
      noise_std: observation noise standard deviation >= 0.

    Returns:
      The prior, with its [2H-1, 2W-1] offset table.
    """
    kernel_fn = get_kernel(kernel)
    length_scale = check_positive_float(length_scale, "length_scale")
    variance = check_positive_float(variance, "variance")
    noise_std = check_positive_float(noise_std, "noise_std", allow_zero=True)
    params = KernelParams(jnp.float32(variance), jnp.float32(length_scale))
    table = offset_table(kernel_fn, params, height, width)
    return GridGP(table, kernel, length_scale, variance, noise_std)


# -------------------------------------------------------------------- offset tables


def _masked_gram(table: Array, cells: Array, mask: Array, width: int) -> Array:
    """[K, K] prior covariance of the cells; masked rows/columns zero."""
    rows, cols = jnp.divmod(cells, width)
    di = rows[None, :] - rows[:, None] + (table.shape[0] - 1) // 2
    dj = cols[None, :] - cols[:, None] + (table.shape[1] - 1) // 2
    both = mask[:, None] & mask[None, :]
    return jnp.where(both, table[di, dj], 0.0)


def _prior_cross(table: Array, cells: Array, cell: Array, height: int, width: int) -> Array:
    """[K] prior covariance ``k(cells[k], cell)`` of K cells with one cell, gathered."""
    rows, cols = jnp.divmod(cells, width)
    r, c = jnp.divmod(cell, width)
    return table[rows - r + height - 1, cols - c + width - 1]
