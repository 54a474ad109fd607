"""The sweep runner of every task (Table 1, Table 2, tree depth, timing).

``run(task, planner, budget, seeds)`` runs the seeds' episodes in lockstep and returns one
record per seed (the figures :mod:`pajax.experiment.report` reads). ``run_first_step`` plans
only the first step of each episode (the paper's tree-depth measurement: the initial tree
over many realizations); its records carry ``"scope": "first_step"`` and equal the first
step of ``run``'s episodes for the same seeds. ``run_depth`` is ``run_first_step`` whose
records also carry the three depth measures of :mod:`pajax.experiment.depth` (``"depth"``);
``run_agreement`` plans each seed's first step twice from the same belief
(:mod:`pajax.experiment.diagnostics`, ``"scope": "agreement"``). ``validate`` checks a point
before a sweep runs anything, and ``estimate`` gives the sizes of one of its episodes (the
sweep's memory and work caps, :func:`pajax.sweep.check_points`). Task and planner dicts
name a registered task and planner (:mod:`pajax.experiment.registry`) and hold overrides of
their defaults. Committed specs and records name these functions by the import paths
they had in ``experiments/`` (this module's, and before 4dce764 the sensor task's runner's):
the sweep resolves those through its table of moved runner modules
(:data:`pajax.sweep.backends.MOVED_RUNNERS`) and counts their records as these functions'.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import numpy as np

from pajax.episodes import run_episodes
from pajax.experiment import depth, diagnostics
from pajax.experiment.registry import build, to_json
from pajax.search import POMCPConfig
from pajax.search.driver import check_depth
from pajax.search.protocols import Policy

__all__ = ["WORK_FACTOR", "estimate", "make_record", "run", "run_agreement", "run_depth", "run_first_step",
           "validate"]

# The device memory of an episode, as a multiple of its belief and environment state: the
# state in, the updated state out, the search's context and one temporary of their size
# (the sensor task's field draw, the GP conditioning's new factors).
WORK_FACTOR = 4
_NODE_BYTES = 256  # the host tree's lists per node (ids, counts, values: Python objects)


def _build(task: dict, planner: dict, budget: int):
    entry, problem, config = build(task, planner, budget)
    if not isinstance(config, Policy):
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


def _nbytes(tree) -> int:
    return sum(math.prod(x.shape) * x.dtype.itemsize for x in jax.tree_util.tree_leaves(tree))


def _sizes(problem) -> tuple[int, int]:
    """(bytes of one episode's belief + environment state, bytes of one simulation state),
    from the shapes of ``reset`` and ``sample_state`` (traced, nothing allocated)."""
    key = jax.random.key(0)
    env, belief = jax.eval_shape(problem.reset, key)
    state = jax.eval_shape(lambda k, b: problem.sample_state(k, problem.context(b)), key, belief)
    return _nbytes((env, belief)), _nbytes(state)


_cached_sizes = functools.lru_cache(maxsize=64)(_sizes)


def estimate(task: dict, planner: dict, budget: int) -> dict:
    """The sizes of one episode of a valid point, for the sweep's caps: ``bytes_per_episode``
    (:data:`WORK_FACTOR` x its belief and environment state, plus a search tree of
    ``budget`` simulations: search-depth state rows each and two nodes, each with a
    packed valid-action mask), ``simulations_per_episode`` (``budget`` x the episode
    limit; 0 for a policy) and ``field`` (the setting that drives the memory). A coarse
    estimate of the dominant terms (within a small factor), not a measurement."""
    entry, problem, config = _build(task, planner, budget)
    try:
        device, state = _cached_sizes(problem)
    except TypeError:  # an unhashable problem
        device, state = _sizes(problem)
    searching = not isinstance(config, Policy)
    depth = check_depth(problem, config) if searching else 1  # a default max_depth (None) included
    tree = budget * (depth * (state + 16) + 2 * (problem.num_actions // 8 + _NODE_BYTES)) if searching else 0
    sizes = [k for k in ("grid", "height", "width") if k in task]
    field = "budget" if tree > WORK_FACTOR * device else "task" + ("." + "/".join(sizes) if sizes else "")
    return {"bytes_per_episode": WORK_FACTOR * device + tree, "bytes_shared": 0, "field": field,
            "simulations_per_episode": budget * int(entry.max_steps(problem)) if searching else 0}


# Per-step figures every record carries, with the value of a step whose planner does not
# produce them: the committed results (and experiments.regress, which compares
# scored_nodes exactly) hold scored_nodes for every searching planner, 0 where nothing is
# scored. A planner's other figures (PlannerStats.record) follow in their own order.
RECORD_DEFAULTS: dict[str, int | float] = {"scored_nodes": 0}


def _planner_figures(stats) -> dict[str, list]:
    """``{key: [value per step]}`` of the planners' own figures (their stats entries'
    ``record()``; ``RECORD_DEFAULTS`` where a step's planner has no such figure)."""
    steps = [{} if s.planner is None else s.planner.record() for s in stats]
    keys = list(RECORD_DEFAULTS) + [k for step in steps for k in step if k not in RECORD_DEFAULTS]
    keys = list(dict.fromkeys(keys))
    return {k: [step.get(k, RECORD_DEFAULTS.get(k, 0)) for step in steps] for k in keys}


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
        **_planner_figures(stats),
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
    if isinstance(config, Policy):
        raise ValueError(f"planner: {name} does not search; this runner needs a planner")


def run_depth(task: dict, planner: dict, budget: int, seeds: list[int]) -> list[dict]:
    """:func:`run_first_step`'s records (the same keys, the same figures) with the first
    search tree's depth measures under ``"depth"`` (:func:`pajax.experiment.depth.depth_measures`:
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
    (:func:`pajax.experiment.diagnostics.plan_agreement`); one record per seed with
    ``"scope": "agreement"``. The first search is the seed's first step in :func:`run`."""
    _, problem, config = _build(task, planner, budget)
    _searching(planner.get("name"), config)
    return [{"scope": "agreement", **r} for r in diagnostics.plan_agreement(problem, config, list(seeds))]
