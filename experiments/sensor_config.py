"""The config of the sensor-placement experiments: overrides of the dataclass defaults.

The defaults themselves live in the dataclasses, each with its source: the task's in
:class:`pajax.tasks.sensor_placement.SensorPlacement`, the planners' in
:mod:`pajax.search` (POMCPOW.jl's and BasicPOMCP's code defaults, the paper for
PA-POMCPOW). What the sensor experiments set differently is here, each with its source:
the paper (section), the authors' code (sisl/PA-POMCPOW.jl at commit 67c56f1), or
"chosen because ...". The README lists the same table. Experiments build problems and
planners only through :func:`make_problem` and :func:`make_planner` (or the registry,
:mod:`experiments.registry`), so a sweep's JSONL records hold the exact overrides.
"""

from __future__ import annotations

from typing import Any

from experiments.registry import TaskEntry, describe_task
from experiments.registry import make_planner as _registry_planner
from pajax.tasks.sensor_placement import SensorPlacement, greedy_action

__all__ = ["GRIDS", "LENGTH_SCALE_FRACTION", "PLANNER_OVERRIDES", "TASK", "length_scale_for", "make_planner",
           "make_problem"]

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
# then picks cells from the grid's corner in raster order; see TieBreak).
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

# Leaf estimate: a random rollout (uniformly random valid action) to the depth limit, the
# default of both reference solvers and of the authors' scripts.


def length_scale_for(grid: int, fraction: float = LENGTH_SCALE_FRACTION) -> float:
    """Kernel length scale in cells for a grid side."""
    return float(fraction) * int(grid)


def make_problem(grid: int = 25, length_scale_fraction: float = LENGTH_SCALE_FRACTION,
                 **overrides: Any) -> SensorPlacement:
    """The sensor task on a ``grid x grid`` field; ``overrides`` are fields of
    :class:`SensorPlacement` (``length_scale`` replaces the fraction rule)."""
    if isinstance(grid, bool) or int(grid) != grid:
        raise ValueError(f"task.grid: expected an integer, got {grid!r}")
    unknown = set(overrides) - {f for f in SensorPlacement.__dataclass_fields__} - {"height", "width"}
    if unknown or {"height", "width"} & set(overrides):
        raise ValueError(f"task: unknown setting(s) {sorted(unknown | ({'height', 'width'} & set(overrides)))}"
                         " (the grid side is 'grid')")
    overrides.setdefault("length_scale", length_scale_for(grid, length_scale_fraction))
    return SensorPlacement(height=int(grid), width=int(grid), **overrides)


def make_planner(name: str, budget: int, **overrides: Any):
    """The planner ``name`` with ``budget`` tree queries, as the sensor experiments run it
    (a :class:`pajax.policies.FunctionPolicy` for "greedy")."""
    return _registry_planner("sensor_placement", name, budget, **overrides)


def _label(task) -> str:
    grid = task.get("grid", 25)
    return describe_task(task, ("grid",), f"{grid}×{grid}")


TASK = TaskEntry(
    name="sensor_placement",
    make_problem=make_problem,
    planner_overrides=PLANNER_OVERRIDES,
    # Paper: Greedy places a sensor at the action of maximum expected reward under the
    # GP posterior.
    policies={"greedy": greedy_action},
    max_steps=lambda problem: problem.max_observations - problem.num_initial,
    label=_label,
)
