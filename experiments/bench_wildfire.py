"""Benchmark: planning time per simulation on the wildfire task, episodes in lockstep.

For each planner (the experiment's configs, ``pajax.experiment.wildfire_config.make_planner``)
and batch size B, B episodes of the default 40 x 40 task are reset, one planning step is
compiled and warmed up, then timed: the figure is the lockstep search's wall time /
(simulations x B), i.e. milliseconds per simulation per episode, median over repeats
(the planners' repeats interleaved). The PA-POMCPOW / POMCPOW ratio is taken in the same
run. Targets (issue): PA-POMCPOW
<= 0.5 ms at B = 32 and <= 1.3 x POMCPOW.

``--profile`` adds, per planner at the largest B, the same planning step split by part:
the batched device calls (root sampling, the generative step, the rollout, PA-POMCPOW's
scoring; each timed to completion) and the rest (the host: trees, row stores, gathers).

Usage: ``python -m experiments.bench_wildfire [--quick] [--queries 100] [--batch 1 32]
[--repeats 3] [--profile]``. Prints a markdown table, then one JSON object as the last
line (figures in ms per simulation per episode, the 1-minute load average beside them).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import jax

from experiments import profiling
from pajax.experiment.wildfire_config import BUDGETS, make_planner, make_problem
from pajax.search import plan

__all__ = ["PLANNERS", "main", "ms_per_simulation", "profile_parts"]

PLANNERS = ("pa_pomcpow", "pomcpow", "pomcp")


def _setup(problem, batch: int):
    keys = jax.random.split(jax.random.key(0), batch)
    _, beliefs = jax.jit(jax.vmap(problem.reset))(keys)
    return beliefs


def ms_per_simulation(problem, planners, batch: int, queries: int, repeats: int) -> dict[str, float]:
    """Median ms per simulation per episode of one planning step at the initial beliefs,
    per planner; the planners' repeats are interleaved (the machine's load drifts)."""
    beliefs = _setup(problem, batch)
    configs = {name: make_planner(name, queries) for name in planners}
    for config in configs.values():
        plan(problem, config, jax.random.split(jax.random.key(1), batch), beliefs)  # compile
    times: dict[str, list[float]] = {name: [] for name in planners}
    for r in range(repeats):
        plan_keys = jax.random.split(jax.random.key(2 + r), batch)
        for name, config in configs.items():
            start = time.perf_counter()
            plan(problem, config, plan_keys, beliefs)
            times[name].append(time.perf_counter() - start)
    return {name: 1e3 * statistics.median(t) / (queries * batch) for name, t in times.items()}


def profile_parts(problem, planner: str, batch: int, queries: int) -> dict[str, float]:
    """One warm planning step split by part, ms per simulation per episode
    (:func:`experiments.profiling.profile_parts`: ``sample``, ``step``, ``rollout``,
    ``scoring``, ``host``, ``total``)."""
    return profiling.profile_parts(problem, make_planner(planner, queries), _setup(problem, batch), queries)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a 12 x 12 task, few queries, B = 1 and 2")
    parser.add_argument("--queries", type=int, default=BUDGETS[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 32])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--profile", action="store_true", help="split one step by part at the largest B")
    args = parser.parse_args(argv)
    for name in ("queries", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}: expected a positive integer, got {getattr(args, name)}")
    if any(b < 1 for b in args.batch):
        parser.error(f"--batch: expected positive integers, got {args.batch}")
    task: dict = {}
    queries, repeats, batches = args.queries, args.repeats, sorted(set(args.batch))
    if args.quick:
        task = {"height": 12, "width": 12, "zone_size": 2, "fire_size": 2, "counter_init": 15,
                "noise_range": 6.0}
        queries, repeats, batches = 10, 1, [1, 2]
    problem = make_problem(**task)
    figures: dict = {}
    load_start = os.getloadavg()[0]
    print(f"| planner | {' | '.join(f'B = {b}' for b in batches)} |")
    print("|---|" + "---|" * len(batches))
    for batch in batches:
        for name, ms in ms_per_simulation(problem, PLANNERS, batch, queries, repeats).items():
            figures[f"{name}_B{batch}_ms"] = ms
    for name in PLANNERS:
        cells = " | ".join(f"{figures[f'{name}_B{b}_ms']:.3f}" for b in batches)
        print(f"| {name} | {cells} |", flush=True)
    for batch in batches:
        figures[f"ratio_pa_pomcpow_B{batch}"] = figures[f"pa_pomcpow_B{batch}_ms"] / figures[f"pomcpow_B{batch}_ms"]
    big = batches[-1]
    figures["ratio_pa_pomcpow"] = figures[f"ratio_pa_pomcpow_B{big}"]
    if args.profile:
        print(f"\nms per simulation per episode by part (B = {big}):")
        print("| planner | sample | step | rollout | scoring | host | total |")
        print("|---|---|---|---|---|---|---|")
        for name in PLANNERS:
            parts = profile_parts(problem, name, big, queries)
            figures[f"profile_{name}_B{big}_ms"] = {k: parts[k] for k in profiling.PARTS}
            cells = " | ".join(f"{parts[k]:.3f}" for k in ("sample", "step", "rollout", "scoring", "host", "total"))
            print(f"| {name} | {cells} |", flush=True)
    figures.update(queries=queries, repeats=repeats, batches=batches, task=task or "default 40x40",
                   load_avg_1min_start=load_start, load_avg_1min=os.getloadavg()[0])
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
