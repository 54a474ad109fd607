"""Benchmark: planning time per simulation on the sensor task, episodes batched in lockstep.

For each grid, batch size B and planner (the experiment's configs,
``experiments/sensor_config.py``), B episodes are reset, one planning step is compiled and
warmed up, then timed: the figure is the lockstep search's wall time / (simulations x B),
i.e. milliseconds per simulation per episode, median over repeats (the planners' repeats
interleaved, since the machine's load drifts). The PA-POMCPOW / POMCPOW ratio is taken in
the same run. Targets (issue): PA-POMCPOW <= 0.15 / 0.18 / 0.25 ms at 25 / 50 / 100 with
B = 32, ratio <= 1.2; B = 1: <= 0.3 / 0.5 ms at 25 / 100.

``--profile`` adds, per grid and B, PA-POMCPOW's planning step split by part
(:func:`experiments.profiling.profile_parts`: the batched device calls, each waited for,
their number per simulation, PA-POMCPOW's scoring, and the host rest).

Usage: ``python -m experiments.bench_sensor [--quick] [--batch 1 32] [--queries 200]
[--grids 25 50 100] [--profile]``. Prints a markdown table, then one JSON object as the
last line: ``ms_per_sim`` {grid: {planner: ms, "pa_over_pomcpow": ..}} at the largest B,
``by_batch`` {"B<b>": the same per B}, the 1-minute load average.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import jax

from experiments import profiling
from experiments.sensor_config import make_planner, make_problem
from pajax.search import plan

__all__ = ["main", "ms_per_simulation"]

PLANNERS = ("pa_pomcpow", "pomcpow", "pomcp")


def _beliefs(problem, batch: int):
    keys = jax.random.split(jax.random.key(0), batch)
    return jax.jit(jax.vmap(problem.reset))(keys)[1]


def ms_per_simulation(grid: int, batch: int, queries: int, repeats: int) -> dict[str, float]:
    """Median ms per simulation per episode of one planning step at the initial beliefs,
    per planner (repeats interleaved), and ``pa_over_pomcpow``."""
    problem = make_problem(grid)
    beliefs = _beliefs(problem, batch)
    configs = {name: make_planner(name, queries) for name in PLANNERS}
    for config in configs.values():
        plan(problem, config, jax.random.split(jax.random.key(1), batch), beliefs)  # compile
    times: dict[str, list[float]] = {name: [] for name in PLANNERS}
    for r in range(repeats):
        plan_keys = jax.random.split(jax.random.key(2 + r), batch)
        for name, config in configs.items():
            start = time.perf_counter()
            plan(problem, config, plan_keys, beliefs)
            times[name].append(time.perf_counter() - start)
    row = {name: 1e3 * statistics.median(t) / (queries * batch) for name, t in times.items()}
    row["pa_over_pomcpow"] = row["pa_pomcpow"] / row["pomcpow"]
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="grid 12 only, few queries, B = 1 and 4")
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 32])
    parser.add_argument("--queries", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--grids", type=int, nargs="+", default=[25, 50, 100])
    parser.add_argument("--profile", action="store_true", help="split PA-POMCPOW's step by part")
    args = parser.parse_args(argv)
    for name in ("queries", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}: expected a positive integer, got {getattr(args, name)}")
    if any(b < 1 for b in args.batch):
        parser.error(f"--batch: expected positive integers, got {args.batch}")
    grids, queries, repeats, batches = args.grids, args.queries, args.repeats, sorted(set(args.batch))
    if args.quick:
        grids, queries, repeats, batches = [12], 20, 1, [1, 4]
    load_start = os.getloadavg()[0]
    by_batch: dict = {f"B{b}": {} for b in batches}
    profiles: dict = {}
    print("| grid | B | " + " | ".join(PLANNERS) + " | PA / POMCPOW |")
    print("|---|---|" + "---|" * (len(PLANNERS) + 1))
    for grid in grids:
        for batch in batches:
            row = ms_per_simulation(grid, batch, queries, repeats)
            by_batch[f"B{batch}"][str(grid)] = row
            cells = " | ".join(f"{row[p]:.3f}" for p in PLANNERS)
            print(f"| {grid}x{grid} | {batch} | {cells} | {row['pa_over_pomcpow']:.2f} |", flush=True)
    if args.profile:
        print("\nPA-POMCPOW, ms per simulation per episode by part (calls per simulation):")
        print("| grid | B | " + " | ".join(profiling.PARTS) + " | step / rollout / scoring calls |")
        print("|---|---|" + "---|" * (len(profiling.PARTS) + 1))
        for grid in grids:
            problem = make_problem(grid)
            for batch in batches:
                parts = profiling.profile_parts(problem, make_planner("pa_pomcpow", queries),
                                                _beliefs(problem, batch), queries)
                profiles[f"{grid}_B{batch}"] = parts
                cells = " | ".join(f"{parts[k]:.3f}" for k in profiling.PARTS)
                calls = " / ".join(f"{parts[f'calls_{k}']:.2f}" for k in ("step", "rollout", "scoring"))
                print(f"| {grid}x{grid} | {batch} | {cells} | {calls} |", flush=True)
    print(json.dumps({"ms_per_sim": by_batch[f"B{batches[-1]}"], "by_batch": by_batch, "batch": batches[-1],
                      "batches": batches, "queries": queries, "repeats": repeats,
                      "profile_pa_pomcpow_ms": profiles or None,
                      "load_avg_1min_start": load_start, "load_avg_1min": os.getloadavg()[0]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
