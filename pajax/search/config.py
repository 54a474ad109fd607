"""What every planner config shares: field checks and the search depth.

Each planner module holds its own frozen config (:mod:`pajax.search.pomcp`,
:mod:`pajax.search.pomcpow`, :mod:`pajax.search.prioritized`); every field is checked on
construction and a bad value raises ``ValueError`` naming the field.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["check", "check_finite_nonneg", "check_tree_queries", "search_depth"]


def check(condition: bool, name: str, message: str) -> None:
    if not condition:
        raise ValueError(f"{name} {message}")


def check_finite_nonneg(value: float, name: str) -> None:
    check(math.isfinite(value) and value >= 0.0, name, f"must be finite and >= 0, got {value}")


def check_tree_queries(value) -> None:
    """``tree_queries``: an integer >= 1 (a bool or a float like 2.7 is rejected)."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 1
    check(ok, "tree_queries", f"must be an integer >= 1, got {value!r}")


def search_depth(config, discount: float) -> int:
    """The depth limit a planner with ``config`` searches to, for discount ``gamma``."""
    if not 0.0 < discount <= 1.0:
        raise ValueError(f"discount must lie in (0, 1], got {discount}")
    return config.depth(discount)
