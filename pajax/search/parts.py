"""The contract between the lockstep driver and a planner.

The driver (:mod:`pajax.search.driver`) knows no planner. A planner is a module that
exports a config class whose ``parts()`` returns a :class:`PlannerParts`: its simulation
(a generator of requests), its final-action rule, what the generative step must compute
for it, and, optionally, its own request types with the handlers that serve them (e.g.
PA-POMCPOW's scoring). A planner reads the search only through a :class:`SearchView`.

Adding a planner: write a module with a frozen config dataclass (a
:class:`~pajax.search.protocols.PlannerConfig`: ``tree_queries``, ``tree_parallel``,
``depth(discount)``, ``parts()``; with run-time parameters a
:class:`~pajax.search.protocols.ParamsConfig`: ``default_params()`` and
``check_params(params)`` too) and its parts; nothing in the driver changes. The parts'
callables are the protocols of :mod:`pajax.search.protocols`, checked when a
:class:`PlannerParts` is made; what the planner keeps per node lives in its own
``Tree.extra`` (``tree_data``), its statistics in its own entry of ``SearchStats``
(``tree_stats``).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Hashable, Mapping, NamedTuple

import numpy as np

from pajax.search.device import PerEpisode
from pajax.search.protocols import (
    BestAction,
    Handler,
    PartError,
    PlannerConfig,
    SearchProblem,
    Simulate,
    Start,
    TreeData,
    TreeStats,
    conform,
)
from pajax.search.tree import HostRandom, Rows
from pajax.types import PyTree

__all__ = ["PlannerParts", "SearchView", "StepNeeds"]


class StepNeeds(NamedTuple):
    """What the batched generative step computes besides (s', o, r) and terminal.

    Attributes:
        obs_weights: Z(o | s, a, s') of the generated and of a requested child's
            observation (POMCPOW's weighted node particles).
        valid_sets: the valid actions of s' (packed bits), for planners that widen over
            a node's valid actions.
    """

    obs_weights: bool
    valid_sets: bool


@dataclasses.dataclass(frozen=True)
class SearchView:
    """What a planner may read of one lockstep search (frozen; the stores it points to
    grow as the search runs).

    Attributes:
        problem: the problem (for its static facts and hooks on the host).
        config: the planner's config.
        params: the run-time parameters (a pytree of arrays, traced in device calls), or
            a :class:`~pajax.search.device.PerEpisode` of them (``[B]`` rows): pass it as
            is as the ``shared`` argument of ``device.mapped``/``device.gathered``.
        ctx: the ``[B]`` planning contexts, on the device.
        num_trees: B.
        num_slots: B W (W = ``config.tree_parallel``): the most requests of one kind
            served in one call (a planner's handler pads its calls to at most this).
        num_actions, discount: the problem's.
        depth: the search's depth limit.
        obs_key: host key under which two observations count as equal.
        rows: the host row store of (state, observation, reward, terminal).
        rngs: the B trees' host random streams.
        active: ``[B]`` bool, the episodes that search.
    """

    problem: SearchProblem
    config: PlannerConfig
    params: PyTree | PerEpisode
    ctx: PyTree
    num_trees: int
    num_slots: int
    num_actions: int
    discount: float
    depth: int
    obs_key: Callable[[np.ndarray], Hashable]
    rows: Rows
    rngs: tuple[HostRandom, ...]
    active: np.ndarray


@dataclasses.dataclass(frozen=True)
class PlannerParts:
    """A planner, as the driver composes it.

    Attributes:
        simulate: ``simulate(tree, rng, view, state, root_row)``: one simulation from the
            root state in ``root_row``, a generator that yields requests and receives
            their answers; returns (``StopIteration.value``) the levels it descended.
        best_action: ``best_action(tree) -> action`` after the search (-1: none).
        step_needs: what the generative step must compute for this planner.
        start: ``start(view, trees) -> state``, called once per search after the trees
            are made (e.g. PA-POMCPOW scores the B roots); ``state`` is passed to
            ``simulate``, the handlers and ``tree_stats``. ``None``: no state.
        handlers: ``{request type: handler(view, state, [(b, request)]) -> [answer]}``
            for the planner's own request types (one batched call per type and round;
            ``b`` is the asking tree, which with ``tree_parallel > 1`` may ask several
            times in one call, at most ``view.num_slots`` requests in all).
        tree_stats: ``tree_stats(state, b, tree) -> entry``: the planner's own
            statistics of tree ``b`` (a :class:`~pajax.search.protocols.PlannerStats`,
            ``SearchStats.planner``). ``None``: no entry.
        tree_data: ``tree_data() -> data``: a new tree's planner-owned data
            (``Tree.extra``, e.g. PA-POMCPOW's E(h) sets). ``None``: no data.

    Raises:
        PartError: a part that is not of its protocol (naming it and what it lacks).
    """

    simulate: Simulate
    best_action: BestAction
    step_needs: StepNeeds
    start: Start | None = None
    handlers: Mapping[type, Handler] = dataclasses.field(default_factory=dict)
    tree_stats: TreeStats | None = None
    tree_data: TreeData | None = None

    def __post_init__(self):
        conform(self.simulate, Simulate, "parts.simulate", "a simulation generator function")
        conform(self.best_action, BestAction, "parts.best_action", "a function best_action(tree)")
        if not isinstance(self.step_needs, StepNeeds):
            raise PartError(f"parts.step_needs must be a StepNeeds, got {type(self.step_needs).__name__}")
        for name, part, protocol in (("start", self.start, Start), ("tree_stats", self.tree_stats, TreeStats),
                                     ("tree_data", self.tree_data, TreeData)):
            if part is not None:
                conform(part, protocol, f"parts.{name}")
        for kind, handler in self.handlers.items():
            if not isinstance(kind, type):
                raise PartError(f"parts.handlers must be keyed by request types, got {kind!r}")
            conform(handler, Handler, f"parts.handlers[{kind.__name__}]")
