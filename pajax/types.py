"""Shared type aliases. One place to change them."""

from __future__ import annotations

from typing import Any

import jax

__all__ = ["Array", "PRNGKey", "PyTree"]

Array = jax.Array
PRNGKey = jax.Array
PyTree = Any
