"""The sweep runner of every task (Table 1, Table 2, tree depth, timing).

``run(task, planner, budget, seeds)`` runs the seeds' episodes in lockstep and returns one
record per seed (the figures :mod:`experiments.report` reads). ``run_first_step`` plans
only the first step of each episode (the paper's tree-depth measurement: the initial tree
over many realizations); its records carry ``"scope": "first_step"`` and equal the first
step of ``run``'s episodes for the same seeds. ``validate`` checks a point before a sweep
runs anything. Task and planner dicts name a registered task and planner
(:mod:`experiments.registry`) and hold overrides of their defaults.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from experiments.registry import build
from pajax.episodes import run_episodes
from pajax.search.driver import check_depth

__all__ = ["make_record", "run", "run_first_step", "validate"]


def _build(task: dict, planner: dict, budget: int):
    entry, problem, config = build(task, planner, budget)
    if hasattr(config, "parts"):
        check_depth(problem, config)
    return entry, problem, config


def validate(task: dict, planner: dict, budget: int) -> None:
    """Raises ValueError for a point that cannot run (before a sweep starts)."""
    if isinstance(budget, bool) or int(budget) != budget or budget < 1:
        raise ValueError(f"budget: expected a positive integer, got {budget!r}")
    _build(task, planner, budget)


def make_record(episode) -> dict[str, Any]:
    """The JSON figures of one :class:`pajax.episodes.EpisodeRecord`."""
    stats = [s for s in episode.stats if s is not None]
    record = {
        "total_reward": float(episode.total_reward),
        "discounted_return": float(episode.discounted_return),
        "steps": int(episode.steps),
        "actions": [int(a) for a in episode.actions],
        "planning_time_s": [float(t) for t in episode.plan_time_s],
        "simulations": [int(s.simulations) for s in stats],
        "nodes": [int(s.obs_nodes + s.action_nodes) for s in stats],
        "max_depth": [int(s.max_depth) for s in stats],
        "mean_depth": [float(s.mean_depth) for s in stats],
        "scored_nodes": [int(s.scored_nodes) for s in stats],
    }
    if stats:
        first = stats[0]
        record["first_step"] = {
            "max_depth": int(first.max_depth),
            "mean_depth": float(first.mean_depth),
            "obs_nodes": int(first.obs_nodes),
            "action_nodes": int(first.action_nodes),
            "root_actions": np.asarray(first.root_actions).tolist(),
            "root_n": np.asarray(first.root_n).tolist(),
        }
    return record


def run(task: dict, planner: dict, budget: int, seeds: list[int]) -> list[dict]:
    """Runs one sweep point's episodes for ``seeds`` in lockstep; one record per seed."""
    entry, problem, config = _build(task, planner, budget)
    episodes = run_episodes(problem, config, list(seeds), entry.max_steps(problem))
    return [make_record(e) for e in episodes]


def run_first_step(task: dict, planner: dict, budget: int, seeds: list[int]) -> list[dict]:
    """The first planning step only of each seed's episode; one record per seed.

    The keys are those of :func:`run` (``run_episodes`` derives them per seed and step), so
    each record's ``first_step`` is that of the full episode with the same seed."""
    _, problem, config = _build(task, planner, budget)
    episodes = run_episodes(problem, config, list(seeds), max_steps=1)
    return [{"scope": "first_step", **make_record(e)} for e in episodes]
