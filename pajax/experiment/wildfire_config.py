"""THE config of the wildfire-containment experiments (paper Table 2).

The task's settings live in one place, the defaults of :class:`pajax.tasks.wildfire.Wildfire`,
each with a comment naming its source (the paper's "Wildfire Containment" section, the
authors' code sisl/PA-POMCPOW.jl at commit 67c56f1, or "chosen because ..."). This module
holds what the experiments change on top of them (:data:`TASK_OVERRIDES`), the planners'
overrides of their dataclass defaults and the budgets, and the registry entry
(:data:`TASK`): experiments build problems and planners only through
:mod:`pajax.experiment.registry`, so a sweep's records hold the exact overrides.

Table 2 reports the mean **loss** of an episode: minus its undiscounted total reward
(:func:`pajax.tasks.wildfire.episode_loss`), i.e. ten times the counters of the zones the
fire breached.
"""

from __future__ import annotations

from typing import Any

from pajax.experiment.registry import TaskEntry, describe_task
from pajax.experiment.registry import make_planner as _registry_planner
from pajax.tasks.wildfire import Wildfire, expert_action

__all__ = ["AUTHORS_PLANNERS", "AUTHORS_TASK", "BUDGETS", "PLANNER_OVERRIDES", "PRESETS", "PRESET_TASKS",
           "RECOMMENDED_PLANNERS", "RECOMMENDED_TASK", "TASK", "TASK_OVERRIDES", "make_planner", "make_problem"]

# Settings of the experiments that differ from the Wildfire dataclass defaults. None do:
# the defaults are the paper's 40 x 40 task with the authors' constants, the full
# 24-neighbour stencil (their 16-neighbour set is a parse bug; stencil="authors"
# reproduces it) and the paper's noise direction (sigma grows with the distance to the
# fire; noise_direction="authors" is their code's reverse). On seeds 0..127 of one batch
# (a check of the task, not a tuning choice) the Expert lost 1192 +- 34 with the full
# stencil and 636 +- 28 with stencil="authors"; uniformly random actions 1792 +- 28 and
# 1086 +- 21. Table 2 reports Expert 722 +- 18 and POMCP ~1000-1021, the scale of the
# authors' stencil: its slower fire is most likely what Table 2 measured.
TASK_OVERRIDES: dict[str, Any] = {}

# Simulator calls (tree queries) per planning step: paper, "Wildfire Containment" and
# Table 2 (100, 250, 500 for a 40 x 40 grid).
BUDGETS = (100, 250, 500)

# The episode length: every episode ends by itself after Wildfire.max_episode_steps =
# ceil(counter_init / substeps) steps (ceil(100 / 5) = 20 by default; all counters at 0),
# so that is the limit (TASK.max_steps); the authors' RolloutSimulator cap of 50 never binds.

MAX_DEPTH = 20  # authors' run_wildfire_experiment.jl: max_depth = 20 for every solver

# The planners' settings that differ from their dataclass defaults. The rest are the
# reference solvers' defaults, as the authors' wildfire scripts kept them: c = 1
# (MaxUCB(1.0)), k_a = k_o = 10, alpha_a = alpha_o = 0.5, eps = 0.01 (depth
# min(20, ceil(log 0.01 / log 0.99)) = 20); for PA-POMCPOW the subset method (paper: a
# Lambda set of several values, Algorithm 2's subset branch), Next = the best remaining
# (paper Algorithm 1; authors: uniform), normalised terms (paper) and the random
# tie-break (chosen because the shaped reward ties exactly across many cells: integer
# grid distances, e.g. every cell of a ring around the fire).
PLANNER_OVERRIDES: dict[str, dict[str, Any]] = {
    "pa_pomcpow": {
        "max_depth": MAX_DEPTH,
        # Paper: "linearly spaced values between 0.5 and 1.5 with a step size of 0.1 for
        # a total of 16 values"; that range holds 11 values, 0.5, 0.6, ..., 1.5, which is
        # what the authors' run_wildfire_experiment.jl used (C = 0.5:0.1:1.5).
        "lambdas": tuple(round(0.5 + 0.1 * i, 1) for i in range(11)),
    },
    "pomcpow": {"max_depth": MAX_DEPTH},  # paper: the same budgets and belief
    "pomcp": {"max_depth": MAX_DEPTH},  # authors: POMCPSolver(tree_queries, max_depth)
}

# Leaf estimate: a random rollout (uniformly random valid action) to the depth limit, the
# default of both reference solvers and of the authors' scripts.

# ---------------------------------------------------------------------- the authors' preset
# PA-POMCPOW's action choice as the authors' code ran Table 2 (sisl/PA-POMCPOW.jl at
# 67c56f1): their action_values (Wildfire.score_form="authors": mu = -(distance to the mid
# cell of the nearest live zone), sig = -(distance to the fire), both - grid_dim at cells
# without fuel; src/pomdps/wildfirepomdp.jl l.264-273), ranked by mu + c sig for each c of
# C = 0.5:0.1:1.5 (scripts/run_wildfire_experiment.jl l.61), unnormalised, each pick removed
# before the next (src/action_select.jl l.49-54, embed_actions). The task's dynamics and
# noise stay the defaults (the paper's text); their score has no information term, so the
# noise direction enters only through the belief.
AUTHORS_TASK: dict[str, Any] = {"score_form": "authors"}
AUTHORS_PLANNERS: dict[str, dict[str, Any]] = {
    "pa_pomcpow": {
        **PLANNER_OVERRIDES["pa_pomcpow"],
        "normalize": False,  # action_select.jl l.50: val = mu + c*sig, unscaled
        "next": "uniform",  # action_select.jl l.83: act = rand(acts)
        # Their argmax breaks exact ties by the first action of POMDPs.actions(p, b)
        # (wildfirepomdp.jl l.206-215: column-major, the lowest column first); "index" breaks
        # them by the lowest row-major id, the transposed order (the task's law is symmetric
        # under the transpose with the full stencil).
        "tie_break": "index",
    },
    "pomcpow": dict(PLANNER_OVERRIDES["pomcpow"]),  # run_wildfire_experiment.jl l.66-67
    "pomcp": dict(PLANNER_OVERRIDES["pomcp"]),  # run_wildfire_experiment.jl l.70
}

# ---------------------------------------------------------------------- the recommended configuration
# The authors' preset with a search worth its cost. Each setting was chosen on seeds
# 10,000-10,031 (never the reported 0-99), 100 calls, the paper's clearing; records and
# figures in results/wildfire_search/ (loss, n = 32, paired with the Expert's -> PA-POMCPOW
# minus Expert):
# * the authors' preset alone: +373 +- 67 (its candidates do not hold the Expert's ring cells
#   often enough, and random rollouts give a started ring no value);
# * + the Expert as the leaf estimate's policy (rollout_policy="expert"): +150 +- 85;
# * + the Expert's action in E(h) as its first candidate (expert_candidate): -83 +- 84;
# * + UCB's c on the losses' scale (c = 300; breaches cost 10 x counter, up to 1,000 a zone):
#   -106 +- 69. Next = best remaining instead of uniform did not help (-58 +- 80 at c = 1,
#   -75 +- 76 at c = 300).
# Tried on top of these and not taken (seeds 10,000-10,063, n = 64, PA-POMCPOW minus Expert;
# results/wildfire_search/, second round): the final action by MaxTries (final="max_tries")
# instead of MaxQ, -58 +- 54 at 100 calls against -102 +- 54 (with c = 100: -38 +- 54;
# c = 1000: -23 +- 59; k_action = 3: -48 +- 57); k_action = 1, -46 +- 58; two values of Lambda
# (0.5, 1.5), -131 +- 50; three (0.5, 1.0, 1.5), -164 +- 50 at 100 calls and -187 +- 51 at 250
# (against -151 +- 58). The three-value variant was run on the reported seeds 0-99 too
# (results/table2_recommended/three_lambdas/): not better at 100 calls and worse at 500 than
# eleven (paired +69.5 +- 33.8), so Lambda stays the authors' eleven values; that decision
# looked at the reported seeds, as that README says.
# Every planner gets the same leaf estimate (the task's) and c; POMCPOW with both: +594 +- 72
# (its candidates are random cells).
RECOMMENDED_TASK: dict[str, Any] = {**AUTHORS_TASK, "rollout_policy": "expert", "expert_candidate": True}
_RECOMMENDED_C = 300.0
RECOMMENDED_PLANNERS: dict[str, dict[str, Any]] = {
    name: {**settings, "c": _RECOMMENDED_C} for name, settings in AUTHORS_PLANNERS.items()
}

PRESETS: dict[str, dict[str, dict[str, Any]]] = {"paper": PLANNER_OVERRIDES, "authors": AUTHORS_PLANNERS,
                                                 "recommended": RECOMMENDED_PLANNERS}
PRESET_TASKS: dict[str, dict[str, Any]] = {"paper": {}, "authors": AUTHORS_TASK, "recommended": RECOMMENDED_TASK}


def make_problem(preset: str = "paper", **overrides: Any) -> Wildfire:
    """The wildfire task under the protocol ``preset`` (:data:`PRESETS`): the dataclass
    defaults, :data:`TASK_OVERRIDES`, the preset's task settings, then ``overrides``."""
    if preset not in PRESETS:
        raise ValueError(f"task.preset: expected one of {sorted(PRESETS)}, got {preset!r}")
    unknown = set(overrides) - set(Wildfire.__dataclass_fields__)
    if unknown:
        raise ValueError(f"task: unknown setting(s) {sorted(unknown)}")
    return Wildfire(**{**TASK_OVERRIDES, **PRESET_TASKS[preset], **overrides})


def make_planner(name: str, budget: int, **overrides: Any):
    """The planner ``name`` with ``budget`` tree queries, as the wildfire experiments run it
    (a :class:`pajax.policies.FunctionPolicy` for "expert")."""
    return _registry_planner("wildfire", name, budget, **overrides)


TASK = TaskEntry(
    name="wildfire",
    make_problem=make_problem,
    planner_overrides=PLANNER_OVERRIDES,
    # Paper: the myopic Expert that rings the keep-out zone nearest the fire, then the next.
    policies={"expert": expert_action},
    max_steps=lambda problem: problem.max_episode_steps,
    label=lambda task: describe_task(task, ("height", "width"),
                                     f"{task.get('height', 40)}×{task.get('width', 40)} wildfire"),
    presets=PRESETS,
)
