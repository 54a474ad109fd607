"""Figures of the exploration runs that the report does not print (the recommended configuration).

    python experiments/exploration/analyze.py summary FILE.jsonl ...
        per point: mean total reward +- SE, steps, placements, planning time, seed range
    python experiments/exploration/analyze.py paired FILE.jsonl ...
        per pair of points with common seeds: mean difference of total reward +- SE
    python experiments/exploration/analyze.py ties GRID SEEDS
        (JAX; run from the repository root with PYTHONPATH=.) how many of PA-POMCPOW's 20
        root picks (paper scores, Algorithm 2) are made among exact score ties, at the
        first step of seeds 10000..10000+SEEDS-1

Reads the sweep JSONL records; nothing is typed in.
"""

from __future__ import annotations

import collections
import itertools
import json
import math
import sys


def _points(paths):
    points = collections.defaultdict(dict)
    for path in paths:
        with open(path) as f:
            for line in f:
                rec = json.loads(line)
                if rec.get("scope"):
                    continue
                task = json.dumps({k: v for k, v in rec["task"].items() if k != "name"}, sort_keys=True)
                key = f"{task} {json.dumps(rec['planner'], sort_keys=True)} b={rec['budget']}"
                points[key][rec["seed"]] = rec
    return dict(sorted(points.items()))


def _mean_se(xs):
    m = sum(xs) / len(xs)
    se = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1) / len(xs)) if len(xs) > 1 else math.nan
    return m, se


def summary(paths):
    for key, recs in _points(paths).items():
        rs = list(recs.values())
        cells = rs[0]["task"]["grid"] ** 2
        m, se = _mean_se([r["total_reward"] for r in rs])
        steps = sum(r["steps"] for r in rs) / len(rs)
        places = sum(sum(a < cells for a in r["actions"]) for r in rs) / len(rs)
        plan = sum(sum(r["planning_time_s"]) for r in rs)
        print(f"{key}: n={len(rs)} total {m:.2f} ± {se:.2f}, steps {steps:.1f}, placements {places:.1f}, "
              f"planning {plan:.0f} s, seeds {min(recs)}-{max(recs)}")


def paired(paths):
    points = _points(paths)
    for a, b in itertools.combinations(points, 2):
        seeds = sorted(set(points[a]) & set(points[b]))
        if len(seeds) < 2:
            continue
        m, se = _mean_se([points[b][s]["total_reward"] - points[a][s]["total_reward"] for s in seeds])
        print(f"[{b}] - [{a}]: {m:+.2f} ± {se:.2f} (n={len(seeds)})")


def ties(grid, count):
    import jax
    import numpy as np

    from pajax import scoring
    from pajax.episodes import env_calls, episode_keys, fold_keys
    from pajax.experiment.registry import build

    _, problem, config = build({"name": "sensor_placement", "grid": grid}, {"name": "pa_pomcpow"}, 10)
    keys = episode_keys(list(range(10000, 10000 + count)))
    _, beliefs = env_calls(problem)[0](fold_keys(keys, 0))
    counts = []
    for b in range(count):
        belief = jax.tree_util.tree_map(lambda x, b=b: x[b], beliefs)
        terms = scoring.normalize_terms(problem.score_terms(belief, problem.root_node_belief(belief)))
        reward, info, available = (np.asarray(x).copy() for x in terms)
        tied = 0
        for lam in np.asarray(config.lambdas, np.float32):
            score = np.where(available, reward + lam * info, -np.inf)
            best = np.flatnonzero(score == score.max())
            tied += len(best) > 1
            available[best[0]] = False
        counts.append(tied)
    print(f"grid {grid}: picks among exact ties per seed (of {len(config.lambdas)}): {counts}, "
          f"mean {np.mean(counts):.2f}")


if __name__ == "__main__":
    command, args = sys.argv[1], sys.argv[2:]
    if command == "ties":
        ties(int(args[0]), int(args[1]))
    else:
        {"summary": summary, "paired": paired}[command](args)
