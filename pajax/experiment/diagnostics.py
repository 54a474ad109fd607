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
* ``root_entropy``: each search's root visit entropy (nats), :func:`visit_entropy`;
* ``class_rank_correlation``: the same rho over *classes* of actions rather than actions
  (:func:`class_rank_correlation`): the problem's ``action_class_features(belief)``
  (``[A, F]``, :meth:`pajax.problems.base.Problem.action_class_features`; the sensor task:
  placement or observation, GP posterior mean and std at the cell, in prior-std units) are
  rounded to multiples of ``class_resolution`` (:data:`CLASS_RESOLUTION` = 1e-3 by
  default) and actions with equal rounded features form a class; a search's value of a
  class is the visit-weighted mean Q of its root actions in it (no visits: no value), and
  rho is taken over the classes both searches hold (``None`` below 3 or for a constant
  side). Actions whose features agree have (nearly) equal values, so their order within
  a class is noise by construction; this rho asks whether the searches order the
  distinguishable choices alike. Every planner gets the classes of the same belief;
* ``shared_classes``: how many classes both searches hold (the mean over pairs);
  ``root_classes``: how many classes each search's root actions span;
  ``class_resolution``: the rounding step used. All four are ``None`` for a problem
  without the hook (``action_class_features`` returns ``None``).

The rounding step: features closer than it can still fall on two sides of a rounding
boundary. A tight step (1e-6 or less) does not merge the sensor task's candidates: their
float32 posteriors differ in the last digits (asymmetries of a few 1e-7 between mirror
cells) and far cells' means differ by up to about 1e-3, values no search can tell apart; 1e-3
of the prior std merges most of them and keeps the differences that matter for a placement's
reward (results/recommended/exploration.md, "Class rank correlation", measures the
figures at steps 1e-9 to 0.1).

The first search of a seed uses the key of the seed's first planning step in
:func:`pajax.experiment.runner.run` (so it is that step's search); search ``j >= 1`` uses
``fold_in(that key, j)``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import jax
import numpy as np

from pajax.checks import check, check_int, check_positive_float
from pajax.episodes import env_calls, episode_keys, fold_keys
from pajax.search import plan
from pajax.search.protocols import Policy

__all__ = ["CLASS_RESOLUTION", "action_classes", "agreement", "belief_classes", "class_rank_correlation",
           "class_values", "plan_agreement", "rank_correlation", "repeated_searches", "spearman", "visit_entropy"]

# The rounding step of the class features (their units: the problem's, see
# ``Problem.action_class_features``; the sensor task's are the prior std). See the module
# docstring for the choice.
CLASS_RESOLUTION = 1e-3


def visit_entropy(counts: Sequence[float]) -> float:
    """Shannon entropy (nats) of the visit distribution ``counts / sum(counts)``, with
    ``0 log 0 = 0``: 0 when one action has every visit, ``log K`` for K equal counts; NaN
    without visits."""
    n = np.asarray(counts, np.float64)
    check(n.ndim == 1 and not np.any(n < 0), "counts", f"must be a 1-D array of non-negative counts, got {counts!r}")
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
    check(x.shape == y.shape and x.ndim == 1, "x, y",
          f"must be two 1-D sequences of one length, got shapes {x.shape}, {y.shape}")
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


def action_classes(features, resolution: float = CLASS_RESOLUTION) -> np.ndarray:
    """``[A]`` class ids (0, 1, ...) of ``A`` actions from their ``[A, F]`` features: two
    actions share a class when their features, rounded to multiples of ``resolution``, are
    equal (so values closer than ``resolution`` can still fall on two sides of a rounding
    boundary)."""
    f = np.asarray(features, np.float64)
    check(f.ndim == 2 and np.all(np.isfinite(f)), "features", f"must be a finite [A, F] array, got shape {f.shape}")
    check_positive_float(resolution, "resolution")
    keys = np.round(f / resolution) + 0.0  # + 0.0: -0.0 -> 0.0
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    return inverse.reshape(-1).astype(np.int64)


def class_values(actions, n, q, classes) -> dict[int, float]:
    """``{class: value}`` of one search's root actions (``[K]`` actions, visits ``n`` and
    ``Q``; ``classes``: ``[A]`` class ids): a class's value is the visit-weighted mean Q of
    its root actions, ``sum n Q / sum n``; a class whose root actions have no visits has no
    value (left out)."""
    actions, n, q = np.asarray(actions, np.int64), np.asarray(n, np.float64), np.asarray(q, np.float64)
    ids = np.asarray(classes)[actions]
    values = {}
    for c in np.unique(ids).tolist():
        weight = n[ids == c]
        if weight.sum() > 0:
            values[int(c)] = float((weight * q[ids == c]).sum() / weight.sum())
    return values


def class_rank_correlation(a, b, classes, min_shared: int = 3) -> tuple[float, int]:
    """``(rho, shared)``: Spearman's rho of the :func:`class_values` of two searches
    (:class:`pajax.search.SearchStats`) over the classes both hold, NaN when
    ``shared < min_shared``."""
    va = class_values(a.root_actions, a.root_n, a.root_q, classes)
    vb = class_values(b.root_actions, b.root_n, b.root_q, classes)
    return rank_correlation(list(va), list(va.values()), list(vb), list(vb.values()), min_shared)


def _class_figures(stats: Sequence, classes) -> dict:
    """The class figures of :func:`agreement` (``None`` each without ``classes``)."""
    if classes is None:
        return {"class_rank_correlation": None, "shared_classes": None, "root_classes": None}
    pairs = [class_rank_correlation(stats[i], stats[j], classes)
             for i, j in itertools.combinations(range(len(stats)), 2)]
    rhos = [rho for rho, _ in pairs if not math.isnan(rho)]
    ids = np.asarray(classes)
    return {
        "class_rank_correlation": float(np.mean(rhos)) if rhos else None,
        "shared_classes": float(np.mean([shared for _, shared in pairs])) if pairs else 0.0,
        "root_classes": [int(len(np.unique(ids[np.asarray(s.root_actions, np.int64)]))) for s in stats],
    }


def _none_if_nan(x: float):
    return None if x is None or math.isnan(x) else float(x)


def agreement(stats: Sequence, classes=None) -> dict:
    """The agreement figures of ``repeats`` searches from one belief (their
    :class:`pajax.search.SearchStats`), see the module docstring; ``classes``: the ``[A]``
    class ids of the belief's actions (:func:`action_classes`), ``None``: no class figures."""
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
        **_class_figures(stats, classes),
    }


def belief_classes(problem, beliefs, resolution: float) -> list | None:
    """``[B]`` class ids ``[A]`` of each belief's actions from the problem's
    ``action_class_features``; ``None`` when the problem defines none."""
    features = jax.vmap(problem.action_class_features)(beliefs)
    if features is None:
        return None
    return [action_classes(f, resolution) for f in np.asarray(features)]


def repeated_searches(problem, config, keys_or_seeds, repeats: int = 2, *, beliefs=None, params=None):
    """``(beliefs, searches)``: the ``[B]`` beliefs searched from and ``repeats`` lists of
    ``B`` :class:`pajax.search.SearchStats`, the searches of :func:`plan_agreement` (same
    arguments, same keys)."""
    check_int(repeats, "repeats", 2)
    if isinstance(config, Policy):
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
    return beliefs, searches


def plan_agreement(problem, config, keys_or_seeds, repeats: int = 2, *, beliefs=None, params=None,
                   class_resolution: float = CLASS_RESOLUTION) -> list[dict]:
    """Plans the first step of each episode ``repeats`` times from the same belief with
    independent keys; one :func:`agreement` dict per episode, with ``class_resolution``
    (``None`` without classes).

    Args:
        problem: a :class:`pajax.problems.base.Problem`.
        config: a planner config.
        keys_or_seeds: ``[B]`` episode keys or seeds (beliefs from ``reset`` with
            ``fold_in(key, 0)``, as :func:`pajax.episodes.run_episodes`).
        repeats: searches per episode (>= 2).
        beliefs: the ``[B]`` beliefs to plan from instead of the episodes' initial ones.
        params: the planner's run-time parameters (see :func:`pajax.search.plan`).
        class_resolution: the rounding step of the action classes (:func:`action_classes`).
    """
    check_positive_float(class_resolution, "class_resolution")
    beliefs, searches = repeated_searches(problem, config, keys_or_seeds, repeats, beliefs=beliefs, params=params)
    classes = belief_classes(problem, beliefs, class_resolution)
    records = []
    for b in range(len(searches[0])):
        record = agreement([s[b] for s in searches], None if classes is None else classes[b])
        records.append({**record, "class_resolution": None if classes is None else float(class_resolution)})
    return records
