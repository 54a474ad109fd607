"""The true field of an episode: one prior draw on the whole grid by circulant embedding."""

from __future__ import annotations

import functools
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pajax.beliefs.gp.prior import GridGP
from pajax.kernels import KernelParams, get_kernel, gram
from pajax.types import Array, PRNGKey

__all__ = ["FieldEmbedding", "field_embedding", "sample_field"]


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
