"""The task and planner registries that every experiment builds from.

A sweep point names a task (``{"name": "sensor_placement", "grid": 25, ...}``) and a
planner (``{"name": "pa_pomcpow", ...}``); the rest of each dict are overrides. This
module turns them into a problem and a planner config (or a policy):

* **tasks**: ``TASKS`` maps a task name to the module of its experiment config, which
  exports ``TASK``, a :class:`TaskEntry` (how to build the problem from overrides, the
  task's planner overrides with their sources, its baseline policies, its episode
  length, its row label in reports). Adding a task = a config module + one line here.
* **presets**: a task dict may name a protocol, ``{"name": "sensor_placement", "grid":
  50, "preset": "authors"}``: the task's ``make_problem`` applies the preset's task
  settings and the planners get the preset's overrides (``TaskEntry.presets``) instead
  of the task's default ones; a spec's planner dict still overrides both.
* **planners**: ``PLANNER_ENTRIES`` maps a planner name to a :class:`PlannerEntry` (its
  config class, its JSON-only options and their translation, whether it takes
  ``params_from``), ``PLANNERS`` to the config class alone; the planner dicts of a spec
  hold the config's fields (JSON values) plus, for PA-POMCPOW, the JSON forms of its typed
  options: ``method`` ("subset" / "priority" / "gumbel"), ``tie_break`` ("random" /
  "index"), ``priority_chunk`` (int), ``gumbel_k`` (int), ``temperature`` (float) and
  ``record_grad`` (bool) of the Gumbel method, ``dynamic`` (``{"reserve", "min_visits",
  "margin", "max_revisions"}``, any subset: the method's rule wrapped in a
  :class:`~pajax.search.DynamicSubset`), ``score`` (``"paper"`` or ``{"name": "linear",
  "features": [...], "weights": [[...], [...]]}``), ``params_from`` (the path of a
  training run's ``params.json``, relative to the project root: its learned score and
  Gumbel settings, see :func:`learned_planner`) and ``next`` ("best" / "uniform");
  ``tree_parallel`` (int, default 1) runs that many simulations of a tree concurrently (a
  different search: see :mod:`pajax.search.driver`). A task's policies (Greedy, Expert) are
  planners too, with no settings.

Defaults live in the dataclasses only; a task's ``planner_overrides`` and the spec hold
overrides, so a record's task and planner dicts are its exact settings.
"""

from __future__ import annotations

import dataclasses
import enum
import importlib
import json
import math
import pathlib
from typing import Any, Callable, Mapping, NamedTuple

import numpy as np

from pajax.policies import FunctionPolicy
from pajax.search import (
    DynamicSubset,
    GumbelSelection,
    LinearScore,
    PaperScore,
    PAPOMCPOWConfig,
    POMCPConfig,
    POMCPOWConfig,
    PrioritySelection,
    SubsetSelection,
    TieBreak,
    next_best,
    next_uniform,
)

__all__ = ["PLANNERS", "PLANNER_ENTRIES", "PROJECT_ROOT", "PlannerEntry", "TASKS", "TaskEntry", "build",
           "describe_task", "learned_planner", "make_planner", "planner_names", "task_entry", "to_json"]

TASKS: dict[str, str] = {
    "sensor_placement": "experiments.sensor_config",
    "wildfire": "experiments.wildfire_config",
    "tiger": "experiments.tiger_config",
}

_NEXT_RULES = {"best": next_best, "uniform": next_uniform}


@dataclasses.dataclass(frozen=True)
class TaskEntry:
    """What the experiments need to know of one task.

    Attributes:
        name: the registry name.
        make_problem: ``make_problem(**overrides) -> Problem`` (a spec's task dict without
            ``name``).
        planner_overrides: ``{planner name: {field: value}}``, the task's experiment
            settings of each planner (each with its source in the config module).
        policies: ``{name: fn(problem, belief) -> action}``, the task's baselines.
        max_steps: ``max_steps(problem) -> int``, the episode length limit.
        label: ``label(task dict) -> str``, the row label of a task point in reports.
        presets: ``{preset name: {planner name: {field: value}}}``: the planner
            overrides of each named protocol (a task dict's ``"preset"``), used instead of
            ``planner_overrides``; ``make_problem`` receives ``preset=`` and applies the
            preset's task settings.
    """

    name: str
    make_problem: Callable[..., Any]
    planner_overrides: Mapping[str, Mapping[str, Any]]
    policies: Mapping[str, Callable]
    max_steps: Callable[[Any], int]
    label: Callable[[Mapping[str, Any]], str]
    presets: Mapping[str, Mapping[str, Mapping[str, Any]]] = dataclasses.field(default_factory=dict)

    def overrides_for(self, preset: str | None) -> Mapping[str, Mapping[str, Any]]:
        """The planner overrides of ``preset`` (``None``: the task's default ones);
        ValueError naming ``task.preset`` for an unknown one."""
        if preset is None:
            return self.planner_overrides
        if preset not in self.presets:
            raise ValueError(f"task.preset: unknown preset {preset!r} for {self.name}; "
                             f"expected one of {sorted(self.presets)}")
        return self.presets[preset]


def describe_task(task: Mapping[str, Any], shown: tuple[str, ...], head: str) -> str:
    """A report label: ``head``, then every task setting not in ``shown`` (nor ``name``)."""
    rest = [f"{k}={task[k]}" for k in sorted(task) if k not in shown and k != "name"]
    return ", ".join([head, *rest])


def task_entry(name: str) -> TaskEntry:
    """The registered task ``name`` (ValueError naming ``task.name`` if unknown)."""
    if name not in TASKS:
        raise ValueError(f"task.name: unknown task {name!r}; expected one of {sorted(TASKS)}")
    return importlib.import_module(TASKS[name]).TASK


def planner_names(task: str) -> tuple[str, ...]:
    """The planners a task can run: the searching planners, then the task's policies."""
    return tuple(PLANNERS) + tuple(task_entry(task).policies)


_GUMBEL_OPTIONS = {"gumbel_k": "k", "temperature": "temperature", "record_grad": "grad"}
_DYNAMIC_FIELDS = ("reserve", "min_visits", "margin", "max_revisions")


def _named_error(prefix: str, build: Callable[[], Any], names: Mapping[str, str] | None = None) -> Any:
    """``build()``; a ValueError's message gets ``prefix`` and its leading field name the
    spec's name for it (``names``: {field: JSON option})."""
    try:
        return build()
    except ValueError as err:
        field, _, rest = str(err).partition(" ")
        field = (names or {}).get(field, field)
        raise ValueError(f"{prefix}{field} {rest}") from None


def _gumbel(options: dict[str, Any]) -> GumbelSelection:
    names = {v: k for k, v in _GUMBEL_OPTIONS.items()}
    return _named_error("planner.", lambda: GumbelSelection(**{_GUMBEL_OPTIONS[k]: v for k, v in options.items()}),
                        names)


def _subset_or_priority(method, tie_break, chunk):
    """The subset / priority rule of the JSON options (``None``: the config's default)."""
    if method == "priority":
        if tie_break is not None:
            raise ValueError("planner.tie_break: the priority method always breaks ties by the lowest id")
        return PrioritySelection() if chunk is None else PrioritySelection(chunk=chunk)
    if chunk is not None:
        raise ValueError("planner.priority_chunk: only for method='priority'")
    if tie_break is None:
        return None
    try:
        return SubsetSelection(tie_break=TieBreak(tie_break))
    except ValueError:
        raise ValueError(f"planner.tie_break: expected 'random' or 'index', got {tie_break!r}") from None


def _selection(settings: dict[str, Any]) -> Any:
    """The selection rule of the JSON options ``method`` ... ``dynamic`` (popped from
    ``settings``); ``None``: the config's default."""
    method = settings.pop("method", None)
    tie_break = settings.pop("tie_break", None)
    chunk = settings.pop("priority_chunk", None)
    gumbel = {k: settings.pop(k) for k in list(_GUMBEL_OPTIONS) if k in settings}
    dynamic = settings.pop("dynamic", None)
    if method not in (None, "subset", "priority", "gumbel"):
        raise ValueError(f"planner.method: expected 'subset', 'priority' or 'gumbel', got {method!r}")
    if gumbel and method != "gumbel":
        raise ValueError(f"planner.{sorted(gumbel)[0]}: only for method='gumbel'")
    if method == "gumbel":
        if tie_break is not None or chunk is not None:
            raise ValueError("planner.tie_break / priority_chunk: not for method='gumbel'")
        rule = _gumbel(gumbel)
    else:
        rule = _subset_or_priority(method, tie_break, chunk)
    if dynamic is None:
        return rule
    if not isinstance(dynamic, dict) or set(dynamic) - set(_DYNAMIC_FIELDS):
        raise ValueError(f"planner.dynamic: expected a dict of {list(_DYNAMIC_FIELDS)}, got {dynamic!r}")
    base = SubsetSelection() if rule is None else rule
    return _named_error("planner.dynamic.", lambda: DynamicSubset(base=base, **dynamic))


def _score(value: Any) -> Any:
    """The score family of the JSON option ``score``."""
    if value == "paper" or value == {"name": "paper"}:
        return PaperScore()
    if not isinstance(value, dict) or value.get("name") != "linear" or set(value) - {"name", "features", "weights"}:
        raise ValueError(f"planner.score: expected 'paper' or {{'name': 'linear', 'features': [...], "
                         f"'weights': [[...], [...]]}}, got {value!r}")
    weights = value.get("weights")
    weights = None if weights is None else tuple(tuple(row) for row in weights)
    return _named_error("planner.", lambda: LinearScore(features=tuple(value.get("features", ("reward", "info"))),
                                                      weights=weights))


def _pa_typed_options(settings: dict[str, Any]) -> dict[str, Any]:
    """JSON forms of the typed PA-POMCPOW options to their values."""
    settings = dict(settings)
    selection = _selection(settings)
    if selection is not None:
        settings["selection"] = selection
    if "score" in settings:
        settings["score"] = _score(settings["score"])
    if "next" in settings:
        rule = settings["next"]
        if rule not in _NEXT_RULES:
            raise ValueError(f"planner.next: expected one of {sorted(_NEXT_RULES)}, got {rule!r}")
        settings["next"] = _NEXT_RULES[rule]
    if isinstance(settings.get("lambdas"), list):  # JSON's list; anything else is the config's to reject
        settings["lambdas"] = tuple(settings["lambdas"])
    return settings


class PlannerEntry(NamedTuple):
    """A searching planner of the registry.

    Attributes:
        config: its config class (the spec's planner dict holds its fields).
        options: the JSON-only options it takes besides the fields (e.g. ``method``).
        typed: ``typed(settings) -> settings``: the JSON forms of its typed options (and
            of any field JSON cannot hold) to their values; ``None``: settings as they are.
        learned: it takes ``params_from`` (a training run's learned planner settings).
    """

    config: type
    options: tuple[str, ...] = ()
    typed: Callable[[dict[str, Any]], dict[str, Any]] | None = None
    learned: bool = False


PLANNER_ENTRIES: dict[str, PlannerEntry] = {
    "pa_pomcpow": PlannerEntry(PAPOMCPOWConfig, ("method", "tie_break", "priority_chunk", "dynamic",
                                                 *_GUMBEL_OPTIONS), _pa_typed_options, learned=True),
    "pomcpow": PlannerEntry(POMCPOWConfig),
    "pomcp": PlannerEntry(POMCPConfig),
}
PLANNERS: dict[str, type] = {name: entry.config for name, entry in PLANNER_ENTRIES.items()}


PROJECT_ROOT = pathlib.Path(__file__).resolve().parents[1]  # a relative params_from is resolved here
_LEARNED_FIELDS = ("method", "gumbel_k", "temperature", "record_grad", "lambdas", "score")


def learned_planner(path: str) -> dict[str, Any]:
    """The planner overrides of a training run's ``params.json`` (``"planner"``:
    :meth:`pajax.learn.ScoreSpace.planner_json`); ``path`` relative to the project root."""
    if not isinstance(path, str) or not path:
        raise ValueError(f"planner.params_from: expected the path of a params.json, got {path!r}")
    full = pathlib.Path(path) if pathlib.Path(path).is_absolute() else PROJECT_ROOT / path
    try:
        planner = json.loads(full.read_text()).get("planner")
    except (OSError, json.JSONDecodeError, AttributeError) as err:
        raise ValueError(f"planner.params_from: cannot read {full}: {err}") from None
    if not isinstance(planner, dict) or not planner or set(planner) - set(_LEARNED_FIELDS):
        raise ValueError(f"planner.params_from: {full} has no 'planner' of the fields {list(_LEARNED_FIELDS)}")
    return planner


def _with_learned(name: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """``overrides`` with a ``params_from`` replaced by the learned planner's settings (the
    spec's own settings win, except ``score``, which the file must give alone)."""
    if "params_from" not in overrides:
        return overrides
    overrides = dict(overrides)
    path = overrides.pop("params_from")
    if name not in PLANNER_ENTRIES or not PLANNER_ENTRIES[name].learned:
        learned = sorted(n for n, e in PLANNER_ENTRIES.items() if e.learned)
        raise ValueError(f"planner.params_from: only for {', '.join(learned)}, not {name}")
    if "score" in overrides:
        raise ValueError("planner.params_from: gives the score; drop planner.score")
    return {**learned_planner(path), **overrides}


def make_planner(task: str, name: str, budget: int, *, preset: str | None = None, **overrides: Any):
    """The planner ``name`` for ``task`` with ``budget`` tree queries: a config with the
    task's planner overrides (those of ``preset`` if given) and then ``overrides``
    applied; a policy for a baseline. ``params_from`` (PA-POMCPOW): the path of a
    training run's ``params.json``, whose learned score (and Gumbel settings) are
    compiled in; the resolved config (``to_json``) holds its exact weights."""
    entry = task_entry(task)
    overrides = _with_learned(name, overrides)
    task_overrides = entry.overrides_for(preset)
    if name in entry.policies:
        if overrides:
            raise ValueError(f"planner: {name} takes no settings, got {sorted(overrides)}")
        return FunctionPolicy(entry.policies[name])
    if name not in PLANNERS:
        raise ValueError(f"planner: unknown planner {name!r}; expected one of {planner_names(task)}")
    planner = PLANNER_ENTRIES[name]
    settings = {**task_overrides.get(name, {}), **overrides}
    fields = {f.name for f in dataclasses.fields(planner.config)} | set(planner.options)
    unknown = set(settings) - fields
    if unknown:
        raise ValueError(f"planner: unknown setting(s) {sorted(unknown)} for {name}")
    if planner.typed is not None:
        settings = planner.typed(settings)
    return planner.config(tree_queries=budget, **settings)


def to_json(value: Any) -> Any:
    """A JSON form of resolved settings: a dataclass as ``{"type": class, field: ...}``, an
    enum by its value, a function by ``"module:name"``, tuples as lists, a non-finite
    float as its string ("inf")."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {"type": type(value).__name__}
        for f in dataclasses.fields(value):
            out[f.name] = to_json(getattr(value, f.name))
        return out
    if isinstance(value, enum.Enum):
        return value.value
    if callable(value):
        return f"{value.__module__}:{value.__qualname__}"
    if isinstance(value, (tuple, list)):
        return [to_json(v) for v in value]
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, (np.generic, np.ndarray)):
        return to_json(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # "inf", "-inf", "nan": strict JSON has no such numbers
    return value


def build(task: Mapping[str, Any], planner: Mapping[str, Any], budget: int):
    """``(entry, problem, planner config or policy)`` of a sweep point."""
    for field, value in (("task", task), ("planner", planner)):
        if not isinstance(value, Mapping):
            raise ValueError(f"{field} must be a table/object (dict), got {value!r}")
    task = dict(task)
    entry = task_entry(task.pop("name", None))
    planner = dict(planner)
    if "name" not in planner:
        raise ValueError("planner.name: missing")
    name = planner.pop("name")
    preset = task.get("preset")
    entry.overrides_for(preset)  # an unknown preset names task.preset before anything is built
    problem = entry.make_problem(**task)
    return entry, problem, make_planner(entry.name, name, budget, preset=preset, **planner)
