"""Microseconds per simulation per episode of POMCP, POMCPOW and PA-POMCPOW.

Problems: Tiger, light-dark, and Tiger with 10,000 extra useless actions (where pomdp_py's
POMCP needs ~9 ms per simulation on this machine). For B in {1, 32}: one planning step of
``tree_queries`` simulations for B episodes in lockstep, timed after a warm-up call (which
compiles), median of ``repeats`` calls; the figure is ``wall / (tree_queries * B)``.

Side by side (B = 1, POMCP only): pomdp_py's Cython POMCP on the same Tiger problems
(listen accuracy 0.85, rewards 10 / -100 / -1, discount 0.95, depth 20, c = 1, a uniformly
random rollout, 1,000 root particles), when ``pomdp-py`` is installed (the ``bench``
extra: ``pip install -e '.[bench]'``); without it the comparison is skipped with a message.
pomdp_py draws from Python's ``random`` module, seeded here.

Tree-parallel search (``--tree-parallel 1 4 8``): each W > 1 also times B = 1 with
``tree_parallel=W`` (W simulations of the tree per round, see :mod:`pajax.search.driver`),
in ``"tree_parallel_us_per_sim": {"W4": {problem: {planner: us}}}``; W = 1 is the main
table.

Prints a markdown table, then as the LAST line one JSON object
``{"us_per_sim": {problem: {planner: {"B1": .., "B32": ..}}}, "pomdp_py_us_per_sim":
{problem: ..} | null, "tree_parallel_us_per_sim": {..}, ...}``.

    python experiments/bench_search.py [--quick] [--no-pomdp-py] [--tree-parallel W ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import random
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
    pomdp_py: bool = True
    tree_parallel: tuple[int, ...] = (1,)


def _problems():
    return {"tiger": Tiger(), "light_dark": LightDark(), "tiger_10k": Tiger(num_extra_actions=10000)}


def _planners(tree_queries: int, tree_parallel: int = 1):
    common = {"tree_queries": tree_queries, "tree_parallel": tree_parallel}
    return {
        "pomcp": POMCPConfig(**common),
        "pomcpow": POMCPOWConfig(**common),
        "pa_pomcpow": PAPOMCPOWConfig(**common, lambdas=(0.0, 0.5, 1.0, 2.0)),
    }


def tree_parallel_us_per_sim(cfg: Config) -> dict:
    """``{"W<w>": {problem: {planner: us per simulation}}}`` at B = 1, each W > 1 of ``cfg``."""
    out: dict = {}
    for workers in (w for w in cfg.tree_parallel if w != 1):
        by_problem = out[f"W{workers}"] = {}
        for pname, problem in _problems().items():
            by_problem[pname] = {}
            for name, config in _planners(cfg.tree_queries, workers).items():
                seconds = time_plan(problem, config, 1, cfg.repeats)
                by_problem[pname][name] = round(seconds / cfg.tree_queries * 1e6, 2)
                print(f"{pname} {name} B=1 W={workers}: {seconds:.3f} s per plan", file=sys.stderr, flush=True)
    return out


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


# ---------------------------------------------------------------------- pomdp_py side by side
POMDP_PY_PROBLEMS = {"tiger": 0, "tiger_10k": 10000}  # problem -> extra no-op actions


def _pomdp_py_agent(pomdp_py, tiger, extra: int, rng: random.Random):
    """pomdp_py's Tiger agent with ``extra`` no-op actions (reward -1, uninformative
    observations: its models treat every action but listen and open that way)."""

    class Policy(tiger.PolicyModel):
        def __init__(self):
            self.actions = list(tiger.PolicyModel.ACTIONS) + [tiger.TigerAction(f"noop-{i}") for i in range(extra)]

        def sample(self, state):
            return random.choice(self.actions)

        def rollout(self, state, history=None):
            return random.choice(self.actions)

        def get_all_actions(self, state=None, history=None):
            return self.actions

    particles = [tiger.TigerState(rng.choice(["tiger-left", "tiger-right"])) for _ in range(1000)]
    return pomdp_py.Agent(pomdp_py.Particles(particles), Policy(), tiger.TransitionModel(),
                          tiger.ObservationModel(0.15), tiger.RewardModel())


def pomdp_py_us_per_sim(tree_queries: int, repeats: int) -> dict | None:
    """pomdp_py's POMCP, us per simulation (one planning step, median of ``repeats`` after
    a warm-up), per problem; ``None`` (with a message on stderr) if it is not installed."""
    try:
        import pomdp_py
        from pomdp_py.problems.tiger import tiger_problem as tiger
    except ImportError:
        print("pomdp_py not installed (pip install -e '.[bench]'): side by side skipped", file=sys.stderr)
        return None
    random.seed(0)
    rng = random.Random(0)
    out = {}
    for name, extra in POMDP_PY_PROBLEMS.items():
        times = []
        for rep in range(repeats + 1):
            agent = _pomdp_py_agent(pomdp_py, tiger, extra, rng)
            planner = pomdp_py.POMCP(max_depth=20, discount_factor=0.95, num_sims=tree_queries,
                                     exploration_const=1.0, rollout_policy=agent.policy_model,
                                     show_progress=False)
            start = time.perf_counter()
            planner.plan(agent)
            if rep:  # the first call warms up
                times.append(time.perf_counter() - start)
        out[name] = round(statistics.median(times) / tree_queries * 1e6, 2)
        print(f"pomdp_py {name} POMCP B=1: {out[name]} us per simulation", file=sys.stderr, flush=True)
    return out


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
    theirs = pomdp_py_us_per_sim(cfg.tree_queries, cfg.repeats) if cfg.pomdp_py else None
    if theirs is not None:
        print("\n| problem | POMCP B=1 (ours) us/sim | pomdp_py POMCP us/sim | ours / pomdp_py |")
        print("|---|---|---|---|")
        for pname, value in theirs.items():
            ours = results[pname]["pomcp"]["B1"]
            print(f"| {pname} | {ours} | {value} | {ours / value:.2f} |")
    parallel = tree_parallel_us_per_sim(cfg)
    for key, by_problem in parallel.items():
        print(f"\n| problem | planner | B=1 {key} us/sim |\n|---|---|---|")
        for pname, by_planner in by_problem.items():
            for name, value in by_planner.items():
                print(f"| {pname} | {name} | {value} |")
    summary = {"us_per_sim": results, "pomdp_py_us_per_sim": theirs, "tree_parallel_us_per_sim": parallel,
               "tree_queries": cfg.tree_queries, "repeats": cfg.repeats, "load_avg_1min": os.getloadavg()[0]}
    print(json.dumps(summary))
    return summary


def _parse() -> Config:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: few simulations, B in {1, 4}")
    parser.add_argument("--tree-queries", type=int, default=Config.tree_queries)
    parser.add_argument("--repeats", type=int, default=Config.repeats)
    parser.add_argument("--no-pomdp-py", action="store_true", help="skip the pomdp_py side by side")
    parser.add_argument("--tree-parallel", type=int, nargs="+", default=[1], metavar="W",
                        help="also time B = 1 with tree_parallel=W for each W > 1 (e.g. 1 4 8)")
    args = parser.parse_args()
    common = {"pomdp_py": not args.no_pomdp_py, "tree_parallel": tuple(args.tree_parallel)}
    if args.quick:
        return Config(tree_queries=10, repeats=1, batch_sizes=(1, 4), **common)
    return Config(tree_queries=args.tree_queries, repeats=args.repeats, **common)


if __name__ == "__main__":
    main(_parse())
