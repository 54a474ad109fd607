"""What every planner config shares: field checks, the enums of their settings, the search depth.

Each planner module holds its own frozen config (:mod:`pajax.search.pomcp`,
:mod:`pajax.search.pomcpow`, :mod:`pajax.search.prioritized`); every field is checked on
construction and a bad value raises ``ValueError`` naming the field. An enum field also
takes its value (``below_root_actions="all"``), read by
:func:`pajax.search.jsonform.enum_value`, as its JSON form is.
"""

from __future__ import annotations

import enum
from typing import Any

from pajax.checks import check, check_in, check_int, check_positive_float

__all__ = ["ActionSet", "FinalRule", "NoRunTimeParams", "UntriedRule", "check", "check_finite_nonneg",
           "check_tree_parallel", "check_tree_queries", "search_depth"]


class ActionSet(enum.Enum):
    """Which actions a planner widens over at the nodes below the root (the root always
    uses the problem's ``root_valid_actions``).

    ``VALID``: the node's ``valid_actions(ctx, s')`` (our default; for PA-POMCPOW the
    score terms' ``valid`` mask). ``ALL``: every action of the problem, as POMCPOW.jl and
    BasicPOMCP do where a problem defines ``actions(m, s)`` only for its own state and
    belief types: below the root they pass a ``StateBelief`` / an ``AOHistoryBelief``
    (``LeafNodeBelief`` since 2021), so POMDPs.jl's fallback ``actions(m, s) = actions(m)``
    returns the whole action space (POMCPOW.jl ``src/solver2.jl``, BasicPOMCP
    ``insert_obs_node!``).
    """

    VALID = "valid"
    ALL = "all"


class UntriedRule(enum.Enum):
    """How UCB scores an untried child (n = 0) of a node h, named after the code whose
    rule it is.

    ``BASICPOMCP``: its value (v = 0; POMCPOW's ``init_v``) while ``N(h) <= 1``, ``+inf``
    after: BasicPOMCP.jl's UCB (so on a node's second visit a tried child with v > 0
    beats an untried one, BasicPOMCP's GitHub issues/21), and POMCPOW.jl's MaxUCB before
    its PR #31 (commit cdba2d4, 2021-12-08), which the authors' 2020 scripts ran with.
    ``POMCPOW``: ``+inf`` always, POMCPOW.jl's MaxUCB since PR #31 (the fix of that
    quirk). POMCP's default is ``BASICPOMCP``, POMCPOW's and PA-POMCPOW's ``POMCPOW``,
    the rules of the codes they follow. :func:`pajax.search.pomcp.pomcp_select` and
    :func:`pajax.search.pomcpow.max_ucb` apply it, each with its code's other details.
    """

    BASICPOMCP = "basicpomcp"
    POMCPOW = "pomcpow"


class FinalRule(enum.Enum):
    """Which root child POMCPOW and PA-POMCPOW act on after the search (POMCPOW.jl's
    ``final_criterion``, ``src/criteria.jl``).

    ``MAX_Q`` (default, POMCPOW.jl's ``MaxQ()``): the largest value v. ``MAX_TRIES``
    (``MaxTries()``, which the POMCPOW paper ran on Laser Tag and Sub Hunt): the largest
    visit count n. Both compare with ``>=``, so the last tied child (insertion order)
    wins, and both refuse a NaN value.
    """

    MAX_Q = "max_q"
    MAX_TRIES = "max_tries"


def check_finite_nonneg(value: float, name: str) -> None:
    """``name`` must be a finite number >= 0."""
    check_positive_float(value, name, allow_zero=True)


def check_tree_queries(value) -> None:
    """``tree_queries``: an integer >= 1 (a bool or a float like 2.7 is rejected)."""
    check_int(value, "tree_queries", 1)


def check_tree_parallel(value) -> None:
    """``tree_parallel``: an integer >= 1, the simulations of one tree run concurrently
    (1: sequential search; see :mod:`pajax.search.driver`)."""
    check_int(value, "tree_parallel", 1)


class NoRunTimeParams:
    """The run-time parameter methods of a planner config that takes none (a
    :class:`~pajax.search.protocols.PlannerConfig` member pair): ``default_params()`` is
    ``None``, and ``check_params`` refuses anything (``params`` must be ``None``)."""

    def default_params(self) -> None:
        """``None``: no run-time parameters."""
        return None

    def check_params(self, params: Any) -> None:
        """ValueError: this config takes no run-time parameters."""
        raise ValueError(f"params must be None: {type(self).__name__} takes no run-time parameters, got {params!r}")


def search_depth(config, discount: float, limit: int | None = None) -> int:
    """The depth limit a planner with ``config`` searches to, for discount ``gamma``, on a
    problem whose simulation states hold ``limit`` steps (``None``: any depth)."""
    check_in(discount, "discount", 0, 1, low_open=True)
    return config.depth(discount, limit)
