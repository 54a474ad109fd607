"""Turns sweep JSONL records into the paper's tables (markdown).

    python -m experiments.report results/table1/table1.jsonl [--out results/table1/table1.md]

Tables: scores (Table 1: mean +- standard error of the total reward per grid x budget x
planner), the tree depth of the first planning step (paper: "initial tree from 500
simulations over 100 realizations"), and the planning time per simulation. Every figure
is computed from the records; nothing is typed in.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import sys
from collections.abc import Iterable, Sequence

__all__ = ["depth_table", "full_report", "load_records", "mean_se", "score_table", "split_scope",
           "timing_table"]

PLANNER_ORDER = ("pa_pomcpow", "pomcpow", "pomcp", "greedy")
PLANNER_LABEL = {"pa_pomcpow": "PA-POMCPOW", "pomcpow": "POMCPOW", "pomcp": "POMCP",
                 "greedy": "Greedy"}


def load_records(paths: Iterable[str]) -> list[dict]:
    """All complete JSON lines of the given JSONL files."""
    records = []
    for path in paths:
        with open(path) as f:
            records.extend(json.loads(line) for line in f if line.strip())
    return records


def mean_se(values: Sequence[float]) -> tuple[float, float, int]:
    """(mean, standard error of the mean, count); SE is NaN for fewer than 2 values."""
    n = len(values)
    if n == 0:
        return math.nan, math.nan, 0
    mean = sum(values) / n
    if n < 2:
        return mean, math.nan, n
    var = sum((v - mean) ** 2 for v in values) / (n - 1)
    return mean, math.sqrt(var / n), n


def _fmt(mean: float, se: float, digits: int = 2) -> str:
    if math.isnan(mean):
        return "–"
    if math.isnan(se):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {se:.{digits}f}"


def _grid(record: dict) -> int:
    return int(record["task"].get("grid", 25))


def _planner(record: dict) -> str:
    """The planner's name, with its overrides of the experiment config if any."""
    planner = dict(record["planner"])
    name = planner.pop("name")
    if not planner:
        return name
    return f"{name} (" + ", ".join(f"{k}={v}" for k, v in sorted(planner.items())) + ")"


def _group(records, key) -> dict:
    groups = collections.defaultdict(list)
    for r in records:
        groups[key(r)].append(r)
    return groups


def _planners_present(records) -> list[str]:
    names = {_planner(r) for r in records}
    return [p for p in PLANNER_ORDER if p in names] + sorted(names - set(PLANNER_ORDER))


def score_table(records: list[dict]) -> str:
    """Table 1: total reward, mean ± SE (n), rows grid x budget, columns planners.

    Greedy does not search, so its figure is the same for every budget of a grid.
    """
    planners = _planners_present(records)
    by_point = _group(records, lambda r: (_grid(r), _planner(r), int(r["budget"])))
    grids = sorted({_grid(r) for r in records})
    budgets = sorted({int(r["budget"]) for r in records if _planner(r) != "greedy"})
    header = "| Grid | Calls | " + " | ".join(PLANNER_LABEL.get(p, p) for p in planners) + " |"
    lines = [header, "|" + "---|" * (len(planners) + 2)]
    for grid in grids:
        for budget in budgets or [None]:  # None: only Greedy, which has no budget
            cells = []
            for p in planners:
                if p == "greedy":
                    pool = [r for (g, q, _), rs in by_point.items() if g == grid and q == p
                            for r in rs]
                else:
                    pool = by_point.get((grid, p, budget), [])
                mean, se, n = mean_se([r["total_reward"] for r in pool])
                cells.append(f"{_fmt(mean, se)} (n={n})" if n else "–")
            calls = "–" if budget is None else budget
            lines.append(f"| {grid}×{grid} | {calls} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _grid_by_planner_table(records: list[dict], cell) -> str:
    """Rows grid, columns searching planners; ``cell(records of one grid and planner)``."""
    planners = [p for p in _planners_present(records) if p != "greedy"]
    grids = sorted({_grid(r) for r in records})
    lines = ["| Grid | " + " | ".join(PLANNER_LABEL.get(p, p) for p in planners) + " |",
             "|" + "---|" * (len(planners) + 1)]
    for grid in grids:
        cells = [cell([r for r in records if _grid(r) == grid and _planner(r) == p])
                 for p in planners]
        lines.append(f"| {grid}×{grid} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def depth_table(records: list[dict], budget: int = 500) -> str:
    """Mean ± SE of the first planning step's max tree depth at ``budget`` simulations."""

    def cell(pool):
        depths = [r["first_step"]["max_depth"] for r in pool if int(r["budget"]) == budget]
        mean, se, n = mean_se(depths)
        return f"{_fmt(mean, se)} (n={n})" if n else "–"

    return _grid_by_planner_table(records, cell)


def timing_table(records: list[dict]) -> str:
    """Planning time per simulation (ms), per episode, with episodes run in lockstep."""

    def cell(pool):
        time_s = sum(sum(r["planning_time_s"]) for r in pool)
        sims = sum(sum(r["simulations"]) for r in pool)
        return f"{1e3 * time_s / sims:.3f}" if sims else "–"

    return _grid_by_planner_table(records, cell)


def split_scope(records: list[dict]) -> tuple[list[dict], list[dict]]:
    """(whole-episode records, first-step-only records of ``run_first_step``)."""
    first = [r for r in records if r.get("scope") == "first_step"]
    return [r for r in records if r.get("scope") != "first_step"], first


def full_report(records: list[dict]) -> str:
    """Scores and timing from whole episodes; the depth table from first-step-only records
    where there are any, else from the whole episodes' first steps."""
    episodes, first_steps = split_scope(records)
    parts = []
    if episodes:
        parts += ["## Scores (total reward, mean ± SE)", score_table(episodes)]
    depth_pool = first_steps or episodes
    if any("first_step" in r and int(r["budget"]) == 500 for r in depth_pool):
        parts += ["", "## Max tree depth of the first planning step (500 simulations)",
                  depth_table(depth_pool)]
    if any(_planner(r) != "greedy" for r in episodes):
        parts += ["", "## Planning time per simulation (ms, per episode, lockstep batches)",
                  timing_table(episodes)]
    return "\n".join(parts).strip("\n")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("jsonl", nargs="+")
    parser.add_argument("--out", help="also write the markdown here")
    args = parser.parse_args(argv)
    text = full_report(load_records(args.jsonl))
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
