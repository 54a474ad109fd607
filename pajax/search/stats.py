"""Per-episode statistics of one planning step."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import numpy as np

__all__ = ["SearchStats", "selection_totals", "summarize_tree"]


@dataclasses.dataclass(frozen=True)
class SearchStats:
    """What one episode's search did in one planning step.

    Attributes:
        action: the chosen action.
        simulations: simulations run (tree queries, terminal root samples included).
        obs_nodes, action_nodes: tree size.
        max_depth: deepest observation node (root = 0).
        mean_depth: mean number of tree levels a simulation descended.
        time_s: wall time of the whole lockstep search (shared by its B episodes).
        root_actions, root_n, root_q: the root's children (insertion order): action, N, Q.
        scored_nodes: PA-POMCPOW: scorings of this tree (new E(h) sets and refills).
        scoring_calls, scoring_time_s: batched scoring calls of the search and their wall
            time (shared by the B episodes).
        selection: PA-POMCPOW with a stochastic or revising selection rule: what a
            score-function estimator needs, ``{"nodes": [M], "actions": [M, K] (-1: no
            pick), "log_prob": [M], "grad": PAParams of [M, ...] gradients of log_prob
            (or None), "revisions": [Revision]}`` (see docs/learned_scores.md); else None.
        tree: the host-side :class:`pajax.search.tree.Tree` if ``keep_tree=True``.
    """

    action: int
    simulations: int
    obs_nodes: int
    action_nodes: int
    max_depth: int
    mean_depth: float
    time_s: float
    root_actions: np.ndarray
    root_n: np.ndarray
    root_q: np.ndarray
    scored_nodes: int = 0
    scoring_calls: int = 0
    scoring_time_s: float = 0.0
    selection: Any = None
    tree: Any = None

    def deterministic(self) -> dict:
        """The fields that depend only on the episode's key (no timings, no batch counts)."""
        return {
            "action": self.action,
            "simulations": self.simulations,
            "obs_nodes": self.obs_nodes,
            "action_nodes": self.action_nodes,
            "max_depth": self.max_depth,
            "mean_depth": self.mean_depth,
            "root_actions": self.root_actions.tolist(),
            "root_n": self.root_n.tolist(),
            "root_q": self.root_q.tolist(),
            "scored_nodes": self.scored_nodes,
        }


def summarize_tree(tree, action: int, depths: list[int], time_s: float, keep_tree: bool, **extra) -> SearchStats:
    """Builds the :class:`SearchStats` of one tree after its search; ``extra``: the
    planner's own fields (e.g. ``scored_nodes``)."""
    root = tree.root_values()
    return SearchStats(
        action=int(action),
        simulations=len(depths),
        obs_nodes=tree.num_obs_nodes,
        action_nodes=tree.num_action_nodes,
        max_depth=max(tree.depth),
        mean_depth=float(np.mean(depths)) if depths else 0.0,
        time_s=float(time_s),
        root_actions=root["action"],
        root_n=root["n"],
        root_q=root["q"],
        tree=tree if keep_tree else None,
        **extra,
    )


def selection_totals(stats) -> tuple[float, Any]:
    """``(sum log p, sum grad log p)`` of every E(h) draw recorded in ``stats`` (a sequence
    of :class:`SearchStats`, e.g. one episode's steps; ``None`` entries skipped): the
    score-function term of an episode, ``grad`` a pytree like the run-time params
    (``None`` if no draw recorded a gradient)."""
    log_prob, grad = 0.0, None
    for s in stats:
        sel = None if s is None else s.selection
        if sel is None or sel["log_prob"] is None:
            continue
        log_prob += float(np.sum(sel["log_prob"], dtype=np.float64))
        if sel["grad"] is not None:
            step = jax.tree_util.tree_map(lambda x: np.sum(x, axis=0, dtype=np.float64), sel["grad"])
            grad = step if grad is None else jax.tree_util.tree_map(np.add, grad, step)
    return log_prob, grad
