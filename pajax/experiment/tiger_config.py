"""THE config of the Tiger experiments (the regression panel's small discrete point).

Tiger (:class:`pajax.problems.Tiger`, Kaelbling, Littman & Cassandra 1998) is not a task of
the paper; it is here so that sweeps, and the regression panel (:mod:`experiments.regress`),
can run the three planners on a problem whose optimal behaviour is known (listen until the
belief is confident, then open the other door). The problem's settings are the dataclass
defaults (the classic values: listening accuracy 0.85, rewards -1 / -100 / +10,
gamma = 0.95). The committed sweep (``experiments/specs/tiger.json``) sets
``rollout_listen``: rollouts that always listen (a domain heuristic), with which 100
simulator calls plan well (mean total reward about 0 over 20 steps on development seeds
10,000-10,031, against -210 to -270 with uniformly random rollouts even at 500 calls).
"""

from __future__ import annotations

from typing import Any

from pajax.experiment.registry import TaskEntry, describe_task
from pajax.problems import Tiger

__all__ = ["MAX_DEPTH", "MAX_STEPS", "PLANNER_OVERRIDES", "TASK", "make_problem"]

# Tiger never terminates. Chosen because 20 steps hold several listen-then-open cycles
# (an optimal policy opens a door every 3-4 steps), so an episode's total reward
# separates good from bad planning, and an episode stays cheap.
MAX_STEPS = 20

# Chosen because 0.95^20 = 0.36 of a return's weight lies beyond depth 20 of a rollout:
# deep enough to value a listen-then-open plan, and 4.5x cheaper than the eps = 0.01 depth
# of 90 (ceil(log 0.01 / log 0.95)).
MAX_DEPTH = 20

PLANNER_OVERRIDES: dict[str, dict[str, Any]] = {
    "pa_pomcpow": {
        "max_depth": MAX_DEPTH,
        # Chosen because Tiger's two score terms (expected reward, exact information gain)
        # are on different scales: 0 weighs the reward only, 2 mostly the information.
        "lambdas": (0.0, 0.5, 1.0, 2.0),
    },
    "pomcpow": {"max_depth": MAX_DEPTH},
    "pomcp": {"max_depth": MAX_DEPTH},
}


def make_problem(**overrides: Any) -> Tiger:
    """Tiger with its dataclass defaults, then ``overrides`` (fields of :class:`Tiger`)."""
    unknown = set(overrides) - set(Tiger.__dataclass_fields__)
    if unknown:
        raise ValueError(f"task: unknown setting(s) {sorted(unknown)}")
    return Tiger(**overrides)


TASK = TaskEntry(
    name="tiger",
    make_problem=make_problem,
    planner_overrides=PLANNER_OVERRIDES,
    policies={},
    max_steps=lambda problem: MAX_STEPS,
    label=lambda task: describe_task(task, (), "Tiger"),
)
