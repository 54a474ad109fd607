"""Golden tiny search trees, kept bit for bit as a refactoring aid.

A search tree is kept exactly only where no exact tie can be decided by the last bits of a
float: Tiger and light-dark (each planner; action values are sums of rollout returns and
PA-POMCPOW's two Tiger score terms do not tie), and a 6x6 sensor grid whose score terms
carry a fixed jitter (:class:`JitteredSensor`: distinct offsets of 1e-3 per action, far
above float32 rounding and far below the terms' spread) so that PA-POMCPOW's candidate
ranking has no exact ties either. Sensor trees of the experiments' settings are left out
on purpose: their scores tie exactly across cells, and a reordering of arithmetic can decide
a tie the other way (the regression panel, :mod:`experiments.regress`, guards them).

A tree is stored as its flat arrays (:meth:`pajax.search.tree.Tree.arrays`) and the chosen
action, each float as ``float.hex`` (exact). ``tests/test_golden_trees.py`` compares every
case with ``tests/data/golden_trees.json``. After a change that is meant to change the
trees, regenerate with::

    python -m experiments.golden_trees --write

and say in the commit why the trees changed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from pajax.problems import LightDark, Tiger
from pajax.scoring import ScoreTerms
from pajax.search import PAPOMCPOWConfig, POMCPConfig, POMCPOWConfig, plan
from pajax.tasks import SensorPlacement

__all__ = ["CASES", "GOLDEN", "JitteredSensor", "case_tree", "main"]

GOLDEN = pathlib.Path(__file__).resolve().parents[1] / "tests" / "data" / "golden_trees.json"


@dataclasses.dataclass(frozen=True)
class JitteredSensor(SensorPlacement):
    """The sensor task with a fixed, distinct offset added to each action's score terms
    (``jitter`` times a permutation of ``0, 1/A, ..., (A-1)/A``), so no two actions tie."""

    jitter: float = 1e-3

    def score_terms(self, ctx, node_belief) -> ScoreTerms:
        terms = super().score_terms(ctx, node_belief)
        num = terms.reward.shape[-1]
        offsets = jax.random.permutation(jax.random.PRNGKey(7), num).astype(jnp.float32) / num
        return ScoreTerms(reward=terms.reward + self.jitter * offsets,
                          info=terms.info + self.jitter * offsets[::-1], valid=terms.valid)


def _sensor() -> JitteredSensor:
    return JitteredSensor(height=6, width=6, length_scale=1.5, num_initial=2, horizon=4, max_observations=8,
                          delta=1, path_capacity=8, node_capacity=6)


_LAMBDAS = {"tiger": (0.0, 0.5, 1.0, 2.0), "light_dark": (0.0, 1.0), "sensor": (0.0, 0.5, 1.0)}
_PROBLEMS: dict[str, Callable[[], Any]] = {"tiger": Tiger, "light_dark": LightDark, "sensor": _sensor}


def _config(planner: str, problem: str):
    common = {"tree_queries": 60, "max_depth": 6}
    if planner == "pomcp":
        return POMCPConfig(**common)
    if planner == "pomcpow":
        return POMCPOWConfig(**common)
    return PAPOMCPOWConfig(**common, lambdas=_LAMBDAS[problem])


CASES = tuple(f"{p}/{q}" for p in _PROBLEMS for q in ("pomcp", "pomcpow", "pa_pomcpow"))


def _hex(values: np.ndarray) -> list[str]:
    return [float(v).hex() for v in np.asarray(values, np.float64).ravel()]


def case_tree(case: str) -> dict[str, Any]:
    """The first search of ``case`` from the problem's initial belief (seed 0): its tree's
    arrays (floats as hex) and chosen action."""
    problem_name, planner = case.split("/")
    problem = _PROBLEMS[problem_name]()
    key = jax.random.PRNGKey(0)
    _, belief = jax.vmap(problem.reset)(jax.random.split(jax.random.fold_in(key, 0), 1))
    actions, stats = plan(problem, _config(planner, problem_name), jax.random.split(jax.random.fold_in(key, 1), 1),
                          belief, keep_tree=True)
    arrays = stats[0].tree.arrays()
    out: dict[str, Any] = {"action": int(actions[0])}
    for name, values in sorted(arrays.items()):
        out[name] = _hex(values) if np.issubdtype(values.dtype, np.floating) else np.asarray(values).tolist()
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"write {GOLDEN.name} (else compare with it)")
    args = parser.parse_args(argv)
    trees = {case: case_tree(case) for case in CASES}
    if args.write:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(json.dumps(trees, indent=None, sort_keys=True) + "\n")
        print(f"wrote {len(trees)} trees to {GOLDEN}")
        return 0
    stored = json.loads(GOLDEN.read_text())
    differ = [case for case in CASES if stored.get(case) != trees[case]]
    print("every tree as stored" if not differ else f"differ: {differ}")
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())
