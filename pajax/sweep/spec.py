"""The sweep spec: a grid of (task, planner, budget) x seeds, and its validation.

A sweep spec (JSON or TOML) names a *runner* by import path and the grid to run::

    name = "sensor_small"
    runner = "pajax.experiment.runner:run"
    tasks = [{name = "sensor_placement", grid = 20}]
    planners = [{name = "pomcpow"}, {name = "pa_pomcpow", lambdas = [0.0, 0.5, 1.0]}]
    budgets = [100, 1000]               # simulator calls per planning step
    seeds = {start = 0, count = 100}    # or an explicit list: [0, 1, 2]
    batch_size = 8                      # episodes per runner call, run in lockstep
    output = "results/sensor_small.jsonl"
    # validate = "module:function"      # optional, see below

Sizes have documented caps, checked before anything runs: a budget at most
:data:`MAX_BUDGET`, B at most :data:`MAX_BATCH_SIZE`, at most :data:`MAX_EPISODES`
episodes in the grid (points x seeds; a ``{"start", "count"}`` seed range is kept as a
``range``, never listed), and, where the runner gives an ``estimate(task, planner,
budget)`` (its attribute, else its module's), one batch's memory at most
:func:`memory_cap` (half the machine's memory) and its simulator calls at most
:data:`MAX_SIMULATIONS_PER_BATCH` (:func:`check_points`).

The runner is ``runner(task, planner, budget, seeds) -> list[dict]``, one record per
seed, in order; a runner that takes a keyword ``progress`` is given
``progress(steps_done, steps_total)`` to report the steps done across the batch's
episodes (local backend). Before anything runs, the sweep checks the spec and calls a
``validate(task, planner, budget)`` on every point (:func:`check_points`), so a
malformed config fails up front. The validator is the spec's ``validate`` path, else the
runner's ``validate`` attribute, else a ``validate`` function in the runner's module; it
raises ``ValueError`` for a bad point and may return the point's resolved settings (a
JSON object: every task and planner setting, defaults included), which the sweep writes
into the point's records as ``settings``.

A relative ``output`` of a spec file is resolved against the spec's *root*: the nearest
folder at or above the spec file that holds a ``pyproject.toml`` or ``.git`` (the
project; so ``experiments/specs/table1.json``'s ``results/table1/table1.jsonl`` is the
project's ``results/`` folder, whatever the current directory), else the spec file's
folder. :func:`parse_spec` resolves against its ``root`` argument (default: the current
directory). A leading ``~`` is the home folder; a path ending in ``/`` is refused (it
names a folder). ``SweepSpec.output`` is always absolute.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from typing import Any

from pajax.checks import MAX_SEED, check_int
from pajax.sweep.backends import SweepPoint, import_callable

__all__ = [
    "MAX_BATCH_SIZE",
    "MAX_BUDGET",
    "MAX_EPISODES",
    "MAX_SEED",
    "MAX_SIMULATIONS_PER_BATCH",
    "MEMORY_FRACTION",
    "SpecError",
    "SweepSpec",
    "check_points",
    "grid_points",
    "load_spec",
    "memory_cap",
    "parse_spec",
    "point_id",
    "select_points",
    "spec_root",
]

_REQUIRED_KEYS = ("name", "runner", "tasks", "planners", "budgets", "seeds", "output")
_OPTIONAL_KEYS = ("batch_size", "validate")
_FILTER_FIELDS = ("task", "planner", "budget", "point")
_MISSING = object()  # a config key a filter names but the point lacks

# Caps on a spec's sizes (SpecError, exit 2, above them). The experiments use budgets up
# to 1,000, B up to 100 and a few thousand episodes per sweep.
MAX_BUDGET = 10**6  # simulator calls per planning step
MAX_BATCH_SIZE = 4096  # B, episodes of one runner call
MAX_EPISODES = 10**6  # points x seeds of one sweep: split larger sweeps over several specs
# One batch is the unit of resuming: a kill loses the running batch. 10^9 simulator calls
# are hours to days at 10 us - 1 ms each.
MAX_SIMULATIONS_PER_BATCH = 10**9
MEMORY_FRACTION = 0.5  # of the machine's memory, the most one batch's estimate may need
MEMORY_ENV = "PAJAX_SWEEP_MEMORY"  # bytes: replaces the machine's memory in the cap
_FALLBACK_MEMORY = 8 * 2**30  # when the machine's memory cannot be read


class SpecError(ValueError):
    """A malformed sweep spec or argument, or an output or backend that cannot be used
    (the command line's exit code 2)."""


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec. Build it with :func:`parse_spec` or :func:`load_spec`.

    Attributes:
        name: the sweep's name, written into every record.
        runner: the runner's import path, ``"module:function"``.
        tasks: task configs, each with a ``name``.
        planners: planner configs, each with a ``name``.
        budgets: simulator calls per planning step, in ``[1, MAX_BUDGET]``.
        seeds: distinct seeds in ``[0, MAX_SEED]``, in run order: a ``range`` for a
            ``{"start", "count"}`` table (never listed), else a tuple.
        output: the JSONL file, an absolute path.
        batch_size: B, the most seeds one runner call receives.
        validate: the validator's import path, or None to look it up by the runner.
    """

    name: str
    runner: str
    tasks: tuple[dict[str, Any], ...]
    planners: tuple[dict[str, Any], ...]
    budgets: tuple[int, ...]
    seeds: range | tuple[int, ...]
    output: str
    batch_size: int = 1
    validate: str | None = None


def _canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def point_id(task: Mapping[str, Any], planner: Mapping[str, Any], budget: int) -> str:
    """Stable id of a grid point: 16 hex digits of the SHA-256 of its canonical JSON.

    Key order does not matter; ``1`` and ``1.0`` are different values.
    """
    text = _canonical_json({"task": task, "planner": planner, "budget": budget})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _check_int(value: Any, field: str, minimum: int, maximum: int | None = None, why: str = "") -> int:
    """``int(value)``: :func:`pajax.checks.check_int`, its ValueError a SpecError (``why``: the
    cap's reason, appended)."""
    try:
        return check_int(value, field, minimum, maximum)
    except ValueError as err:
        raise SpecError(f"{err}{why}") from None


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
    why = " (simulator calls per planning step; MAX_BUDGET)"
    budgets = [_check_int(budget, f"budgets[{index}]", 1, MAX_BUDGET, why)
               for index, budget in enumerate(_check_list(value, "budgets"))]
    _check_distinct(budgets, "budgets")
    return tuple(budgets)


def _check_seeds(value: Any) -> range | tuple[int, ...]:
    """An explicit list of seeds, or ``{"start": S, "count": N}`` (a ``range``)."""
    if isinstance(value, dict):
        if set(value) != {"start", "count"}:
            raise SpecError(
                f"seeds as a table needs exactly the keys 'start' and 'count', "
                f"got {sorted(value)}"
            )
        start = _check_int(value["start"], "seeds.start", 0, MAX_SEED)
        count = _check_int(value["count"], "seeds.count", 1, MAX_SEED + 1 - start)
        return range(start, start + count)
    seeds = [_check_int(seed, f"seeds[{index}]", 0, MAX_SEED) for index, seed in enumerate(_check_list(value, "seeds"))]
    _check_distinct(seeds, "seeds")
    return tuple(seeds)


def parse_spec(raw: Mapping[str, Any], root: str | os.PathLike[str] | None = None) -> SweepSpec:
    """Checks a sweep spec's structure and returns it as a :class:`SweepSpec`.

    Args:
        raw: the spec as read from JSON/TOML (keys as in the module docstring).
        root: the folder a relative ``output`` is resolved against (None: the current
            directory).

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
    spec = SweepSpec(
        name=_check_str(raw["name"], "name"),
        runner=_check_import_path(raw["runner"], "runner"),
        tasks=_check_configs(raw["tasks"], "tasks"),
        planners=_check_configs(raw["planners"], "planners"),
        budgets=_check_budgets(raw["budgets"]),
        seeds=_check_seeds(raw["seeds"]),
        output=_resolve_output(raw["output"], root),
        batch_size=_check_int(raw.get("batch_size", 1), "batch_size", 1, MAX_BATCH_SIZE,
                              " (episodes of one runner call; MAX_BATCH_SIZE)"),
        validate=None if validate is None else _check_import_path(validate, "validate"),
    )
    points = len(spec.tasks) * len(spec.planners) * len(spec.budgets)
    if points * len(spec.seeds) > MAX_EPISODES:
        field = "seeds.count" if isinstance(spec.seeds, range) else "seeds"
        raise SpecError(f"{field}: {len(spec.seeds):,} seeds x {points} point(s) = {points * len(spec.seeds):,} "
                        f"episodes, over the cap of {MAX_EPISODES:,} per sweep (MAX_EPISODES); split the seeds "
                        f"over several sweeps")
    return spec


def _resolve_output(value: Any, root: str | os.PathLike[str] | None) -> str:
    """The absolute output path: ``~`` expanded, a relative path joined to ``root`` (None:
    the current directory); a path ending in a separator names a folder, not a file."""
    path = _check_str(value, "output")
    if path.endswith(("/", os.sep)):
        raise SpecError(f"output must name a file, got {path!r} (a folder)")
    return os.path.abspath(os.path.join(os.fspath(root or os.getcwd()), os.path.expanduser(path)))


def _reject_constant(name: str) -> None:
    raise SpecError(f"spec contains {name}; values must be finite")


def _read_spec_file(path: str) -> dict[str, Any]:
    """Reads a ``.json`` or ``.toml`` spec file."""
    if not os.path.isfile(path):
        raise SpecError(f"spec file {path!r} does not exist")
    try:
        return _parse_spec_file(path)
    except OSError as err:
        raise SpecError(f"spec file {path!r} cannot be read: {err.strerror or err}") from err


def _parse_spec_file(path: str) -> Any:
    suffix = os.path.splitext(path)[1].lower()
    try:
        if suffix == ".toml":
            with open(path, "rb") as handle:
                return tomllib.load(handle)
        if suffix == ".json":
            with open(path, encoding="utf-8") as handle:
                return json.load(handle, parse_constant=_reject_constant)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise SpecError(f"spec file {path!r} does not parse: {err}") from err
    raise SpecError(f"spec file {path!r} must end in .json or .toml")


def spec_root(path: str | os.PathLike[str]) -> str:
    """The folder a spec file's relative ``output`` resolves against: the nearest folder
    at or above the file holding ``pyproject.toml`` or ``.git``, else the file's folder."""
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    candidate = folder
    while True:
        if any(os.path.exists(os.path.join(candidate, name)) for name in ("pyproject.toml", ".git")):
            return candidate
        parent = os.path.dirname(candidate)
        if parent == candidate:
            return folder
        candidate = parent


def load_spec(
    path: str | os.PathLike[str], overrides: Mapping[str, Any] | None = None
) -> SweepSpec:
    """Reads, overrides and checks a spec file.

    Args:
        path: a ``.json`` or ``.toml`` file.
        overrides: top-level keys replacing the file's (e.g. ``{"output": ...}``); a
            relative ``output`` among them resolves against the current directory.

    Raises:
        SpecError: the file is missing, does not parse, or the spec is malformed.
    """
    raw = _read_spec_file(os.fspath(path))
    if not isinstance(raw, Mapping):
        raise SpecError(f"spec file {os.fspath(path)!r}: a sweep spec must be a table/object, "
                        f"got {type(raw).__name__}")
    overrides = dict(overrides or {})
    if isinstance(overrides.get("output"), str) and overrides["output"].strip():
        overrides["output"] = _resolve_output(overrides["output"], None)  # a command-line path: the current directory's
    return parse_spec({**raw, **overrides}, root=spec_root(path))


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


def _settings_json(settings: Any, point: SweepPoint) -> Any:
    """A validator's resolved settings as strict JSON (None: the validator gave none)."""
    if settings is None:
        return None
    if not isinstance(settings, Mapping):
        raise SpecError(f"{_describe(point)}: the validator returned a {type(settings).__name__}, "
                        f"not None or the resolved settings (a JSON object)")
    try:
        return json.loads(json.dumps(settings, allow_nan=False))
    except (TypeError, ValueError) as err:
        raise SpecError(f"{_describe(point)}: the validator's resolved settings are not strict JSON ({err})") from err


def _machine_memory() -> tuple[int, str]:
    """(bytes, where from): ``$PAJAX_SWEEP_MEMORY``, else the physical memory
    (``os.sysconf``, else ``/proc/meminfo``), else 8 GiB."""
    text = os.environ.get(MEMORY_ENV)
    if text is not None:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise SpecError(f"${MEMORY_ENV} must be a positive number of bytes, got {text!r}")
        return int(value), f"${MEMORY_ENV}"
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "this machine's memory"
    except (ValueError, OSError, AttributeError):
        pass
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemTotal:"):
                    return int(line.split()[1]) * 1024, "this machine's memory"
    except (OSError, ValueError, IndexError):
        pass
    return _FALLBACK_MEMORY, "an assumed memory (unreadable here)"


def memory_cap() -> tuple[int, str]:
    """(bytes, description): the most one batch's estimated memory may need,
    :data:`MEMORY_FRACTION` of the machine's memory (``$PAJAX_SWEEP_MEMORY`` bytes
    replace the machine's, e.g. for a Ray cluster's workers)."""
    total, source = _machine_memory()
    return int(MEMORY_FRACTION * total), f"{MEMORY_FRACTION:.0%} of {source}, {_gb(total)}"


def _gb(size: float) -> str:
    return f"{size / 1e9:.3g} GB" if size >= 1e9 else f"{size / 1e6:.3g} MB"


def _find_estimate(spec: SweepSpec, runner: Any):
    """The runner's ``estimate`` attribute, else its module's ``estimate`` (None: neither)."""
    attribute = getattr(runner, "estimate", None)
    if callable(attribute):
        return attribute
    try:
        return import_callable(f"{spec.runner.partition(':')[0]}:estimate")
    except ValueError:
        return None


def _check_size(spec: SweepSpec, point: SweepPoint, estimate: Mapping[str, Any], cap: tuple[int, str]) -> None:
    """SpecError naming the field and the estimate when one batch of ``point`` needs more
    memory than ``cap`` or more simulator calls than :data:`MAX_SIMULATIONS_PER_BATCH`."""
    if not isinstance(estimate, Mapping):
        raise SpecError(f"{_describe(point)}: the runner's estimate returned a {type(estimate).__name__}, not a dict")
    batch = min(spec.batch_size, len(spec.seeds))
    field = str(estimate.get("field", "task"))
    per_episode = int(estimate.get("bytes_per_episode", 0))
    need = int(estimate.get("bytes_shared", 0)) + batch * per_episode
    limit, source = cap
    if need > limit:
        one = need - (batch - 1) * per_episode
        culprit = "batch_size" if batch > 1 and one <= limit else field
        fits = f"; batch_size {max(1, (limit - one) // per_episode + 1)} would fit" if culprit == "batch_size" else ""
        raise SpecError(f"{_describe(point)}: {culprit}: one batch of {batch} episode(s) needs about {_gb(need)} "
                        f"({_gb(per_episode)} per episode, estimated from {field}), over the cap of {_gb(limit)} "
                        f"({source}){fits}")
    simulations = batch * int(estimate.get("simulations_per_episode", 0))
    if simulations > MAX_SIMULATIONS_PER_BATCH:
        raise SpecError(f"{_describe(point)}: budget: one batch of {batch} episode(s) makes about {simulations:.3g} "
                        f"simulator calls (budget {point.budget} x steps x B), over the cap of "
                        f"{MAX_SIMULATIONS_PER_BATCH:.0e} per batch (MAX_SIMULATIONS_PER_BATCH); lower the budget "
                        f"or batch_size")


def _call_point(function, point: SweepPoint, what: str) -> Any:
    """``function(task, planner, budget)`` on copies; its ValueError, TypeError or KeyError
    as a SpecError naming the point."""
    try:
        return function(copy.deepcopy(point.task), copy.deepcopy(point.planner), point.budget)
    except (ValueError, TypeError, KeyError) as err:
        raise SpecError(f"{_describe(point)}: {what}{err}") from err


def check_points(spec: SweepSpec, points: Sequence[SweepPoint]) -> list[SweepPoint]:
    """Imports the runner and calls the validator on every point, then the runner's
    ``estimate`` if it has one (the sizes of one batch, :func:`memory_cap`); runs nothing.

    ``estimate(task, planner, budget)`` (the runner's attribute, else its module's) returns
    ``{"bytes_per_episode", "bytes_shared", "simulations_per_episode", "field"}``: the
    memory one episode and one batch's shared data need, the simulator calls of one
    episode, and the setting that drives them (named in the error).

    Returns:
        The points with their resolved ``settings`` (what the validator returned; None
        without a validator or when it returns None).

    Raises:
        SpecError: the runner is not importable, the validator rejects a point, or one
            batch of a point would need more memory or simulator calls than the caps.
    """
    runner = _import(spec.runner, "runner")
    validator = _find_validator(spec, runner)
    estimate = _find_estimate(spec, runner)
    cap = memory_cap() if estimate is not None else None
    checked = []
    for point in points:
        settings = None if validator is None else _call_point(validator, point, "")
        if estimate is not None:
            _check_size(spec, point, _call_point(estimate, point, "estimate: "), cap)
        checked.append(point._replace(settings=_settings_json(settings, point)))
    return checked
