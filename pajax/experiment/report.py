"""Turns sweep JSONL records into the paper's tables (markdown).

    python -m experiments.report results/table1/table1.jsonl [--out results/table1/table1.md]
        [--score total_reward | discounted_return | loss | discounted_loss]
    python -m experiments.report results/table2/*.jsonl --score loss   # Table 2
    python -m experiments.report A.jsonl B.jsonl --paired 'pa_pomcpow (tree_parallel=8)' pa_pomcpow

Tables: scores (Table 1: mean +- standard error of the episode score per task point x
budget x planner; ``--score`` picks it (:data:`SCORES`): ``total_reward``, the default,
``discounted_return``, what the authors' ``RolloutSimulator`` summed, ``loss``, minus
the undiscounted total reward, as the paper's Table 2 reports the wildfire task, or
``discounted_loss``, minus the discounted return (Table 2 as the authors' runner summed it); the table
title names it), the tree depth of the first planning step (paper: "initial tree from 500
simulations over 100 realizations"), the depth measures of :mod:`pajax.experiment.depth` where
the records carry them (``run_depth``), the agreement of repeated searches
(``run_agreement``), the planning time per simulation, and with ``--paired VARIANT BASE``
the per-seed differences of two planner columns over the seeds both hold (a paired
comparison: common seeds share initial states, so their difference has a smaller SE than
the two means' difference). Rows are
the records' task points (labelled by the task's registry entry, e.g. "25×25"), columns
their planners with any overrides; a task's policies (Greedy, Expert) do not search, so
their figure is the same for every budget. Every figure is computed from the records;
nothing is typed in. The last table lists, for every cell, how many records it holds
from which file.

Each (point, seed) counts once (runner and scope are part of the key): a repeat holding
the same episode (a file given twice, two sweeps that ran one point) is dropped with a
warning; what the report refuses (ValueError, naming the records): a repeat holding a
different episode, and a cell whose records carry different resolved ``settings`` (the
same task and planner dicts run with different defaults or code settings; records
without ``settings``, written before records held them, join any cell). A torn last line of a
file (a sweep was killed mid-write, or is writing) is skipped with a warning, as the sweep
skips it; a bad line inside a file, a line without ``task``, ``planner``, ``budget`` and
``seed``, a score that is not a finite number (NaN, a bool, a string) and files without
records are errors. The settings are compared before repeats are dropped, so a repeat
holding the same figures under other resolved settings is refused too. When the output
pipe closes early (``... | head``) the report stops quietly, as UNIX tools do (exit 141).
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import sys
from collections.abc import Iterable, Sequence

from pajax.experiment import registry
from pajax.sweep import current_path, point_id
from pajax.sweep.provenance import settings_conflict

__all__ = ["SCORES", "agreement_table", "drop_duplicates", "check_settings", "depth_measures_table", "depth_table",
           "full_report", "load_records", "mean_se", "paired_table", "score_table", "sources_table", "split_scope",
           "timing_table"]

# The score a table reports: its title (what it measures), the record's field and whether
# the score is minus that field.
SCORES = {
    "total_reward": ("total reward, `total_reward`", "total_reward", False),  # Table 1
    "discounted_return": ("discounted return, `discounted_return`", "discounted_return",
                          False),  # the authors' RolloutSimulator
    "loss": ("loss = −total reward", "total_reward", True),  # Table 2 (wildfire)
    # Table 2 under the authors' protocol: their RolloutSimulator summed discounted rewards
    "discounted_loss": ("discounted loss = −discounted return (γ = 0.99 on wildfire)", "discounted_return", True),
}

PLANNER_ORDER = ("pa_pomcpow", "pomcpow", "pomcp", "greedy", "expert")
PLANNER_LABEL = {"pa_pomcpow": "PA-POMCPOW", "pomcpow": "POMCPOW", "pomcp": "POMCP",
                 "greedy": "Greedy", "expert": "Expert"}


def _read_lines(path: str) -> list[dict]:
    """The JSON objects of one JSONL file, each with its ``_file`` and ``_line``; a torn
    last line is skipped with a warning."""
    with open(path, "rb") as f:
        data = f.read()
    *lines, tail = data.split(b"\n")
    records = []
    for number, line in enumerate([*lines, tail], start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            record = None
        if not isinstance(record, dict):
            if number == len(lines) + 1:  # the unterminated last line
                print(f"report: skipped the partial last line {number} of {path}", file=sys.stderr)
                continue
            raise ValueError(f"{path}: line {number} is not a JSON object")
        missing = [k for k in _POINT_FIELDS if k not in record]
        if missing:
            raise ValueError(f"{path}: line {number} has no {', '.join(missing)} (not a sweep record)")
        records.append({**record, "_file": path, "_line": number})
    return records


_POINT_FIELDS = ("task", "planner", "budget", "seed")  # what every sweep record holds


def load_records(paths: Iterable[str]) -> list[dict]:
    """The records of the given JSONL files, each tagged with its ``_file`` and ``_line``
    (ValueError: no file holds a record)."""
    paths = list(paths)
    records = [record for path in paths for record in _read_lines(path)]
    if not records:
        raise ValueError(f"no records in {', '.join(paths)}")
    return records


def _where(record: dict) -> str:
    return f"{record.get('_file', 'records')} line {record['_line']}" if "_line" in record else "a given record"


_BOOKKEEPING = {"sweep", "runner", "timestamp", "host", "pajax_version", "code", "settings", "allow_mixed", "_file",
                "_line"}


def _episode(record: dict) -> dict:
    """What a record says about its episode: everything but bookkeeping and timings (the
    runner is part of :func:`drop_duplicates`' key, under its current import path)."""
    return {k: v for k, v in record.items() if k not in _BOOKKEEPING and "time" not in k}


def drop_duplicates(records: list[dict]) -> list[dict]:
    """Each (runner, scope, point, seed) once (a runner under its current import path,
    :func:`pajax.sweep.current_path`): a repeat holding the same episode (a file given
    twice, two sweeps that ran one point) is dropped with a warning on stderr; a repeat
    holding a different episode is a ValueError naming both records."""
    kept: dict[tuple, dict] = {}
    dropped = []
    for r in records:
        point = r.get("point") or point_id(r["task"], r["planner"], r["budget"])
        runner = r.get("runner")
        key = (current_path(runner) if isinstance(runner, str) else runner, r.get("scope"), point, r.get("seed"))
        first = kept.setdefault(key, r)
        if first is r:
            continue
        if _episode(first) != _episode(r):
            raise ValueError(f"point {point} seed {r.get('seed')} has two different episodes, in {_where(first)} and "
                             f"{_where(r)}; each (point, seed) may appear once")
        dropped.append((first, r))
    if dropped:
        first, again = dropped[0]
        print(f"report: counted {len(dropped)} repeated record(s) once (the same episodes), e.g. point "
              f"{again.get('point')} seed {again.get('seed')}: {_where(first)} and {_where(again)}", file=sys.stderr)
    return list(kept.values())


def _cell_key(r: dict) -> tuple:
    """The table cell of a record: scope, task point, planner, budget (None for a policy)."""
    return (r.get("scope"), _task_key(r), _planner(r), None if _is_policy(r) else int(r["budget"]))


def check_settings(records: list[dict]) -> None:
    """ValueError if two of one cell's records record one resolved setting differently
    (a setting only some of them record is a field added later: see
    :func:`pajax.sweep.provenance.settings_conflict`)."""
    for key, pool in _group(records, _cell_key).items():
        kept = [r for r in pool if r.get("settings") is not None]
        if settings_conflict([r["settings"] for r in kept]) is None:
            continue
        a, b, conflict = next((a, b, c) for i, a in enumerate(kept) for b in kept[i + 1:]
                              if (c := settings_conflict([a["settings"], b["settings"]])) is not None)
        raise ValueError(f"the cell {_cell_label(key)} mixes records of different resolved settings "
                         f"({_where(a)} and {_where(b)}: {conflict}); report them separately")


def _cell_label(key: tuple) -> str:
    scope, task, planner, budget = key
    where = f"{_task_label(task)}, {PLANNER_LABEL.get(planner, planner)}, " + ("–" if budget is None else f"{budget}")
    return f"({where}{', ' + scope if scope else ''})"


def mean_se(values: Sequence[float]) -> tuple[float, float, int]:
    """(mean, standard error of the mean, count); SE is NaN for fewer than 2 values."""
    n = len(values)
    if n == 0:
        return math.nan, math.nan, 0
    mean = sum(values) / n
    if n < 2:
        return mean, math.nan, n
    var = sum((v - mean) ** 2 for v in values) / (n - 1)
    return mean, math.sqrt(var / n), n


def _fmt(mean: float, se: float, digits: int = 2) -> str:
    if math.isnan(mean):
        return "–"
    if math.isnan(se):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {se:.{digits}f}"


def _task_key(record: dict) -> str:
    """The task point of a record (its task dict, canonical JSON)."""
    return json.dumps(record["task"], sort_keys=True)


def _task_label(key: str) -> str:
    task = json.loads(key)
    try:
        return registry.task_entry(task.get("name")).label(task)
    except ValueError:
        return ", ".join(f"{k}={v}" for k, v in sorted(task.items()))


def _task_order(keys) -> list[str]:
    """Task points by name, then by their settings (numbers numerically)."""
    def sort_key(key):
        task = json.loads(key)
        return (task.get("name", ""), [(k, (0, v, "") if isinstance(v, (int, float)) else (1, 0, str(v)))
                                       for k, v in sorted(task.items()) if k != "name"])
    return sorted(set(keys), key=sort_key)


def _is_policy(record: dict) -> bool:
    """Whether the record's planner is one of its task's policies (no search, no budget)."""
    try:
        entry = registry.task_entry(record["task"].get("name"))
    except ValueError:
        return False
    return record["planner"]["name"] in entry.policies


def _planner(record: dict) -> str:
    """The planner's name, with its overrides of the experiment config if any."""
    planner = dict(record["planner"])
    name = planner.pop("name")
    if not planner:
        return name
    return f"{name} (" + ", ".join(f"{k}={v}" for k, v in sorted(planner.items())) + ")"


def _group(records, key) -> dict:
    groups = collections.defaultdict(list)
    for r in records:
        groups[key(r)].append(r)
    return groups


def _planners_present(records) -> list[str]:
    names = {_planner(r) for r in records}
    return [p for p in PLANNER_ORDER if p in names] + sorted(names - set(PLANNER_ORDER))


def _score_of(score: str):
    """The record -> finite number function of ``score`` (ValueError naming the record for a
    missing field or a value that is not a finite number: a bool, a string, NaN)."""
    if score not in SCORES:
        raise ValueError(f"score: expected one of {sorted(SCORES)}, got {score!r}")
    _, field, negate = SCORES[score]

    def value(record: dict) -> float:
        if field not in record:
            raise ValueError(f"{_where(record)} has no {field!r} (the score {score!r})")
        x = record[field]
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ValueError(f"{_where(record)}: {field} must be a finite number, got {x!r}")
        return -x if negate else x
    return value


def score_table(records: list[dict], score: str = "total_reward") -> str:
    """Table 1: the records' ``score``, mean ± SE (n), rows task point x budget, columns planners
    (``score``: see :data:`SCORES`).

    A policy does not search, so its figure is the same for every budget of a task point.
    """
    value = _score_of(score)
    planners = _planners_present(records)
    policies = {_planner(r) for r in records if _is_policy(r)}
    by_point = _group(records, lambda r: (_task_key(r), _planner(r), int(r["budget"])))
    tasks = _task_order(_task_key(r) for r in records)
    budgets = sorted({int(r["budget"]) for r in records if not _is_policy(r)})
    header = "| Task | Calls | " + " | ".join(PLANNER_LABEL.get(p, p) for p in planners) + " |"
    lines = [header, "|" + "---|" * (len(planners) + 2)]
    for task in tasks:
        for budget in budgets or [None]:  # None: only policies, which have no budget
            cells = []
            for p in planners:
                if p in policies:
                    pool = [r for (t, q, _), rs in by_point.items() if t == task and q == p for r in rs]
                else:
                    pool = by_point.get((task, p, budget), [])
                mean, se, n = mean_se([value(r) for r in pool])
                cells.append(f"{_fmt(mean, se)} (n={n})" if n else "–")
            calls = "–" if budget is None else budget
            lines.append(f"| {_task_label(task)} | {calls} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _task_by_planner_table(records: list[dict], cell) -> str:
    """Rows task points, columns searching planners; ``cell(records of one point and planner)``."""
    searching = [r for r in records if not _is_policy(r)]
    planners = _planners_present(searching)
    tasks = _task_order(_task_key(r) for r in searching)
    lines = ["| Task | " + " | ".join(PLANNER_LABEL.get(p, p) for p in planners) + " |",
             "|" + "---|" * (len(planners) + 1)]
    for task in tasks:
        cells = [cell([r for r in searching if _task_key(r) == task and _planner(r) == p])
                 for p in planners]
        lines.append(f"| {_task_label(task)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def depth_table(records: list[dict], budget: int = 500) -> str:
    """Mean ± SE of the first planning step's max tree depth at ``budget`` simulations."""

    def cell(pool):
        depths = [r["first_step"]["max_depth"] for r in pool if int(r["budget"]) == budget]
        mean, se, n = mean_se(depths)
        return f"{_fmt(mean, se)} (n={n})" if n else "–"

    return _task_by_planner_table(records, cell)


def timing_table(records: list[dict]) -> str:
    """Planning time per simulation (ms), per episode, with episodes run in lockstep."""

    def cell(pool):
        time_s = sum(sum(r["planning_time_s"]) for r in pool)
        sims = sum(sum(r["simulations"]) for r in pool)
        return f"{1e3 * time_s / sims:.3f}" if sims else "–"

    return _task_by_planner_table(records, cell)


def _points(pool: list[dict]):
    """``(task, planner, budget, records)`` of each sweep point in ``pool``, in table order
    (task points, then planners as :func:`_planners_present` orders them, then budget)."""
    groups = _group(pool, lambda r: (_task_key(r), _planner(r), int(r["budget"])))
    order = {p: i for i, p in enumerate(_planners_present(pool))}
    tasks = _task_order(_task_key(r) for r in pool)
    for key in sorted(groups, key=lambda k: (tasks.index(k[0]), order[k[1]], k[2])):
        yield (*key, groups[key])


def depth_measures_table(records: list[dict]) -> str:
    """The depth measures of ``run_depth`` records: rows task point x planner x budget;
    mean ± SE of the true depth, of the levels and of the authors' height over the trees
    where it returns, and how many trees it fails on (never returns / BoundsError)."""
    lines = ["| Task | Planner | Calls | True depth | Levels | Authors' height | Authors' fails (cycle / bounds) |",
             "|---|---|---|---|---|---|---|"]
    for task, planner, budget, rs in _points([r for r in records if "depth" in r]):
        cells = []
        for field in ("true_depth", "levels", "authors_height"):
            values = [r["depth"][field] for r in rs if r["depth"][field] is not None]
            mean, se, n = mean_se(values)
            cells.append(f"{_fmt(mean, se)} (n={n})" if n else "–")
        cycles = sum(r["depth"]["authors_error"] == "cycle" for r in rs)
        bounds = sum(r["depth"]["authors_error"] == "bounds" for r in rs)
        cells.append(f"{cycles} / {bounds} of {len(rs)}")
        label = PLANNER_LABEL.get(planner, planner)
        lines.append(f"| {_task_label(task)} | {label} | {budget} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _class_cells(rs: list[dict], cell: str, steps: set) -> tuple[str, str]:
    """The class rank correlation (mean ± SE (n)) and the mean shared classes of one cell's
    agreement records; "–" each where no record holds them (written before the field, or a
    problem without classes). Adds the cell's rounding step to ``steps``; two steps in one
    cell are a ValueError naming it."""
    held = [r for r in rs if r.get("shared_classes") is not None]
    if not held:
        return "–", "–"
    cell_steps = {r.get("class_resolution") for r in held}
    if len(cell_steps) > 1:
        raise ValueError(f"{cell}: agreement records with class_resolution {sorted(map(str, cell_steps))}; "
                         f"one cell needs one rounding step")
    steps |= cell_steps
    rho, se, n = mean_se([r["class_rank_correlation"] for r in held if r["class_rank_correlation"] is not None])
    shared, _, _ = mean_se([r["shared_classes"] for r in held])
    return f"{_fmt(rho, se)} (n={n})", _fmt(shared, math.nan, 1)


def agreement_table(records: list[dict]) -> str:
    """The agreement of repeated searches (``run_agreement`` records): rows task point x
    planner x budget; the rate at which the searches chose the same action, the mean
    Spearman rho of their root Q ± SE (over the seeds where it is defined: n), the same for
    the class rank correlation (over classes of root actions with equal rounded features,
    :mod:`pajax.experiment.diagnostics`), the mean number of shared root actions and of shared
    classes, and the mean root visit entropy (nats). The class columns read "–" where no
    record holds them (records written before them, problems without classes); a note
    under the table names the classes' rounding step."""
    lines = ["| Task | Planner | Calls | Agreement | Rank correlation | Class rank correlation | Shared actions | "
             "Shared classes | Root entropy |", "|---|---|---|---|---|---|---|---|---|"]
    steps: set = set()
    for task, planner, budget, rs in _points([r for r in records if r.get("scope") == "agreement"]):
        agree = sum(bool(r["agree"]) for r in rs) / len(rs)
        rho, rho_se, n_rho = mean_se([r["rank_correlation"] for r in rs if r["rank_correlation"] is not None])
        shared, _, _ = mean_se([r["shared_actions"] for r in rs])
        entropy, _, _ = mean_se([h for r in rs for h in r["root_entropy"] if h is not None])
        label = PLANNER_LABEL.get(planner, planner)
        class_rho, shared_classes = _class_cells(rs, f"{_task_label(task)} {label} {budget}", steps)
        lines.append(f"| {_task_label(task)} | {label} | {budget} | {agree:.2f} (n={len(rs)}) | "
                     f"{_fmt(rho, rho_se)} (n={n_rho}) | {class_rho} | {_fmt(shared, math.nan, 1)} | "
                     f"{shared_classes} | {_fmt(entropy, math.nan)} |")
    if steps:
        lines += ["", "Classes: root actions whose features (`action_class_features`) agree after rounding to "
                  f"multiples of {', '.join(f'{x:g}' for x in sorted(steps))} (`class_resolution`)."]
    return "\n".join(lines)


def paired_table(records: list[dict], pairs: Sequence[tuple[str, str]], score: str = "total_reward") -> str:
    """Paired differences ``variant - base`` of ``score`` over the seeds both hold, per task
    point and budget: mean ± SE (n) of the per-seed differences. ``pairs``: (variant, base)
    planner columns as the score table names them (e.g. ``"pa_pomcpow (tree_parallel=8)"``,
    ``"pa_pomcpow"``, or a policy such as ``"expert"``, whose episodes pair with every
    budget's). A column of no record is a ValueError naming it."""
    value = _score_of(score)
    searching = [r for r in records if not _is_policy(r)]
    policies = [r for r in records if _is_policy(r)]
    present = set(_planners_present(searching))
    policy_names = set(_planners_present(policies))
    for variant, base in pairs:
        for name in (variant, base):
            if name not in present | policy_names:
                raise ValueError(f"--paired {variant!r} {base!r}: no planner {name!r} in the records "
                                 f"(present: {sorted(present | policy_names)})")
    by_cell = _group(searching, lambda r: (_task_key(r), _planner(r), int(r["budget"])))
    # A policy (Greedy, Expert) does not search: its episodes pair with every budget's.
    by_policy = _group(policies, lambda r: (_task_key(r), _planner(r)))
    tasks = _task_order(_task_key(r) for r in searching)
    budgets = sorted({int(r["budget"]) for r in searching})

    def column(task, name, budget):
        rows = by_policy.get((task, name), []) if name in policy_names else by_cell.get((task, name, budget), [])
        return {r["seed"]: value(r) for r in rows}

    lines = ["| Task | Calls | " + " | ".join(f"{v} − {b}" for v, b in pairs) + " |",
             "|" + "---|" * (len(pairs) + 2)]
    for task in tasks:
        for budget in budgets:
            cells = []
            for variant, base in pairs:
                a, b = column(task, variant, budget), column(task, base, budget)
                mean, se, n = mean_se([a[k] - b[k] for k in sorted(a.keys() & b.keys())])
                cells.append(f"{_fmt(mean, se)} (n={n})" if n else "–")
            if any(c != "–" for c in cells):
                lines.append(f"| {_task_label(task)} | {budget} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def split_scope(records: list[dict]) -> tuple[list[dict], list[dict]]:
    """(whole-episode records, first-step-only records of ``run_first_step`` /
    ``run_depth``); agreement records are in neither."""
    first = [r for r in records if r.get("scope") == "first_step"]
    return [r for r in records if r.get("scope") not in ("first_step", "agreement")], first


def sources_table(records: list[dict]) -> str:
    """Every cell's records: how many, from which files (``_file``, as given)."""
    lines = ["| Records | Task | Planner | Calls | n | Files |", "|---|---|---|---|---|---|"]
    groups = _group(records, _cell_key)
    order = {p: i for i, p in enumerate(_planners_present(records))}
    tasks = _task_order(_task_key(r) for r in records)
    scopes = {None: 0, "first_step": 1, "agreement": 2}
    for key in sorted(groups, key=lambda k: (scopes.get(k[0], 3), str(k[0]), tasks.index(k[1]), order[k[2]],
                                              -1 if k[3] is None else k[3])):
        scope, task, planner, budget = key
        files = collections.Counter(r.get("_file", "(given records)") for r in groups[key])
        listed = ", ".join(f"{name} ({n})" for name, n in files.items())
        label = {None: "episodes", "first_step": "first step"}.get(scope, scope)
        lines.append(f"| {label} | {_task_label(task)} | {PLANNER_LABEL.get(planner, planner)} | "
                     f"{'–' if budget is None else budget} | {len(groups[key])} | {listed} |")
    return "\n".join(lines)


def full_report(records: list[dict], score: str = "total_reward",
                pairs: Sequence[tuple[str, str]] = ()) -> str:
    """Scores (``score``, see :data:`SCORES`) and timing from whole episodes; the depth
    table from first-step-only records where there are any, else from the whole episodes'
    first steps; the depth measures and the agreement tables where records carry them;
    the records of every cell. Counts a repeated (point, seed) once and refuses
    contradictory repeats and cells of mixed settings (see the module docstring). ``pairs``
    adds :func:`paired_table` after the scores."""
    _score_of(score)
    check_settings(records)  # before the repeats are dropped: a repeat of other settings is a conflict
    records = drop_duplicates(records)
    episodes, first_steps = split_scope(records)
    parts = []
    if episodes:
        parts += [f"## Scores ({SCORES[score][0]}, mean ± SE)", score_table(episodes, score)]
    if pairs:
        parts += ["", f"## Paired differences over the seeds both hold ({SCORES[score][0]}, mean ± SE)",
                  paired_table(episodes, pairs, score)]
    depth_pool = first_steps or episodes
    if any("first_step" in r and int(r["budget"]) == 500 for r in depth_pool):
        parts += ["", "## Max tree depth of the first planning step (500 simulations)",
                  depth_table(depth_pool)]
    if any("depth" in r for r in first_steps):
        parts += ["", "## Depth measures of the first search tree (true depth: deepest observation node, "
                  "root 0; levels: action + observation nodes on the longest path; the authors' max_height)",
                  depth_measures_table(first_steps)]
    if any(r.get("scope") == "agreement" for r in records):
        parts += ["", "## Agreement of two searches from the same belief (first step)", agreement_table(records)]
    if any(not _is_policy(r) for r in episodes):
        parts += ["", "## Planning time per simulation (ms, per episode, lockstep batches)",
                  timing_table(episodes)]
    if records:
        parts += ["", "## Records of every cell (files and counts)", sources_table(records)]
    return "\n".join(parts).strip("\n")


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (``python -m experiments.report``, the module docstring's usage);
    0, 2 for bad records or arguments, 141 when the reader closed the pipe."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("jsonl", nargs="+")
    parser.add_argument("--out", help="also write the markdown here")
    parser.add_argument("--score", choices=sorted(SCORES), default="total_reward",
                        help="the score table's figure: total_reward (Table 1), discounted_return (the "
                             "authors' protocol), loss = -total reward (Table 2) or discounted_loss = "
                             "-discounted return (Table 2, the authors' protocol)")
    parser.add_argument("--paired", nargs=2, action="append", default=[], metavar=("VARIANT", "BASE"),
                        help="also a table of per-seed differences VARIANT - BASE (planner columns as the "
                             "score table names them, e.g. 'pa_pomcpow (tree_parallel=8)' pa_pomcpow); "
                             "repeatable")
    args = parser.parse_args(argv)
    try:
        text = full_report(load_records(args.jsonl), score=args.score, pairs=[tuple(p) for p in args.paired])
    except (ValueError, OSError) as err:
        print(f"report: error: {err}", file=sys.stderr)
        return 2
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return _print_quietly(text)


def _print_quietly(text: str) -> int:
    """Prints ``text``; 0, or 141 (128 + SIGPIPE, as a UNIX tool's) without a traceback
    when the reader closed the pipe (``| head``)."""
    try:
        print(text)
        sys.stdout.flush()
    except BrokenPipeError:
        # Python flushes stdout again at exit: point it at /dev/null so that flush is quiet.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return 141
    return 0

