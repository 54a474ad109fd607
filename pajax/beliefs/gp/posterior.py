"""The GP posterior over a grid: :class:`GPBelief`, rank-one conditioning, mean and variance.

A :class:`GPBelief` is the posterior given up to ``C`` observations (fixed capacity +
mask). It keeps the latent mean and variance at every cell and the normalised
posterior covariance columns ("factors") of its observations, ``Sigma = K - F^T F``,
so one more observation is a rank-one update in O(N * C) (:func:`condition`); a tree
path of K more points is one rank-K block update (:mod:`pajax.beliefs.gp.path`).
:func:`posterior_mean_var` is the direct solve from scratch (the reference).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np

from pajax.beliefs.gp.prior import JITTER, GridGP, _masked_gram
from pajax.checks import check, check_finite, check_positive_int, is_concrete
from pajax.kernels import kernel_row
from pajax.types import Array, PRNGKey

__all__ = [
    "GPBelief",
    "mark_invalid",
    "condition",
    "condition_many",
    "init_belief",
    "posterior_mean_var",
    "predict",
    "sample_at",
]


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
    check_positive_int(capacity, "capacity")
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


def _check_cells(name: str, cells, num_cells: int, ndim: int) -> None:
    """Shape (always) and range (when concrete) of cell indices."""
    shape = jnp.shape(cells)
    check(len(shape) == ndim, name, f"must have {ndim} dimension(s), got shape {shape}")
    dtype = jnp.result_type(cells)
    check(jnp.issubdtype(dtype, jnp.integer), name, f"must be integer cell indices, got {dtype}")
    if is_concrete(cells):
        arr = np.asarray(cells)
        inside = not arr.size or (arr.min() >= 0 and arr.max() < num_cells)
        check(inside, name, f"must lie in [0, {num_cells}), got {arr}")


def _check_values(name: str, values, shape: tuple[int, ...]) -> None:
    """Shape (always) and finiteness (when concrete) of observed values."""
    check(jnp.shape(values) == shape, name, f"must have shape {shape}, got {jnp.shape(values)}")
    check_finite(values, name)


def mark_invalid(belief: GPBelief, ok: Array) -> GPBelief:
    """The belief with its ``values`` buffer NaN unless ``ok`` ([] bool): inside jit, where
    nothing can raise, a belief built from an impossible observation is marked so that
    :func:`pajax.search.plan` and :func:`pajax.episodes.run_episodes` (which reject any
    NaN) stop, instead of going on with a silently wrong posterior. Only ``values`` is
    touched (no later update reads it), so a valid belief's numerics are unchanged."""
    return belief.replace(values=jnp.where(ok, belief.values, jnp.nan))


def _mark_outside(belief: GPBelief, cells) -> GPBelief:
    """Traced ``cells``: :func:`mark_invalid` unless every cell lies in ``[0, N)`` (the
    update read a clamped cell). Concrete cells were range-checked already."""
    if is_concrete(cells):
        return belief
    num_cells = belief.var.shape[-1]
    return mark_invalid(belief, jnp.all((cells >= 0) & (cells < num_cells)))


def _check_mask(mask, shape: tuple[int, ...]) -> Array:
    """Checks the shape of a mask; returns it as a bool array."""
    check(jnp.shape(mask) == shape, "mask", f"must have shape {shape}, got {jnp.shape(mask)}")
    return jnp.asarray(mask, bool)


def _check_room(belief: GPBelief, extra: int) -> None:
    """Raises eagerly when a concrete belief has no room for ``extra`` observations."""
    check(jnp.ndim(belief.count) == 0, "belief", "must be one (unbatched) belief; vmap the call instead")
    if is_concrete(belief.count):
        check(int(belief.count) + extra <= belief.capacity, "belief",
              f"has no room: observation buffer full ({int(belief.count)} of capacity {belief.capacity}, "
              f"{extra} more requested); use a larger capacity")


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
    ``overflowed`` becomes True. A cell out of range or a non-finite value raises
    eagerly; inside jit a non-finite value makes the posterior non-finite and an
    out-of-range cell marks it (:func:`mark_invalid`), never a silently wrong belief.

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
    updated = _rank_one_update(belief, jnp.asarray(cell, jnp.int32), jnp.asarray(value, belief.mean.dtype),
                               jnp.bool_(True))
    return _mark_outside(updated, cell)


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
    extra = int(np.sum(np.asarray(mask))) if is_concrete(mask) else 0
    _check_room(belief, extra)

    def step(carry, inputs):
        return _rank_one_update(carry, *inputs), None

    inputs = (
        jnp.asarray(cells, jnp.int32),
        jnp.asarray(values, belief.mean.dtype),
        mask,
    )
    belief, _ = jax.lax.scan(step, belief, inputs)
    return _mark_outside(belief, cells)


def predict(belief: GPBelief, cell: Array) -> tuple[Array, Array]:
    """Latent posterior mean and variance at one cell, O(1): ([], [])."""
    _check_cells("cell", cell, belief.var.shape[-1], ndim=0)
    return belief.mean[cell], belief.var[cell]


# ------------------------------------------------------ direct solve (reference)


def _innovation_cholesky(cov: Array, mask: Array, noise: Array) -> Array:
    """Cholesky of ``cov + noise I`` with masked entries replaced by the identity."""
    diag = jnp.where(mask, noise, 1.0)
    return jnp.linalg.cholesky(cov + jnp.diag(diag))


def _solve_lower(chol: Array, rhs: Array) -> Array:
    """``chol^-1 rhs`` for a small [K, K] lower factor and a wide [K, N] right side.

    Inverts the factor and multiplies: XLA's CPU triangular solve with a wide right side
    is far slower than this matmul.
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


# ------------------------------------------------------------------------ sampling


def _noisy_draw(key: PRNGKey, belief: GPBelief, mean: Array, var: Array) -> Array:
    std = jnp.sqrt(var + belief.noise_var)
    return mean + std * jax.random.normal(key, (), belief.mean.dtype)


def sample_at(key: PRNGKey, belief: GPBelief, cell: Array) -> Array:
    """A noisy observation ``y = f(cell) + eps`` from the posterior predictive: []."""
    mean, var = predict(belief, cell)
    return _noisy_draw(key, belief, mean, var)

