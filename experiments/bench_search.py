"""Microseconds per simulation per episode of POMCP, POMCPOW and PA-POMCPOW.

Problems: Tiger, light-dark, and Tiger with 10,000 extra useless actions (where pomdp_py's
POMCP needs ~9 ms per simulation on this machine). For B in {1, 32}: one planning step of
``tree_queries`` simulations for B episodes in lockstep, timed after a warm-up call (which
compiles), median of ``repeats`` calls; the figure is ``wall / (tree_queries * B)``.

Prints a markdown table, then as the LAST line one JSON object
``{"us_per_sim": {problem: {planner: {"B1": .., "B32": ..}}}, ...}``.

    python experiments/bench_search.py [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time

import jax
import jax.numpy as jnp

from pajax.problems import LightDark, Tiger
from pajax.search import PAPOMCPOWConfig, POMCPConfig, POMCPOWConfig, plan

__all__ = ["Config", "main"]


@dataclasses.dataclass(frozen=True)
class Config:
    """Benchmark settings."""

    tree_queries: int = 200
    repeats: int = 3
    batch_sizes: tuple[int, ...] = (1, 32)


def _problems():
    return {"tiger": Tiger(), "light_dark": LightDark(), "tiger_10k": Tiger(num_extra_actions=10000)}


def _planners(tree_queries: int):
    return {
        "pomcp": POMCPConfig(tree_queries=tree_queries),
        "pomcpow": POMCPOWConfig(tree_queries=tree_queries),
        "pa_pomcpow": PAPOMCPOWConfig(tree_queries=tree_queries, lambdas=(0.0, 0.5, 1.0, 2.0)),
    }


def _beliefs(problem, batch: int):
    keys = jax.random.split(jax.random.key(0), batch)
    return jax.vmap(problem.reset)(keys)[1]


def time_plan(problem, config, batch: int, repeats: int) -> float:
    """Median seconds of one planning step for ``batch`` episodes (after a warm-up)."""
    beliefs = _beliefs(problem, batch)
    keys = jax.random.split(jax.random.key(1), batch)
    actions, _ = plan(problem, config, keys, beliefs)
    jax.block_until_ready(jnp.asarray(actions))
    times = []
    for rep in range(repeats):
        keys = jax.random.split(jax.random.key(2 + rep), batch)
        start = time.perf_counter()
        actions, _ = plan(problem, config, keys, beliefs)
        jax.block_until_ready(jnp.asarray(actions))
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main(cfg: Config) -> dict:
    results: dict = {}
    for pname, problem in _problems().items():
        results[pname] = {}
        for name, config in _planners(cfg.tree_queries).items():
            results[pname][name] = {}
            for batch in cfg.batch_sizes:
                seconds = time_plan(problem, config, batch, cfg.repeats)
                results[pname][name][f"B{batch}"] = round(seconds / (cfg.tree_queries * batch) * 1e6, 2)
                print(f"{pname} {name} B={batch}: {seconds:.3f} s per plan", file=sys.stderr, flush=True)
    header = "| problem | planner | " + " | ".join(f"B={b} us/sim/episode" for b in cfg.batch_sizes) + " |"
    print(header)
    print("|" + "---|" * (2 + len(cfg.batch_sizes)))
    for pname, by_planner in results.items():
        for name, by_batch in by_planner.items():
            print(f"| {pname} | {name} | " + " | ".join(str(by_batch[f'B{b}']) for b in cfg.batch_sizes) + " |")
    summary = {"us_per_sim": results, "tree_queries": cfg.tree_queries, "repeats": cfg.repeats}
    print(json.dumps(summary))
    return summary


def _parse() -> Config:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: few simulations, B in {1, 4}")
    parser.add_argument("--tree-queries", type=int, default=Config.tree_queries)
    parser.add_argument("--repeats", type=int, default=Config.repeats)
    args = parser.parse_args()
    if args.quick:
        return Config(tree_queries=10, repeats=1, batch_sizes=(1, 4))
    return Config(tree_queries=args.tree_queries, repeats=args.repeats)


if __name__ == "__main__":
    main(_parse())
