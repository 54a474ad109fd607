"""Per-episode statistics of one planning step, the same for every planner (a planner's
own figures are its entry, ``SearchStats.planner``)."""

from __future__ import annotations

import dataclasses

import numpy as np

from pajax.search.protocols import PlannerStats, conform
from pajax.search.tree import Tree

__all__ = ["SearchStats", "summarize_tree"]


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
        planner: the planner's own entry (a :class:`~pajax.search.protocols.PlannerStats`
            from ``PlannerParts.tree_stats``; ``None`` for POMCP and POMCPOW), e.g.
            PA-POMCPOW's :class:`pajax.search.prioritized.PAStats` (its scorings, scoring
            calls and time, and its selection record).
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
    planner: PlannerStats | None = None
    tree: Tree | None = None

    def deterministic(self) -> dict:
        """The fields that depend only on the episode's key (no timings, no batch counts),
        the planner entry's own included."""
        own = {} if self.planner is None else self.planner.deterministic()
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
            **own,
        }


def summarize_tree(tree: Tree, action: int, depths: list[int], time_s: float, keep_tree: bool,
                   planner: PlannerStats | None = None) -> SearchStats:
    """Builds the :class:`SearchStats` of one tree after its search; ``planner``: the
    planner's own entry (checked to be a :class:`~pajax.search.protocols.PlannerStats`)."""
    if planner is not None:
        conform(planner, PlannerStats, "parts.tree_stats(...)", "a PlannerStats entry")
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
        planner=planner,
        tree=tree if keep_tree else None,
    )
