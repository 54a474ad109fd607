"""GP hyperparameters by maximum marginal likelihood (optax Adam on the log scale)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from pajax.beliefs.gp.posterior import _check_mask, _check_values, _innovation_cholesky
from pajax.beliefs.gp.prior import JITTER
from pajax.checks import check, check_positive_float, check_positive_int
from pajax.kernels import KernelParams, get_kernel, gram
from pajax.types import Array

__all__ = ["HyperparameterFit", "fit_hyperparameters", "log_marginal_likelihood"]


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
    check(jnp.ndim(coords) == 2, "coords", f"must be [n, D], got shape {jnp.shape(coords)}")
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
    check_positive_float(init_params.variance, "init_params.variance")
    check_positive_float(init_params.length_scale, "init_params.length_scale")
    check_positive_float(noise_std, "noise_std", allow_zero=not fit_noise)
    check_positive_int(num_steps, "num_steps")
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
