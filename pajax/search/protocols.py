"""The plug points of the search, declared as :class:`typing.Protocol` types, and their one
conformance check.

Every part a user can swap is one of these protocols: a planner config and its
:class:`~pajax.search.parts.PlannerParts` (the callables the driver composes, the
planner's statistics entry), PA-POMCPOW's selection rules (plain, stochastic, revising),
score families and Next rules, a problem's leaf estimate and a policy (a problem's
roles are the protocols of :mod:`pajax.problems.protocols`, checked the same way). A part is checked
**once, when it is given** (a config's ``__post_init__``, ``PlannerParts``' construction,
``plan``'s input checks): :func:`conform` raises :class:`PartError` naming the part and
each missing member. The search itself never asks a part what it has: an optional
capability is a declared member (a selection rule's ``stochastic`` and ``revising``
flags), read as such.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Generator, Protocol, Sequence, runtime_checkable

import numpy as np

from pajax.problems.protocols import GenerativeModel, PlannerHooks
from pajax.types import Array, PRNGKey, PyTree

if TYPE_CHECKING:  # annotations only: these modules import this one
    from pajax.scoring import ScoreTerms
    from pajax.search.parts import PlannerParts, SearchView
    from pajax.search.selection import Revise
    from pajax.search.tree import HostRandom, Tree

__all__ = [
    "BestAction",
    "Handler",
    "LeafEstimate",
    "NextRule",
    "ParamsConfig",
    "PartError",
    "PlannerConfig",
    "PlannerStats",
    "Policy",
    "RevisingRule",
    "ScoreFamily",
    "SearchProblem",
    "SelectionRule",
    "Simulate",
    "Start",
    "StochasticRule",
    "TreeData",
    "TreeStats",
    "conform",
    "conforms",
    "members",
    "require",
]


class PartError(TypeError, ValueError):
    """A part that lacks a member of its protocol (a ``TypeError``, and a ``ValueError``
    like every other bad argument of the library; the message reads ``"{part} must be
    ..., got {type} without {members}"``)."""


# ---------------------------------------------------------------------- the check
_PROTOCOL_BASES = frozenset({"Protocol", "Generic", "object"})


def members(protocol: type) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(attributes, methods)`` that ``protocol`` declares, its protocol bases' included,
    in declaration order (annotations and properties are attributes; ``__call__`` counts
    as a method)."""
    attributes: list[str] = []
    methods: list[str] = []
    for cls in reversed(protocol.__mro__):
        if cls.__name__ in _PROTOCOL_BASES:
            continue
        for name in cls.__dict__.get("__annotations__", {}):
            if name not in attributes:
                attributes.append(name)
        for name, value in cls.__dict__.items():
            public = not name.startswith("_") or name == "__call__"
            if public and isinstance(value, property) and name not in attributes:
                attributes.append(name)
            elif public and callable(value) and name not in methods:
                methods.append(name)
    return tuple(a for a in attributes if a not in methods), tuple(methods)


def _missing(part: object, attributes: Sequence[str], methods: Sequence[str]) -> list[str]:
    """The members of ``attributes`` that ``part`` lacks, then those of ``methods`` it has no callable for."""
    missing = [m for m in attributes if not hasattr(part, m)]
    return missing + [m for m in methods if not callable(getattr(part, m, None))]


def require(part: object, name: str, what: str, attributes: Sequence[str] = (), methods: Sequence[str] = ()) -> None:
    """:class:`PartError` ``"{name} must be {what}, got {type} without {missing}"`` unless
    ``part`` has each of ``attributes`` and a callable for each of ``methods``."""
    missing = _missing(part, attributes, methods)
    if missing:
        raise PartError(f"{name} must be {what}, got {type(part).__name__} without {', '.join(missing)}")


def conforms(part: object, protocol: type) -> bool:
    """Whether ``part`` has every member of ``protocol`` (the test of :func:`conform`,
    for a caller that adapts to a role a part may lack, once, when it is given)."""
    return not _missing(part, *members(protocol))


def conform(part: object, protocol: type, name: str, what: str | None = None) -> None:
    """:func:`require` every member of ``protocol`` (``what`` defaults to "a {protocol}")."""
    attributes, methods = members(protocol)
    if methods == ("__call__",):  # a function type: any callable
        if not callable(part):
            raise PartError(f"{name} must be {what or 'a ' + protocol.__name__}, got {type(part).__name__}"
                            f" without __call__")
        return
    require(part, name, what or f"a {protocol.__name__}", attributes, methods)


# ---------------------------------------------------------------------- problems and policies
class LeafEstimate(Protocol):
    """A new leaf's value estimate, ``Problem.rollout``: the value of ``state`` with
    ``steps`` ([] int) steps left, [] float32 (``max_steps`` static: the scan length)."""

    def __call__(self, key: PRNGKey, ctx: PyTree, state: PyTree, steps: Array, max_steps: int) -> Array: ...


class SearchProblem(PlannerHooks, GenerativeModel, Protocol):
    """What the lockstep driver calls of a problem: its
    :class:`~pajax.problems.protocols.GenerativeModel` and
    :class:`~pajax.problems.protocols.PlannerHooks` roles (``rollout`` is its
    :class:`LeafEstimate`); PA-POMCPOW's score families check their own roles
    (:class:`~pajax.problems.protocols.ScoreHooks`, :class:`~pajax.problems.protocols.FeatureHooks`)."""


@runtime_checkable
class Policy(Protocol):
    """A policy run by :func:`pajax.episodes.run_episodes` in place of a planner (told
    apart from a planner config by ``isinstance``, once per run)."""

    def act(self, problem: Any, keys: Array, beliefs: PyTree) -> np.ndarray: ...


# ---------------------------------------------------------------------- planners
class PlannerConfig(Protocol):
    """A planner's (frozen, hashable) config, what :func:`pajax.search.plan` takes."""

    tree_queries: int
    tree_parallel: int

    def depth(self, discount: float, limit: int | None = None) -> int:
        """The search depth for ``discount`` on a problem whose simulation states hold
        ``limit`` steps (its ``max_search_depth``; ``None``: any depth). A depth the
        config sets itself may exceed ``limit`` (the driver then refuses it, naming the
        setting); one it leaves to its default should stay within it."""
        ...

    def parts(self) -> PlannerParts: ...


class ParamsConfig(PlannerConfig, Protocol):
    """A planner config that takes run-time parameters (a traced pytree of arrays)."""

    def default_params(self) -> PyTree: ...
    def check_params(self, params: PyTree) -> PyTree: ...


class Simulate(Protocol):
    """``PlannerParts.simulate``: one simulation of ``tree`` from the root state in
    ``root_row``, a generator that yields requests and receives their answers; returns
    (``StopIteration.value``) the levels it descended."""

    def __call__(self, tree: Tree, rng: HostRandom, view: SearchView, state: Any,
                 root_row: int) -> Generator[Any, Any, int]: ...


class BestAction(Protocol):
    """``PlannerParts.best_action``: the action chosen after the search (-1: none)."""

    def __call__(self, tree: Tree) -> int: ...


class Start(Protocol):
    """``PlannerParts.start``: the planner's state of one search, once the B trees exist."""

    def __call__(self, view: SearchView, trees: list[Tree]) -> Any: ...


class Handler(Protocol):
    """A planner's server of its own request type: one batched call for ``asked``, a
    list of ``(tree index b, request)``; answer ``j`` belongs to ``asked[j]``."""

    def __call__(self, view: SearchView, state: Any, asked: list[tuple[int, Any]]) -> list[Any]: ...


class TreeData(Protocol):
    """``PlannerParts.tree_data``: a new tree's planner-owned data (``Tree.extra``)."""

    def __call__(self) -> Any: ...


class PlannerStats(Protocol):
    """A planner's own entry of :class:`pajax.search.stats.SearchStats` (``planner``)."""

    def deterministic(self) -> dict[str, Any]:
        """Its fields that depend only on the episode's key (for equality checks)."""
        ...

    def record(self) -> dict[str, int | float]:
        """Its per-step figures of the JSON episode record (``pajax.experiment.runner.
        make_record`` lists each key over the steps)."""
        ...

    def calls(self) -> dict[str, tuple[float, int]]:
        """Its own batched calls of the search by kind: ``{kind: (wall time s, calls)}``
        (shared by the B episodes)."""
        ...


class TreeStats(Protocol):
    """``PlannerParts.tree_stats``: the planner's statistics entry of tree ``b``."""

    def __call__(self, state: Any, b: int, tree: Tree) -> PlannerStats: ...


# ---------------------------------------------------------------------- PA-POMCPOW's parts
class SelectionRule(Protocol):
    """SelectActions (:mod:`pajax.search.selection`): the score terms of one node belief
    to (part of) E(h) on the device, and the refill cursor on the host.

    ``stochastic``: the rule is also a :class:`StochasticRule`; ``revising``: also a
    :class:`RevisingRule` (each checked at construction when set)."""

    cursor_dtypes: tuple[Any, ...]
    stochastic: bool
    revising: bool

    def check(self, lambdas: tuple[float, ...]) -> None: ...
    def size(self, num_lambdas: int) -> int: ...
    def select(self, terms: ScoreTerms, lambdas: Array, cursor: tuple[Array, ...],
               salt: Array) -> tuple[Array, Array, Array]: ...
    def cursor_values(self, cursor: Any) -> tuple: ...
    def cursor_after(self, actions: list[int], k: int, scores: np.ndarray) -> Any: ...


class StochasticRule(SelectionRule, Protocol):
    """A selection rule that draws E(h): its draw takes a temperature, and ``log_prob`` is
    the exact, differentiable log-probability of a draw; ``grad``: record its gradient."""

    grad: bool
    temperature: float | None

    def select(self, terms: ScoreTerms, lambdas: Array, cursor: tuple[Array, ...], salt: Array,
               temperature: Array | float | None = None) -> tuple[Array, Array, Array]: ...
    def log_prob(self, terms: ScoreTerms, lambdas: Array, actions: Array, ok: Array,
                 temperature: Array | float | None = None) -> Array: ...


class RevisingRule(SelectionRule, Protocol):
    """A selection rule whose E(h) the search revises: ``split`` a scoring's actions into
    E(h) and a reserve; ``revise`` reads the tree and returns the revision of ``h``
    (:class:`~pajax.search.selection.Revise`, which the planner applies) or ``None``."""

    def split(self, actions: list[int], num_lambdas: int) -> tuple[list[int], list[int]]: ...
    def revise(self, tree: Tree, h: int, reserve: Sequence[int], revised: int) -> Revise | None: ...


class ScoreFamily(Protocol):
    """Where the two score terms come from (:mod:`pajax.search.scores`)."""

    weight_shape: tuple[int, ...] | None
    default_weights: Any

    def check_problem(self, problem: Any) -> None: ...
    def raw(self, problem: Any, ctx: PyTree, node_belief: PyTree, all_valid: Array | None,
            normalize: bool) -> Any: ...
    def combine(self, raw: Any, weights: Array | None) -> ScoreTerms: ...


class NextRule(Protocol):
    """Next(E(h)): the index of the next action among the ``remaining`` E(h) entries."""

    def __call__(self, remaining: list[int], rng: HostRandom) -> int: ...

