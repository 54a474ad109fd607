"""Frozen, validated settings of the three planners.

Defaults follow the reference code (``docs``: ``/work/shared/reference/algorithms.md``):
BasicPOMCP.jl for :class:`POMCPConfig`, POMCPOW.jl for :class:`POMCPOWConfig` and the
authors' PA-POMCPOW.jl plus the paper for :class:`PAPOMCPOWConfig`. Every field is checked
on construction; a bad value raises ``ValueError`` naming the field.
"""

from __future__ import annotations

import dataclasses
import math

__all__ = ["POMCPConfig", "POMCPOWConfig", "PAPOMCPOWConfig", "search_depth"]


def _check(condition: bool, name: str, message: str) -> None:
    if not condition:
        raise ValueError(f"{name} {message}")


def _check_finite_nonneg(value: float, name: str) -> None:
    _check(math.isfinite(value) and value >= 0.0, name, f"must be finite and >= 0, got {value}")


@dataclasses.dataclass(frozen=True)
class POMCPConfig:
    """BasicPOMCP settings.

    Attributes:
        tree_queries: simulations per planning step (>= 1).
        max_depth: tree depth limit; rollouts run ``max_depth - depth - 1`` steps.
        c: UCB exploration constant (>= 0).
        untried_first: ``False`` (default) keeps BasicPOMCP's rule that an untried action
            scores its initial value 0 while ``N(h) <= 1`` (so a tried action can be chosen
            again on the second visit, BasicPOMCP issue #21); ``True`` scores untried
            actions ``+inf`` always (the POMCPOW PR #31 fix).
    """

    tree_queries: int = 1000
    max_depth: int = 20
    c: float = 1.0
    untried_first: bool = False

    def __post_init__(self):
        _check(int(self.tree_queries) >= 1, "tree_queries", f"must be >= 1, got {self.tree_queries}")
        _check(int(self.max_depth) >= 1, "max_depth", f"must be >= 1, got {self.max_depth}")
        _check_finite_nonneg(self.c, "c")

    def depth(self, discount: float) -> int:
        """Depth limit of the search (BasicPOMCP: ``max_depth``)."""
        del discount
        return int(self.max_depth)


@dataclasses.dataclass(frozen=True)
class POMCPOWConfig:
    """POMCPOW.jl settings (its code defaults).

    Attributes:
        tree_queries: simulations per planning step (>= 1).
        max_depth: depth cap (``None``: unbounded, the code's ``typemax(Int)``).
        eps: the search depth is ``min(max_depth, ceil(log eps / log gamma))``.
        c: MaxUCB constant.
        k_action, alpha_action: action widening while ``|C(h)| <= k_a N(h)^alpha_a``.
        k_observation, alpha_observation: observation widening, same form per action node.
        check_repeat_obs: reuse an existing child when a generated observation repeats.
        check_repeat_act: never add the same action twice to a node.
        enable_action_pw: ``False`` adds every valid action on the first visit.
        init_v: initial Q of a new action node.
    """

    tree_queries: int = 1000
    max_depth: int | None = None
    eps: float = 0.01
    c: float = 1.0
    k_action: float = 10.0
    alpha_action: float = 0.5
    k_observation: float = 10.0
    alpha_observation: float = 0.5
    check_repeat_obs: bool = True
    check_repeat_act: bool = True
    enable_action_pw: bool = True
    init_v: float = 0.0

    def __post_init__(self):
        _check(int(self.tree_queries) >= 1, "tree_queries", f"must be >= 1, got {self.tree_queries}")
        if self.max_depth is not None:
            _check(int(self.max_depth) >= 1, "max_depth", f"must be >= 1 or None, got {self.max_depth}")
        _check(0.0 < self.eps < 1.0, "eps", f"must lie in (0, 1), got {self.eps}")
        _check_finite_nonneg(self.c, "c")
        for name in ("k_action", "alpha_action", "k_observation", "alpha_observation"):
            _check_finite_nonneg(getattr(self, name), name)
        _check(not math.isnan(self.init_v), "init_v", "must not be NaN")

    def depth(self, discount: float) -> int:
        """``min(max_depth, ceil(log eps / log gamma))``; gamma = 1 gives ``max_depth``.

        Raises:
            ValueError: gamma = 1 with ``max_depth=None`` (the depth would be infinite).
        """
        if discount >= 1.0:
            if self.max_depth is None:
                raise ValueError("max_depth must be set when the discount is 1")
            return int(self.max_depth)
        horizon = math.ceil(math.log(self.eps) / math.log(discount))
        return int(horizon if self.max_depth is None else min(self.max_depth, horizon))


@dataclasses.dataclass(frozen=True)
class PAPOMCPOWConfig(POMCPOWConfig):
    """PA-POMCPOW: POMCPOW whose action widening takes actions from the scored set E(h).

    Attributes:
        lambdas: the information weights Lambda (each >= 0); default 0, 0.1, ..., 2.0
            (21 values, the authors' README ``0:0.1:2.0``; the sensor experiments use the
            paper's 20, see ``experiments/sensor_config.py``). ``method="subset"`` needs
            ``len >= 2`` (paper Algorithm 2 uses the subset branch for |Lambda| > 1);
            ``method="priority"`` needs exactly one.
        method: ``"subset"`` (at most |Lambda| actions per node) or ``"priority"`` (all
            actions, by descending score, produced ``priority_chunk`` at a time).
        next: ``"best"`` takes E(h) in its order (descending score for priority, the order
            of Lambda for subset); ``"uniform"`` draws uniformly from what remains (the
            authors' ``rand(acts)``).
        normalize: scale both score terms to [-1, 1] over the valid actions first.
        priority_chunk: how many prioritised actions one scoring call produces.
        tie_break: how SelectActions breaks exact score ties (subset method):
            ``"random"`` (default) by a per-node random relabelling of the action ids,
            ``"index"`` by the lowest action id (Julia's ``argmax``, the authors' code).
            Chosen because with GP score terms thousands of actions tie exactly (cells at
            prior variance, observe actions of equal reward), and the lowest id then picks
            cells in raster order from the grid's corner. The priority method always uses
            the lowest id (its refill cursor is defined in id order).
    """

    lambdas: tuple[float, ...] = tuple(0.1 * i for i in range(21))
    method: str = "subset"
    next: str = "best"
    normalize: bool = True
    priority_chunk: int = 16
    tie_break: str = "random"

    def __post_init__(self):
        super().__post_init__()
        lambdas = tuple(float(x) for x in self.lambdas)
        object.__setattr__(self, "lambdas", lambdas)
        _check(len(lambdas) >= 1, "lambdas", "must not be empty")
        _check(all(math.isfinite(x) and x >= 0.0 for x in lambdas), "lambdas", f"must be finite and >= 0, got {lambdas}")
        _check(self.method in ("subset", "priority"), "method", f"must be 'subset' or 'priority', got {self.method!r}")
        if self.method == "subset":
            _check(len(lambdas) >= 2, "lambdas", "needs >= 2 values for method='subset' (one value: use 'priority')")
        else:
            _check(len(lambdas) == 1, "lambdas", "needs exactly one value for method='priority'")
        _check(self.next in ("best", "uniform"), "next", f"must be 'best' or 'uniform', got {self.next!r}")
        _check(self.tie_break in ("random", "index"), "tie_break", f"must be 'random' or 'index', got {self.tie_break!r}")
        _check(int(self.priority_chunk) >= 1, "priority_chunk", f"must be >= 1, got {self.priority_chunk}")


def search_depth(config, discount: float) -> int:
    """The depth limit a planner with ``config`` searches to, for discount ``gamma``."""
    if not 0.0 < discount <= 1.0:
        raise ValueError(f"discount must lie in (0, 1], got {discount}")
    return config.depth(discount)
