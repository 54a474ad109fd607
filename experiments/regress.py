"""The regression panel: committed results rerun with today's code, compared paired per seed.

A Monte Carlo planner's results are guarded by their distribution, not their bits: a change
that only reorders floating-point arithmetic can flip an exact score tie and send an episode
down another path, yet it must not move the results' distribution. The panel reruns a fixed
selection of committed sweep points on a fixed seed range and compares each rerun episode
with the committed episode of the same seed (the same start state and the same keys), so the
comparison is **paired**: differences between two planners' luck cancel, and what is left
is the change of the code.

Points (:data:`POINTS`; each with its committed reference file):

* Table 1 (``results/table1/table1.jsonl``: the paper's text protocol, reward = value - 1,
  undiscounted total; made on an Intel Xeon, so on another CPU type the rerun is also a
  comparison across CPU types): the 25x25 and 100x100 grids, each planner, 100 and 1,000
  simulator calls;
* Table 2 (``results/table2/table2.jsonl``: loss = -total reward, undiscounted):
  PA-POMCPOW at 100 calls;
* Tiger (``results/tiger/tiger.jsonl``, :mod:`pajax.experiment.tiger_config`, rollouts that
  listen): each planner at 100 and 1,000 calls, 20 steps, total reward.

Figures compared per point: the protocol's score of an episode (``total_reward``; Table 2's
loss is its negative, which does not change a paired test), and two statistics of the
search itself, averaged over the episode's planning steps: the tree size (``nodes``) and the
mean depth a simulation descended (``mean_depth``), and the first step's root focus (the
most visited root action's share of the root's visits). They move with widening,
selection and backup bugs even where the score moves little (a planner without exploration
can score as well as one with it at a small budget, but its root visits concentrate).

Tolerance (derived in ``docs/regression_panel.md``): for each point and figure the paired
differences d_i = new_i - committed_i of n seeds give t = mean(d) / (sd(d) / sqrt(n)); a test
fails when |t| exceeds the two-sided Student-t critical value at level alpha / K, where K
is the number of tests run and alpha = 0.01 (Bonferroni): if the code's distribution is
unchanged, the whole panel fails by chance with probability at most 1 %. A figure with no
spread (every d_i equal) fails when that common difference is not 0.

Tiers: ``quick`` (the 100-call points and Tiger at 1,000 calls; seeds 0-15 at Table 1 and
2 and at Tiger's 1,000 calls, 0-31 at Tiger's 100) and ``full`` (every point, seeds 0-31;
0-63 at Tiger's 100 calls).

Usage::

    python -m experiments.regress [--tier quick|full] [--only NAME ...] [--out DIR] [--records FOLDER]

Reruns go to ``DIR/<code state>/`` (default ``.regress/``) as resumable sweep outputs, so
an interrupted panel resumes; the same code state never reruns a finished point.
``--records FOLDER`` compares the reruns in such a folder without running anything. The last
line of the output is one JSON object with every figure; the exit code is 0 when every
test passes, 1 when one fails.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import math
import pathlib
import statistics
import sys
from collections.abc import Mapping, Sequence
from typing import Any

from pajax.checks import check_in, check_one_of, check_positive_int
from pajax.sweep import parse_spec, read_records, run_sweep
from pajax.sweep.provenance import code_key, code_state, machine, settings_conflict
from pajax.sweep.spec import point_id

__all__ = ["ALPHA", "POINTS", "TIERS", "PanelPoint", "compare", "main", "paired_test", "run_panel", "t_critical"]

ROOT = pathlib.Path(__file__).resolve().parents[1]
RUNNER = "pajax.experiment.runner:run"
ALPHA = 0.01  # the panel's family-wise false-alarm rate (chosen: one spurious failure in 100 runs)


@dataclasses.dataclass(frozen=True)
class PanelPoint:
    """One compared sweep point.

    Attributes:
        name: the point's name on the command line and in the output.
        reference: the committed JSONL file (relative to the repository root).
        task, planner, budget: the sweep point, as the reference's records name it.
        score_sign: +1 where the reported score is the total reward, -1 where it is the
            loss (Table 2); the test does not depend on it, the printed difference does.
    """

    name: str
    reference: str
    task: Mapping[str, Any]
    planner: Mapping[str, Any]
    budget: int
    score_sign: int = 1

    @property
    def point_id(self) -> str:
        return point_id(dict(self.task), dict(self.planner), self.budget)


def _table1(grid: int, planner: str, budget: int) -> PanelPoint:
    return PanelPoint(f"t1-g{grid}-{planner}-{budget}", "results/table1/table1.jsonl",
                      {"name": "sensor_placement", "grid": grid}, {"name": planner}, budget)


PLANNER_NAMES = ("pa_pomcpow", "pomcpow", "pomcp")
POINTS: tuple[PanelPoint, ...] = (
    *(_table1(g, p, b) for g in (25, 100) for b in (100, 1000) for p in PLANNER_NAMES),
    PanelPoint("t2-pa_pomcpow-100", "results/table2/table2.jsonl", {"name": "wildfire"}, {"name": "pa_pomcpow"},
               100, score_sign=-1),
    *(PanelPoint(f"tiger-{p}-{b}", f"results/tiger/{file}.jsonl", {"name": "tiger", "rollout_listen": True},
                 {"name": p}, b) for b, file in ((100, "tiger"), (1000, "tiger_1000")) for p in PLANNER_NAMES),
)

# tier -> (point filter, seeds per reference kind). Seeds are the lowest of the committed
# range, fixed in advance (no choice on outcomes).
# The quick tier holds Tiger at 1,000 calls too: at 100 calls the sensor searches are about
# one level deep (k_a N^alpha_a = 10 sqrt(N) >= N lets every visit widen), so exploration,
# widening and backup bugs barely show there; Tiger's 1,000-call searches are deep and cheap.
TIERS: dict[str, dict[str, Any]] = {
    "quick": {"points": lambda p: p.budget == 100 or p.task["name"] == "tiger",
              "seeds": {"sensor_placement": 16, "wildfire": 16, "tiger": 32, "tiger-1000": 16}},
    "full": {"points": lambda p: True, "seeds": {"sensor_placement": 32, "wildfire": 32, "tiger": 64,
                                                 "tiger-1000": 32}},
}


def _seed_kind(point: PanelPoint) -> str:
    """Which of a tier's seed counts a point takes (Tiger at 1,000 calls has its own: its
    committed records hold seeds 0-31)."""
    name = point.task["name"]
    return f"{name}-{point.budget}" if name == "tiger" and point.budget == 1000 else name

FIGURES = ("score", "nodes", "depth", "focus")


def t_critical(level: float, dof: int) -> float:
    """The two-sided critical value of Student's t: P(|T_dof| > t) = ``level``.

    The normal quantile (``statistics.NormalDist``) with the Cornish-Fisher expansion of
    Hill (1970, Algorithm 396's series) to the fourth order in 1/dof: within 2e-3 of the
    exact value for dof >= 15 at levels down to 1e-4 (checked against SciPy in the tests; every
    tier has at least 16 seeds a point).
    """
    check_in(level, "level", 0, 1, low_open=True, high_open=True)  # a probability
    check_positive_int(dof, "dof")
    z = statistics.NormalDist().inv_cdf(1.0 - level / 2.0)
    g1 = (z ** 3 + z) / 4.0
    g2 = (5 * z ** 5 + 16 * z ** 3 + 3 * z) / 96.0
    g3 = (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / 384.0
    g4 = (79 * z ** 9 + 776 * z ** 7 + 1482 * z ** 5 - 1920 * z ** 3 - 945 * z) / 92160.0
    return z + g1 / dof + g2 / dof ** 2 + g3 / dof ** 3 + g4 / dof ** 4


def paired_test(differences: Sequence[float], critical: float) -> dict[str, Any]:
    """Mean, paired standard error, t and verdict of paired differences (see the module
    docstring): passes when |t| <= ``critical``; with no spread, when the mean is 0."""
    n = len(differences)
    if n < 2:
        raise ValueError(f"differences: a paired test needs at least 2, got {n}")
    mean = math.fsum(differences) / n
    sd = math.sqrt(math.fsum((d - mean) ** 2 for d in differences) / (n - 1))
    se = sd / math.sqrt(n)
    if se > 1e-12 * max(1.0, abs(mean)):
        t = mean / se
    else:
        t = 0.0 if abs(mean) <= 1e-12 else math.copysign(math.inf, mean)
    return {"n": n, "mean": mean, "se": se, "t": t, "critical": critical, "passes": abs(t) <= critical}


def _mean(values: Sequence[float]) -> float:
    return math.fsum(values) / len(values) if values else 0.0


def _figures(record: Mapping[str, Any]) -> dict[str, float]:
    root_n = record["first_step"]["root_n"]
    return {"score": float(record["total_reward"]), "nodes": _mean(record["nodes"]),
            "depth": _mean(record["mean_depth"]), "focus": max(root_n) / sum(root_n)}


_EXACT = ("total_reward", "steps", "actions", "nodes", "max_depth", "scored_nodes")


def compare(point: PanelPoint, fresh: Sequence[Mapping], committed: Sequence[Mapping], critical: float
            ) -> dict[str, Any]:
    """The paired comparison of one point's rerun episodes with the committed ones."""
    by_seed = {r["seed"]: r for r in committed}
    pairs = [(r, by_seed[r["seed"]]) for r in sorted(fresh, key=lambda r: r["seed"]) if r["seed"] in by_seed]
    if len(pairs) != len(fresh):
        missing = sorted(r["seed"] for r in fresh if r["seed"] not in by_seed)
        raise ValueError(f"{point.name}: the reference {point.reference} lacks seed(s) {missing}")
    out: dict[str, Any] = {"point": point.name, "n": len(pairs),
                           "identical": sum(all(a[f] == b[f] for f in _EXACT) for a, b in pairs)}
    figures = [(_figures(a), _figures(b)) for a, b in pairs]
    for figure in FIGURES:
        out[figure] = paired_test([a[figure] - b[figure] for a, b in figures], critical)
    out["score_mean"] = point.score_sign * _mean([a["score"] for a, _ in figures])
    out["score_mean_committed"] = point.score_sign * _mean([b["score"] for _, b in figures])
    out["passes"] = all(out[f]["passes"] for f in FIGURES)
    return out


@functools.lru_cache(maxsize=None)
def _committed(reference: str) -> tuple[dict, ...]:
    """Every record of a committed reference file, read once per process."""
    return tuple(read_records(ROOT / reference))


def _reference(point: PanelPoint, seeds: Sequence[int]) -> list[dict]:
    """The committed records of ``point`` at ``seeds`` (ValueError if one is missing)."""
    records = [r for r in _committed(point.reference)
               if r.get("task") == dict(point.task) and r.get("planner") == dict(point.planner)
               and r.get("budget") == point.budget and r.get("seed") in set(seeds)]
    found = {r["seed"] for r in records}
    if found != set(seeds) or len(records) != len(seeds):
        raise ValueError(f"{point.name}: {point.reference} holds {len(records)} record(s) for seeds "
                         f"{min(seeds)}-{max(seeds)}, expected one per seed")
    return records


def _state_dir(out: pathlib.Path, code: Mapping[str, Any]) -> pathlib.Path:
    """``out/<code state>``: one folder per :func:`pajax.sweep.provenance.code_key` (commit,
    uncommitted diff, versions), so reruns of one code state resume and reruns of two never mix."""
    digest = hashlib.sha256(json.dumps(code_key(code)).encode()).hexdigest()[:12]
    return out / f"{str(code.get('commit'))[:12]}-{digest}"


def _rerun(point: PanelPoint, seeds: Sequence[int], folder: pathlib.Path, progress: bool) -> list[dict]:
    spec = parse_spec({
        "name": f"regress-{point.name}", "runner": RUNNER, "tasks": [dict(point.task)],
        "planners": [dict(point.planner)], "budgets": [point.budget], "seeds": list(seeds),
        "batch_size": len(seeds), "output": str(folder / f"{point.name}.jsonl"),
    })
    run_sweep(spec, progress=progress)
    return [r for r in read_records(spec.output) if r["seed"] in set(seeds)]


def _settings_check(point: PanelPoint, fresh: Sequence[Mapping], committed: Sequence[Mapping]) -> str | None:
    """Why the rerun's resolved settings differ from the committed ones (None: they agree or
    the reference predates resolved settings)."""
    old = next((r["settings"] for r in committed if "settings" in r), None)
    if old is None or not fresh:
        return None
    return settings_conflict([old, fresh[0]["settings"]])


def select(tier: str, only: Sequence[str] = ()) -> list[tuple[PanelPoint, tuple[int, ...]]]:
    """The points of ``tier`` (restricted to the names in ``only``) with their seeds."""
    check_one_of(tier, "tier", tuple(sorted(TIERS)))
    names = {p.name for p in POINTS}
    unknown = sorted(set(only) - names)
    if unknown:
        raise ValueError(f"only: unknown point(s) {unknown}; expected names among {sorted(names)}")
    spec = TIERS[tier]
    chosen = [p for p in POINTS if (p.name in only if only else spec["points"](p))]
    return [(p, tuple(range(spec["seeds"][_seed_kind(p)]))) for p in chosen]


def _finished(point: PanelPoint, seeds: Sequence[int], folder: pathlib.Path) -> list[dict]:
    """The rerun records of ``point`` already in ``folder`` (ValueError if some are missing)."""
    path = folder / f"{point.name}.jsonl"
    records = [r for r in read_records(path) if r["seed"] in set(seeds)] if path.exists() else []
    if len(records) != len(seeds):
        raise ValueError(f"records: {path} holds {len(records)} of the {len(seeds)} rerun episodes of {point.name}")
    return records


def run_panel(tier: str = "quick", only: Sequence[str] = (), out: str | pathlib.Path = ".regress",
              progress: bool = True, alpha: float = ALPHA, records: str | pathlib.Path | None = None
              ) -> dict[str, Any]:
    """Reruns the selected points and compares them (see the module docstring); with
    ``records`` (a folder of an earlier panel run), compares that run's records instead of
    running anything."""
    chosen = select(tier, only)
    code = code_state()
    folder = pathlib.Path(records) if records is not None else _state_dir(pathlib.Path(out), code)
    tests = len(chosen) * len(FIGURES)
    results = []
    for point, seeds in chosen:
        committed = _reference(point, seeds)
        fresh = _finished(point, seeds, folder) if records is not None else _rerun(point, seeds, folder, progress)
        result = compare(point, fresh, committed, t_critical(alpha / tests, len(seeds) - 1))
        conflict = _settings_check(point, fresh, committed)
        if conflict is not None:
            result.update(passes=False, settings=conflict)
        results.append(result)
        print(_row(result), flush=True)
    return {"tier": tier, "alpha": alpha, "tests": tests, "passes": all(r["passes"] for r in results),
            "failed": [r["point"] for r in results if not r["passes"]], "code": code.get("commit"),
            "machine": machine()["fingerprint"], "folder": str(folder), "points": results}


def _row(r: Mapping[str, Any]) -> str:
    def fig(f):
        t = r[f]
        return f"{t['mean']:+.3f} ± {t['se']:.3f} (t {t['t']:+.2f})"

    verdict = "pass" if r["passes"] else "FAIL" + (f" (settings: {r['settings']})" if "settings" in r else "")
    return (f"{r['point']:<24} n {r['n']:>3}  identical {r['identical']:>3}  score {r['score_mean']:8.2f} "
            f"(committed {r['score_mean_committed']:8.2f})  Δscore {fig('score')}  Δnodes {fig('nodes')}  "
            f"Δdepth {fig('depth')}  Δfocus {fig('focus')}  {verdict}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tier", default="quick", choices=sorted(TIERS))
    parser.add_argument("--only", nargs="+", default=(), metavar="NAME", help="run only these points")
    parser.add_argument("--out", default=".regress", help="folder of the reruns (default .regress/)")
    parser.add_argument("--records", metavar="FOLDER",
                        help="compare the reruns of an earlier panel run (its code-state folder); run nothing")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        summary = run_panel(args.tier, args.only, args.out, progress=not args.no_progress, records=args.records)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    critical = summary["points"][0]["score"]["critical"] if summary["points"] else float("nan")
    print(f"{len(summary['points'])} point(s), {summary['tests']} paired tests at family-wise alpha "
          f"{summary['alpha']} (|t| <= {critical:.2f}): "
          + ("all pass" if summary["passes"] else f"FAILED: {', '.join(summary['failed'])}"))
    print(json.dumps(summary))
    return 0 if summary["passes"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
