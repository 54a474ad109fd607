"""Bit for bit: committed Table-1 and tree-depth records rerun with today's code.

A refactor keeps results. These slow tests rerun a fixed selection of the committed
records through the sweep runner and compare every figure that depends only on the seed
(actions, rewards, steps, simulations, node counts, depths, PA scorings); timings are
left out. Selection rule (fixed, no choice on outcomes): for each grid and each
(planner, budget) of ``results/table1/table1.jsonl``, the record with the fewest steps,
the lowest seed among equals (9 per grid), plus the grid's PA-POMCPOW record at 100 calls
with the second-fewest steps (10 per grid, 30 in all); and the 5 lowest seeds of each
grid's PA-POMCPOW points of ``results/tree_depth/tree_depth.jsonl`` (15).

Select one grid with ``-k g25`` etc.
"""

from __future__ import annotations

import importlib
import json
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DETERMINISTIC = ("total_reward", "discounted_return", "steps", "actions", "simulations",
                 "nodes", "max_depth", "mean_depth", "scored_nodes")


def _records(path: str) -> list[dict]:
    with open(ROOT / path) as f:
        return [json.loads(line) for line in f if line.strip()]


def _table1_selection() -> list[dict]:
    groups: dict = {}
    for rec in _records("results/table1/table1.jsonl"):
        key = (rec["task"]["grid"], rec["planner"]["name"], rec["budget"])
        groups.setdefault(key, []).append(rec)
    chosen = []
    for key in sorted(groups):
        ranked = sorted(groups[key], key=lambda r: (r["steps"], r["seed"]))
        chosen.append(ranked[0])
        if key[1:] == ("pa_pomcpow", 100):
            chosen.append(ranked[1])
    return chosen


def _depth_selection() -> list[dict]:
    groups: dict = {}
    for rec in _records("results/tree_depth/tree_depth.jsonl"):
        if rec["planner"]["name"] == "pa_pomcpow":
            groups.setdefault(rec["task"]["grid"], []).append(rec)
    return [r for g in sorted(groups) for r in sorted(groups[g], key=lambda r: r["seed"])[:5]]


def _id(rec: dict) -> str:
    scope = "depth" if rec.get("scope") == "first_step" else "table1"
    return f"{scope}-g{rec['task']['grid']}-{rec['planner']['name']}-{rec['budget']}-s{rec['seed']}"


def _runner(path: str):
    """The record's runner, by its import path; the runner of every task since the records
    were made is ``experiments.runner`` (the records name ``experiments.sensor_runner``)."""
    module, _, name = path.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except ModuleNotFoundError:
        return getattr(importlib.import_module("experiments.runner"), name)


SELECTION = _table1_selection() + _depth_selection()


def test_selection_covers_every_grid_planner_and_budget():
    table1 = [r for r in SELECTION if r.get("scope") != "first_step"]
    assert len(table1) == 30 and len(SELECTION) == 45
    combos = {(r["task"]["grid"], r["planner"]["name"], r["budget"]) for r in table1}
    assert len(combos) == 27


@pytest.mark.slow
@pytest.mark.parametrize("record", SELECTION, ids=_id)
def test_committed_record_reproduces(record):
    run = _runner(record["runner"])
    fresh = run(record["task"], record["planner"], record["budget"], [record["seed"]])[0]
    for field in DETERMINISTIC:
        assert fresh[field] == record[field], field
    if record.get("scope") == "first_step":
        assert fresh["first_step"] == record["first_step"]
