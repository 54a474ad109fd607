"""Determinism, exact: the same code, machine and seed give the same record, bit for bit.

Together with the golden tiny trees (tests/test_golden_trees.py) these are the only
bit-level guards of search results; agreement with the committed results is statistical
(the regression panel, :mod:`experiments.regress`). Every planner on both tasks (small
sizes, a few steps): twice in one process, and once more in a fresh process. That an
episode alone equals the same episode inside a batch is tested in tests/test_search.py.

Run as a script (``python tests/test_determinism.py [TASK]``), this file prints the records
of every case (of TASK's cases only, if given) as JSON: the second process of the test, one
per task so that no single test waits for all six cases.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys

import pytest

from pajax.episodes import run_episodes
from pajax.experiment.registry import build
from pajax.experiment.runner import make_record

TASKS = {
    "sensor": {"name": "sensor_placement", "grid": 8},
    "wildfire": {"name": "wildfire", "height": 12, "width": 12, "zone_size": 3, "fire_size": 2,
                 "counter_init": 5},
}
PLANNERS = ("pa_pomcpow", "pomcpow", "pomcp")
CASES = [(t, p) for t in TASKS for p in PLANNERS]
SEEDS = [3, 4]
BUDGET, STEPS = 20, 3
_TIMING = ("planning_time_s",)


def _records(task: str, planner: str) -> list[dict]:
    _, problem, config = build(TASKS[task], {"name": planner}, BUDGET)
    episodes = run_episodes(problem, config, SEEDS, STEPS)
    return [{k: v for k, v in make_record(e).items() if k not in _TIMING} for e in episodes]


def _all_records(only: str | None = None) -> dict[str, list[dict]]:
    return {f"{t}/{p}": _records(t, p) for t, p in CASES if only in (None, t)}


@functools.cache
def _first_run(task: str, planner: str) -> list[dict]:
    return _records(task, planner)


@functools.cache
def _other_process(task: str) -> dict[str, list[dict]]:
    """The records of ``task``'s cases, made by a fresh Python process (run once per task).

    This process makes its own records of those cases first: their compiled programs are
    then in the session's persistent compilation cache, which the fresh process reads
    instead of compiling them again (the cache holds compiled code, never a result). So this
    test checks that running the same programs gives the same records; that compiling
    them afresh gives the same programs is what the golden trees check, against bits
    committed from another process."""
    for planner in PLANNERS:
        _first_run(task, planner)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.path.dirname(os.path.dirname(__file__)), *sys.path])}
    out = subprocess.run([sys.executable, __file__, task], capture_output=True, text=True, check=True, timeout=600,
                         env=env).stdout
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.parametrize("task, planner", CASES)
def test_same_seed_same_record_twice_in_one_process(task, planner):
    first = _first_run(task, planner)
    assert _records(task, planner) == first
    assert first[0] != first[1]  # the two seeds really differ


@pytest.mark.parametrize("task, planner", CASES)
def test_same_seed_same_record_in_another_process(task, planner):
    other = _other_process(task)
    assert sorted(other) == [f"{task}/{p}" for p in sorted(PLANNERS)]
    assert other[f"{task}/{planner}"] == _first_run(task, planner)


if __name__ == "__main__":
    print(json.dumps(_all_records(*sys.argv[1:2])))
