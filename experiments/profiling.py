"""One planning step split by part, for the benchmarks' ``--profile``.

The lockstep search's batched model calls (root sampling, the generative step, the
rollout) are wrapped with timers that wait for their results; a planner's own calls are
timed by the planner (its stats entry's ``calls()``: PA-POMCPOW's ``scoring``); the rest
is the host (trees, row stores, gathers,
transfers, dispatch).
"""

from __future__ import annotations

import contextlib
import time

import jax

from pajax.search import driver, plan

__all__ = ["PARTS", "profile_parts", "timed_device_calls"]

PARTS = ("sample", "step", "rollout", "scoring", "host", "total")


@contextlib.contextmanager
def timed_device_calls(totals: dict, counts: dict | None = None):
    """Wraps the lockstep search's batched model calls (sample, step, rollout) with timers
    that wait for their results; adds seconds (and call counts) into ``totals``."""
    original_init = driver._Lockstep.__init__
    counts = {} if counts is None else counts

    def timer(name, fn):
        def call(*args):
            start = time.perf_counter()
            out = jax.block_until_ready(fn(*args))
            totals[name] = totals.get(name, 0.0) + time.perf_counter() - start
            counts[name] = counts.get(name, 0) + 1
            return out
        return call

    def init(self, *args, **kwargs):
        original_init(self, *args, **kwargs)
        self.sample, self.step = timer("sample", self.sample), timer("step", self.step)
        if self.rollout is not None:
            self.rollout = timer("rollout", self.rollout)

    driver._Lockstep.__init__ = init
    try:
        yield totals
    finally:
        driver._Lockstep.__init__ = original_init


def profile_parts(problem, config, beliefs, queries: int) -> dict[str, float]:
    """One warm planning step of ``config`` for the ``[B]`` ``beliefs``, split by part (see
    the module docstring): ms per simulation per episode for each of :data:`PARTS`, and
    the calls per simulation of each batched call (``calls_sample``, ... ``calls_scoring``),
    ``scored_nodes`` (PA-POMCPOW's scorings in all B trees) and ``ms_per_scored_node``."""
    batch = len(jax.tree_util.tree_leaves(beliefs)[0])
    plan(problem, config, jax.random.split(jax.random.key(1), batch), beliefs)  # compile
    totals: dict[str, float] = {}
    counts: dict[str, int] = {}
    with timed_device_calls(totals, counts):
        start = time.perf_counter()
        _, stats = plan(problem, config, jax.random.split(jax.random.key(2), batch), beliefs)
        total = time.perf_counter() - start
    first = next(s for s in stats if s is not None)
    own = {} if first.planner is None else first.planner.calls()  # the planner's own calls (PA: scoring)
    for name, (seconds, calls) in own.items():
        totals[name], counts[name] = float(seconds), int(calls)
    scale = 1e3 / (queries * batch)
    parts = {name: totals.get(name, 0.0) * scale for name in ("sample", "step", "rollout", "scoring")}
    parts["host"] = total * scale - sum(parts.values())
    parts["total"] = total * scale
    for name in ("sample", "step", "rollout", "scoring"):
        parts[f"calls_{name}"] = counts.get(name, 0) / queries
    parts["scored_nodes"] = sum(s.planner.record().get("scored_nodes", 0) for s in stats
                                if s is not None and s.planner is not None)
    scoring_ms = totals.get("scoring", 0.0) * 1e3
    parts["ms_per_scored_node"] = scoring_ms / parts["scored_nodes"] if parts["scored_nodes"] else None
    return parts
