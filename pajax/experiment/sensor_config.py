"""The config of the sensor-placement experiments: overrides of the dataclass defaults.

The defaults themselves live in the dataclasses, each with its source: the task's in
:class:`pajax.tasks.sensor_placement.SensorPlacement`, the planners' in
:mod:`pajax.search` (POMCPOW.jl's and BasicPOMCP's code defaults, the paper for
PA-POMCPOW). What the sensor experiments set differently is here, each with its source:
the paper (section), the authors' code (sisl/PA-POMCPOW.jl at commit 67c56f1), or
"chosen because ...". docs/protocols.md lists the same table. Experiments build problems and
planners only through :func:`make_problem` and :func:`make_planner` (or the registry,
:mod:`pajax.experiment.registry`), so a sweep's JSONL records hold the exact overrides.

Protocols (a task dict's ``"preset"``): ``"paper"`` (the default: the paper's text where
it says something, the choices above where it does not), ``"authors"`` (Table 1 as the
authors' ``scripts/run_gp_experiment.jl`` ran it: :data:`AUTHORS_TASK`,
:data:`AUTHORS_PLANNERS`), ``"authors_trees"`` (the tree-depth study as their
``scripts/analyze_trees.jl`` ran it: :data:`AUTHORS_TASK`, :data:`AUTHORS_TREE_PLANNERS`)
and ``"recommended"`` (the paper's protocol with a leaf estimate, c and observation
widening chosen on seeds 10,000 and up so that the search carries signal:
:data:`RECOMMENDED_TASK`, :data:`RECOMMENDED_PLANNERS`; results/recommended/exploration.md).
"""

from __future__ import annotations

import math
from typing import Any

from pajax.checks import is_int
from pajax.experiment.registry import TaskEntry, describe_task
from pajax.experiment.registry import make_planner as _registry_planner
from pajax.tasks.sensor_placement import SensorPlacement, greedy_action

__all__ = ["AUTHORS_PLANNERS", "AUTHORS_TASK", "AUTHORS_TREE_PLANNERS", "GRIDS", "LENGTH_SCALE_FRACTION",
           "PLANNER_OVERRIDES", "PRESETS", "PRESET_TASKS", "RECOMMENDED_PLANNERS", "RECOMMENDED_TASK", "TASK",
           "authors_length_scale", "length_scale_for", "make_planner", "make_problem"]

# Grid sides of Table 1. The paper's text says 25x25 (1,250 actions) while the table says
# 20x20; we run 25 (the text, and the action count it states) and support 20.
GRIDS = (25, 50, 100)

# Chosen because the paper gives no length scale and the authors' configs are lost:
# l = 0.1 x grid side (2.5 / 5 / 10 cells), close to the authors' grid-50 setting
# (log l = 4 under exp(-r^2/l): a correlation length of ~5 cells), scaled with the grid
# so every grid has the same number of "bumps" per side.
LENGTH_SCALE_FRACTION = 0.1

MAX_DEPTH = 25  # authors' run_gp_experiment.jl: max_depth = 25 for every solver

# The planners' settings that differ from their dataclass defaults. The rest are the
# reference solvers' defaults, as the authors ran them: c = 1 (MaxUCB(1.0) /
# BasicPOMCP), k_a = k_o = 10, alpha_a = alpha_o = 0.5, eps = 0.01 (POMCPOW.jl; the
# authors' solve script used k_o = 5); for PA-POMCPOW the subset method (paper, "Sensor
# Placement"), Next = the best remaining (paper Algorithm 1; authors: uniform),
# normalised terms (paper: normalising both terms improves search), and the random
# tie-break (chosen because GP score terms tie exactly by thousands and the lowest id
# would pick cells from the grid's corner in raster order; the authors' argmax did not
# do that either: their action list is collect() of a Julia Set, so exact ties fall in
# the Set's hash order, which no NumPy order reproduces; see TieBreak).
PLANNER_OVERRIDES: dict[str, dict[str, Any]] = {
    "pa_pomcpow": {
        "max_depth": MAX_DEPTH,
        # Paper, "Sensor Placement": "linearly spaced values between 0 and 2 with a step
        # size of 0.1 for a total of 20": 0.0, 0.1, ..., 1.9 (20 values; 0:0.1:2 has 21).
        "lambdas": tuple(round(0.1 * i, 1) for i in range(20)),
    },
    "pomcpow": {"max_depth": MAX_DEPTH},
    "pomcp": {"max_depth": MAX_DEPTH},  # authors: POMCPSolver(tree_queries, max_depth)
}

# Leaf estimate: a random rollout to the depth limit, the default of both reference solvers
# and of the authors' scripts; ours draws uniformly among the valid actions (chosen: the
# exclusion holds in the rollout too), the authors' among all actions
# (rollout_actions="all" in their presets). The "recommended" preset replaces the rollout by
# a value heuristic (RECOMMENDED_TASK below).

# ---------------------------------------------------------------------- the authors' protocol
# Sources are sisl/PA-POMCPOW.jl at commit 67c56f1 (2020-03-25): scripts/run_gp_experiment.jl
# (Table 1, "rge.jl" below), scripts/analyze_trees.jl (tree depth, "at.jl"),
# src/pomdps/gaussianpomdp.jl ("gp.jl"), src/utils/linexp_kernel.jl, src/action_select.jl,
# src/beliefstates.jl; and POMCPOW.jl / BasicPOMCP.jl / POMDPPolicies as of March 2020.


def authors_length_scale(grid: int) -> float:
    """The authors' length scale for a grid side: at.jl l.22-23 ``true_cl = belief_cl =
    4.0*(grid_size/50.)``, passed to ``LEIso(l, 0.0)`` (gp.jl l.23, l.53), whose ``l`` is
    the log length scale (linexp_kernel.jl: ``LEIso(ll, lσ) = LEIso(exp(ll), exp(2lσ))``) of
    ``exp(-r²/ℓ)`` (r² the squared distance: ``Isotropic{SqEuclidean}``). So ℓ =
    exp(4 grid / 50) under our ``kernel="authors"``: e⁴ ≈ 54.6 at 50 (a squared exponential
    of length √(ℓ/2) ≈ 5.2 cells), e² ≈ 7.4 at 25, e⁸ ≈ 2981 at 100. (rge.jl l.31 reads
    ``l`` from the uncommitted gp_config.csv; at.jl and the solve scripts use this rule.)"""
    return math.exp(4.0 * int(grid) / 50.0)


# Task settings of both authors' presets (the length scale: authors_length_scale(grid)).
AUTHORS_TASK: dict[str, Any] = {
    "kernel": "authors",  # linexp_kernel.jl: LEIso <: Isotropic{SqEuclidean}: exp(-r²/ℓ)
    "delta": 3,  # at.jl l.20 (rge.jl l.30 reads delta from the uncommitted gp_config.csv)
    "num_initial": 2,  # rge.jl l.22, at.jl l.21 (the default already)
    "horizon": 10,  # rge.jl l.21, at.jl l.19: max_steps = 10 placements (the default already)
    "place_cost": 0.0,  # gp.jl l.32-33: a placement's reward is the observed value, r = o
    "score_form": "authors",  # gp.jl l.133-161 action_values: place mu - γσ, observe -max(mu)(1-γ), sig σ
    # POMDPPolicies' RandomPolicy under RolloutEstimator(RandomSolver): its updater is a
    # NothingUpdater, so action(policy, nothing) draws from actions(m), all 2N actions.
    "rollout_actions": "all",
}

# Settings the authors' scripts shared across planners.
_AUTHORS_POMCPOW: dict[str, Any] = {
    "max_depth": 25,  # rge.jl l.55, l.59; at.jl l.32, l.36
    # check_repeat_obs = check_repeat_act = true (rge.jl l.55-60, at.jl l.31-36): our defaults.
    # POMCPOW.jl's MaxUCB in March 2020 (src/criteria.jl before cdba2d4 / PR #31, 2021-12-08):
    # an untried child scores v = 0 while N(h) <= 1 (BasicPOMCP's rule).
    "untried": "basicpomcp",
    # Below the root POMCPOW.jl calls actions(m, StateBelief(...)); gp.jl l.90-125 defines
    # actions only for a GaussianProcessState or GaussianProcessBelief, so POMDPs.jl's
    # fallback actions(m) gives every action, the exclusion around sensors ignored.
    "below_root_actions": "all",
}
_AUTHORS_PA: dict[str, Any] = {
    **_AUTHORS_POMCPOW,
    # The selector scores action_values(pomdp, b) of the belief it carries down the path
    # (src/pa_pomcpow.jl), whose actions(p, b) excludes cells near its sensors (gp.jl
    # l.114-125, l.133-134; the updater extends x_act, beliefstates.jl l.36-47).
    "below_root_actions": "valid",
    "normalize": False,  # action_values' mu and sig enter max_action unscaled (action_select.jl l.50)
    "next": "uniform",  # action_select.jl l.83: act = rand(acts)
    # tie_break stays "random": argmax over collect(Set(...)) breaks exact ties in Julia's
    # hash order (gp.jl l.115), which we cannot reproduce; "index" would be raster order.
}

# Table 1 as rge.jl ran it (the grids and budgets come from the uncommitted config: the
# specs use the paper's).
AUTHORS_PLANNERS: dict[str, dict[str, Any]] = {
    # rge.jl l.54: ActionSelector(action_values, [0:0.01:1.0;]) (101 values); k_observation
    # is POMCPOW's default 10 (rge.jl l.55 does not set it).
    "pa_pomcpow": {**_AUTHORS_PA, "lambdas": tuple(round(0.01 * i, 2) for i in range(101))},
    "pomcpow": dict(_AUTHORS_POMCPOW),  # rge.jl l.59-60
    # rge.jl l.63: POMCPSolver(tree_queries=queries, max_depth=25); BasicPOMCP's UCB keeps
    # its quirk (untried="basicpomcp", our default).
    "pomcp": {"max_depth": 25, "below_root_actions": "all"},
}

# The tree-depth study as at.jl ran it (grid 50, 500 queries, 100 trials; first step).
AUTHORS_TREE_PLANNERS: dict[str, dict[str, Any]] = {
    # at.jl l.28-32: C = [0:0.1:2.0;] (21 values), k_observation=5, max_depth=25.
    "pa_pomcpow": {**_AUTHORS_PA, "lambdas": tuple(round(0.1 * i, 1) for i in range(21)),
                   "k_observation": 5.0},
    "pomcpow": {**_AUTHORS_POMCPOW, "k_observation": 5.0},  # at.jl l.35-36
    # at.jl l.39: POMCPSolver(tree_queries=N_QUERIES): BasicPOMCP's default max_depth 20.
    "pomcp": {"max_depth": 20, "below_root_actions": "all"},
}

# ---------------------------------------------------------------------- the recommended configuration
# The paper's protocol (reward = value - 1, undiscounted totals, the settings above) with a
# leaf estimate that carries signal. Each setting was chosen on seeds
# 10,000 and up (never the reported 0-99), 25x25; the runs E1-E8 and their figures are in
# results/recommended/exploration.md. Every planner gets the same leaf estimate (the task's).
RECOMMENDED_TASK: dict[str, Any] = {
    # E1-E3: the leaf valued by its posterior's best remaining means minus the placement cost
    # (SensorPlacement.leaf_value). It makes POMCPOW's root Q reproducible (E1: rank
    # correlation 0.06 -> 0.71), POMCPOW's return grow with the budget (E3: -9.0 -> +0.4 at
    # 100 -> 1000 calls) and PA-POMCPOW's return rise (E3: 4.01 at 1000 calls vs 2.96 with
    # random rollouts at 100). "greedy" (a rollout placing at the highest simulated mean) did
    # no better (E1, E2) at 2.4x the cost on 25x25 and O(N (C + K)) per rollout step.
    "leaf": "value",
}
# c = 1, the reference solvers' value, is on the reward's scale here (a placement's reward is
# value - 1, root Q span about 1): at 1000 calls it spreads PA-POMCPOW's root visits over its
# 20 candidates (E4: entropy 2.95 of log 20 = 3.00 nats); c = 0.1 and 0.3 concentrated them
# without making the root Q rank the same twice (E4) and c = 0.1 gave lower returns (E5,
# paired against E3: -0.56 +- 0.40 at 100 calls, -0.36 +- 0.35 at 1000).
_RECOMMENDED_C = 1.0
# Observation widening k_o = 10, alpha_o = 0.5 (POMCPOW.jl's defaults): the narrower
# k_o = 2, alpha_o = 0.2 deepened the trees (E4: 2.2 -> 3.2) but lowered POMCPOW's return at
# 1000 calls from 0.40 to -4.25 (E6, paired -4.65 +- 1.02) and did not raise PA-POMCPOW's
# (E6, paired -0.24 +- 0.55 at 1000 calls).
_RECOMMENDED_WIDENING: dict[str, Any] = {"k_observation": 10.0, "alpha_observation": 0.5}
RECOMMENDED_PLANNERS: dict[str, dict[str, Any]] = {
    "pa_pomcpow": {**PLANNER_OVERRIDES["pa_pomcpow"], "c": _RECOMMENDED_C, **_RECOMMENDED_WIDENING},
    "pomcpow": {**PLANNER_OVERRIDES["pomcpow"], "c": _RECOMMENDED_C, **_RECOMMENDED_WIDENING},
    "pomcp": {**PLANNER_OVERRIDES["pomcp"], "c": _RECOMMENDED_C},  # POMCP matches observations exactly
}

PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "paper": PLANNER_OVERRIDES,
    "authors": AUTHORS_PLANNERS,
    "authors_trees": AUTHORS_TREE_PLANNERS,
    "recommended": RECOMMENDED_PLANNERS,
}

# The task settings of each preset (over the SensorPlacement defaults); the authors' presets
# also replace the length-scale rule (authors_length_scale).
PRESET_TASKS: dict[str, dict[str, Any]] = {
    "paper": {},
    "authors": AUTHORS_TASK,
    "authors_trees": AUTHORS_TASK,
    "recommended": RECOMMENDED_TASK,
}
_AUTHORS_LENGTH_SCALE = ("authors", "authors_trees")


def length_scale_for(grid: int, fraction: float = LENGTH_SCALE_FRACTION) -> float:
    """Kernel length scale in cells for a grid side."""
    return float(fraction) * int(grid)


def make_problem(grid: int = 25, length_scale_fraction: float | None = None, preset: str = "paper",
                 **overrides: Any) -> SensorPlacement:
    """The sensor task on a ``grid x grid`` field under the protocol ``preset``
    (:data:`PRESETS`, task settings :data:`PRESET_TASKS`); ``overrides`` are fields of
    :class:`SensorPlacement`
    (``length_scale`` replaces the preset's rule: ``length_scale_fraction`` x grid for
    "paper" and "recommended", :func:`authors_length_scale` for the authors' presets).
    A ``delta`` with which one placement blocks every cell while the episode goes on (no
    legal action after it, whatever is placed) is a ValueError naming ``task.delta``; the
    subtler case, a few placements that can block the grid, is refused by the runner's
    ``validate`` (:meth:`SensorPlacement.check_feasible`), since short runs (a first step on
    a small grid) use such settings."""
    if not is_int(grid):  # not a bool, a float such as 25.0 (another point id), NaN or None
        raise ValueError(f"task.grid: expected an integer, got {grid!r}")
    if preset not in PRESETS:
        raise ValueError(f"task.preset: expected one of {sorted(PRESETS)}, got {preset!r}")
    if preset in _AUTHORS_LENGTH_SCALE:
        if length_scale_fraction is not None:
            raise ValueError(f"task.length_scale_fraction: preset {preset!r} scales the length scale as "
                             "exp(4 grid / 50); set length_scale instead")
        overrides = {**PRESET_TASKS[preset], "length_scale": authors_length_scale(grid), **overrides}
    else:
        overrides = {**PRESET_TASKS[preset], **overrides}
        if length_scale_fraction is None:
            length_scale_fraction = LENGTH_SCALE_FRACTION
    unknown = set(overrides) - {f for f in SensorPlacement.__dataclass_fields__} - {"height", "width"}
    if unknown or {"height", "width"} & set(overrides):
        raise ValueError(f"task: unknown setting(s) {sorted(unknown | ({'height', 'width'} & set(overrides)))}"
                         " (the grid side is 'grid')")
    if "length_scale" not in overrides:
        overrides["length_scale"] = length_scale_for(grid, length_scale_fraction)
    try:
        problem = SensorPlacement(height=int(grid), width=int(grid), **overrides)
    except ValueError as err:
        if str(err).startswith("height x width"):  # the spec's field is the grid side
            raise ValueError(f"task.grid: {err}") from None
        raise
    if 2 * problem.delta + 1 >= int(grid):  # one placement can block every cell
        try:
            problem.check_feasible()
        except ValueError as err:
            raise ValueError(f"task.{err}") from None
    return problem


def make_planner(name: str, budget: int, preset: str | None = None, **overrides: Any):
    """The planner ``name`` with ``budget`` tree queries, as the sensor experiments run it
    under ``preset`` (default "paper"; a :class:`pajax.policies.FunctionPolicy` for
    "greedy")."""
    return _registry_planner("sensor_placement", name, budget, preset=preset, **overrides)


def _label(task) -> str:
    grid = task.get("grid", 25)
    preset = task.get("preset")
    head = f"{grid}×{grid}" + ("" if preset in (None, "paper") else f" ({preset})")
    return describe_task(task, ("grid", "preset"), head)


TASK = TaskEntry(
    name="sensor_placement",
    make_problem=make_problem,
    planner_overrides=PLANNER_OVERRIDES,
    # Paper: Greedy places a sensor at the action of maximum expected reward under the
    # GP posterior.
    policies={"greedy": greedy_action},
    max_steps=lambda problem: problem.max_observations - problem.num_initial,
    label=_label,
    presets=PRESETS,
)
