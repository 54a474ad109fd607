"""The class rank correlation against the rounding step of the classes.

    PYTHONPATH=. nice -n 5 python experiments/exploration/classes.py GRID SEEDS OUT.jsonl

Searches the first step of seeds 10000..10000+SEEDS-1 twice (PA-POMCPOW and POMCPOW, the
recommended preset, 1000 calls; the searches of ``run_agreement``) and, for each rounding
step, records per seed the plain and the class rank correlation
(:mod:`pajax.experiment.diagnostics`), then prints mean +- SE (n) per planner and step.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from pajax.experiment import diagnostics
from pajax.experiment.registry import build
from pajax.experiment.report import mean_se

RESOLUTIONS = (1e-9, 1e-6, 1e-4, 1e-3, 1e-2, 1e-1)


def _mean_se(xs):
    mean, se, n = mean_se([x for x in xs if x is not None])
    return "–" if n == 0 else f"{mean:.2f} ± {se:.2f} (n={n})"


def main(grid: int, count: int, out: str) -> None:
    seeds = list(range(10000, 10000 + count))
    rows = []
    for name in ("pa_pomcpow", "pomcpow"):
        _, problem, config = build({"name": "sensor_placement", "grid": grid, "preset": "recommended"},
                                   {"name": name}, 1000)
        beliefs, searches = diagnostics.repeated_searches(problem, config, seeds)
        for resolution in RESOLUTIONS:
            classes = diagnostics.belief_classes(problem, beliefs, resolution)
            for b, seed in enumerate(seeds):
                r = diagnostics.agreement([s[b] for s in searches], classes[b])
                rows.append({"planner": name, "resolution": resolution, "seed": seed,
                             **{k: r[k] for k in ("rank_correlation", "shared_actions", "class_rank_correlation",
                                                  "shared_classes", "root_classes", "root_actions")}})
    with open(out, "w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    print("| planner | resolution | rho | class rho | shared actions | shared classes | root classes |")
    print("|---|---|---|---|---|---|---|")
    for name in ("pa_pomcpow", "pomcpow"):
        for resolution in RESOLUTIONS:
            rs = [r for r in rows if r["planner"] == name and r["resolution"] == resolution]
            print(f"| {name} | {resolution:g} | {_mean_se([r['rank_correlation'] for r in rs])} | "
                  f"{_mean_se([r['class_rank_correlation'] for r in rs])} | "
                  f"{np.mean([r['shared_actions'] for r in rs]):.1f} | "
                  f"{np.mean([r['shared_classes'] for r in rs]):.1f} | "
                  f"{np.mean([c for r in rs for c in r['root_classes']]):.1f} |")


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3])
