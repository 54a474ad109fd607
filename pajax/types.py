"""Shared type aliases. One place to change them."""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

__all__ = ["Array", "PRNGKey", "PyTree", "dtype_of"]

Array = jax.Array
PRNGKey = jax.Array
PyTree = Any


def dtype_of(value: Any) -> Any:
    """The dtype of an array (NumPy, JAX, a tracer) or of ``np.asarray(value)``."""
    if isinstance(value, (np.ndarray, np.generic, jax.Array)):
        return value.dtype
    return np.asarray(value).dtype
