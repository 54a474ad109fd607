"""Does the search carry signal? Root visit entropy and the agreement of repeated searches.

A search that has found something concentrates its root visits and, searched again from
the same belief with another key, chooses the same action and ranks the root actions the
same way. For each seed, :func:`plan_agreement` plans the first step ``repeats`` times
from the same belief with independent keys and records:

* ``agree``: whether every search chose the same action;
* ``rank_correlation``: Spearman's rho of the root Q of the actions both searches tried
  (a pair of searches; the mean over pairs for ``repeats > 2``), ``None`` (NaN) when they
  share fewer than 3 actions or either Q is constant;
* ``shared_actions``: how many root actions both tried;
* ``root_entropy``: each search's root visit entropy (nats), :func:`visit_entropy`.

The first search of a seed uses the key of the seed's first planning step in
:func:`experiments.runner.run` (so it is that step's search); search ``j >= 1`` uses
``fold_in(that key, j)``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from pajax.episodes import env_calls, episode_keys, fold_keys
from pajax.search import plan

__all__ = ["agreement", "plan_agreement", "rank_correlation", "spearman", "visit_entropy"]


def visit_entropy(counts: Sequence[float]) -> float:
    """Shannon entropy (nats) of the visit distribution ``counts / sum(counts)``, with
    ``0 log 0 = 0``: 0 when one action has every visit, ``log K`` for K equal counts; NaN
    without visits."""
    n = np.asarray(counts, np.float64)
    if n.ndim != 1 or np.any(n < 0):
        raise ValueError(f"counts: expected a 1-D array of non-negative counts, got {counts!r}")
    total = n.sum()
    if total <= 0:
        return math.nan
    p = n[n > 0] / total
    return float(-(p * np.log(p)).sum())


def _average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties sharing the mean of their ranks."""
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x), np.float64)
    sorted_x = x[order]
    start = 0
    for end in range(1, len(x) + 1):
        if end == len(x) or sorted_x[end] != sorted_x[start]:
            ranks[order[start:end]] = 0.5 * (start + end + 1)
            start = end
    return ranks


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rank correlation (average ranks for ties): the Pearson correlation of
    the ranks; NaN for fewer than 3 pairs or a constant sequence."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x, y: expected two 1-D sequences of one length, got shapes {x.shape}, {y.shape}")
    if len(x) < 3:
        return math.nan
    rx, ry = _average_ranks(x), _average_ranks(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    denom = math.sqrt(float((rx * rx).sum() * (ry * ry).sum()))
    if denom == 0.0:
        return math.nan
    return float((rx * ry).sum() / denom)


def rank_correlation(actions_a, q_a, actions_b, q_b, min_shared: int = 3) -> tuple[float, int]:
    """``(rho, shared)``: Spearman's rho of the Q values of the actions two searches both
    tried (root actions and their Q, in any order), NaN when ``shared < min_shared``."""
    qa = dict(zip(np.asarray(actions_a).tolist(), np.asarray(q_a, np.float64).tolist()))
    qb = dict(zip(np.asarray(actions_b).tolist(), np.asarray(q_b, np.float64).tolist()))
    shared = sorted(set(qa) & set(qb))
    if len(shared) < min_shared:
        return math.nan, len(shared)
    return spearman([qa[a] for a in shared], [qb[a] for a in shared]), len(shared)


def _none_if_nan(x: float):
    return None if x is None or math.isnan(x) else float(x)


def agreement(stats: Sequence) -> dict:
    """The agreement figures of ``repeats`` searches from one belief (their
    :class:`pajax.search.SearchStats`), see the module docstring."""
    pairs = []
    for i, j in itertools.combinations(range(len(stats)), 2):
        a, b = stats[i], stats[j]
        rho, shared = rank_correlation(a.root_actions, a.root_q, b.root_actions, b.root_q)
        pairs.append({"i": i, "j": j, "agree": bool(a.action == b.action), "rank_correlation": _none_if_nan(rho),
                      "shared_actions": shared})
    rhos = [p["rank_correlation"] for p in pairs if p["rank_correlation"] is not None]
    return {
        "repeats": len(stats),
        "chosen": [int(s.action) for s in stats],
        "agree": len({int(s.action) for s in stats}) == 1,
        "rank_correlation": float(np.mean(rhos)) if rhos else None,
        "shared_actions": float(np.mean([p["shared_actions"] for p in pairs])) if pairs else 0.0,
        "root_entropy": [_none_if_nan(visit_entropy(s.root_n)) for s in stats],
        "root_actions": [int(len(s.root_actions)) for s in stats],
        "max_depth": [int(s.max_depth) for s in stats],
        "pairs": pairs,
    }


def plan_agreement(problem, config, keys_or_seeds, repeats: int = 2, *, beliefs=None, params=None) -> list[dict]:
    """Plans the first step of each episode ``repeats`` times from the same belief with
    independent keys; one :func:`agreement` dict per episode.

    Args:
        problem: a :class:`pajax.problems.base.Problem`.
        config: a planner config.
        keys_or_seeds: ``[B]`` episode keys or seeds (beliefs from ``reset`` with
            ``fold_in(key, 0)``, as :func:`pajax.episodes.run_episodes`).
        repeats: searches per episode (>= 2).
        beliefs: the ``[B]`` beliefs to plan from instead of the episodes' initial ones.
        params: the planner's run-time parameters (see :func:`pajax.search.plan`).
    """
    if isinstance(repeats, bool) or int(repeats) != repeats or repeats < 2:
        raise ValueError(f"repeats: expected an integer >= 2, got {repeats!r}")
    if not callable(getattr(config, "parts", None)):
        raise ValueError(f"config: {type(config).__name__} does not search (agreement needs a planner)")
    keys = episode_keys(keys_or_seeds)
    if beliefs is None:
        reset, _, _ = env_calls(problem)
        _, beliefs = reset(fold_keys(keys, 0))
    first = fold_keys(fold_keys(keys, 1), 0)  # run_episodes' key of step 0
    searches = []
    for j in range(int(repeats)):
        plan_keys = first if j == 0 else fold_keys(first, j)
        _, stats = plan(problem, config, plan_keys, beliefs, params=params)
        searches.append(stats)
    return [agreement([searches[j][b] for j in range(int(repeats))]) for b in range(len(keys))]
