"""A one-step scored bandit: the smallest problem whose expected return under a stochastic
E(root) can be enumerated exactly (the exact-gradient checks of :mod:`pajax.learn`).

``A`` arms with fixed rewards ``rewards[a]`` and ``F`` fixed per-arm features
``features[f][a]`` (the inputs of a :class:`~pajax.search.LinearScore`). Each of the
episode's ``steps`` real steps (default 1) is the same pick: an arm and its reward. The
model is deterministic and the belief carries nothing (``[1]`` zeros).

With PA-POMCPOW at ``max_depth=1`` and at least ``k`` tree queries (k = the size of E(root),
at most ``k_action``), every arm of E(root) is tried once, its Q is its reward exactly, no
node below the root is ever scored, and MaxQ returns the best arm of E(root). So the
return of a step is ``max_{a in E} rewards[a]``, and for a Plackett–Luce E(root) of logits
``l`` its expected value is ``sum_E p(E | l) max_{a in E} rewards[a]`` over the ordered
k-subsets ``E`` (tested against the search itself).
"""

from __future__ import annotations

import dataclasses
import itertools

import jax.numpy as jnp
import numpy as np

from pajax.checks import check, check_int
from pajax.problems.base import EnvStep, Problem, Step
from pajax.types import Array, PRNGKey

__all__ = ["ScoredBandit"]


@dataclasses.dataclass(frozen=True)
class ScoredBandit(Problem):
    """One pick among ``A`` arms; reward ``rewards[a]``; features for a learnable score.

    Attributes:
        rewards: the A arm rewards (distinct values make MaxQ's pick unique).
        features: ``F`` rows of ``A`` values, the score features ``f0, f1, ...``.
        steps: real steps per episode, each the same one-pick problem (the search always
            plans one pick: its state starts at 0 and is terminal after it).
    """

    rewards: tuple[float, ...] = (0.0, 1.0, 0.5, 2.0, -1.0)
    steps: int = 1
    features: tuple[tuple[float, ...], ...] = ((0.2, 0.9, -0.4, 0.5, 1.1), (-0.7, 0.3, 0.8, 0.6, -0.2))

    def __post_init__(self):
        rewards = np.asarray(self.rewards, np.float64)
        check(rewards.ndim == 1 and rewards.size >= 2 and np.all(np.isfinite(rewards)), "rewards",
              f"must be >= 2 finite numbers, got {self.rewards!r}")
        features = np.asarray(self.features, np.float64)
        check(features.ndim == 2 and features.shape[1] == rewards.size and np.all(np.isfinite(features)),
              "features", f"must be F rows of {rewards.size} finite numbers, got shape {features.shape}")
        check_int(self.steps, "steps", 1)
        object.__setattr__(self, "rewards", tuple(float(x) for x in rewards))
        object.__setattr__(self, "features", tuple(tuple(float(x) for x in row) for row in features))

    @property
    def num_actions(self) -> int:
        return len(self.rewards)

    @property
    def discount(self) -> float:
        return 1.0

    @property
    def score_feature_names(self) -> tuple[str, ...]:
        return tuple(f"f{i}" for i in range(len(self.features)))

    def _reward(self, action: Array) -> Array:
        return jnp.asarray(self.rewards, jnp.float32)[action]

    def reset(self, key: PRNGKey):
        del key
        return jnp.zeros((), jnp.int32), jnp.zeros((1,), jnp.float32)

    def env_step(self, key: PRNGKey, env_state: Array, action: Array) -> EnvStep:
        del key
        self.check_action(action)
        done = env_state + 1 >= self.steps
        return EnvStep(env_state + 1, jnp.zeros((), jnp.int32), self._reward(action), done)

    def update_belief(self, belief: Array, action: Array, obs: Array) -> Array:
        self.check_action(action)
        return belief

    def sample_state(self, key: PRNGKey, ctx: Array) -> Array:
        return jnp.zeros((), jnp.int32)

    def step(self, key: PRNGKey, ctx, state: Array, action: Array) -> Step:
        return Step(state + 1, jnp.zeros((), jnp.int32), self._reward(action))

    def is_terminal(self, ctx, state: Array) -> Array:
        return state >= 1

    def valid_actions(self, ctx, state: Array) -> Array:
        return jnp.ones((self.num_actions,), bool)

    def obs_weight(self, ctx, state, action, next_state, obs) -> Array:
        return jnp.ones((), jnp.float32)

    def score_features(self, ctx, node_belief):
        from pajax.scoring import ScoreFeatures

        values = jnp.asarray(self.features, jnp.float32)
        return ScoreFeatures({name: values[i] for i, name in enumerate(self.score_feature_names)},
                             jnp.ones((self.num_actions,), bool))

    def score_terms(self, ctx, node_belief):
        """The first two features as E[r] and I (the paper's score, for PaperScore)."""
        from pajax.scoring import ScoreTerms

        values = jnp.asarray(self.features, jnp.float32)
        info = values[1] if values.shape[0] > 1 else jnp.zeros_like(values[0])
        return ScoreTerms(values[0], info, jnp.ones((self.num_actions,), bool))

    def expected_return(self, logits, k: int) -> float:
        """One step's expected return when E(root) is a Plackett–Luce draw of ``k`` arms
        with ``logits`` [A]: ``sum_E p(E) max_{a in E} rewards[a]`` over the ordered
        k-subsets, float64 by enumeration (see the module docstring)."""
        weights = np.exp(np.asarray(logits, np.float64))
        check(weights.shape == (self.num_actions,), "logits", f"must be [{self.num_actions}], got {weights.shape}")
        check_int(k, "k", 1, self.num_actions)
        rewards = np.asarray(self.rewards)
        total = 0.0
        for picks in itertools.permutations(range(self.num_actions), k):
            left, prob = np.ones(self.num_actions, bool), 1.0
            for a in picks:
                prob *= weights[a] / weights[left].sum()
                left[a] = False
            total += prob * rewards[list(picks)].max()
        return total
