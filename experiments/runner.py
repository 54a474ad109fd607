"""The sweep runner of every task (Table 1, Table 2, tree depth, timing).

``run(task, planner, budget, seeds)`` runs the seeds' episodes in lockstep and returns one
record per seed (the figures :mod:`experiments.report` reads). ``run_first_step`` plans
only the first step of each episode (the paper's tree-depth measurement: the initial tree
over many realizations); its records carry ``"scope": "first_step"`` and equal the first
step of ``run``'s episodes for the same seeds. ``run_depth`` is ``run_first_step`` whose
records also carry the three depth measures of :mod:`experiments.depth` (``"depth"``);
``run_agreement`` plans each seed's first step twice from the same belief
(:mod:`experiments.diagnostics`, ``"scope": "agreement"``). ``validate`` checks a point
before a sweep runs anything. Task and planner dicts name a registered task and planner
(:mod:`experiments.registry`) and hold overrides of their defaults.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from experiments import depth, diagnostics
from experiments.registry import build, to_json
from pajax.episodes import run_episodes
from pajax.search import POMCPConfig
from pajax.search.driver import check_depth

__all__ = ["make_record", "run", "run_agreement", "run_depth", "run_first_step", "validate"]


def _build(task: dict, planner: dict, budget: int):
    entry, problem, config = build(task, planner, budget)
    if hasattr(config, "parts"):
        check_depth(problem, config)
    if hasattr(config, "score"):
        try:
            config.score.check_problem(problem)  # a learnable score's features exist
        except ValueError as err:
            raise ValueError(f"planner.{err}") from None
    return entry, problem, config


def validate(task: dict, planner: dict, budget: int) -> dict:
    """Raises ValueError for a point that cannot run (before a sweep starts): a bad
    setting, or a task whose episodes can reach a state without a legal action
    (``Problem.check_feasible``). Returns the point's resolved settings, which the sweep
    writes into its records: ``{"task": every field of the problem, "planner": every
    field of the config (or the policy), "max_steps": the episode limit}``."""
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ValueError(f"budget: expected a positive integer, got {budget!r}")
    entry, problem, config = _build(task, planner, budget)
    try:
        problem.check_feasible()
    except ValueError as err:
        raise ValueError(f"task.{err}") from None
    return {"task": to_json(problem), "planner": to_json(config), "max_steps": int(entry.max_steps(problem))}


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


def run(task: dict, planner: dict, budget: int, seeds: list[int], progress=None) -> list[dict]:
    """Runs one sweep point's episodes for ``seeds`` in lockstep; one record per seed
    (``progress(steps_done, steps_total)``: see :func:`pajax.episodes.run_episodes`)."""
    entry, problem, config = _build(task, planner, budget)
    episodes = run_episodes(problem, config, list(seeds), entry.max_steps(problem), progress=progress)
    return [make_record(e) for e in episodes]


def run_first_step(task: dict, planner: dict, budget: int, seeds: list[int], progress=None) -> list[dict]:
    """The first planning step only of each seed's episode; one record per seed.

    The keys are those of :func:`run` (``run_episodes`` derives them per seed and step), so
    each record's ``first_step`` is that of the full episode with the same seed."""
    _, problem, config = _build(task, planner, budget)
    episodes = run_episodes(problem, config, list(seeds), max_steps=1, progress=progress)
    return [{"scope": "first_step", **make_record(e)} for e in episodes]


def _searching(name: str, config) -> None:
    if not hasattr(config, "parts"):
        raise ValueError(f"planner: {name} does not search; this runner needs a planner")


def run_depth(task: dict, planner: dict, budget: int, seeds: list[int]) -> list[dict]:
    """:func:`run_first_step`'s records (the same keys, the same figures) with the first
    search tree's depth measures under ``"depth"`` (:func:`experiments.depth.depth_measures`:
    true depth, levels, the authors' ``max_height`` and whether it fails); POMCP trees are
    laid out as BasicPOMCP's, the others as POMCPOW's."""
    _, problem, config = _build(task, planner, budget)
    _searching(planner.get("name"), config)
    layout = "basicpomcp" if isinstance(config, POMCPConfig) else "pomcpow"
    episodes = run_episodes(problem, config, list(seeds), max_steps=1, keep_tree=True)
    records = []
    for e in episodes:
        tree = e.stats[0].tree
        e.stats[0] = dataclasses.replace(e.stats[0], tree=None)
        records.append({"scope": "first_step", **make_record(e), "depth": depth.depth_measures(tree, layout)})
    return records


def run_agreement(task: dict, planner: dict, budget: int, seeds: list[int]) -> list[dict]:
    """Two searches of each seed's first step from the same belief with independent keys
    (:func:`experiments.diagnostics.plan_agreement`); one record per seed with
    ``"scope": "agreement"``. The first search is the seed's first step in :func:`run`."""
    _, problem, config = _build(task, planner, budget)
    _searching(planner.get("name"), config)
    return [{"scope": "agreement", **r} for r in diagnostics.plan_agreement(problem, config, list(seeds))]
