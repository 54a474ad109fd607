"""Policies that act without a search (the Greedy and Expert baselines).

A policy is what :func:`pajax.episodes.run_episodes` accepts in place of a planner config:
an object with ``act(problem, keys [B], beliefs) -> actions [B]``.
:class:`FunctionPolicy` wraps a per-episode function ``fn(problem, belief) -> action``
(for example :func:`pajax.tasks.sensor_placement.greedy_action`) and jits and vmaps it
once per problem.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import numpy as np

from pajax.types import Array, PyTree

__all__ = ["FunctionPolicy", "Policy"]


class Policy:
    """Interface: ``act(problem, keys, beliefs) -> [B] int32 actions``."""

    def act(self, problem, keys: Array, beliefs: PyTree) -> np.ndarray:
        raise NotImplementedError


@functools.lru_cache(maxsize=None)
def _batched(fn, problem):
    return jax.jit(jax.vmap(lambda belief: fn(problem, belief)))


@dataclasses.dataclass(frozen=True)
class FunctionPolicy(Policy):
    """A deterministic policy ``fn(problem, belief) -> action`` of one episode."""

    fn: Callable

    def act(self, problem, keys: Array, beliefs: PyTree) -> np.ndarray:
        del keys
        return np.asarray(_batched(self.fn, problem)(beliefs), np.int32)
