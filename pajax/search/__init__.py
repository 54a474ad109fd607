"""pajax.search: POMCP, POMCPOW and PA-POMCPOW, Python trees driven in lockstep over B episodes.

``plan(problem, config, keys [B], beliefs) -> (actions [B], stats)`` is the entry point;
``config`` picks the planner (:class:`POMCPConfig`, :class:`POMCPOWConfig`,
:class:`PAPOMCPOWConfig`).
"""

from pajax.search.batched import Planner, plan
from pajax.search.config import PAPOMCPOWConfig, POMCPConfig, POMCPOWConfig
from pajax.search.stats import SearchStats
from pajax.search.tree import Tree

__all__ = ["PAPOMCPOWConfig", "POMCPConfig", "POMCPOWConfig", "Planner", "SearchStats", "Tree", "plan"]
