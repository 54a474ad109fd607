"""What a tree's simulation asks the batched driver for, and what it gets back.

A simulation is a Python generator (one per tree per lockstep iteration). It yields a
request; the driver gathers the requests of all B trees into one padded call per kind and
sends each tree its slice of the answer (the batch and the tree's index in it).
"""

from __future__ import annotations

from typing import Any, NamedTuple

__all__ = ["StepRequest", "RolloutRequest", "ScoreRequest", "BatchSlice"]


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


class ScoreRequest(NamedTuple):
    """PA-POMCPOW scoring. ``update``: the node belief is ``update_node_belief(belief in
    belief_row, action, obs in obs_row)`` (else the belief in ``belief_row`` itself);
    ``after``: (score, index) of the last action already produced (priority refills), or
    ``None``."""

    belief_row: int
    action: int
    obs_row: int
    update: bool
    after: Any


class BatchSlice(NamedTuple):
    """One tree's view of a batched answer: the host arrays ``out`` and index ``i``."""

    out: Any
    i: int
