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
    "MAX_SEED",
    "check",
    "check_bool",
    "check_finite",
    "check_in",
    "check_int",
    "check_number",
    "check_one_of",
    "check_positive_float",
    "check_positive_int",
    "is_concrete",
    "is_int",
]

MAX_SEED = 2**32 - 1  # jax.random.key(seed) keeps 32 bits: larger seeds wrap onto smaller ones
_NOT_NUMBERS = (bool, np.bool_, str, bytes)


def check(condition: Any, field: str, message: str) -> None:
    """Raises ``ValueError(f"{field} {message}")`` unless ``condition``."""
    if not condition:
        raise ValueError(f"{field} {message}")


def is_concrete(*xs: Any) -> bool:
    """True when none of ``xs`` is a JAX tracer, i.e. their values can be checked eagerly."""
    from jax.core import Tracer  # here, so that importing this module imports no JAX

    return not any(isinstance(x, Tracer) for x in xs)


def check_bool(value: Any, field: str) -> bool:
    """Returns ``value``; raises unless it is a Python or NumPy bool (not 0 or 1)."""
    check(isinstance(value, (bool, np.bool_)), field, f"must be a bool, got {value!r}")
    return bool(value)


def check_finite(value: Any, field: str, where: Any = None) -> None:
    """Raises if the concrete ``value`` (only its entries at ``where``, if given) has NaN or inf."""
    if not is_concrete(value, where):
        return
    values = np.asarray(value)
    if where is not None:
        values = values[np.asarray(where, bool)]
    check(np.all(np.isfinite(values)), field, "contains NaN or inf")


def is_int(value: Any) -> bool:
    """True for a Python or NumPy integer that is not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def check_int(value: Any, field: str, minimum: int | None = None, maximum: int | None = None) -> int:
    """Returns ``int(value)``; raises unless ``value`` is a Python or NumPy int (not a
    bool, a float such as ``25.0`` or a string) in ``[minimum, maximum]``."""
    ok = is_int(value) and (minimum is None or value >= minimum) and (maximum is None or value <= maximum)
    if minimum is not None and maximum is not None:
        bounds = f" in [{minimum}, {maximum}]"
    else:
        bounds = f" >= {minimum}" if minimum is not None else (f" <= {maximum}" if maximum is not None else "")
    check(ok, field, f"must be an integer{bounds}, got {value!r}")
    return int(value)


def _as_float(value: Any) -> float:
    """``float(value)``, NaN for a bool, a string or anything else that is not a number."""
    try:
        return float(value) if not isinstance(value, _NOT_NUMBERS) else math.nan
    except (TypeError, ValueError):
        return math.nan


def check_number(value: Any, field: str, *, allow_inf: bool = False) -> float:
    """Returns ``float(value)``; raises unless ``value`` is a finite real number (a bool
    or a string is not one; ``allow_inf``: +-inf pass too)."""
    number = _as_float(value)
    ok = not math.isnan(number) and (allow_inf or math.isfinite(number))
    check(ok, field, f"must be a {'' if allow_inf else 'finite '}number, got {value!r}")
    return number


def check_positive_int(value: Any, field: str, *, minimum: int = 1) -> int:
    """Returns ``int(value)``; raises unless ``value`` is a Python or NumPy int >= ``minimum``
    (1: positive, 0: non-negative). A float never passes, ``3.0`` included, nor a bool or a
    string (a size or a count: a caller holding an integral float converts it itself)."""
    ok = is_int(value) and value >= minimum
    kind = {1: "a positive integer", 0: "a non-negative integer"}.get(minimum, f"an integer >= {minimum}")
    check(ok, field, f"must be {kind}, got {value!r}")
    return int(value)


def check_in(value: Any, field: str, low: float, high: float, *, low_open: bool = False,
             high_open: bool = False) -> float:
    """Returns ``float(value)``; raises unless it is a finite number in the interval from
    ``low`` to ``high`` (each end closed unless ``low_open`` / ``high_open``: a discount
    lies in (0, 1], a probability in [0, 1]). A bool or a string is not a number."""
    number = check_number(value, field)
    ok = (low < number if low_open else low <= number) and (number < high if high_open else number <= high)
    bounds = f"{'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
    check(ok, field, f"must lie in {bounds}, got {value!r}")
    return number


def check_one_of(value: Any, field: str, allowed: tuple) -> Any:
    """Returns ``value``; raises unless it is one of ``allowed`` (a setting's names)."""
    check(value in allowed, field, f"must be one of {allowed}, got {value!r}")
    return value


def check_positive_float(value: Any, field: str, *, allow_zero: bool = False) -> float:
    """Returns ``float(value)``; raises unless it is a finite number > 0 (>= 0 with
    ``allow_zero``); a bool or a string is not a number."""
    number = _as_float(value)
    ok = math.isfinite(number) and (number > 0.0 or (allow_zero and number == 0.0))
    check(ok, field, f"must be a finite value {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return number
