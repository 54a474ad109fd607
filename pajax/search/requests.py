"""What a tree's simulation asks the driver for, and the typed answers it gets back.

A simulation is a Python generator (one per tree per lockstep iteration). It yields a
request; the driver gathers the requests of all B trees into one padded call per kind and
sends each tree an :class:`Answer`: the batch's typed result and the tree's index in it.
The driver serves :class:`StepRequest` and :class:`RolloutRequest` (the generative model)
itself; any other request type is served by the planner that yields it
(:attr:`pajax.search.parts.PlannerParts.handlers`).
"""

from __future__ import annotations

from typing import Generic, NamedTuple, TypeVar

import numpy as np

__all__ = ["Answer", "RolloutRequest", "StepBatch", "StepRequest"]


class StepRequest(NamedTuple):
    """G(s, a) from the state in row ``row``; ``child_row``: the observation row whose
    weight Z(o_child | s, a, s') is wanted (-1: none); ``level``: the tree depth."""

    row: int
    action: int
    child_row: int
    level: int


class RolloutRequest(NamedTuple):
    """A rollout of ``steps`` steps from the state in row ``row``."""

    row: int
    steps: int


class StepBatch(NamedTuple):
    """The host result of one batched generative step, ``[B]`` per field.

    ``row0 + i`` is the row of tree i's new (s', o, r); ``w_gen``/``w_child`` are
    Z(o | s, a, s') of the generated and of the requested child's observation (zeros
    unless the planner asked for observation weights); ``n_valid``/``valid_bits`` are the
    valid-action sets of s' (unless the planner never reads them: all actions).
    """

    row0: int
    obs: np.ndarray
    reward: np.ndarray
    w_gen: np.ndarray
    w_child: np.ndarray
    n_valid: np.ndarray
    valid_bits: np.ndarray


T = TypeVar("T")


class Answer(NamedTuple, Generic[T]):
    """One tree's view of a batched result: the batch ``out`` and the tree's index ``i``."""

    out: T
    i: int

