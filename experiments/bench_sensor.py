"""Benchmark: planning time per simulation on the sensor task, episodes batched in lockstep.

For each grid, batch size B and planner (the experiment's configs,
``pajax/experiment/sensor_config.py``), B episodes are reset, one planning step is compiled and
warmed up, then timed: the figure is the lockstep search's wall time / (simulations x B),
i.e. milliseconds per simulation per episode, median over repeats (the planners' repeats
interleaved, since the machine's load drifts). The PA-POMCPOW / POMCPOW ratio is taken in
the same run. Targets (issue): PA-POMCPOW <= 0.15 / 0.18 / 0.25 ms at 25 / 50 / 100 with
B = 32, ratio <= 1.2; B = 1: <= 0.3 / 0.5 ms at 25 / 100. ``--presets paper recommended`` times each planner under
each protocol (``sensor_config.PRESETS``) in turn, interleaved, so the ratios come from one
run.

``--tree-parallel 1 4 8`` also times B = 1 with ``tree_parallel=W`` for each W > 1 (W
simulations of a tree per round, :mod:`pajax.search.driver`), interleaved with the rest:
``by_batch["B1"][grid]`` gains ``"<planner>_W<w>"`` entries and ``pa_over_pomcpow_W<w>``.

``--profile`` adds, per grid and B, PA-POMCPOW's planning step split by part
(:func:`experiments.profiling.profile_parts`: the batched device calls, each waited for,
their number per simulation, PA-POMCPOW's scoring, and the host rest).

Usage: ``python -m experiments.bench_sensor [--quick] [--batch 1 32] [--queries 200]
[--grids 25 50 100] [--presets paper ...] [--tree-parallel 1 4 8] [--profile]``. Prints a markdown table, then one
JSON object as the last line: ``ms_per_sim`` {grid: {planner: ms, "pa_over_pomcpow": ..}}
at the largest B and the first preset, ``by_batch`` {"B<b>": the same per B} (first preset),
``by_preset`` {preset: {"B<b>": ...}}, the 1-minute load average.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import jax

from experiments import profiling
from pajax.experiment.sensor_config import PRESETS, make_planner, make_problem
from pajax.search import plan

__all__ = ["main", "ms_per_simulation"]

PLANNERS = ("pa_pomcpow", "pomcpow", "pomcp")


def _beliefs(problem, batch: int):
    keys = jax.random.split(jax.random.key(0), batch)
    return jax.jit(jax.vmap(problem.reset))(keys)[1]


def _suffix(workers: int) -> str:
    return "" if workers == 1 else f"_W{workers}"


def ms_per_simulation(grid: int, batch: int, queries: int, repeats: int, presets: tuple[str, ...] = ("paper",),
                      tree_parallel: tuple[int, ...] = (1,)) -> dict[str, dict[str, float]]:
    """Median ms per simulation per episode of one planning step at the initial beliefs,
    per preset and planner (all repeats interleaved), with ``pa_over_pomcpow``; each
    ``tree_parallel`` W > 1 adds ``<planner>_W<w>`` and ``pa_over_pomcpow_W<w>``."""
    runs = {}
    for preset in presets:
        problem = make_problem(grid, preset=preset)
        beliefs = _beliefs(problem, batch)
        for name in PLANNERS:
            for workers in tree_parallel:
                config = make_planner(name, queries, preset=preset, tree_parallel=workers)
                plan(problem, config, jax.random.split(jax.random.key(1), batch), beliefs)  # compile
                runs[preset, name + _suffix(workers)] = (problem, config, beliefs)
    times: dict = {run: [] for run in runs}
    for r in range(repeats):
        plan_keys = jax.random.split(jax.random.key(2 + r), batch)
        for run, (problem, config, beliefs) in runs.items():
            start = time.perf_counter()
            plan(problem, config, plan_keys, beliefs)
            times[run].append(time.perf_counter() - start)
    rows: dict[str, dict[str, float]] = {preset: {} for preset in presets}
    for (preset, name), t in times.items():
        rows[preset][name] = 1e3 * statistics.median(t) / (queries * batch)
    for row in rows.values():
        for workers in tree_parallel:
            end = _suffix(workers)
            row["pa_over_pomcpow" + end] = row["pa_pomcpow" + end] / row["pomcpow" + end]
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="grid 12 only, few queries, B = 1 and 4")
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 32])
    parser.add_argument("--queries", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--grids", type=int, nargs="+", default=[25, 50, 100])
    parser.add_argument("--presets", nargs="+", default=["paper"], help="protocols (sensor_config.PRESETS)")
    parser.add_argument("--tree-parallel", type=int, nargs="+", default=[1], metavar="W",
                        help="also time B = 1 with tree_parallel=W for each W > 1 (e.g. 1 4 8)")
    parser.add_argument("--profile", action="store_true", help="split PA-POMCPOW's step by part")
    args = parser.parse_args(argv)
    for name in ("queries", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}: expected a positive integer, got {getattr(args, name)}")
    for name in ("batch", "tree_parallel"):
        if any(b < 1 for b in getattr(args, name)):
            parser.error(f"--{name.replace('_', '-')}: expected positive integers, got {getattr(args, name)}")
    workers = tuple(dict.fromkeys([1, *args.tree_parallel]))
    unknown = sorted(set(args.presets) - set(PRESETS))
    if unknown:
        parser.error(f"--presets: expected names from {sorted(PRESETS)}, got {unknown}")
    grids, queries, repeats, batches = args.grids, args.queries, args.repeats, sorted(set(args.batch))
    if args.quick:
        grids, queries, repeats, batches = [12], 20, 1, [1, 4]
    load_start = os.getloadavg()[0]
    presets = tuple(dict.fromkeys(args.presets))
    by_preset: dict = {preset: {f"B{b}": {} for b in batches} for preset in presets}
    profiles: dict = {}
    print("| grid | preset | B | " + " | ".join(PLANNERS) + " | PA / POMCPOW |")
    print("|---|---|---|" + "---|" * (len(PLANNERS) + 1))
    for grid in grids:
        for batch in batches:
            timed = workers if batch == 1 else (1,)
            for preset, row in ms_per_simulation(grid, batch, queries, repeats, presets, timed).items():
                by_preset[preset][f"B{batch}"][str(grid)] = row
                for end in map(_suffix, timed):
                    cells = " | ".join(f"{row[p + end]:.3f}" for p in PLANNERS)
                    label = f"{batch}{end.replace('_W', ' W=')}"
                    print(f"| {grid}x{grid} | {preset} | {label} | {cells} | {row['pa_over_pomcpow' + end]:.2f} |",
                          flush=True)
    by_batch = by_preset[presets[0]]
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
    print(json.dumps({"ms_per_sim": by_batch[f"B{batches[-1]}"], "by_batch": by_batch, "by_preset": by_preset,
                      "batch": batches[-1],
                      "batches": batches, "queries": queries, "repeats": repeats,
                      "profile_pa_pomcpow_ms": profiles or None,
                      "load_avg_1min_start": load_start, "load_avg_1min": os.getloadavg()[0]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
