"""Gaussian-process belief over an H x W grid: prior, incremental posterior, sampling.

The prior is a zero-mean stationary GP on the cells of a row-major grid (cell
``c = i * W + j``), observed through Gaussian noise ``y = f(c) + eps``,
``eps ~ N(0, sigma_n^2)``. Its covariance is stored as an offset table
(:func:`pajax.kernels.offset_table`), so a kernel row is a slice, not N ``exp`` calls.

A :class:`GPBelief` is the posterior given up to ``C`` observations (fixed capacity +
mask). It keeps the latent mean and variance at every cell and the normalised
posterior covariance columns ("factors") of its observations, ``Sigma = K - F^T F``,
so one more observation is a rank-one update in O(N * C) (:func:`condition`) and a
tree path of K more points is one rank-K block update (:func:`condition_path`).

Numerical floor: every solve adds a jitter of ``JITTER * k(0)`` to the noise variance,
so noise 0 and repeated cells stay finite; the effective noise variance is
``sigma_n^2 + JITTER * sigma^2``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax

from pajax.kernels import (
    KernelParams,
    get_kernel,
    gram,
    kernel_row,
    offset_table,
)
from pajax.types import Array, PRNGKey

__all__ = [
    "JITTER",
    "PathFactor",
    "FieldEmbedding",
    "GPBelief",
    "GridGP",
    "HyperparameterFit",
    "condition",
    "condition_many",
    "condition_path",
    "field_embedding",
    "fit_hyperparameters",
    "grid_gp",
    "init_belief",
    "log_marginal_likelihood",
    "path_conditional",
    "path_factor",
    "posterior_mean_var",
    "predict",
    "sample_at",
    "sample_field",
    "sample_path_at",
]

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


def _positive_float(name: str, value: float, *, allow_zero: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}: expected a finite value {bound}, got {value!r}")
    return value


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
    length_scale = _positive_float("length_scale", length_scale)
    variance = _positive_float("variance", variance)
    noise_std = _positive_float("noise_std", noise_std, allow_zero=True)
    params = KernelParams(jnp.float32(variance), jnp.float32(length_scale))
    table = offset_table(kernel_fn, params, height, width)
    return GridGP(table, kernel, length_scale, variance, noise_std)


# ---------------------------------------------------------------------------- belief


@chex.dataclass(frozen=True)
class GPBelief:
    """GP posterior over a grid given up to C observations (fixed capacity C).

    Every field is an array, so a belief can be vmapped and passed through jit without
    retracing; H, W, N and C come from the shapes.

    Attributes:
      table: [2H-1, 2W-1] prior offset table.
      noise_var: [] observation noise variance ``sigma_n^2``.
      mean: [N] latent posterior mean.
      var: [N] latent posterior variance.
      factors: [C, N] normalised posterior covariance columns; rows >= count are zero.
      cells: [C] int32 observed cells (0 where unused).
      values: [C] observed values (0 where unused).
      mask: [C] bool, True for the ``count`` used slots.
      count: [] int32 number of observations.
      overflowed: [] bool, True once an observation was dropped because C was full.
    """

    table: Array
    noise_var: Array
    mean: Array
    var: Array
    factors: Array
    cells: Array
    values: Array
    mask: Array
    count: Array
    overflowed: Array

    @property
    def height(self) -> int:
        return (self.table.shape[-2] + 1) // 2

    @property
    def width(self) -> int:
        return (self.table.shape[-1] + 1) // 2

    @property
    def capacity(self) -> int:
        return self.factors.shape[-2]

    @property
    def prior_var(self) -> Array:
        """[] the prior variance k(0)."""
        return self.table[self.height - 1, self.width - 1]


def init_belief(gp: GridGP, capacity: int) -> GPBelief:
    """The prior as a belief with room for ``capacity`` observations.

    Args:
      gp: the prior.
      capacity: C >= 1, the most observations the belief can hold.

    Returns:
      Mean 0, variance k(0) at every cell, zero factors, empty buffers.
    """
    if int(capacity) != capacity or capacity < 1:
        raise ValueError(f"capacity: expected a positive integer, got {capacity!r}")
    n = gp.num_cells
    return GPBelief(
        table=jnp.copy(
            gp.table
        ),  # own buffer: donating the belief must not free the prior's
        noise_var=jnp.float32(gp.noise_var),
        mean=jnp.zeros(n, jnp.float32),
        var=jnp.full(n, gp.variance, jnp.float32),
        factors=jnp.zeros((capacity, n), jnp.float32),
        cells=jnp.zeros(capacity, jnp.int32),
        values=jnp.zeros(capacity, jnp.float32),
        mask=jnp.zeros(capacity, bool),
        count=jnp.int32(0),
        overflowed=jnp.bool_(False),
    )


# ------------------------------------------------------------------- input checks


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _check_cells(name: str, cells, num_cells: int, ndim: int) -> None:
    """Shape (always) and range (when concrete) of cell indices."""
    shape = jnp.shape(cells)
    if len(shape) != ndim:
        raise ValueError(f"{name}: expected {ndim} dimension(s), got shape {shape}")
    if not jnp.issubdtype(jnp.result_type(cells), jnp.integer):
        raise ValueError(
            f"{name}: expected integer cell indices, got {jnp.result_type(cells)}"
        )
    if _is_concrete(cells):
        arr = np.asarray(cells)
        if arr.size and (arr.min() < 0 or arr.max() >= num_cells):
            raise ValueError(
                f"{name}: cell indices must lie in [0, {num_cells}), got {arr}"
            )


def _check_values(name: str, values, shape: tuple[int, ...]) -> None:
    """Shape (always) and finiteness (when concrete) of observed values."""
    if jnp.shape(values) != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {jnp.shape(values)}")
    if _is_concrete(values) and not np.all(np.isfinite(np.asarray(values))):
        raise ValueError(f"{name}: values must be finite (no NaN or inf)")


def _check_mask(mask, shape: tuple[int, ...]) -> Array:
    """Checks the shape of a mask; returns it as a bool array."""
    if jnp.shape(mask) != shape:
        raise ValueError(f"mask: expected shape {shape}, got {jnp.shape(mask)}")
    return jnp.asarray(mask, bool)


def _check_room(belief: GPBelief, extra: int) -> None:
    """Raises eagerly when a concrete belief has no room for ``extra`` observations."""
    if jnp.ndim(belief.count) != 0:
        raise ValueError(
            "belief: expected one (unbatched) belief; vmap the call instead"
        )
    if _is_concrete(belief.count) and int(belief.count) + extra > belief.capacity:
        raise ValueError(
            f"belief: observation buffer full ({int(belief.count)} of capacity "
            f"{belief.capacity}, {extra} more requested); use a larger capacity"
        )


def _check_path(belief: GPBelief, cells, values, mask) -> tuple[Array, Array, Array]:
    """Validates a path of K points; returns (cells int32, values, mask bool)."""
    _check_cells("cells", cells, belief.var.shape[-1], ndim=1)
    k = jnp.shape(cells)[0]
    _check_values("values", values, (k,))
    mask = _check_mask(mask, (k,))
    return jnp.asarray(cells, jnp.int32), jnp.asarray(values, belief.mean.dtype), mask


# ------------------------------------------------------------- rank-one conditioning


def _rank_one_update(
    belief: GPBelief, cell: Array, value: Array, active: Array
) -> GPBelief:
    """One observation as a rank-one update; a no-op unless ``active`` (and room)."""
    height, width = belief.height, belief.width
    slot = belief.count
    has_room = slot < belief.capacity
    apply = active & has_room
    proj = jax.lax.dynamic_index_in_dim(belief.factors, cell, axis=1, keepdims=False)
    column = kernel_row(belief.table, cell, height, width) - proj @ belief.factors
    cell_var = jax.lax.dynamic_index_in_dim(belief.var, cell, keepdims=False)
    innovation_var = cell_var + belief.noise_var + JITTER * belief.prior_var
    scale = jnp.where(apply, jax.lax.rsqrt(innovation_var), 0.0)
    factor = column * scale
    residual = value - jax.lax.dynamic_index_in_dim(belief.mean, cell, keepdims=False)
    row = jnp.minimum(slot, belief.capacity - 1)
    old_row = jax.lax.dynamic_index_in_dim(belief.factors, row, axis=0, keepdims=False)
    new_row = jnp.where(apply, factor, old_row)
    return belief.replace(
        mean=belief.mean + factor * (residual * scale),
        var=jnp.maximum(belief.var - factor * factor, 0.0),
        factors=jax.lax.dynamic_update_index_in_dim(
            belief.factors, new_row, row, axis=0
        ),
        cells=belief.cells.at[row].set(jnp.where(apply, cell, belief.cells[row])),
        values=belief.values.at[row].set(jnp.where(apply, value, belief.values[row])),
        mask=belief.mask.at[row].set(apply | belief.mask[row]),
        count=slot + apply.astype(jnp.int32),
        overflowed=belief.overflowed | (active & ~has_room),
    )


def condition(belief: GPBelief, cell: Array, value: Array) -> GPBelief:
    """Conditions the belief on one noisy observation ``value`` at ``cell``, O(N * C).

    When the buffer is full: a concrete (eager) belief raises ``ValueError``; inside
    jit/vmap the observation is dropped, the belief is returned unchanged except that
    ``overflowed`` becomes True.

    For speed, jit with the belief donated so the factor row is written in place:
    ``jax.jit(condition, donate_argnums=0)`` (the donated belief is freed; every belief
    from :func:`init_belief` owns its buffers, so the prior is unaffected).

    Args:
      belief: the current posterior.
      cell: [] int cell index.
      value: [] observed value.

    Returns:
      The posterior given one more observation.
    """
    _check_cells("cell", cell, belief.var.shape[-1], ndim=0)
    _check_values("value", value, ())
    _check_room(belief, 1)
    cell = jnp.asarray(cell, jnp.int32)
    value = jnp.asarray(value, belief.mean.dtype)
    return _rank_one_update(belief, cell, value, jnp.bool_(True))


def condition_many(
    belief: GPBelief, cells: Array, values: Array, mask: Array | None = None
) -> GPBelief:
    """Conditions on k observations in sequence (a scan of rank-one updates).

    Args:
      belief: the current posterior.
      cells: [k] int cell indices.
      values: [k] observed values.
      mask: optional [k] bool; False entries are skipped.

    Returns:
      The posterior given the observations (see :func:`condition` for a full buffer).
    """
    _check_cells("cells", cells, belief.var.shape[-1], ndim=1)
    k = jnp.shape(cells)[0]
    _check_values("values", values, (k,))
    mask = _check_mask(jnp.ones(k, bool) if mask is None else mask, (k,))
    extra = int(np.sum(np.asarray(mask))) if _is_concrete(mask) else 0
    _check_room(belief, extra)

    def step(carry, inputs):
        return _rank_one_update(carry, *inputs), None

    inputs = (
        jnp.asarray(cells, jnp.int32),
        jnp.asarray(values, belief.mean.dtype),
        mask,
    )
    belief, _ = jax.lax.scan(step, belief, inputs)
    return belief


def predict(belief: GPBelief, cell: Array) -> tuple[Array, Array]:
    """Latent posterior mean and variance at one cell, O(1): ([], [])."""
    _check_cells("cell", cell, belief.var.shape[-1], ndim=0)
    return belief.mean[cell], belief.var[cell]


# ------------------------------------------------------ direct solve (reference)


def _masked_gram(table: Array, cells: Array, mask: Array, width: int) -> Array:
    """[K, K] prior covariance of the cells; masked rows/columns zero."""
    rows, cols = jnp.divmod(cells, width)
    di = rows[None, :] - rows[:, None] + (table.shape[0] - 1) // 2
    dj = cols[None, :] - cols[:, None] + (table.shape[1] - 1) // 2
    both = mask[:, None] & mask[None, :]
    return jnp.where(both, table[di, dj], 0.0)


def _innovation_cholesky(cov: Array, mask: Array, noise: Array) -> Array:
    """Cholesky of ``cov + noise I`` with masked entries replaced by the identity."""
    diag = jnp.where(mask, noise, 1.0)
    return jnp.linalg.cholesky(cov + jnp.diag(diag))


def _solve_lower(chol: Array, rhs: Array) -> Array:
    """``chol^-1 rhs`` for a small [K, K] lower factor and a wide [K, N] right side.

    Inverts the factor and multiplies: XLA's CPU triangular solve with a wide right side
    is ~100x slower than this matmul (15 ms vs 0.1 ms at K = 8, N = 10,000).
    """
    eye = jnp.eye(chol.shape[0], dtype=chol.dtype)
    return jax.scipy.linalg.solve_triangular(chol, eye, lower=True) @ rhs


def posterior_mean_var(
    gp: GridGP, cells: Array, values: Array, mask: Array
) -> tuple[Array, Array]:
    """Posterior from scratch by a direct Cholesky solve (the reference / cold start).

    Args:
      gp: the prior (a :class:`GridGP`; a :class:`GPBelief` also works, its prior is
        used and its observations are ignored).
      cells: [C] int observed cells.
      values: [C] observed values.
      mask: [C] bool, False entries are ignored.

    Returns:
      ([N], [N]) latent posterior mean and variance.
    """
    height = (gp.table.shape[0] + 1) // 2
    width = (gp.table.shape[1] + 1) // 2
    _check_cells("cells", cells, height * width, ndim=1)
    k = jnp.shape(cells)[0]
    _check_values("values", values, (k,))
    mask = _check_mask(mask, (k,))
    cells = jnp.asarray(cells, jnp.int32)
    prior_var = gp.table[height - 1, width - 1]
    rows = jax.vmap(kernel_row, in_axes=(None, 0, None, None))(
        gp.table, cells, height, width
    )
    rows = jnp.where(mask[:, None], rows, 0.0)
    noise = gp.noise_var + JITTER * prior_var
    chol = _innovation_cholesky(_masked_gram(gp.table, cells, mask, width), mask, noise)
    whitened = _solve_lower(chol, rows)
    residual = jax.scipy.linalg.solve_triangular(
        chol, jnp.where(mask, values, 0.0), lower=True
    )
    mean = residual @ whitened
    var = jnp.maximum(prior_var - jnp.sum(whitened * whitened, axis=0), 0.0)
    return mean, var


# --------------------------------------------------------------- path (rank-K) updates


def _path_system(
    belief: GPBelief, cells: Array, values: Array, mask: Array, proj: Array
):
    """Cholesky of the path's innovation covariance and its whitened residual.

    Args:
      proj: [C, K] factors at the path cells, ``F[:, cells]``.

    Returns:
      (chol [K, K], whitened residual [K]) of ``Sigma_b(Z, Z) + noise I``, masked.
    """
    prior_cov = _masked_gram(belief.table, cells, mask, belief.width)
    cov = jnp.where(mask[:, None] & mask[None, :], prior_cov - proj.T @ proj, 0.0)
    noise = belief.noise_var + JITTER * belief.prior_var
    chol = _innovation_cholesky(cov, mask, noise)
    residual = jnp.where(mask, values - belief.mean[cells], 0.0)
    return chol, jax.scipy.linalg.solve_triangular(chol, residual, lower=True)


def condition_path(
    belief: GPBelief, cells: Array, values: Array, mask: Array
) -> tuple[Array, Array]:
    """Mean and variance at every cell given the belief and K more points, one block.

    A rank-K update that stores no factors: what a tree node needs for scoring
    (node belief = root belief + the points of its path). O(N * C * K + N * K^2).

    Args:
      belief: the root posterior.
      cells: [K] int path cells (repeats allowed).
      values: [K] path observations.
      mask: [K] bool, False entries are ignored.

    Returns:
      ([N], [N]) latent posterior mean and variance.
    """
    cells, values, mask = _check_path(belief, cells, values, mask)
    rows = jax.vmap(kernel_row, in_axes=(None, 0, None, None))(
        belief.table, cells, belief.height, belief.width
    )
    proj = belief.factors[:, cells]
    cross = jnp.where(mask[:, None], rows - proj.T @ belief.factors, 0.0)  # [K, N]
    chol, residual = _path_system(belief, cells, values, mask, proj)
    gain = _solve_lower(chol, cross)  # [K, N]
    mean = belief.mean + residual @ gain
    var = jnp.maximum(belief.var - jnp.sum(gain * gain, axis=0), 0.0)
    return mean, var


class PathFactor(NamedTuple):
    """A path's innovation factor, for extending the path one point at a time.

    Attributes:
      inv_chol: [K, K] inverse of the Cholesky factor of ``Sigma_b(Z, Z) + noise I``
        (identity rows/columns at masked entries).
      whitened: [K] ``inv_chol @ (z - mean_b(Z))`` (0 at masked entries).
      proj: [C, K] the belief's factors at the path cells, ``F[:, Z]``.
    """

    inv_chol: Array
    whitened: Array
    proj: Array


def path_factor(belief: GPBelief, cells: Array, values: Array, mask: Array) -> PathFactor:
    """The factor of K path points given the belief (see :class:`PathFactor`).

    With it, the conditional at a new cell ``c`` is ``g = inv_chol @ Sigma_b(Z, c)``,
    mean ``mean_b(c) + g @ whitened``, variance ``var_b(c) - g @ g``, in O(C K + K^2),
    and appending the point to the path is one new row of ``inv_chol``.
    """
    cells, values, mask = _check_path(belief, cells, values, mask)
    proj = belief.factors[:, cells]
    chol, whitened = _path_system(belief, cells, values, mask, proj)
    inv_chol = _solve_lower(chol, jnp.eye(chol.shape[0], dtype=chol.dtype))
    return PathFactor(inv_chol, whitened, jnp.where(mask[None, :], proj, 0.0))


def path_conditional(
    belief: GPBelief, cells: Array, values: Array, mask: Array, cell: Array
) -> tuple[Array, Array]:
    """Latent mean and variance at ONE cell given the belief and K path points.

    O(C * K^2 + K^3), never touching all N cells: the lazy conditional of a simulation
    that holds only the cells it has drawn.

    Args:
      belief: the root posterior.
      cells: [K] int path cells.
      values: [K] path observations.
      mask: [K] bool, False entries are ignored.
      cell: [] int query cell.

    Returns:
      ([], []) latent conditional mean and variance at ``cell``.
    """
    cells, values, mask = _check_path(belief, cells, values, mask)
    _check_cells("cell", cell, belief.var.shape[-1], ndim=0)
    cell = jnp.asarray(cell, jnp.int32)
    proj = belief.factors[:, cells]
    query_proj = belief.factors[:, cell]
    prior_cross = _masked_gram(
        belief.table, jnp.append(cell, cells), jnp.append(True, mask), belief.width
    )[0, 1:]
    cross = jnp.where(mask, prior_cross - query_proj @ proj, 0.0)  # [K]
    chol, residual = _path_system(belief, cells, values, mask, proj)
    gain = jax.scipy.linalg.solve_triangular(chol, cross, lower=True)  # [K]
    mean = belief.mean[cell] + residual @ gain
    var = jnp.maximum(belief.var[cell] - gain @ gain, 0.0)
    return mean, var


def _noisy_draw(key: PRNGKey, belief: GPBelief, mean: Array, var: Array) -> Array:
    std = jnp.sqrt(var + belief.noise_var)
    return mean + std * jax.random.normal(key, (), belief.mean.dtype)


def sample_at(key: PRNGKey, belief: GPBelief, cell: Array) -> Array:
    """A noisy observation ``y = f(cell) + eps`` from the posterior predictive: []."""
    mean, var = predict(belief, cell)
    return _noisy_draw(key, belief, mean, var)


def sample_path_at(
    key: PRNGKey,
    belief: GPBelief,
    cells: Array,
    values: Array,
    mask: Array,
    cell: Array,
) -> Array:
    """A noisy observation at ``cell`` given the belief and the K path points: [].

    Drawing cells one after another, each appended to the path, has the same joint
    distribution as observing them under one draw of the field.
    """
    mean, var = path_conditional(belief, cells, values, mask, cell)
    return _noisy_draw(key, belief, mean, var)


# ------------------------------------------------------------------- the true field


class FieldEmbedding(NamedTuple):
    """How :func:`sample_field` draws the prior field (host-built, float32 arrays).

    Exactly one of the two factors is set.

    Attributes:
      sqrt_eigenvalues: [m1, m2] ``sqrt(max(lambda, 0) / (m1 m2))`` of the kernel's
        circulant embedding on an m1 x m2 torus, or None.
      dense_factor: [N, N] ``U sqrt(max(lambda, 0))`` of the prior covariance (small
        grids, where the torus would cost more than the dense draw), or None.
      error_bound: max abs error of the sampled covariance caused by clipping negative
        eigenvalues to 0 (0 when exact).
    """

    sqrt_eigenvalues: np.ndarray | None
    dense_factor: np.ndarray | None
    error_bound: float


_EMBEDDING_TOLERANCE = 1e-6  # max covariance error accepted, relative to sigma^2
_MAX_TORUS = 4096  # largest torus side tried
_MAX_DENSE_CELLS = 1024  # grids up to this size may use the dense factor


def _fft_size(n: int) -> int:
    """Smallest integer >= n of the form 2^a 3^b 5^c."""
    size = max(n, 1)
    while True:
        rest = size
        for p in (2, 3, 5):
            while rest % p == 0:
                rest //= p
        if rest == 1:
            return size
        size += 1


def _kernel_float64(
    kernel: str, length_scale: float, variance: float, offsets: np.ndarray
):
    """[M] float64 kernel at integer offsets [M, 2] from the origin, on the host."""
    with jax.ensure_compile_time_eval(), jax.enable_x64(True):
        params = KernelParams(np.float64(variance), np.float64(length_scale))
        cov = gram(
            get_kernel(kernel), params, offsets.astype(np.float64), np.zeros((1, 2))
        )
        return np.asarray(cov, np.float64)[:, 0]


def _torus_eigenvalues(
    kernel: str, length_scale: float, variance: float, m1: int, m2: int
) -> np.ndarray:
    """[m1, m2] float64 eigenvalues of the kernel wrapped onto an m1 x m2 torus."""
    d1 = np.minimum(np.arange(m1), m1 - np.arange(m1))
    d2 = np.minimum(np.arange(m2), m2 - np.arange(m2))
    offsets = np.stack(np.meshgrid(d1, d2, indexing="ij"), axis=-1).reshape(-1, 2)
    cov = _kernel_float64(kernel, length_scale, variance, offsets).reshape(m1, m2)
    return np.fft.fft2(cov).real


def _circulant_embedding(
    kernel, length_scale, variance, height, width
) -> FieldEmbedding:
    m1, m2 = _fft_size(2 * (height - 1)), _fft_size(2 * (width - 1))
    while True:
        eig = _torus_eigenvalues(kernel, length_scale, variance, m1, m2)
        error = float(-eig[eig < 0].sum() / eig.size)
        if error <= _EMBEDDING_TOLERANCE * variance or max(m1, m2) >= _MAX_TORUS:
            break
        m1 = min(_fft_size(int(m1 * 1.5)), _MAX_TORUS)
        m2 = min(_fft_size(int(m2 * 1.5)), _MAX_TORUS)
    sqrt_eig = np.sqrt(np.maximum(eig, 0.0) / eig.size).astype(np.float32)
    return FieldEmbedding(sqrt_eig, None, error)


def _dense_factor(kernel, length_scale, variance, height, width) -> FieldEmbedding:
    # NumPy, not grid_coords: this runs on the host, possibly while a caller traces.
    rows, cols = np.divmod(np.arange(height * width), width)
    coords = np.stack([rows, cols], axis=-1).astype(np.float64)
    offsets = (coords[:, None, :] - coords[None, :, :]).reshape(-1, 2)
    n = height * width
    cov = _kernel_float64(kernel, length_scale, variance, offsets).reshape(n, n)
    eig, vecs = np.linalg.eigh(cov)
    error = float(-eig.min()) if eig.min() < 0 else 0.0
    factor = (vecs * np.sqrt(np.maximum(eig, 0.0))).astype(np.float32)
    return FieldEmbedding(None, factor, error)


@functools.lru_cache(maxsize=32)
def _cached_embedding(kernel, length_scale, variance, height, width) -> FieldEmbedding:
    args = (kernel, length_scale, variance, height, width)
    embedding = _circulant_embedding(*args)
    torus = embedding.sqrt_eigenvalues.size
    n = height * width
    dense_cheaper = n * n < 4 * torus * np.log2(torus)
    if n <= _MAX_DENSE_CELLS and (dense_cheaper or embedding.error_bound > 0):
        dense = _dense_factor(*args)
        if dense.error_bound <= embedding.error_bound or dense_cheaper:
            embedding = dense
    if embedding.error_bound > _EMBEDDING_TOLERANCE * variance:
        warnings.warn(
            f"field sampler for {kernel} (length_scale={length_scale}) is inexact: "
            f"covariance error up to {embedding.error_bound:.2e}",
            stacklevel=3,
        )
    return embedding


def field_embedding(gp: GridGP) -> FieldEmbedding:
    """The (cached) factor used by :func:`sample_field`, built on the host in float64.

    Circulant embedding: start from the minimal torus ``2(H-1) x 2(W-1)`` and grow it
    1.5x until the negative eigenvalues (clipped to 0) change the covariance by at most
    ``1e-6 sigma^2`` (``error_bound = sum |lambda_-| / (m1 m2)``), up to a 4096 side.
    Grids of at most 1024 cells use a dense eigen-factor instead when that draw is
    cheaper (large length scales need a torus much larger than the grid). Warns when
    the error bound exceeds the tolerance.
    """
    return _cached_embedding(
        gp.kernel, gp.length_scale, gp.variance, gp.height, gp.width
    )


def sample_field(key: PRNGKey, gp: GridGP) -> Array:
    """Draws the latent field of an episode from the prior.

    Args:
      key: PRNG key.
      gp: the prior.

    Returns:
      [H, W] latent field (no observation noise).
    """
    embedding = field_embedding(gp)
    if embedding.dense_factor is not None:
        factor = jnp.asarray(embedding.dense_factor)
        draw = factor @ jax.random.normal(key, (factor.shape[1],), jnp.float32)
        return draw.reshape(gp.height, gp.width)
    sqrt_eig = jnp.asarray(embedding.sqrt_eigenvalues)
    noise = jax.random.normal(key, (2, *sqrt_eig.shape), jnp.float32)
    spectrum = sqrt_eig * jax.lax.complex(noise[0], noise[1])
    return jnp.fft.fft2(spectrum).real[: gp.height, : gp.width]


# ------------------------------------------------------------ hyperparameter fitting


def log_marginal_likelihood(
    kernel: str,
    params: KernelParams,
    noise_std: Array,
    coords: Array,
    values: Array,
    mask: Array | None = None,
) -> Array:
    """Log marginal likelihood of observations under a zero-mean GP: [].

    Differentiable in ``params`` and ``noise_std``.

    Args:
      kernel: kernel name.
      params: kernel hyperparameters.
      noise_std: [] observation noise standard deviation.
      coords: [n, D] observation locations (``grid_coords(H, W)[cells]`` on a grid).
      values: [n] observations.
      mask: optional [n] bool, False entries are ignored.
    """
    kernel_fn = get_kernel(kernel)
    if jnp.ndim(coords) != 2:
        raise ValueError(f"coords: expected [n, D], got shape {jnp.shape(coords)}")
    n = jnp.shape(coords)[0]
    _check_values("values", values, (n,))
    mask = _check_mask(jnp.ones(n, bool) if mask is None else mask, (n,))
    cov = gram(kernel_fn, params, coords, coords)
    cov = jnp.where(mask[:, None] & mask[None, :], cov, 0.0)
    noise = noise_std**2 + JITTER * params.variance
    chol = _innovation_cholesky(cov, mask, noise)
    residual = jax.scipy.linalg.solve_triangular(
        chol, jnp.where(mask, values, 0.0), lower=True
    )
    log_det = 2.0 * jnp.sum(jnp.where(mask, jnp.log(jnp.diag(chol)), 0.0))
    count = jnp.sum(mask)
    return -0.5 * (residual @ residual + log_det + count * jnp.log(2.0 * jnp.pi))


class HyperparameterFit(NamedTuple):
    """Result of :func:`fit_hyperparameters`.

    Attributes:
      params: fitted kernel hyperparameters.
      noise_std: [] fitted (or the given, fixed) noise standard deviation.
      log_likelihood: [num_steps] log marginal likelihood before each step.
    """

    params: KernelParams
    noise_std: Array
    log_likelihood: Array


def fit_hyperparameters(
    kernel: str,
    coords: Array,
    values: Array,
    *,
    init_params: KernelParams,
    noise_std: float,
    fit_noise: bool = False,
    num_steps: int = 300,
    learning_rate: float = 0.05,
    mask: Array | None = None,
) -> HyperparameterFit:
    """Maximises the log marginal likelihood with Adam on the log-hyperparameters.

    Args:
      kernel: kernel name.
      coords: [n, D] observation locations.
      values: [n] observations.
      init_params: starting kernel hyperparameters (positive).
      noise_std: noise standard deviation: the fixed value, or the start if fitted.
      fit_noise: also fit the noise standard deviation.
      num_steps: Adam steps (a ``lax.scan``).
      learning_rate: Adam learning rate on the log scale.
      mask: optional [n] bool.

    Returns:
      The fitted hyperparameters and the likelihood trace.
    """
    get_kernel(kernel)
    _positive_float("init_params.variance", init_params.variance)
    _positive_float("init_params.length_scale", init_params.length_scale)
    _positive_float("noise_std", noise_std, allow_zero=not fit_noise)
    if int(num_steps) != num_steps or num_steps < 1:
        raise ValueError(f"num_steps: expected a positive integer, got {num_steps!r}")
    coords = jnp.asarray(coords, jnp.float32)
    values = jnp.asarray(values, jnp.float32)
    log_noise_fixed = jnp.log(jnp.float32(max(noise_std, 1e-30)))

    def unpack(theta):
        params = KernelParams(jnp.exp(theta[0]), jnp.exp(theta[1]))
        noise = jnp.exp(theta[2]) if fit_noise else jnp.exp(log_noise_fixed)
        return params, noise

    def loss(theta):
        params, noise = unpack(theta)
        return -log_marginal_likelihood(kernel, params, noise, coords, values, mask)

    optimizer = optax.adam(learning_rate)
    theta = jnp.log(
        jnp.array(
            [init_params.variance, init_params.length_scale, max(noise_std, 1e-30)],
            jnp.float32,
        )
    )

    def step(carry, _):
        theta, state = carry
        value, grad = jax.value_and_grad(loss)(theta)
        updates, state = optimizer.update(grad, state, theta)
        return (optax.apply_updates(theta, updates), state), -value

    (theta, _), trace = jax.lax.scan(
        step, (theta, optimizer.init(theta)), length=num_steps
    )
    params, noise = unpack(theta)
    return HyperparameterFit(params, noise, trace)
