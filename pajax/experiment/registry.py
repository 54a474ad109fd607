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
  config class, whether it takes ``params_from``), ``PLANNERS`` to the config class alone.
  A spec's planner dict is the config's JSON form, read by the config itself
  (``config.from_dict``, :mod:`pajax.search.jsonform`; PA-POMCPOW's flat selection
  options ``method``, ``tie_break``, ... included, see
  :class:`~pajax.search.PAPOMCPOWConfig`), plus ``params_from`` (the path of a training
  run's ``params.json``, relative to the project root: its learned score and Gumbel
  settings, see :func:`learned_planner`); the budget gives ``tree_queries``. A task's
  policies (Greedy, Expert) are planners too, with no settings. :func:`to_json` (the
  configs' ``to_dict``) writes the resolved settings of a record.

Defaults live in the dataclasses only; a task's ``planner_overrides`` and the spec hold
overrides, so a record's task and planner dicts are its exact settings.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import pathlib
from typing import Any, Callable, Mapping, NamedTuple

from pajax.policies import FunctionPolicy
from pajax.search import PAPOMCPOWConfig, POMCPConfig, POMCPOWConfig
from pajax.search.jsonform import to_json

__all__ = ["PLANNERS", "PLANNER_ENTRIES", "PROJECT_ROOT", "PlannerEntry", "TASKS", "TaskEntry", "build",
           "describe_task", "learned_planner", "make_planner", "planner_names", "task_entry", "to_json"]

TASKS: dict[str, str] = {
    "sensor_placement": "pajax.experiment.sensor_config",
    "wildfire": "pajax.experiment.wildfire_config",
    "tiger": "pajax.experiment.tiger_config",
}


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


class PlannerEntry(NamedTuple):
    """A searching planner of the registry.

    Attributes:
        config: its config class; ``config.from_dict(settings, "planner")`` reads a spec's
            planner dict (the config's JSON form, see :mod:`pajax.search.jsonform`).
        learned: it takes ``params_from`` (a training run's learned planner settings).
    """

    config: type
    learned: bool = False


PLANNER_ENTRIES: dict[str, PlannerEntry] = {
    "pa_pomcpow": PlannerEntry(PAPOMCPOWConfig, learned=True),
    "pomcpow": PlannerEntry(POMCPOWConfig),
    "pomcp": PlannerEntry(POMCPConfig),
}
PLANNERS: dict[str, type] = {name: entry.config for name, entry in PLANNER_ENTRIES.items()}


PROJECT_ROOT = pathlib.Path(__file__).resolve().parents[2]  # a relative params_from is resolved here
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
    if "tree_queries" in overrides:
        raise ValueError("planner.tree_queries: set by the budget, not by the planner dict")
    settings = {**task_overrides.get(name, {}), **overrides, "tree_queries": budget}
    return PLANNER_ENTRIES[name].config.from_dict(settings, "planner")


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
