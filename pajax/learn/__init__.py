"""pajax.learn: learning the score of PA-POMCPOW from episode returns (docs/learned_scores.md, section 4).

* :mod:`~pajax.learn.space`: theta (a LinearScore's reward head) and its run-time params;
* :mod:`~pajax.learn.estimators`: REINFORCE with a leave-one-out baseline over the recorded
  selection log-probabilities, and antithetic evolution strategies;
* :mod:`~pajax.learn.loop`: the optax loop (:class:`Trainer`) and :func:`train`, its
  learning curve, checkpoints and resume.

The CLI is ``python -m experiments.train_score``; see docs/learned_scores.md.
"""

from pajax.learn.estimators import Estimate, evolution_strategies, reinforce
from pajax.learn.loop import TRAIN_SEED_START, TrainConfig, Trainer, TrainState, read_curve, train
from pajax.learn.space import ScoreSpace

__all__ = ["Estimate", "ScoreSpace", "TRAIN_SEED_START", "TrainConfig", "TrainState", "Trainer", "evolution_strategies",
           "read_curve", "reinforce", "train"]
