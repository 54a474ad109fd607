"""pajax: JAX-vectorized online POMDP planning with prioritized action branching.

The curated public API; the modules hold the rest (see docs/architecture.md)::

    from pajax import PAPOMCPOWConfig, Tiger, plan, run_episodes
"""

__version__ = "0.1.0"

from pajax.episodes import EpisodeRecord, run_episodes
from pajax.policies import FunctionPolicy, Policy
from pajax.problems import EnvStep, LightDark, Problem, Step, Tiger
from pajax.scoring import (
    ScoreTerms,
    action_scores,
    normalize_terms,
    select_priority,
    select_subset,
    soft_select,
)
from pajax.search import (
    PAParams,
    PAPOMCPOWConfig,
    POMCPConfig,
    POMCPOWConfig,
    PrioritySelection,
    SearchStats,
    SubsetSelection,
    TieBreak,
    plan,
)

__all__ = (
    "EnvStep",
    "EpisodeRecord",
    "FunctionPolicy",
    "LightDark",
    "PAPOMCPOWConfig",
    "POMCPConfig",
    "POMCPOWConfig",
    "PAParams",
    "PrioritySelection",
    "SubsetSelection",
    "TieBreak",
    "Policy",
    "Problem",
    "ScoreTerms",
    "SearchStats",
    "Step",
    "Tiger",
    "__version__",
    "action_scores",
    "normalize_terms",
    "plan",
    "run_episodes",
    "select_priority",
    "select_subset",
    "soft_select",
)
