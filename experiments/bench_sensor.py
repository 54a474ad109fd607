"""Benchmark: planning time per simulation on the sensor task, episodes batched in lockstep.

For each grid and planner (the experiment's configs, ``experiments/sensor_config.py``),
B episodes are reset, one planning step is compiled and warmed up, then timed: the figure
is the lockstep search's wall time / (simulations x B), i.e. milliseconds per simulation
per episode, median over repeats. The PA-POMCPOW / POMCPOW ratio is taken in the same
run. Targets (issue): PA-POMCPOW <= 0.3 ms at 100x100 and <= 0.1 ms at 25x25 with B = 32,
ratio <= 1.3. ``--presets paper recommended`` times each planner under each protocol in
turn (interleaved, so the ratios come from one run; ``ms_per_sim`` holds the first
preset's figures, ``by_preset`` all of them).

Usage: ``python -m experiments.bench_sensor [--quick] [--batch 32] [--queries 200]
[--presets paper ...]``. Prints a markdown table, then one JSON object as the last line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import jax

from experiments.sensor_config import make_planner, make_problem
from pajax.search import plan

__all__ = ["main", "ms_per_simulation"]

PLANNERS = ("pa_pomcpow", "pomcpow", "pomcp")


def ms_per_simulation(grid: int, planner: str, batch: int, queries: int, repeats: int,
                      preset: str = "paper") -> float:
    """Median ms per simulation per episode of one planning step at the initial beliefs."""
    problem = make_problem(grid, preset=preset)
    config = make_planner(planner, queries, preset=preset)
    keys = jax.random.split(jax.random.key(0), batch)
    _, beliefs = jax.jit(jax.vmap(problem.reset))(keys)
    plan(problem, config, jax.random.split(jax.random.key(1), batch), beliefs)  # compile
    times = []
    for r in range(repeats):
        plan_keys = jax.random.split(jax.random.key(2 + r), batch)
        start = time.perf_counter()
        plan(problem, config, plan_keys, beliefs)
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times) / (queries * batch)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="grid 25 only, few queries")
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--queries", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--grids", type=int, nargs="+", default=[25, 50, 100])
    parser.add_argument("--presets", nargs="+", default=["paper"], help="protocols (sensor_config.PRESETS)")
    args = parser.parse_args(argv)
    grids, queries, repeats, batch = args.grids, args.queries, args.repeats, args.batch
    if args.quick:
        grids, queries, repeats, batch = [12], 20, 1, 4
    by_preset: dict[str, dict] = {preset: {} for preset in args.presets}
    print("| grid | preset | B | " + " | ".join(PLANNERS) + " | PA / POMCPOW |")
    print("|---|---|---|" + "---|" * (len(PLANNERS) + 1))
    for grid in grids:
        times = {(p, preset): ms_per_simulation(grid, p, batch, queries, repeats, preset)
                 for p in PLANNERS for preset in args.presets}
        for preset in args.presets:
            row = {p: times[p, preset] for p in PLANNERS}
            row["pa_over_pomcpow"] = row["pa_pomcpow"] / row["pomcpow"]
            by_preset[preset][str(grid)] = row
            cells = " | ".join(f"{row[p]:.3f}" for p in PLANNERS)
            print(f"| {grid}x{grid} | {preset} | {batch} | {cells} | {row['pa_over_pomcpow']:.2f} |", flush=True)
    print(json.dumps({"ms_per_sim": by_preset[args.presets[0]], "by_preset": by_preset, "batch": batch,
                      "queries": queries, "repeats": repeats}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
