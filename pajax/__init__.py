"""pajax: JAX-vectorized online POMDP planning with prioritized action branching.

The curated public API; the modules hold the rest (see docs/architecture.md)::

    from pajax import PAPOMCPOWConfig, Tiger, plan, run_episodes

The names are resolved on first use (PEP 562), so ``import pajax`` and the JAX-free
subpackages (``pajax.sweep``) do not import JAX.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {  # public name -> the module that defines it
    "EnvStep": "pajax.problems",
    "EpisodeRecord": "pajax.episodes",
    "FunctionPolicy": "pajax.policies",
    "LightDark": "pajax.problems",
    "PAPOMCPOWConfig": "pajax.search",
    "POMCPConfig": "pajax.search",
    "POMCPOWConfig": "pajax.search",
    "PAParams": "pajax.search",
    "PrioritySelection": "pajax.search",
    "SubsetSelection": "pajax.search",
    "TieBreak": "pajax.search",
    "Policy": "pajax.policies",
    "Problem": "pajax.problems",
    "ScoreTerms": "pajax.scoring",
    "SearchStats": "pajax.search",
    "Step": "pajax.problems",
    "Tiger": "pajax.problems",
    "action_scores": "pajax.scoring",
    "normalize_terms": "pajax.scoring",
    "plan": "pajax.search",
    "run_episodes": "pajax.episodes",
    "select_priority": "pajax.scoring",
    "select_subset": "pajax.scoring",
    "soft_select": "pajax.scoring",
}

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


def __getattr__(name: str) -> Any:
    """Imports a public name's module on first access (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'pajax' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later accesses skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # the same names, for type checkers and IDEs
    from pajax.episodes import EpisodeRecord, run_episodes
    from pajax.policies import FunctionPolicy, Policy
    from pajax.problems import EnvStep, LightDark, Problem, Step, Tiger
    from pajax.scoring import ScoreTerms, action_scores, normalize_terms, select_priority, select_subset, soft_select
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
