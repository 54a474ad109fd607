"""Score families: how PA-POMCPOW turns a node belief into the score terms of E(h).

Every selection rule (:mod:`pajax.search.selection`) ranks actions by ``reward + lambda
info`` of a :class:`~pajax.scoring.ScoreTerms`. A **score family**
(:class:`pajax.search.protocols.ScoreFamily`) says where those two
terms come from, in two device steps of one node:

* ``raw(problem, ctx, node_belief, all_valid, normalize)``: what does not depend on the
  score's weights (the problem's terms or features, the valid mask widened by
  ``all_valid`` ([] bool or ``None``), normalised if ``normalize``);
* ``combine(raw, weights) -> ScoreTerms``: the two terms given the weights (``None`` for
  a family without any).

and on the host ``weight_shape`` (``None``: no weights), ``default_weights`` and
``check_problem(problem)``. Weights are the run-time ``PAParams.score_weights`` (traced,
so changing them never recompiles) or, when that is ``None``, the family's own
``default_weights`` compiled in.

Built-ins:

* :class:`PaperScore` (the default): the paper's ``k(a, b; lambda) = E[r] + lambda I``, the
  problem's ``score_terms`` as they are (bit for bit the committed results);
* :class:`LinearScore`: two linear heads over named per-action features
  (``problem.score_features``), ``reward' = w_r . phi(a)`` and ``info' = w_i . phi(a)``,
  so ``k = w_r . phi + lambda w_i . phi``. With the features ``("reward", "info")`` and
  the identity weights it is the paper's score (exactly: the products are by 1 and 0).
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from pajax import scoring
from pajax.problems.protocols import FeatureHooks, ScoreHooks
from pajax.search.config import check
from pajax.search.jsonform import JsonForm, OneOf
from pajax.search.protocols import ScoreFamily, conform

__all__ = ["SCORE_FAMILIES", "LinearScore", "PaperScore", "check_family", "identity_weights"]


def _widen(valid, all_valid):
    return valid if all_valid is None else valid | all_valid


@dataclasses.dataclass(frozen=True)
class PaperScore(JsonForm):
    """The paper's score terms: ``problem.score_terms`` (eq. 1), normalised to [-1, 1]
    if the config's ``normalize``; no weights of its own (Lambda and the term weights
    are ``PAParams``' ``lambdas``, ``reward_weight``, ``info_weight``)."""

    weight_shape = None
    default_weights = None

    def check_problem(self, problem) -> None:
        conform(problem, ScoreHooks, "problem", "a problem with score terms (the PaperScore family)")

    def raw(self, problem, ctx, node_belief, all_valid, normalize: bool):
        terms = problem.score_terms(ctx, node_belief)
        if all_valid is not None:
            terms = terms._replace(valid=terms.valid | all_valid)
        return scoring.normalize_terms(terms) if normalize else terms

    def combine(self, raw, weights):
        del weights
        return raw


def identity_weights(features: tuple[str, ...]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The :class:`LinearScore` weights that give the paper's terms: ``w_r`` picks the
    feature ``"reward"``, ``w_i`` the feature ``"info"``."""
    check("reward" in features and "info" in features, "score.features", "needs 'reward' and 'info'")
    return tuple(tuple(float(f == name) for f in features) for name in ("reward", "info"))


@dataclasses.dataclass(frozen=True)
class LinearScore(JsonForm):
    """A learnable score: two linear heads over per-action features.

    ``reward'(a) = sum_f w[0, f] phi_f(a)``, ``info'(a) = sum_f w[1, f] phi_f(a)``, with
    ``phi_f`` the problem's ``score_features`` (each min-max scaled to [-1, 1] over the
    valid actions when the config's ``normalize``; invalid entries 0). The selection rule
    then ranks by ``reward' + lambda info'``. A constant shift of a head changes no
    ranking, so there is no bias.

    Attributes:
        features: names among the problem's ``score_feature_names`` (see
            docs/learned_scores.md for each task's).
        weights: the default weights ``[2, F]`` (rows: reward head, info head); ``None``:
            :func:`identity_weights` (the paper's score; needs "reward" and "info").
    """

    features: tuple[str, ...] = ("reward", "info")
    weights: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    def __post_init__(self):
        check(isinstance(self.features, (tuple, list)) and len(self.features) > 0
              and all(isinstance(f, str) for f in self.features), "score.features",
              f"must be a non-empty sequence of feature names, got {self.features!r}")
        features = tuple(self.features)
        check(len(set(features)) == len(features), "score.features", f"has repeats: {features}")
        object.__setattr__(self, "features", features)
        weights = identity_weights(features) if self.weights is None else self.weights
        shape = np.shape(weights)
        check(shape == (2, len(features)), "score.weights", f"must have shape (2, {len(features)}), got {shape}")
        values = np.asarray(weights, np.float64)
        check(bool(np.all(np.isfinite(values))), "score.weights", f"must be finite, got {values.tolist()}")
        object.__setattr__(self, "weights", tuple(tuple(float(x) for x in row) for row in values))

    @property
    def weight_shape(self) -> tuple[int, int]:
        return (2, len(self.features))

    @property
    def default_weights(self):
        return self.weights

    def check_problem(self, problem) -> None:
        conform(problem, FeatureHooks, "problem", "a problem with score features (a LinearScore)")
        names = tuple(problem.score_feature_names)
        unknown = [f for f in self.features if f not in names]
        check(not unknown, "score.features",
              f"{unknown} not among {type(problem).__name__}'s score features {names}")

    def raw(self, problem, ctx, node_belief, all_valid, normalize: bool):
        """``ScoreFeatures(values [F, A], valid [A])``, finite (invalid entries 0)."""
        out = problem.score_features(ctx, node_belief)
        valid = _widen(out.valid, all_valid)
        values = jnp.stack([jnp.asarray(out.values[f], jnp.float32) for f in self.features])
        if normalize:
            return scoring.ScoreFeatures(scoring.normalize_features(values, valid), valid)
        return scoring.ScoreFeatures(jnp.where(valid[None, :], values, 0.0), valid)

    def combine(self, raw, weights):
        weights = jnp.asarray(self.weights if weights is None else weights, jnp.float32)
        reward, info = weights @ raw.values
        return scoring.ScoreTerms(reward, info, raw.valid)


SCORE_FAMILIES = OneOf({"paper": PaperScore, "linear": LinearScore})  # the built-ins, a config's score field


def check_family(score: ScoreFamily) -> None:
    """:class:`~pajax.search.protocols.PartError` naming ``score`` and its missing members
    unless it is a :class:`~pajax.search.protocols.ScoreFamily`; ValueError for a bad
    ``weight_shape``."""
    conform(score, ScoreFamily, "score", "a score family (see pajax.search.scores)")
    shape = score.weight_shape
    check(shape is None or (isinstance(shape, tuple) and math.prod(shape) > 0), "score",
          f"weight_shape must be None or a non-empty shape, got {shape!r}")
