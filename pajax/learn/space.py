"""The trained parameters theta and how they reach a planner.

theta is the **reward head** of a :class:`~pajax.search.LinearScore`, ``[F]`` weights over
the score's features: ``PAParams.score_weights = [theta; w_info]`` with the info head
``w_info`` kept at the config's weights. With one lambda (a Gumbel rule) the two heads
are redundant (``(w_r + lambda w_i) . phi``), so one head is the whole family; the
temperature is not trained either: ``logits = theta . phi / tau``, so the norm of theta
already sets how sharp the draw is.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from pajax.checks import check
from pajax.search import GumbelSelection, LinearScore, PAParams, PAPOMCPOWConfig, PerEpisode

__all__ = ["ScoreSpace"]


@dataclasses.dataclass(frozen=True)
class ScoreSpace:
    """theta in ``R^F`` for a PA-POMCPOW config with a LinearScore and a Gumbel rule.

    Attributes:
        config: the planner (``score`` a LinearScore, ``selection`` a GumbelSelection).
    """

    config: PAPOMCPOWConfig

    def __post_init__(self):
        check(isinstance(self.config, PAPOMCPOWConfig), "planner",
              f"must be a PA-POMCPOW config, got {type(self.config).__name__}")
        check(isinstance(self.config.score, LinearScore), "planner.score",
              f"must be a linear score to train, got {type(self.config.score).__name__}")
        check(isinstance(self.config.selection, GumbelSelection), "planner.method",
              f"must be 'gumbel' (a GumbelSelection) to train, got {type(self.config.selection).__name__}")

    @property
    def features(self) -> tuple[str, ...]:
        return self.config.score.features

    @property
    def size(self) -> int:
        return len(self.features)

    def initial(self) -> np.ndarray:
        """The config's reward head: [F] float32."""
        return np.asarray(self.config.score.weights[0], np.float32)

    def params(self, theta) -> PAParams:
        """The run-time parameters of ``theta`` [F] (float32, traced: no recompiles)."""
        theta = np.asarray(theta, np.float32)
        check(theta.shape == (self.size,) and bool(np.all(np.isfinite(theta))), "theta",
              f"must be {self.size} finite weights, got {theta.tolist()}")
        info = np.asarray(self.config.score.weights[1], np.float32)
        return PAParams(score_weights=np.stack([theta, info]))

    def params_per_episode(self, thetas) -> PerEpisode:
        """One episode's params per row of ``thetas`` [B, F] (each as :meth:`params`)."""
        rows = [self.params(theta) for theta in np.asarray(thetas)]
        return PerEpisode(PAParams(score_weights=np.stack([row.score_weights for row in rows])))

    def score_grad(self, grad: Any) -> np.ndarray:
        """The theta part of a recorded ``sum grad log p`` (a PAParams, or ``None`` for an
        episode whose searches drew nothing): [F] float64."""
        if grad is None or grad.score_weights is None:
            return np.zeros(self.size, np.float64)
        return np.asarray(grad.score_weights, np.float64)[0]

    def planner_json(self, theta) -> dict:
        """The spec overrides of the planner with ``theta`` compiled in (what a sweep's
        ``"params_from"`` reads)."""
        rule = self.config.selection
        info = [float(x) for x in self.config.score.weights[1]]
        return {
            "method": "gumbel", "gumbel_k": int(rule.k), "temperature": float(rule.temperature), "record_grad": False,
            "lambdas": [float(x) for x in self.config.lambdas],
            "score": {"name": "linear", "features": list(self.features),
                      "weights": [[float(x) for x in np.asarray(theta, np.float32)], info]},
        }
