"""Action scores (paper eq. 1) and SelectActions (paper Algorithm 2).

* :mod:`~pajax.scoring.terms`: :class:`ScoreTerms` (``E_b[r]`` and ``I`` for every
  action of one belief), the term builders of each belief family, normalisation and
  the scores ``E_b[r] + lam * I``;
* :mod:`~pajax.scoring.select`: SelectActions, the subset and prioritisation methods
  (exact, pruned, ranked, lazy) and a soft relaxation;
* :mod:`~pajax.scoring.stochastic`: Plackett–Luce draws of E(h) (Gumbel-top-k) and their
  exact log-probabilities.

Every public name is re-exported here: ``from pajax import scoring``.
"""

from pajax.scoring.select import (
    NO_ACTION,
    priority_order,
    select_priority,
    select_subset,
    select_subset_exact,
    select_subset_ranked,
    soft_select,
)
from pajax.scoring.stochastic import gumbel_top_k, plackett_luce_log_prob
from pajax.scoring.terms import (
    ScoreFeatures,
    ScoreTerms,
    action_scores,
    expected_reward_finite,
    expected_reward_gp,
    expected_reward_linear,
    info_gain_finite,
    info_gain_gp,
    info_gain_linear_gaussian,
    normalize_features,
    normalize_terms,
)

__all__ = [
    "NO_ACTION",
    "ScoreFeatures",
    "ScoreTerms",
    "action_scores",
    "expected_reward_finite",
    "expected_reward_gp",
    "expected_reward_linear",
    "gumbel_top_k",
    "info_gain_finite",
    "info_gain_gp",
    "info_gain_linear_gaussian",
    "normalize_features",
    "normalize_terms",
    "plackett_luce_log_prob",
    "priority_order",
    "select_priority",
    "select_subset",
    "select_subset_exact",
    "select_subset_ranked",
    "soft_select",
]
