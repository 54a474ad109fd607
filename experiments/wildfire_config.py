"""THE config of the wildfire-containment experiments (paper Table 2).

The task's settings live in one place, the defaults of :class:`pajax.tasks.wildfire.Wildfire`,
each with a comment naming its source (the paper's "Wildfire Containment" section, the
authors' code sisl/PA-POMCPOW.jl at commit 67c56f1 as read in ``shared/reference/tasks.md``
section 1, or "chosen because ..."). This module holds what the experiments change on top
of them (:data:`TASK_OVERRIDES`), the planners' settings and the budgets. Experiments build
their problems and planners only through :func:`make_problem`, :func:`make_planner` and
:func:`make_policy`, so a sweep's records hold the exact overrides.

Table 2 reports the mean **loss** of an episode: minus its undiscounted total reward
(:func:`pajax.tasks.wildfire.episode_loss`), i.e. ten times the counters of the zones the
fire breached.
"""

from __future__ import annotations

from typing import Any

from pajax.policies import FunctionPolicy
from pajax.search import PAPOMCPOWConfig, POMCPConfig, POMCPOWConfig
from pajax.tasks.wildfire import Wildfire, expert_action

__all__ = [
    "BUDGETS",
    "MAX_STEPS",
    "PLANNERS",
    "PLANNER_DEFAULTS",
    "POLICIES",
    "TASK_OVERRIDES",
    "make_planner",
    "make_policy",
    "make_problem",
]

# Settings of the experiments that differ from the Wildfire dataclass defaults. None do:
# the defaults are the paper's 40 x 40 task with the authors' constants, the full
# 24-neighbour stencil (their 16-neighbour set is a parse bug, tasks.md 1b; use
# stencil="authors" to reproduce it) and the paper's noise direction (sigma grows with
# the distance to the fire; noise_direction="authors" is their code's reverse).
# Measured (128 episodes, seeds 0..127 of one batch): the Expert loses 1192 +- 34 with
# the full stencil and 636 +- 28 with stencil="authors"; uniformly random actions 1792
# +- 28 and 1086 +- 21. Table 2 reports Expert 722 +- 18 and POMCP ~1000-1021, the
# scale of the authors' stencil: its slower fire is most likely what Table 2 measured.
TASK_OVERRIDES: dict[str, Any] = {}

# Simulator calls (tree queries) per planning step: paper, "Wildfire Containment" and
# Table 2 (100, 250, 500 for a 40 x 40 grid).
BUDGETS = (100, 250, 500)

# Every episode ends by itself after ceil(counter_init / substeps) = ceil(100 / 5) = 20
# steps (all counters at 0); the authors' RolloutSimulator cap of 50 never binds.
MAX_STEPS = 20

MAX_DEPTH = 20  # authors' run_wildfire_experiment.jl: max_depth = 20 for every solver
_WIDENING = {
    "c": 1.0,  # POMCPOW.jl / authors: MaxUCB(1.0)
    "k_action": 10.0,  # POMCPOW.jl / authors' PAPOMCPOWSolver defaults
    "alpha_action": 0.5,
    "k_observation": 10.0,  # authors' wildfire scripts keep the default (tasks.md 3)
    "alpha_observation": 0.5,
    "eps": 0.01,  # POMCPOW.jl default (depth min(20, ceil(log 0.01 / log 0.99) = 459) = 20)
}
PLANNER_DEFAULTS: dict[str, dict[str, Any]] = {
    "pa_pomcpow": {
        "max_depth": MAX_DEPTH,
        **_WIDENING,
        # Paper: "linearly spaced values between 0.5 and 1.5 with a step size of 0.1 for
        # a total of 16 values"; that range holds 11 values, 0.5, 0.6, ..., 1.5, which is
        # what the authors' run_wildfire_experiment.jl used (C = 0.5:0.1:1.5).
        "lambdas": tuple(round(0.5 + 0.1 * i, 1) for i in range(11)),
        "method": "subset",  # paper: a Lambda set of several values (Algorithm 2's subset branch)
        "next": "best",  # paper Algorithm 1 ("next" = highest remaining); authors: uniform
        "normalize": True,  # paper: normalising both terms to [-1, 1] improves search
        # Chosen because the shaped reward ties exactly across many cells (integer grid
        # distances, e.g. every cell of a ring around the fire); the lowest-index rule of
        # the authors' argmax would then pick cells in raster order.
        "tie_break": "random",
    },
    "pomcpow": {"max_depth": MAX_DEPTH, **_WIDENING},  # paper: the same budgets and belief
    "pomcp": {"max_depth": MAX_DEPTH, "c": 1.0},  # authors: POMCPSolver(tree_queries, max_depth)
}
PLANNERS = tuple(PLANNER_DEFAULTS)
_PLANNER_CLASSES = {"pa_pomcpow": PAPOMCPOWConfig, "pomcpow": POMCPOWConfig, "pomcp": POMCPConfig}

# Baselines without a search. Paper: the myopic Expert that rings the keep-out zone
# nearest the fire, then the next (pajax.tasks.wildfire.expert_action).
POLICIES = ("expert",)

# Leaf estimate: a random rollout (uniformly random valid action) to the depth limit, the
# default of both reference solvers and of the authors' scripts.


def make_problem(**overrides: Any) -> Wildfire:
    """The wildfire task: the dataclass defaults, :data:`TASK_OVERRIDES`, then ``overrides``."""
    fields = set(Wildfire.__dataclass_fields__)
    unknown = set(overrides) - fields - {"name"}
    if unknown:
        raise ValueError(f"task: unknown setting(s) {sorted(unknown)}")
    settings = dict(TASK_OVERRIDES)
    settings.update({k: v for k, v in overrides.items() if k != "name"})
    return Wildfire(**settings)


def make_planner(name: str, budget: int, **overrides: Any):
    """The planner config ``name`` with ``budget`` tree queries."""
    if name not in PLANNER_DEFAULTS:
        raise ValueError(f"planner: unknown planner {name!r}; expected one of {PLANNERS}")
    settings = dict(PLANNER_DEFAULTS[name])
    settings.update(overrides)
    if "lambdas" in settings:
        settings["lambdas"] = tuple(settings["lambdas"])
    return _PLANNER_CLASSES[name](tree_queries=int(budget), **settings)


def make_policy(name: str) -> FunctionPolicy:
    """A baseline policy by name (see :data:`POLICIES`)."""
    if name != "expert":
        raise ValueError(f"policy: unknown policy {name!r}; expected one of {POLICIES}")
    return FunctionPolicy(expert_action)
