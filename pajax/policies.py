"""Policies that act without a search (the sensor task's Greedy baseline).

A policy is what :func:`pajax.episodes.run_episodes` accepts in place of a planner config:
an object with ``act(problem, keys [B], beliefs) -> actions [B]``.
:class:`FunctionPolicy` wraps a per-episode function ``fn(problem, belief) -> action``
(for example :func:`pajax.tasks.sensor_placement.greedy_action`); it is jitted and vmapped
once per problem by :func:`pajax.episodes.policy_call`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from pajax.checks import check
from pajax.episodes import policy_call
from pajax.search.inputs import check_beliefs, check_keys
from pajax.types import Array, PyTree

__all__ = ["FunctionPolicy", "Policy"]


class Policy:
    """Interface: ``act(problem, keys, beliefs) -> [B] int32 actions``."""

    def act(self, problem, keys: Array, beliefs: PyTree) -> np.ndarray:
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class FunctionPolicy(Policy):
    """A deterministic policy ``fn(problem, belief) -> action`` of one episode."""

    fn: Callable

    def __post_init__(self):
        check(callable(self.fn), "fn", f"must be a function fn(problem, belief) -> action, got {self.fn!r}")

    def act(self, problem, keys: Array, beliefs: PyTree) -> np.ndarray:
        """The B actions; ``keys`` and ``beliefs`` are checked as :func:`pajax.search.plan`
        checks them (ValueError naming the argument)."""
        check_beliefs(problem, check_keys(keys), beliefs)
        actions = np.asarray(policy_call(self.fn, problem)(beliefs))
        check(np.issubdtype(actions.dtype, np.integer), "fn", f"must return an integer action, got {actions.dtype}")
        return actions.astype(np.int32)
