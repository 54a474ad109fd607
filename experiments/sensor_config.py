"""THE config of the sensor-placement experiments: every parameter the paper leaves open.

Each value names its source: the paper (section), the authors' code (sisl/PA-POMCPOW.jl
at commit 67c56f1, as read in ``shared/reference/tasks.md``), the reference solvers
(POMCPOW.jl / BasicPOMCP, ``shared/reference/algorithms.md``), or "chosen because ...".
The README lists the same table. Experiments build their problems and planners only
through :func:`make_problem` and :func:`make_planner`, so a sweep's JSONL records the
exact overrides of these defaults.
"""

from __future__ import annotations

import math
from typing import Any

from pajax.search import PAPOMCPOWConfig, POMCPConfig, POMCPOWConfig
from pajax.tasks.sensor_placement import SensorPlacement

__all__ = [
    "GRIDS",
    "PLANNERS",
    "PLANNER_DEFAULTS",
    "TASK_DEFAULTS",
    "length_scale_for",
    "make_planner",
    "make_problem",
]

# Grid sides of Table 1. The paper's text says 25x25 (1,250 actions) while the table says
# 20x20; we run 25 (the text, and the action count it states) and support 20.
GRIDS = (25, 50, 100)

TASK_DEFAULTS: dict[str, Any] = {
    # Paper, "Sensor Placement": GP prior with zero mean and a linear-exponential kernel;
    # we read "linear-exponential" as exp(-r/l) (tasks.md section 2b; the authors' code in
    # fact computed exp(-r^2/l), available as kernel="authors").
    "kernel": "exponential",
    # Chosen because the paper gives no length scale and the authors' configs are lost:
    # l = 0.1 x grid side (2.5 / 5 / 10 cells), close to the authors' grid-50 setting
    # (log l = 4 under exp(-r^2/l): a correlation length of ~5 cells), scaled with the grid
    # so every grid has the same number of "bumps" per side.
    "length_scale_fraction": 0.1,
    "variance": 1.0,  # authors' code: LEIso(l, 0.0), log sigma = 0 -> sigma^2 = 1
    "noise_std": math.exp(-3.0),  # authors' code: GP logNoise = -3
    "num_initial": 2,  # authors' run_gp_experiment.jl: n_initial = 2 (observed, not placed)
    "horizon": 10,  # authors' code: timesteps T = 10 placements
    "max_observations": 50,  # authors' code: terminal at 50 observations (initial included)
    "delta": 2,  # authors' solve scripts use 2 or 3 (the config csv is lost); chosen: 2
    "gamma": 0.9,  # authors' GaussianPOMDP discount
    "place_cost": 1.0,  # paper: reward = value of information at the cell minus one
    "obs_resolution": 0.1,  # authors' code: observations rounded to 0.1 ...
    "obs_clip": 3.0,  # ... and clamped to [-3, 3]
    "path_capacity": 25,  # = the planners' max_depth below: one simulation's longest path
    # Chosen because scoring a node costs O(N C K) in the node-belief capacity K (0.39 ms
    # per belief at K = 12 vs 1.1 ms at K = 25, N = 10,000, vmapped over 16) and the paper's
    # PA-POMCPOW trees are ~8 deep; a node deeper than 12 would be scored with its depth-12
    # ancestor's belief (the records' max_depth shows whether that ever happened).
    "node_capacity": 12,
    "score_form": "paper",  # paper eq. 1 GP forms; "authors" = their mu - gamma sigma variant
}

# Planner settings. Budgets (tree queries = simulator calls per step) come from Table 1.
MAX_DEPTH = 25  # authors' run_gp_experiment.jl: max_depth = 25 for every solver
PLANNER_DEFAULTS: dict[str, dict[str, Any]] = {
    "pa_pomcpow": {
        "max_depth": MAX_DEPTH,
        "c": 1.0,  # POMCPOW.jl / authors: MaxUCB(1.0)
        "k_action": 10.0,  # POMCPOW.jl / authors' defaults
        "alpha_action": 0.5,
        "k_observation": 10.0,  # POMCPOW.jl default (the authors' solve script used 5)
        "alpha_observation": 0.5,
        "eps": 0.01,  # POMCPOW.jl default (depth min(25, ceil(log 0.01 / log 0.9) = 44))
        # Paper, "Sensor Placement": "linearly spaced values between 0 and 2 with a step
        # size of 0.1 for a total of 20": 0.0, 0.1, ..., 1.9 (20 values; 0:0.1:2 has 21).
        "lambdas": tuple(round(0.1 * i, 1) for i in range(20)),
        "method": "subset",  # paper: the subset method for the sensor task
        "next": "best",  # paper Algorithm 1 ("next" = highest remaining); authors: uniform
        "normalize": True,  # paper: normalising both terms to [-1, 1] improves search
        # Chosen because GP score terms tie exactly by thousands (cells at prior variance,
        # observe actions of equal reward); the authors' Julia argmax ("index") then picks
        # cells in raster order from the grid's corner. See PAPOMCPOWConfig.tie_break.
        "tie_break": "random",
    },
    "pomcpow": {
        "max_depth": MAX_DEPTH,
        "c": 1.0,
        "k_action": 10.0,
        "alpha_action": 0.5,
        "k_observation": 10.0,
        "alpha_observation": 0.5,
        "eps": 0.01,
    },
    "pomcp": {
        "max_depth": MAX_DEPTH,  # authors: POMCPSolver(tree_queries, max_depth)
        "c": 1.0,  # BasicPOMCP default
    },
    "greedy": {},  # paper: the action of maximum expected reward under the GP posterior
}
PLANNERS = tuple(PLANNER_DEFAULTS)
_PLANNER_CLASSES = {"pa_pomcpow": PAPOMCPOWConfig, "pomcpow": POMCPOWConfig, "pomcp": POMCPConfig}

# Leaf estimate: a random rollout (uniformly random valid action) to the depth limit, the
# default of both reference solvers and of the authors' scripts.


def length_scale_for(grid: int, fraction: float) -> float:
    """Kernel length scale in cells for a grid side."""
    return float(fraction) * int(grid)


def make_problem(grid: int = 25, **overrides: Any) -> SensorPlacement:
    """The sensor task on a ``grid x grid`` field; ``overrides`` replace TASK_DEFAULTS."""
    settings = dict(TASK_DEFAULTS)
    unknown = set(overrides) - set(settings) - {"length_scale", "name"}
    if unknown:
        raise ValueError(f"task: unknown setting(s) {sorted(unknown)}")
    settings.update({k: v for k, v in overrides.items() if k != "name"})
    fraction = settings.pop("length_scale_fraction")
    settings.setdefault("length_scale", length_scale_for(grid, fraction))
    return SensorPlacement(height=int(grid), width=int(grid), **settings)


def make_planner(name: str, budget: int, **overrides: Any):
    """The planner config ``name`` with ``budget`` tree queries (None for "greedy")."""
    if name not in PLANNER_DEFAULTS:
        raise ValueError(f"planner: unknown planner {name!r}; expected one of {PLANNERS}")
    if name == "greedy":
        return None
    settings = dict(PLANNER_DEFAULTS[name])
    settings.update(overrides)
    if "lambdas" in settings:
        settings["lambdas"] = tuple(settings["lambdas"])
    return _PLANNER_CLASSES[name](tree_queries=int(budget), **settings)
