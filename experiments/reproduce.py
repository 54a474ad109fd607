"""Bit-for-bit reruns of committed records, and per-machine reference fixtures.

The selection (fixed, no choice on outcomes): for each grid and each (planner, budget) of
``results/table1/table1.jsonl``, the record with the fewest steps, the lowest seed among
equals (9 per grid), plus the grid's PA-POMCPOW record at 100 calls with the second-fewest
steps (10 per grid, 30 in all); and the 5 lowest seeds of each grid's PA-POMCPOW points of
``results/tree_depth/tree_depth.jsonl`` (15).

XLA compiles for the host CPU, so the last bits of float results differ between CPU types
and PA-POMCPOW's exact score ties can fall the other way: the committed records were made
on one machine type (sessions 1-5; its fingerprint was not recorded). A *fixture*
``tests/data/reproduce/<fingerprint>.jsonl`` holds what a named commit gives for the
selection on one machine type (:func:`pajax.sweep.provenance.machine`), so later code can
be checked bit for bit on that type too.

Usage: ``python -m experiments.reproduce [--grids 25 50 100]`` writes this machine's
fixture from the code it imports; make it only from a commit whose code is the one that
made the records (say which in the commit message), never from code under test.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pathlib

from pajax.sweep.provenance import code_state, machine

__all__ = ["DETERMINISTIC", "FIXTURES", "compared", "fixture_path", "load_fixture", "record_id", "rerun",
           "selection"]

ROOT = pathlib.Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "data" / "reproduce"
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


def selection() -> list[dict]:
    """The 45 committed records that are rerun (see the module docstring)."""
    return _table1_selection() + _depth_selection()


def record_id(rec: dict) -> str:
    scope = "depth" if rec.get("scope") == "first_step" else "table1"
    return f"{scope}-g{rec['task']['grid']}-{rec['planner']['name']}-{rec['budget']}-s{rec['seed']}"


def compared(rec: dict) -> dict:
    """The figures of a record that depend only on its seed (timings left out)."""
    out = {field: rec[field] for field in DETERMINISTIC}
    if rec.get("scope") == "first_step":
        out["first_step"] = rec["first_step"]
    return out


def _runner(path: str):
    """The record's runner by its import path; records that name the old
    ``experiments.sensor_runner`` run through ``experiments.runner``."""
    module, _, name = path.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except ModuleNotFoundError:
        return getattr(importlib.import_module("experiments.runner"), name)


def rerun(rec: dict) -> dict:
    """The record's episode run again with the code imported now: its :func:`compared` figures."""
    fresh = _runner(rec["runner"])(rec["task"], rec["planner"], rec["budget"], [rec["seed"]])[0]
    return compared(fresh)


def fixture_path(fingerprint: str | None = None) -> pathlib.Path:
    return FIXTURES / f"{fingerprint or machine()['fingerprint']}.jsonl"


def load_fixture(fingerprint: str | None = None) -> dict[str, dict] | None:
    """``{record id: figures}`` of this machine's fixture, or None if there is none."""
    path = fixture_path(fingerprint)
    if not path.exists():
        return None
    lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {line["id"]: line["figures"] for line in lines[1:]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grids", type=int, nargs="+", default=[25, 50, 100])
    args = parser.parse_args(argv)
    chosen = [rec for rec in selection() if rec["task"]["grid"] in args.grids]
    header = {"machine": machine(), "code": code_state(), "records": len(chosen)}
    lines, differ = [json.dumps(header)], []
    for rec in chosen:
        figures = rerun(rec)
        lines.append(json.dumps({"id": record_id(rec), "figures": figures}))
        if figures != compared(rec):
            differ.append(record_id(rec))
        print(record_id(rec), "same as the record" if figures == compared(rec) else "DIFFERS", flush=True)
    path = fixture_path(header["machine"]["fingerprint"])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    print(json.dumps({"fixture": str(path.relative_to(ROOT)), "records": len(chosen), "differ_from_records": differ}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
