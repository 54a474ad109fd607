"""Kernels and grid offset tables against float64 NumPy formulas."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pajax import kernels
from pajax.kernels import KernelParams

NAMES = ["exponential", "squared_exponential", "authors"]


def numpy_kernel(name, sq_dist, variance, length_scale):
    """Reference kernel of the squared distance, float64."""
    r = np.sqrt(sq_dist)
    if name == "exponential":
        return variance * np.exp(-r / length_scale)
    if name == "squared_exponential":
        return variance * np.exp(-sq_dist / (2 * length_scale**2))
    return variance * np.exp(-sq_dist / length_scale)


def sq_dists(x1, x2):
    x1, x2 = np.asarray(x1, np.float64), np.asarray(x2, np.float64)
    return ((x1[:, None, :] - x2[None, :, :]) ** 2).sum(-1)


@pytest.mark.parametrize("name", NAMES)
def test_gram_matches_numpy_formula(name):
    rng = np.random.default_rng(0)
    x1 = rng.normal(size=(7, 3)) * 3
    x2 = np.concatenate([rng.normal(size=(5, 3)) * 3, x1[:2]])  # includes r = 0
    params = KernelParams(jnp.float32(1.7), jnp.float32(2.3))
    got = kernels.gram(kernels.get_kernel(name), params, x1, x2)
    want = numpy_kernel(name, sq_dists(x1, x2), 1.7, 2.3)
    chex.assert_shape(got, (7, 7))
    np.testing.assert_allclose(got, want, rtol=2e-6, atol=1e-7)


@pytest.mark.parametrize("name", NAMES)
def test_parameter_gradients_finite_at_zero_distance(name):
    kernel_fn = kernels.get_kernel(name)
    x = jnp.array([1.0, 2.0])

    def value(variance, length_scale, point):
        return kernel_fn(x, point, KernelParams(variance, length_scale))

    grads = jax.grad(value, argnums=(0, 1, 2))(2.0, 3.0, x)
    # At r = 0 the kernel is sigma^2 whatever ell: d/dsigma^2 = 1, d/dell = 0, d/dx = 0.
    np.testing.assert_allclose(grads[0], 1.0, rtol=1e-6)
    np.testing.assert_allclose(grads[1], 0.0, atol=1e-7)
    np.testing.assert_allclose(grads[2], np.zeros(2), atol=1e-7)


@pytest.mark.parametrize("name", NAMES)
def test_parameter_gradients_match_finite_differences(name):
    kernel_fn = kernels.get_kernel(name)
    x1, x2 = np.array([0.0, 0.0]), np.array([1.5, -2.0])
    sq = sq_dists(x1[None], x2[None])[0, 0]

    def value(theta):
        return kernel_fn(x1, x2, KernelParams(theta[0], theta[1]))

    theta = np.array([1.3, 2.1])
    got = jax.grad(value)(jnp.asarray(theta, jnp.float32))
    h = 1e-6
    fd = [
        (
            numpy_kernel(name, sq, *(theta + h * e))
            - numpy_kernel(name, sq, *(theta - h * e))
        )
        / (2 * h)
        for e in np.eye(2)
    ]
    np.testing.assert_allclose(got, fd, rtol=1e-4)


def test_grid_coords_row_major():
    coords = np.asarray(kernels.grid_coords(3, 4))
    chex.assert_shape(coords, (12, 2))
    cells = np.arange(12)
    np.testing.assert_array_equal(coords[:, 0], cells // 4)
    np.testing.assert_array_equal(coords[:, 1], cells % 4)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("height,width", [(5, 7), (1, 4), (6, 1)])
def test_offset_table_and_kernel_row_match_gram(name, height, width):
    params = KernelParams(jnp.float32(1.4), jnp.float32(2.5))
    kernel_fn = kernels.get_kernel(name)
    table = kernels.offset_table(kernel_fn, params, height, width)
    chex.assert_shape(table, (2 * height - 1, 2 * width - 1))
    coords = np.asarray(kernels.grid_coords(height, width))
    want = numpy_kernel(name, sq_dists(coords, coords), 1.4, 2.5)
    rows = jax.vmap(kernels.kernel_row, in_axes=(None, 0, None, None))(
        table, jnp.arange(height * width), height, width
    )
    np.testing.assert_allclose(rows, want, rtol=2e-6, atol=1e-7)


def test_kernel_row_does_not_retrace():
    table = kernels.offset_table(
        kernels.exponential, KernelParams(jnp.float32(1.0), jnp.float32(2.0)), 4, 6
    )
    chex.clear_trace_counter()
    row_fn = jax.jit(
        chex.assert_max_traces(kernels.kernel_row, n=1), static_argnums=(2, 3)
    )
    for cell in (0, 7, 23):
        row_fn(table, jnp.int32(cell), 4, 6).block_until_ready()


def test_bad_inputs_raise_naming_the_argument():
    params = KernelParams(jnp.float32(1.0), jnp.float32(1.0))
    with pytest.raises(ValueError, match="kernel"):
        kernels.get_kernel("matern52")
    with pytest.raises(ValueError, match="x1, x2"):
        kernels.gram(kernels.exponential, params, np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="height"):
        kernels.grid_coords(0, 3)
    with pytest.raises(ValueError, match="width"):
        kernels.offset_table(kernels.exponential, params, 3, 2.5)
    with pytest.raises(ValueError, match="table"):
        kernels.kernel_row(jnp.zeros((5, 5)), 0, 4, 3)
