"""The training configs of ``python -m experiments.train_score`` (docs/learned_scores.md, section 4).

A config is ``{"task": task dict, "planner": planner dict, "budget": tree queries,
"train": TrainConfig fields}`` (the task and planner dicts as in a sweep spec:
:mod:`pajax.experiment.registry`). What the paper leaves open is chosen here, each with its
reason; ``--config PATH.json`` takes a file of the same form instead.

Seed ranges: training uses seeds from ``train.seed_start`` >= 20,000
(:data:`pajax.learn.TRAIN_SEED_START`) upward, ``seeds_per_iteration`` per iteration
(grid25: 20,000-20,399 for 25 iterations of 16); never the report seeds 0-99 nor the
tuning seeds 10,000-19,999 of the recommended configuration.
"""

from __future__ import annotations

from typing import Any

from pajax.tasks.wildfire import WILDFIRE_FEATURES  # the task's own list of its features

__all__ = ["CONFIGS", "FEATURES_SENSOR"]

# Every sensor feature (docs/learned_scores.md): the two paper terms, the GP posterior's mean
# and std, the placement flag and the distance to the placed sensors.
FEATURES_SENSOR = ("reward", "info", "mean", "std", "place", "sensor_distance")

# theta starts at reward + info, i.e. the paper's score at lambda = 1 (the middle of the
# hand-set Lambda = 0.0 ... 1.9): chosen because it is the paper's score family, so training
# starts from a member of it and the learned weights on the other features start at 0.
_INITIAL = [[1.0, 1.0, 0.0, 0.0, 0.0, 0.0], [0.0] * len(FEATURES_SENSOR)]

_PLANNER_25: dict[str, Any] = {
    "name": "pa_pomcpow",
    "method": "gumbel",
    # |E(h)| = 20, the size of the paper's Lambda (20 values), so E(h) is as large as the
    # hand-set subset method's.
    "gumbel_k": 20,
    # tau = 0.1 on normalised terms (each feature in [-1, 1], the score reward + info in
    # [-2, 2]): chosen because an action 0.1 below the best score then has e^-1 of its
    # weight, so E(h) holds the best-scored actions and random ones among exact ties (the GP
    # terms tie by the hundreds far from the data), close to the subset method's random
    # tie-break; tau = 1 would draw nearly uniformly among 1,250 actions. The norm of theta
    # can sharpen or flatten the draw further (logits = theta . phi / tau).
    "temperature": 0.1,
    "record_grad": True,
    "lambdas": [1.0],  # one lambda: the info head is 0, so its value does not matter
    "score": {"name": "linear", "features": list(FEATURES_SENSOR), "weights": _INITIAL},
}

# The ES runs' sensor planner: theta starts at E[r] alone (from E[r] + I the Gumbel draws fill
# E(h) with observations and returns stay near 0: results/learned/README.md), no recorded
# selection gradients (ES does not use them).
_PLANNER_25_FROM_REWARD: dict[str, Any] = {
    **_PLANNER_25, "record_grad": False,
    "score": {"name": "linear", "features": list(FEATURES_SENSOR),
              "weights": [[1.0] + [0.0] * 5, [0.0] * 6]},
}

_TRAIN_25: dict[str, Any] = {
    "estimator": "reinforce",
    # 25 iterations of 16 episodes: chosen to fit the 1-hour target on this 2-core machine
    # (16 episodes of 25x25 at 100 calls took ~2 min under load in the recommended
    # exploration, results/recommended/exploration.md, E2).
    "iterations": 25,
    "batch": 16,
    # Adam step 0.05: the weights are O(1) (normalised features), so 20 consistent steps can
    # move a weight by ~1, while one noisy step moves each by at most ~0.05.
    "learning_rate": 0.05,
    "seed_start": 20_000,
    "checkpoint_every": 2,
    "score": "total_reward",  # Table 1's figure
    # Each step's draws against the return from that step on: unbiased (a draw cannot change
    # earlier rewards) and of less variance than the whole return over ~46-step episodes.
    "reward_to_go": True,
}

CONFIGS: dict[str, dict[str, Any]] = {
    # 25x25 under the recommended configuration (the configuration where
    # search carries signal), at 100 calls per step (Table 1's smallest budget: the cheapest
    # to train on).
    "grid25": {
        "task": {"name": "sensor_placement", "grid": 25, "preset": "recommended"},
        "planner": _PLANNER_25,
        "budget": 100,
        "train": _TRAIN_25,
    },
    # The same with evolution strategies: 4 antithetic directions x 2 episodes a side (16
    # episodes per iteration, as grid25) on the same seeds; sigma = 0.1, a tenth of the unit
    # weight of the initial score (chosen: large enough that a perturbation changes some
    # E(h) draws, small enough to stay near theta).
    "grid25_es": {
        "task": {"name": "sensor_placement", "grid": 25, "preset": "recommended"},
        "planner": {**_PLANNER_25, "record_grad": False},
        "budget": 100,
        "train": {**_TRAIN_25, "estimator": "es", "pairs": 4, "pair_batch": 2, "sigma": 0.1},
    },
    # grid25 from E[r] alone (lambda = 0, the first member of the hand-set Lambda), chosen
    # after the grid25 run: its start E[r] + I draws E(h) almost only among observations
    # (normalised, every observation's reward is 0 and its information is high), so the
    # planner seldom places and the returns sit at 0 (results/learned/README.md).
    "grid25_reward": {
        "task": {"name": "sensor_placement", "grid": 25, "preset": "recommended"},
        "planner": {**_PLANNER_25, "score": {"name": "linear", "features": list(FEATURES_SENSOR),
                                             "weights": [[1.0] + [0.0] * 5, [0.0] * 6]}},
        "budget": 100,
        "train": {**_TRAIN_25, "iterations": 10},
    },
    # ES from E[r] alone (grid25_reward's start, level with the hand-set Lambda), with 8x
    # grid25_es's episodes per iteration: 8 antithetic directions x 8 episodes a side = 128
    # (one lockstep batch since the per-episode params). Chosen after the three runs above:
    # ES had ~190x less gradient variance per second than REINFORCE, but at 16 episodes its
    # estimate was no larger than its SE (median |g|/SE 1.0); the SE falls as 1/sqrt(B), so 8x
    # the batch should lift |g|/SE to ~3 where the gradient is ~1 SE at 16. Adam 0.02 (not
    # 0.05): a smaller random walk while the estimate is still noisy. Seeds from 21,000, apart
    # from the other runs' (iteration i: 21,000 + 64 i ... + 63, each on both sides of
    # every direction: 21,000-21,767 for the 12 iterations).
    "grid25_reward_es": {
        "task": {"name": "sensor_placement", "grid": 25, "preset": "recommended"},
        "planner": _PLANNER_25_FROM_REWARD,
        "budget": 100,
        "train": {**_TRAIN_25, "estimator": "es", "pairs": 8, "pair_batch": 8, "sigma": 0.1,
                  "learning_rate": 0.02, "iterations": 12, "seed_start": 21_000},
    },
    # The wildfire task of Table 2 (pajax/experiment/wildfire_config.py: the paper's 40 x 40 task,
    # max_depth 20) at 100 calls per step (Table 2's smallest budget: the cheapest to train
    # on), with grid25_reward_es's estimator (the one that won on the sensor task:
    # results/learned/README.md) and sigma. A wildfire episode costs about a tenth of a
    # 25 x 25 one (measured: an iteration of 8 episodes in 3 s), so twice the directions
    # (16 x 8 episodes a side = 256 an iteration) and 30 iterations at Adam 0.05 fit about
    # the same half hour: chosen so the weights can move by up to ~1.5 (30 x 0.05) while
    # the SE of each estimate is 1/sqrt(2) of grid25_reward_es's. theta on the 5 wildfire
    # features starts at reward + info, the paper's score at lambda = 1.0, the middle of
    # Table 2's hand-set Lambda (0.5 ... 1.5): chosen because it is a member of the hand-set
    # family, level with it, and the other weights start at 0. |E(h)| = 11 = |Lambda| of
    # Table 2, so E(h) is as large as the hand-set subset's; tau = 0.1 as for the sensor task
    # (normalised terms). Seeds from
    # 23,000 (iteration i: 23,000 + 128 i ... + 127, each on both sides of every direction,
    # so 23,000-26,839), apart from every other run and from the report seeds 0-99.
    "wildfire_es": {
        "task": {"name": "wildfire"},
        "planner": {**_PLANNER_25, "record_grad": False, "gumbel_k": 11, "max_depth": 20,
                    "score": {"name": "linear", "features": list(WILDFIRE_FEATURES),
                              "weights": [[1.0, 1.0, 0.0, 0.0, 0.0], [0.0] * len(WILDFIRE_FEATURES)]}},
        "budget": 100,
        "train": {**_TRAIN_25, "estimator": "es", "pairs": 16, "pair_batch": 8, "sigma": 0.1,
                  "learning_rate": 0.05, "iterations": 30, "seed_start": 23_000},
    },
    # About a minute on 25x25 (notebooks/05_learned_scores.ipynb): 20 calls per step, short
    # episodes (4 placements). ES from E[r], as grid25_reward_es (its start and estimator
    # are the ones that learned on 25x25; from E[r] + I the Gumbel draws fill E(h) with
    # observations, every episode returns 0 and the ES differences vanish). 8 directions x
    # 4 episodes a side (32 seeds an iteration, 30 iterations: 30,000-30,959), sigma 0.2 and
    # Adam 0.1: chosen on these training seeds so the curve moves within the
    # notebook's minutes; a 10-iteration run went from 0.26 to 0.80 mean return.
    "grid25_quick": {
        "task": {"name": "sensor_placement", "grid": 25, "preset": "recommended", "horizon": 4,
                 "max_observations": 12},
        "planner": _PLANNER_25_FROM_REWARD,
        "budget": 20,
        "train": {**_TRAIN_25, "estimator": "es", "pairs": 8, "pair_batch": 4, "sigma": 0.2,
                  "iterations": 30, "learning_rate": 0.1, "seed_start": 30_000},
    },
    # Seconds: the CLI's tests (an 8x8 grid, 2 placements).
    "smoke": {
        "task": {"name": "sensor_placement", "grid": 8, "horizon": 2, "max_observations": 5, "delta": 1},
        "planner": {**_PLANNER_25, "gumbel_k": 4},
        "budget": 6,
        "train": {**_TRAIN_25, "iterations": 3, "batch": 2, "checkpoint_every": 1, "seed_start": 90_000},
    },
}
