"""Path conditioning: the belief plus K more points of one tree path, without storing them.

A tree node's belief is the root posterior plus the points of its path; a simulation's
state is the cells it has drawn. :func:`condition_path` gives the mean and variance at
every cell in one rank-K block update (scoring a node); :func:`path_conditional` and
:func:`sample_path_at` the conditional at one cell (a simulation's next draw);
:class:`PathFactor` with :func:`path_factor`, :func:`path_predict` and
:func:`path_factor_extend` the same conditional for a path that grows one point at a
time (a rollout), O(C K + K^2) per point, and :func:`path_mean` the mean at every cell
given such a path, O(N (C + K)) (a leaf's value heuristic, a greedy rollout).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from pajax.beliefs.gp.posterior import (
    GPBelief,
    _check_cells,
    _check_mask,
    _check_values,
    _innovation_cholesky,
    _noisy_draw,
    _solve_lower,
)
from pajax.beliefs.gp.prior import JITTER, _masked_gram, _prior_cross
from pajax.checks import check
from pajax.kernels import kernel_row
from pajax.types import Array, PRNGKey

__all__ = [
    "PathFactor",
    "PathPoint",
    "condition_path",
    "path_conditional",
    "path_factor",
    "path_factor_extend",
    "path_mean",
    "path_noise_var",
    "path_predict",
    "sample_path_at",
    "sample_point",
]


def _check_path(belief: GPBelief, cells, values, mask) -> tuple[Array, Array, Array]:
    """Validates a path of K points; returns (cells int32, values, mask bool)."""
    _check_cells("cells", cells, belief.var.shape[-1], ndim=1)
    k = jnp.shape(cells)[0]
    _check_values("values", values, (k,))
    mask = _check_mask(mask, (k,))
    return jnp.asarray(cells, jnp.int32), jnp.asarray(values, belief.mean.dtype), mask


def path_noise_var(belief: GPBelief) -> Array:
    """[] the noise variance of a path point's innovation, ``sigma_n^2 + JITTER k(0)``."""
    return belief.noise_var + JITTER * belief.prior_var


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
    noise = path_noise_var(belief)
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

    In the shape descriptions, ``C`` is the belief's capacity and ``K`` the path's.

    Attributes:
      inv_chol: [K, K] inverse of the Cholesky factor of ``Sigma_b(Z, Z) + noise I``
        (identity rows/columns at masked entries).
      whitened: [K] ``inv_chol @ (z - mean_b(Z))`` (0 at masked entries).
      proj: [C, K] the belief's factors at the path cells, ``F[:, Z]``.
    """

    inv_chol: Array
    whitened: Array
    proj: Array


class PathPoint(NamedTuple):
    """The conditional at one cell ``c`` given the belief and a path (:func:`path_predict`).

    Attributes:
      mean: [] latent conditional mean.
      var: [] latent conditional variance.
      std: [] ``sqrt(var + noise_var)``, the innovation std of an observation at ``c``.
      gain: [K] ``inv_chol @ Sigma_b(Z, c)`` (0 at masked path entries).
      query: [C] the belief's factors at the cell, ``F[:, c]``.
    """

    mean: Array
    var: Array
    std: Array
    gain: Array
    query: Array


def path_factor(belief: GPBelief, cells: Array, values: Array, mask: Array) -> PathFactor:
    """The factor of K path points given the belief (see :class:`PathFactor`).

    With it, the conditional at a new cell is :func:`path_predict`, in O(C K + K^2), and
    appending the point to the path is one new row of ``inv_chol``
    (:func:`path_factor_extend`).

    Args:
      belief: the root posterior.
      cells: [K] int path cells.
      values: [K] path observations.
      mask: [K] bool, False entries are ignored.
    """
    cells, values, mask = _check_path(belief, cells, values, mask)
    proj = belief.factors[:, cells]
    chol, whitened = _path_system(belief, cells, values, mask, proj)
    inv_chol = _solve_lower(chol, jnp.eye(chol.shape[0], dtype=chol.dtype))
    return PathFactor(inv_chol, whitened, jnp.where(mask[None, :], proj, 0.0))


def path_predict(
    belief: GPBelief, factor: PathFactor, cells: Array, mask: Array, cell: Array, noise_var: Array
) -> PathPoint:
    """The latent conditional at ``cell`` given the belief and the path of ``factor``.

    ``g = inv_chol @ Sigma_b(Z, c)``, mean ``mean_b(c) + g @ whitened``, variance
    ``max(var_b(c) - g @ g, 0)``, in O(C K + K^2); the prior covariance of the path
    cells with the cell is gathered from the offset table.

    Args:
      belief: the root posterior.
      factor: the path's :class:`PathFactor` (K slots).
      cells: [K] int32 path cells.
      mask: [K] bool, the path's used slots.
      cell: [] int32 query cell.
      noise_var: [] :func:`path_noise_var` of the belief (computed once, outside loops).

    Returns:
      A :class:`PathPoint`; pass it to :func:`path_factor_extend` to append the cell.
    """
    _check_cells("cells", cells, belief.var.shape[-1], ndim=1)
    _check_cells("cell", cell, belief.var.shape[-1], ndim=0)
    mask = _check_mask(mask, jnp.shape(cells))
    slots = jnp.shape(factor.whitened)
    check(slots == jnp.shape(cells), "factor", f"must have {jnp.shape(cells)[0]} path slots, got {slots}")
    query = belief.factors[:, cell]  # [C]
    prior = _prior_cross(belief.table, cells, cell, belief.height, belief.width)
    cross = jnp.where(mask, prior - query @ factor.proj, 0.0)  # [K]
    gain = factor.inv_chol @ cross  # [K] = L^{-1} Sigma(Z, c)
    mean = belief.mean[cell] + gain @ factor.whitened
    var = jnp.maximum(belief.var[cell] - gain @ gain, 0.0)
    return PathPoint(mean, var, jnp.sqrt(var + noise_var), gain, query)


def path_factor_extend(
    factor: PathFactor, point: PathPoint, value: Array, *, count: Array, mask: Array, active: Array
) -> PathFactor:
    """The factor with the predicted point appended at slot ``min(count, K - 1)``.

    The Cholesky factor gains the row ``[gain, std]``, so its inverse gains the row
    ``[-(gain @ inv_chol) / std, 1 / std]``; ``whitened`` gains ``(value - mean) / std``
    and ``proj`` the column ``query``. O(K^2 + C K).

    Args:
      factor: the path's factor, K slots.
      point: the new point's :func:`path_predict`.
      value: [] the value observed (or drawn) at the point.
      count: [] int32 used path slots before the point.
      mask: [K] bool, the path's used slots before the point.
      active: [] bool; the factor is returned unchanged unless ``active`` and
        ``count < K``.

    Returns:
      The extended :class:`PathFactor`.
    """
    capacity = factor.inv_chol.shape[0]
    mask = _check_mask(mask, (capacity,))
    std = point.std
    slot = jnp.minimum(count, capacity - 1)
    new_inv = jnp.where(jnp.arange(capacity) == slot, 1.0 / std,
                        -(point.gain @ factor.inv_chol) / std)
    new_inv = jnp.where(mask, new_inv, 0.0).at[slot].set(1.0 / std)
    grow = active & (count < capacity)
    inv_chol = jnp.where(grow, factor.inv_chol.at[slot].set(new_inv), factor.inv_chol)
    whitened = jnp.where(grow, factor.whitened.at[slot].set((value - point.mean) / std),
                         factor.whitened)
    proj = jnp.where(grow, factor.proj.at[:, slot].set(point.query), factor.proj)
    return PathFactor(inv_chol, whitened, proj)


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


def sample_point(key: PRNGKey, belief: GPBelief, point: PathPoint) -> Array:
    """A noisy observation ``y = f + eps`` from a :class:`PathPoint`'s conditional: []."""
    return _noisy_draw(key, belief, point.mean, point.var)


def path_mean(belief: GPBelief, factor: PathFactor, cells: Array, mask: Array) -> Array:
    """[N] latent mean at every cell given the belief and the path of ``factor``.

    The mean of :func:`condition_path` without its variance, in O(N (C + K)) instead of
    O(N C K): ``mean_b + Sigma_b(., Z) alpha`` with ``alpha = inv_chol^T whitened``, and
    ``Sigma_b(., Z) alpha = K(., Z) alpha - F^T (F[:, Z] alpha)``. The kernel rows are
    added one slot at a time up to the last used slot (a loop, so a path of K slots of
    which the first k are used costs k rows, not K).

    Args:
      belief: the root posterior.
      factor: the path's :class:`PathFactor` (K slots).
      cells: [K] int32 path cells.
      mask: [K] bool, the path's used slots.
    """
    _check_cells("cells", cells, belief.var.shape[-1], ndim=1)
    mask = _check_mask(mask, jnp.shape(cells))
    cells = jnp.asarray(cells, jnp.int32)
    alpha = jnp.where(mask, factor.inv_chol.T @ factor.whitened, 0.0)  # [K]
    used = jnp.max(jnp.where(mask, jnp.arange(mask.shape[0]) + 1, 0))

    def add_row(carry):
        slot, mean = carry
        row = kernel_row(belief.table, cells[slot], belief.height, belief.width)
        return slot + 1, mean + alpha[slot] * row

    start = belief.mean - (factor.proj @ alpha) @ belief.factors
    return jax.lax.while_loop(lambda carry: carry[0] < used, add_row, (jnp.int32(0), start))[1]
