"""pajax.search: POMCP, POMCPOW and PA-POMCPOW, Python trees driven in lockstep over B episodes.

``plan(problem, config, keys [B], beliefs, params=None) -> (actions [B], stats)`` is the
entry point; ``config`` picks the planner (:class:`POMCPConfig`, :class:`POMCPOWConfig`,
:class:`PAPOMCPOWConfig`, or a new planner's config: see :mod:`pajax.search.parts`; every
plug point is a protocol of :mod:`pajax.search.protocols`); ``params`` is shared by the
B episodes, or ``PerEpisode(params)`` with a leading ``[B]`` axis gives each episode its
own.
"""

from pajax.search.config import ActionSet, FinalRule, UntriedRule
from pajax.search.device import PerEpisode
from pajax.search.driver import plan
from pajax.search.parts import PlannerParts, SearchView, StepNeeds
from pajax.search.pomcp import POMCPConfig
from pajax.search.pomcpow import POMCPOWConfig
from pajax.search.prioritized import PANodes, PAParams, PAPOMCPOWConfig, PAStats
from pajax.search.protocols import PartError
from pajax.search.scores import LinearScore, PaperScore
from pajax.search.selection import (
    DynamicSubset,
    GumbelSelection,
    PrioritySelection,
    SubsetSelection,
    TieBreak,
    next_best,
    next_uniform,
)
from pajax.search.stats import SearchStats
from pajax.search.tree import Tree

__all__ = [
    "ActionSet",
    "DynamicSubset",
    "FinalRule",
    "GumbelSelection",
    "LinearScore",
    "PANodes",
    "PAParams",
    "PAPOMCPOWConfig",
    "PAStats",
    "POMCPConfig",
    "POMCPOWConfig",
    "PaperScore",
    "PartError",
    "PerEpisode",
    "PlannerParts",
    "PrioritySelection",
    "SearchStats",
    "SearchView",
    "StepNeeds",
    "SubsetSelection",
    "TieBreak",
    "Tree",
    "UntriedRule",
    "next_best",
    "next_uniform",
    "plan",
]
