"""True-field sampler (circulant embedding) and hyperparameter fitting."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from pajax.beliefs import gp as gpm
from pajax.kernels import KernelParams, grid_coords


def numpy_kernel(name, sq, variance, length_scale):
    if name == "exponential":
        return variance * np.exp(-np.sqrt(sq) / length_scale)
    if name == "squared_exponential":
        return variance * np.exp(-sq / (2 * length_scale**2))
    return variance * np.exp(-sq / length_scale)


def grid_covariance(name, height, width, variance, length_scale):
    x = np.asarray(grid_coords(height, width), np.float64)
    return numpy_kernel(
        name, ((x[:, None] - x[None]) ** 2).sum(-1), variance, length_scale
    )


@pytest.mark.parametrize(
    "name, length_scale",
    [
        ("exponential", 1.0),
        ("exponential", 60.0),
        ("squared_exponential", 1.0),
        ("squared_exponential", 60.0),
        ("authors", 1.0),
        ("authors", 60.0),
    ],
)
def test_embedding_reproduces_the_kernel_on_a_100_grid(name, length_scale):
    """The covariance the sampler draws from (FFT of its spectrum) is the kernel."""
    gp = gpm.grid_gp(
        name, height=100, width=100, length_scale=length_scale, noise_std=0.1
    )
    embedding = gpm.field_embedding(gp)
    assert embedding.error_bound <= 1e-6
    spectrum = np.asarray(embedding.sqrt_eigenvalues, np.float64) ** 2
    implied = np.fft.fft2(spectrum).real[:100, :100]  # covariance with offset (di, dj)
    di, dj = np.meshgrid(np.arange(100.0), np.arange(100.0), indexing="ij")
    np.testing.assert_allclose(
        implied, numpy_kernel(name, di**2 + dj**2, 1.0, length_scale), atol=2e-5
    )


@pytest.mark.parametrize(
    "name, length_scale, variance, height, width",
    [
        ("exponential", 3.0, 1.0, 9, 7),  # small grids: the dense factor
        ("exponential", 40.0, 2.0, 9, 7),
        ("squared_exponential", 15.0, 0.5, 9, 7),
        ("exponential", 3.0, 1.0, 40, 34),  # larger grids: circulant embedding
        ("exponential", 12.0, 2.0, 40, 34),
        ("squared_exponential", 2.0, 1.0, 40, 34),
        ("authors", 6.0, 1.0, 40, 34),
    ],
)
def test_field_empirical_covariance_matches_kernel(
    name, length_scale, variance, height, width
):
    num = 4000
    gp = gpm.grid_gp(
        name,
        height=height,
        width=width,
        length_scale=length_scale,
        variance=variance,
        noise_std=0.0,
    )
    assert (gpm.field_embedding(gp).dense_factor is not None) == (
        height * width <= 1024
    )
    cells = np.arange(0, height * width, 11)  # a spread-out subset of cells
    draw = jax.jit(jax.vmap(lambda k: gpm.sample_field(k, gp).ravel()[cells]))
    keys = jax.random.split(jax.random.key(3), num).reshape(20, num // 20)
    samples = np.concatenate([np.asarray(draw(k), np.float64) for k in keys])
    want = grid_covariance(name, height, width, variance, length_scale)[
        np.ix_(cells, cells)
    ]
    sd = np.sqrt(np.diag(want))
    emp_cov = samples.T @ samples / num  # the mean is known to be 0
    z = np.abs(emp_cov - want) / np.sqrt((np.outer(sd**2, sd**2) + want**2) / num)
    assert z.max() < 5.5 and z.mean() < 1.0, (z.max(), z.mean())
    assert np.all(np.abs(samples.mean(0)) < 4.5 * sd / np.sqrt(num))


def test_field_same_key_same_field_and_no_retrace():
    gp = gpm.grid_gp(
        "exponential", height=20, width=30, length_scale=5.0, noise_std=0.1
    )
    draw = jax.jit(gpm.sample_field)
    a, b = draw(jax.random.key(5), gp), draw(jax.random.key(5), gp)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, draw(jax.random.key(6), gp))
    assert draw._cache_size() == 1


def random_points(seed, n, extent=20.0):
    return np.random.default_rng(seed).uniform(0.0, extent, size=(n, 2))


@pytest.mark.parametrize("name", ["exponential", "squared_exponential", "authors"])
def test_log_marginal_likelihood_matches_scipy(name):
    x = random_points(0, 40)
    y = np.random.default_rng(1).normal(size=40)
    mask = np.ones(40, bool)
    mask[[5, 17]] = False
    params = KernelParams(jnp.float32(1.3), jnp.float32(2.5))
    got = gpm.log_marginal_likelihood(name, params, 0.2, x, y, mask)
    sq = ((x[mask, None] - x[None, mask]) ** 2).sum(-1)
    noise = 0.2**2 + gpm.JITTER * 1.3
    cov = numpy_kernel(name, sq, 1.3, 2.5) + noise * np.eye(mask.sum())
    want = multivariate_normal(np.zeros(mask.sum()), cov).logpdf(y[mask])
    np.testing.assert_allclose(got, want, rtol=1e-4)


@pytest.mark.parametrize("name", ["exponential", "squared_exponential", "authors"])
def test_log_marginal_likelihood_gradient_matches_finite_differences(name):
    x = random_points(2, 25)
    y = np.random.default_rng(3).normal(size=25)
    with jax.enable_x64(True):

        @jax.jit  # one compiled call (eagerly, every operation and derivative compiles its own)
        def lml(theta):
            params = KernelParams(theta[0], theta[1])
            return gpm.log_marginal_likelihood(name, params, theta[2], x, y)

        theta = np.array([1.2, 3.0, 0.3])
        grad = np.asarray(jax.jit(jax.grad(lml))(jnp.asarray(theta)))
        h = 1e-6
        fd = [
            (float(lml(theta + h * e)) - float(lml(theta - h * e))) / (2 * h)
            for e in np.eye(3)
        ]
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6)


def test_fit_recovers_the_length_scale_of_gp_data():
    x = random_points(4, 250)
    sq = ((x[:, None] - x[None]) ** 2).sum(-1)
    true_ls, noise = 3.0, 0.1
    cov = numpy_kernel("squared_exponential", sq, 1.0, true_ls) + noise**2 * np.eye(250)
    y = np.linalg.cholesky(cov) @ np.random.default_rng(5).normal(size=250)
    fit = gpm.fit_hyperparameters(
        "squared_exponential",
        x,
        y,
        init_params=KernelParams(0.5, 1.0),
        noise_std=noise,
        num_steps=400,
        learning_rate=0.05,
    )
    assert abs(float(fit.params.length_scale) - true_ls) / true_ls < 0.2, fit.params
    assert 0.4 < float(fit.params.variance) < 2.5, fit.params
    truth = gpm.log_marginal_likelihood(
        "squared_exponential", KernelParams(1.0, true_ls), noise, x, y
    )
    assert float(fit.log_likelihood[-1]) >= float(truth) - 0.5
    assert float(fit.log_likelihood[-1]) > float(fit.log_likelihood[0])


def test_fit_with_noise_returns_positive_noise():
    x = random_points(6, 120)
    sq = ((x[:, None] - x[None]) ** 2).sum(-1)
    cov = numpy_kernel("exponential", sq, 1.0, 4.0) + 0.3**2 * np.eye(120)
    y = np.linalg.cholesky(cov) @ np.random.default_rng(7).normal(size=120)
    fit = gpm.fit_hyperparameters(
        "exponential",
        x,
        y,
        init_params=KernelParams(1.0, 1.0),
        noise_std=1.0,
        fit_noise=True,
        num_steps=400,
    )
    assert 0.1 < float(fit.noise_std) < 0.6
    assert float(fit.log_likelihood[-1]) > float(fit.log_likelihood[0])


def test_fit_bad_inputs_raise():
    x, y = random_points(0, 5), np.zeros(5)
    with pytest.raises(ValueError, match="kernel"):
        gpm.fit_hyperparameters(
            "rbf", x, y, init_params=KernelParams(1.0, 1.0), noise_std=0.1
        )
    with pytest.raises(ValueError, match=r"^init_params.variance must be a finite value > 0, got -1.0$"):
        gpm.fit_hyperparameters(
            "exponential", x, y, init_params=KernelParams(-1.0, 1.0), noise_std=0.1
        )
    with pytest.raises(ValueError, match=r"^init_params.length_scale must be a finite value > 0, got -1.0$"):
        gpm.fit_hyperparameters(
            "exponential", x, y, init_params=KernelParams(1.0, -1.0), noise_std=0.1
        )
    with pytest.raises(ValueError, match="noise_std"):
        gpm.fit_hyperparameters(
            "exponential", x, y, init_params=KernelParams(1.0, 1.0), noise_std=-0.1
        )
    with pytest.raises(ValueError, match="values"):
        gpm.log_marginal_likelihood(
            "exponential", KernelParams(1.0, 1.0), 0.1, x, np.zeros(4)
        )
