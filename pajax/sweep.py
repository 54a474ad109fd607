"""Resumable seed sweeps: a grid of (task, planner, budget) x seeds -> JSONL.

A sweep spec (JSON or TOML) names a *runner* by import path and the grid to run::

    name = "sensor_small"
    runner = "experiments.sensor_runner:run"
    tasks = [{name = "sensor_placement", grid = 20}]
    planners = [{name = "pomcpow"}, {name = "pa_pomcpow", lambdas = [0.0, 0.5, 1.0]}]
    budgets = [100, 1000]               # simulator calls per planning step
    seeds = {start = 0, count = 100}    # or an explicit list: [0, 1, 2]
    batch_size = 8                      # episodes per runner call, run in lockstep
    output = "results/sensor_small.jsonl"
    # validate = "module:function"      # optional, see below

The runner is ``runner(task, planner, budget, seeds) -> list[dict]``, one record per
seed, in order. Before anything runs, the sweep checks the spec and calls a
``validate(task, planner, budget)`` on every point, so a malformed config fails up
front. The validator is the spec's ``validate`` path, else the runner's ``validate``
attribute, else a ``validate`` function in the runner's module; it raises
``ValueError`` for a bad point.

Each record is the runner's figures plus: sweep, point (a stable hash of the
canonical JSON of task, planner and budget), runner, task, planner, budget, seed,
pajax_version, timestamp and host. The unit of work is (point, seed): killed at any
moment and restarted, a sweep reads its output, repairs a partial last line, and
runs only the missing episodes (see :mod:`pajax.sweep_store`). Batches are ordered
seed-chunk first, so a stopped sweep has about as many seeds at every point.

Command line (also the ``pajax-sweep`` script)::

    python -m pajax.sweep run SPEC [--output PATH] [--backend local|ray]
        [--address ADDR] [--batch-size B] [--only FIELD=VALUE ...]
        [--max-points N] [--no-progress]
    python -m pajax.sweep status SPEC [--output PATH] [--only ...] [--max-points N]

Exit codes: 0 done, 1 a runner failed, 2 bad spec or arguments (nothing ran),
3 the output is locked by another running sweep, 130 interrupted.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import hashlib
import json
import math
import os
import sys
import tomllib
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from tqdm import tqdm

from pajax.sweep_backends import (
    BACKENDS,
    Batch,
    SweepPoint,
    import_callable,
    make_backend,
)
from pajax.sweep_store import OutputLockedError, open_output, read_records

__all__ = [
    "MAX_SEED",
    "PointStatus",
    "SpecError",
    "SweepSpec",
    "SweepSummary",
    "check_points",
    "grid_points",
    "load_spec",
    "main",
    "parse_spec",
    "plan_batches",
    "point_id",
    "run_sweep",
    "select_points",
    "sweep_status",
]

MAX_SEED = 2**32 - 1  # jax.random.key(seed) wraps larger seeds onto smaller ones
_REQUIRED_KEYS = ("name", "runner", "tasks", "planners", "budgets", "seeds", "output")
_OPTIONAL_KEYS = ("batch_size", "validate")
_FILTER_FIELDS = ("task", "planner", "budget", "point")
_MISSING = object()  # a config key a filter names but the point lacks


class SpecError(ValueError):
    """A malformed sweep spec or argument, found before anything runs."""


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec. Build it with :func:`parse_spec` or :func:`load_spec`.

    Attributes:
        name: the sweep's name, written into every record.
        runner: the runner's import path, ``"module:function"``.
        tasks: task configs, each with a ``name``.
        planners: planner configs, each with a ``name``.
        budgets: simulator calls per planning step, positive.
        seeds: distinct seeds in ``[0, MAX_SEED]``, in run order.
        output: the JSONL file.
        batch_size: B, the most seeds one runner call receives.
        validate: the validator's import path, or None to look it up by the runner.
    """

    name: str
    runner: str
    tasks: tuple[dict[str, Any], ...]
    planners: tuple[dict[str, Any], ...]
    budgets: tuple[int, ...]
    seeds: tuple[int, ...]
    output: str
    batch_size: int = 1
    validate: str | None = None


class PointStatus(NamedTuple):
    """How many of a point's episodes the output holds."""

    point: SweepPoint
    done: int
    total: int


class SweepSummary(NamedTuple):
    """What :func:`run_sweep` did.

    Attributes:
        total: episodes in the selected grid.
        done_before: of those, already in the output when the sweep started.
        ran: episodes run and written by this call.
        output: the JSONL file.
    """

    total: int
    done_before: int
    ran: int
    output: str


def _canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def point_id(task: Mapping[str, Any], planner: Mapping[str, Any], budget: int) -> str:
    """Stable id of a grid point: 16 hex digits of the SHA-256 of its canonical JSON.

    Key order does not matter; ``1`` and ``1.0`` are different values.
    """
    text = _canonical_json({"task": task, "planner": planner, "budget": budget})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_int(value: Any, field: str, minimum: int, maximum: int | None = None) -> int:
    if (
        not _is_int(value)
        or value < minimum
        or (maximum is not None and value > maximum)
    ):
        bound = f"in [{minimum}, {maximum}]" if maximum is not None else f">= {minimum}"
        raise SpecError(f"{field} must be an integer {bound}, got {value!r}")
    return value


def _check_str(value: Any, field: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise SpecError(f"{field} must be a non-empty string, got {value!r}")
    return value


def _check_import_path(value: Any, field: str) -> str:
    _check_str(value, field)
    module, sep, attribute = value.partition(":")
    if not (sep and module and attribute):
        raise SpecError(f"{field} must be 'module:function', got {value!r}")
    return value


def _check_json_value(value: Any, field: str) -> None:
    """Config values must be plain, finite JSON (they are hashed and written)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise SpecError(f"{field} must be finite, got {value!r}")
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise SpecError(f"{field} has a non-string key {key!r}")
            _check_json_value(item, f"{field}.{key}")
    elif isinstance(value, list):
        for index, item in enumerate(value):
            _check_json_value(item, f"{field}[{index}]")
    elif not (value is None or isinstance(value, (str, int, float))):
        raise SpecError(f"{field} must be JSON (got a {type(value).__name__})")


def _check_list(value: Any, field: str) -> list[Any]:
    if not isinstance(value, list) or not value:
        raise SpecError(f"{field} must be a non-empty list, got {value!r}")
    return value


def _check_distinct(items: Sequence[Any], field: str) -> None:
    seen: dict[str, int] = {}
    for index, item in enumerate(items):
        key = _canonical_json(item)
        if key in seen:
            raise SpecError(f"{field}[{index}] duplicates {field}[{seen[key]}]")
        seen[key] = index


def _check_configs(value: Any, field: str) -> tuple[dict[str, Any], ...]:
    """A non-empty list of distinct JSON objects, each with a string ``name``."""
    configs = _check_list(value, field)
    for index, config in enumerate(configs):
        if not isinstance(config, dict):
            raise SpecError(f"{field}[{index}] must be a table/object, got {config!r}")
        _check_str(config.get("name"), f"{field}[{index}].name")
        _check_json_value(config, f"{field}[{index}]")
    _check_distinct(configs, field)
    return tuple(copy.deepcopy(configs))


def _check_budgets(value: Any) -> tuple[int, ...]:
    budgets = _check_list(value, "budgets")
    for index, budget in enumerate(budgets):
        _check_int(budget, f"budgets[{index}]", 1)
    _check_distinct(budgets, "budgets")
    return tuple(budgets)


def _check_seeds(value: Any) -> tuple[int, ...]:
    """An explicit list of seeds, or ``{"start": S, "count": N}``."""
    if isinstance(value, dict):
        if set(value) != {"start", "count"}:
            raise SpecError(
                f"seeds as a table needs exactly the keys 'start' and 'count', "
                f"got {sorted(value)}"
            )
        start = _check_int(value["start"], "seeds.start", 0, MAX_SEED)
        count = _check_int(value["count"], "seeds.count", 1, MAX_SEED + 1 - start)
        return tuple(range(start, start + count))
    seeds = _check_list(value, "seeds")
    for index, seed in enumerate(seeds):
        _check_int(seed, f"seeds[{index}]", 0, MAX_SEED)
    _check_distinct(seeds, "seeds")
    return tuple(seeds)


def parse_spec(raw: Mapping[str, Any]) -> SweepSpec:
    """Checks a sweep spec's structure and returns it as a :class:`SweepSpec`.

    Args:
        raw: the spec as read from JSON/TOML (keys as in the module docstring).

    Raises:
        SpecError: unknown or missing keys, empty lists, bad or duplicate seeds,
            non-positive budgets or batch size, configs without a name, ...
    """
    if not isinstance(raw, Mapping):
        raise SpecError(
            f"a sweep spec must be a table/object, got {type(raw).__name__}"
        )
    unknown = sorted(set(raw) - set(_REQUIRED_KEYS) - set(_OPTIONAL_KEYS))
    if unknown:
        raise SpecError(
            f"unknown spec keys {unknown}; allowed: "
            f"{sorted(_REQUIRED_KEYS + _OPTIONAL_KEYS)}"
        )
    missing = [key for key in _REQUIRED_KEYS if key not in raw]
    if missing:
        raise SpecError(f"missing spec keys {missing}")
    validate = raw.get("validate")
    return SweepSpec(
        name=_check_str(raw["name"], "name"),
        runner=_check_import_path(raw["runner"], "runner"),
        tasks=_check_configs(raw["tasks"], "tasks"),
        planners=_check_configs(raw["planners"], "planners"),
        budgets=_check_budgets(raw["budgets"]),
        seeds=_check_seeds(raw["seeds"]),
        output=_check_str(raw["output"], "output"),
        batch_size=_check_int(raw.get("batch_size", 1), "batch_size", 1),
        validate=None if validate is None else _check_import_path(validate, "validate"),
    )


def _reject_constant(name: str) -> None:
    raise SpecError(f"spec contains {name}; values must be finite")


def _read_spec_file(path: str) -> dict[str, Any]:
    """Reads a ``.json`` or ``.toml`` spec file."""
    if not os.path.isfile(path):
        raise SpecError(f"spec file {path!r} does not exist")
    suffix = os.path.splitext(path)[1].lower()
    try:
        if suffix == ".toml":
            with open(path, "rb") as handle:
                return tomllib.load(handle)
        if suffix == ".json":
            with open(path, encoding="utf-8") as handle:
                return json.load(handle, parse_constant=_reject_constant)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        raise SpecError(f"spec file {path!r} does not parse: {err}") from err
    raise SpecError(f"spec file {path!r} must end in .json or .toml")


def load_spec(
    path: str | os.PathLike[str], overrides: Mapping[str, Any] | None = None
) -> SweepSpec:
    """Reads, overrides and checks a spec file.

    Args:
        path: a ``.json`` or ``.toml`` file.
        overrides: top-level keys replacing the file's (e.g. ``{"output": ...}``).

    Raises:
        SpecError: the file is missing, does not parse, or the spec is malformed.
    """
    raw = _read_spec_file(os.fspath(path))
    return parse_spec({**raw, **(overrides or {})})


def grid_points(spec: SweepSpec) -> list[SweepPoint]:
    """All points of the grid, tasks x planners x budgets, in that nesting order."""
    return [
        SweepPoint(point_id(task, planner, budget), task, planner, budget)
        for task in spec.tasks
        for planner in spec.planners
        for budget in spec.budgets
    ]


def _parse_filter(text: str) -> tuple[str, Any]:
    """``"field=value"`` -> (field, value); the value is JSON when it parses."""
    field, sep, value = text.partition("=")
    base, dot, key = field.strip().partition(".")
    valid_key = not dot or (base in ("task", "planner") and key)
    if not sep or base not in _FILTER_FIELDS or not valid_key:
        raise SpecError(
            f"--only {text!r}: expected FIELD=VALUE with FIELD one of "
            f"{_FILTER_FIELDS}, task.KEY or planner.KEY"
        )
    try:
        return field.strip(), json.loads(value)
    except json.JSONDecodeError:
        return field.strip(), value


def _point_value(point: SweepPoint, field: str) -> Any:
    """The value a filter field names: task/planner mean their ``name``."""
    base, _, key = field.partition(".")
    if base == "point":
        return point.point_id
    if base == "budget":
        return point.budget
    config = point.task if base == "task" else point.planner
    return config.get(key or "name", _MISSING)


def select_points(
    points: Sequence[SweepPoint],
    only: Sequence[str] = (),
    max_points: int | None = None,
) -> list[SweepPoint]:
    """Keeps the points matching every filter field (any of a field's values).

    Args:
        points: grid points, in order.
        only: filters ``"FIELD=VALUE"``: ``task=NAME``, ``planner=NAME``,
            ``budget=N``, ``point=ID``, ``task.KEY=VALUE``, ``planner.KEY=VALUE``.
        max_points: keep at most this many (the first) matching points.

    Raises:
        SpecError: a malformed filter, filters matching nothing, bad max_points.
    """
    wanted: dict[str, list[Any]] = {}
    for text in only:
        field, value = _parse_filter(text)
        wanted.setdefault(field, []).append(value)
    selected = [
        point
        for point in points
        if all(_point_value(point, f) in values for f, values in wanted.items())
    ]
    if not selected:
        raise SpecError(f"--only {list(only)} matches no point of the grid")
    if max_points is not None:
        selected = selected[: _check_int(max_points, "max_points", 1)]
    return selected


def _find_validator(spec: SweepSpec, runner: Any):
    """The spec's validator, else the runner's attribute, else its module's."""
    if spec.validate is not None:
        return _import(spec.validate, "validate")
    attribute = getattr(runner, "validate", None)
    if callable(attribute):
        return attribute
    sibling = f"{spec.runner.partition(':')[0]}:validate"
    try:
        return import_callable(sibling)
    except ValueError:
        return None


def _import(path: str, field: str):
    try:
        return import_callable(path)
    except ValueError as err:
        raise SpecError(f"{field}: {err}") from err


def _describe(point: SweepPoint) -> str:
    return (
        f"point {point.point_id} (task {point.task['name']!r}, planner "
        f"{point.planner['name']!r}, budget {point.budget})"
    )


def check_points(spec: SweepSpec, points: Sequence[SweepPoint]) -> None:
    """Imports the runner and calls the validator on every point; runs nothing.

    Raises:
        SpecError: the runner is not importable, or the validator rejects a point.
    """
    runner = _import(spec.runner, "runner")
    validator = _find_validator(spec, runner)
    if validator is None:
        return
    for point in points:
        try:
            validator(
                copy.deepcopy(point.task), copy.deepcopy(point.planner), point.budget
            )
        except (ValueError, TypeError, KeyError) as err:
            raise SpecError(f"{_describe(point)}: {err}") from err


def _done_keys(records: Sequence[Mapping[str, Any]], spec: SweepSpec) -> set:
    """(point id, seed) of the records already written; refuses another sweep's."""
    keys = set()
    for number, record in enumerate(records, start=1):
        if not isinstance(record.get("point"), str) or not _is_int(record.get("seed")):
            raise SpecError(
                f"output {spec.output!r}: record {number} has no "
                f"point/seed; it is not a sweep output"
            )
        if record.get("sweep") != spec.name:
            raise SpecError(
                f"output {spec.output!r} holds records of sweep "
                f"{record.get('sweep')!r}, not {spec.name!r}; use another output"
            )
        keys.add((record["point"], record["seed"]))
    return keys


def plan_batches(
    spec: SweepSpec, points: Sequence[SweepPoint], done: set
) -> list[Batch]:
    """The missing episodes, in batches of at most B seeds of one point.

    Batches are ordered by seed chunk, then point: every point gets its first B
    missing seeds before any point gets more.

    Args:
        spec: the sweep (seeds in order, batch size B).
        points: the selected grid points.
        done: (point id, seed) pairs already in the output.
    """
    chunked = []
    for point in points:
        missing = [s for s in spec.seeds if (point.point_id, s) not in done]
        chunks = [
            missing[i : i + spec.batch_size]
            for i in range(0, len(missing), spec.batch_size)
        ]
        chunked.append([Batch(spec.name, spec.runner, point, tuple(c)) for c in chunks])
    depth = max((len(c) for c in chunked), default=0)
    return [c[i] for i in range(depth) for c in chunked if i < len(c)]


def run_sweep(
    spec: SweepSpec,
    *,
    backend: str | Any = "local",
    address: str | None = None,
    only: Sequence[str] = (),
    max_points: int | None = None,
    progress: bool = True,
) -> SweepSummary:
    """Runs the missing episodes of a sweep and appends their records to its output.

    Everything is checked (spec, filters, runner, every point's validation, the
    existing output) before the first episode runs.

    Args:
        spec: the sweep.
        backend: ``"local"`` (default), ``"ray"``, or an object with
            ``run(batches) -> iterator of (batch, records)``.
        address: the Ray cluster's address (ray backend; None: a local instance).
        only: point filters, see :func:`select_points`.
        max_points: run at most this many points.
        progress: show a progress bar on stderr.

    Returns:
        A :class:`SweepSummary`.

    Raises:
        SpecError: anything found malformed before running.
        OutputLockedError: another sweep is writing to the output.
    """
    grid = grid_points(spec)
    points = select_points(grid, only, max_points)
    check_points(spec, grid)
    if isinstance(backend, str):
        try:
            backend = make_backend(backend, address)
        except (ValueError, ImportError) as err:
            raise SpecError(f"backend: {err}") from err
    total = len(points) * len(spec.seeds)
    try:
        output = open_output(spec.output)
    except ValueError as err:
        raise SpecError(str(err)) from err
    with output:
        done = _done_keys(output.records, spec)
        batches = plan_batches(spec, points, done)
        done_before = total - sum(len(b.seeds) for b in batches)
        with tqdm(
            total=total,
            initial=done_before,
            desc=spec.name,
            unit="ep",
            disable=not progress,
            file=sys.stderr,
            dynamic_ncols=True,
        ) as bar:
            for _, records in backend.run(batches):
                output.append(records)
                bar.update(len(records))
    return SweepSummary(total, done_before, total - done_before, spec.output)


def sweep_status(
    spec: SweepSpec, only: Sequence[str] = (), max_points: int | None = None
) -> list[PointStatus]:
    """Done/total episodes per selected point, read from the output (not locked)."""
    points = select_points(grid_points(spec), only, max_points)
    done = _done_keys(read_records(spec.output), spec)
    return [
        PointStatus(
            p, sum((p.point_id, s) in done for s in spec.seeds), len(spec.seeds)
        )
        for p in points
    ]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pajax-sweep", description=__doc__.split("\n")[0]
    )
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run the missing episodes of a sweep")
    status = commands.add_parser("status", help="done/total episodes per point")
    for sub in (run, status):
        sub.add_argument("spec", help="sweep spec, .json or .toml")
        sub.add_argument("--output", help="JSONL output (overrides the spec)")
        sub.add_argument(
            "--only",
            action="append",
            default=[],
            metavar="FIELD=VALUE",
            help="keep matching points (task=, planner=, budget=, "
            "point=, task.KEY=, planner.KEY=); repeatable",
        )
        sub.add_argument("--max-points", type=int, help="at most this many points")
    run.add_argument("--backend", choices=BACKENDS, default="local")
    run.add_argument("--address", help="Ray cluster address (ray backend)")
    run.add_argument("--batch-size", type=int, help="episodes per runner call (B)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _spec_from_args(args: argparse.Namespace) -> SweepSpec:
    overrides = {"output": args.output, "batch_size": getattr(args, "batch_size", None)}
    return load_spec(args.spec, {k: v for k, v in overrides.items() if v is not None})


def _print_status(statuses: Sequence[PointStatus]) -> None:
    print(f"{'point':16}  {'task':20}  {'planner':20}  {'budget':>8}  done/total")
    for point, done, total in statuses:
        print(
            f"{point.point_id:16}  {point.task['name']:20}  "
            f"{point.planner['name']:20}  {point.budget:>8}  {done}/{total}"
        )
    print(f"total {sum(s.done for s in statuses)}/{sum(s.total for s in statuses)}")


def _command(args: argparse.Namespace) -> None:
    spec = _spec_from_args(args)
    if args.command == "status":
        _print_status(sweep_status(spec, args.only, args.max_points))
        return
    if args.address is not None and args.backend != "ray":
        raise SpecError("--address needs --backend ray")
    summary = run_sweep(
        spec,
        backend=args.backend,
        address=args.address,
        only=args.only,
        max_points=args.max_points,
        progress=not args.no_progress,
    )
    print(
        f"sweep {spec.name!r}: ran {summary.ran} episodes, {summary.done_before} "
        f"were done, {summary.total} in all -> {summary.output}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (see the module docstring)."""
    args = _parser().parse_args(argv)
    try:
        _command(args)
    except SpecError as err:
        print(f"pajax-sweep: error: {err}", file=sys.stderr)
        return 2
    except OutputLockedError as err:
        print(f"pajax-sweep: error: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("pajax-sweep: interrupted; run again to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
