"""Input checks shared by the library: a ``ValueError`` that names the field.

Every message reads ``"{field} {message}"`` (``"capacity must be a positive integer, got
0"``). Checks of values run only when the values can be inspected (:func:`is_concrete`:
outside jit); inside jit only shapes are checked. Importing this module imports no JAX.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "check",
    "check_finite",
    "check_positive_float",
    "check_positive_int",
    "is_concrete",
]


def check(condition: Any, field: str, message: str) -> None:
    """Raises ``ValueError(f"{field} {message}")`` unless ``condition``."""
    if not condition:
        raise ValueError(f"{field} {message}")


def is_concrete(*xs: Any) -> bool:
    """True when none of ``xs`` is a JAX tracer, i.e. their values can be checked eagerly."""
    from jax.core import Tracer  # here, so that importing this module imports no JAX

    return not any(isinstance(x, Tracer) for x in xs)


def check_finite(value: Any, field: str, where: Any = None) -> None:
    """Raises if the concrete ``value`` (only its entries at ``where``, if given) has NaN or inf."""
    if not is_concrete(value, where):
        return
    values = np.asarray(value)
    if where is not None:
        values = values[np.asarray(where, bool)]
    check(np.all(np.isfinite(values)), field, "contains NaN or inf")


def check_positive_int(value: Any, field: str, *, minimum: int = 1, strict: bool = False) -> None:
    """Raises unless ``value`` is an integer >= ``minimum`` (1: positive, 0: non-negative).

    Integral floats such as ``3.0`` pass, unless ``strict``: then ``value`` must be a Python
    or NumPy int (a static size or count).
    """
    if strict:
        ok = isinstance(value, (int, np.integer)) and value >= minimum
        kind = "a positive Python int" if minimum == 1 else f"a Python int >= {minimum}"
    else:
        ok = int(value) == value and value >= minimum
        kind = {1: "a positive integer", 0: "a non-negative integer"}.get(minimum, f"an integer >= {minimum}")
    check(ok, field, f"must be {kind}, got {value!r}")


def check_positive_float(value: Any, field: str, *, allow_zero: bool = False) -> float:
    """Returns ``float(value)``; raises unless it is finite and > 0 (>= 0 with ``allow_zero``)."""
    value = float(value)
    ok = math.isfinite(value) and (value > 0.0 or (allow_zero and value == 0.0))
    check(ok, field, f"must be a finite value {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return value
