"""The classic Tiger POMDP (Kaelbling, Littman & Cassandra 1998), optionally with useless actions.

States: 0 = tiger behind the left door, 1 = behind the right door. Actions: 0 = listen,
1 = open left, 2 = open right, then ``num_extra_actions`` no-ops (``3, 4, ...``).
Observations: 0 = hear left, 1 = hear right.

* listen: reward -1, state unchanged, hears the correct side with probability 0.85;
* open a door: -100 if the tiger is behind it, +10 otherwise; the problem resets (the tiger
  is placed uniformly at random) and the observation is uniform;
* no-op (the "useless" actions): reward -1, state unchanged, uniform observation.

gamma = 0.95, never terminal. The belief is ``probs`` ([2], P(tiger left), P(tiger right)).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from pajax.checks import check, check_bool, check_in, check_int, check_number, is_concrete
from pajax.problems.base import EnvStep, Problem, Step
from pajax.types import Array, PRNGKey

__all__ = ["Tiger", "LISTEN", "OPEN_LEFT", "OPEN_RIGHT"]

LISTEN, OPEN_LEFT, OPEN_RIGHT = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class Tiger(Problem):
    """Tiger with ``num_extra_actions`` useless no-op actions appended.

    Attributes:
        listen_accuracy: P(hear the correct side | listen).
        num_extra_actions: extra actions with reward -1 and uninformative observations.
        gamma: discount.
        rollout_listen: rollouts always listen (a domain heuristic with deterministic
            value -1 per step) instead of the default uniformly random action.
    """

    listen_accuracy: float = 0.85
    num_extra_actions: int = 0
    gamma: float = 0.95
    listen_reward: float = -1.0
    tiger_reward: float = -100.0
    escape_reward: float = 10.0
    rollout_listen: bool = False

    def __post_init__(self):
        check_in(self.listen_accuracy, "listen_accuracy", 0.5, 1)
        check_int(self.num_extra_actions, "num_extra_actions", 0)
        check_in(self.gamma, "gamma", 0, 1, low_open=True)
        for name, value in (("listen_reward", self.listen_reward), ("tiger_reward", self.tiger_reward),
                            ("escape_reward", self.escape_reward)):
            check_number(value, name)
        check_bool(self.rollout_listen, "rollout_listen")

    def check_beliefs(self, beliefs: np.ndarray) -> None:
        """Each belief is a distribution over the two doors: entries >= 0 summing to 1."""
        probs = np.asarray(beliefs, np.float64)
        bad = np.flatnonzero(np.any(probs < 0, axis=-1) | (np.abs(probs.sum(axis=-1) - 1.0) > 1e-4))
        check(bad.size == 0, "beliefs",
              f"must be probabilities >= 0 summing to 1; episode(s) {bad.tolist()} are not "
              f"(first: {probs[bad[0]].tolist() if bad.size else None})")

    @property
    def num_actions(self) -> int:
        return 3 + int(self.num_extra_actions)

    @property
    def discount(self) -> float:
        return float(self.gamma)

    # ------------------------------------------------------------------ model tables
    def reward_table(self) -> np.ndarray:
        """[S, A] r(s, a)."""
        table = np.full((2, self.num_actions), self.listen_reward, np.float32)
        table[:, OPEN_LEFT] = [self.tiger_reward, self.escape_reward]
        table[:, OPEN_RIGHT] = [self.escape_reward, self.tiger_reward]
        return table

    def obs_table(self) -> np.ndarray:
        """[A, S, O] P(o | s, a) with s the state before the action."""
        table = np.full((self.num_actions, 2, 2), 0.5, np.float32)
        p = self.listen_accuracy
        table[LISTEN] = [[p, 1.0 - p], [1.0 - p, p]]
        return table

    # ------------------------------------------------------------------ Environment (pajax.problems.protocols)
    def reset(self, key: PRNGKey):
        tiger = jax.random.bernoulli(key).astype(jnp.int32)
        return tiger, jnp.full((2,), 0.5, jnp.float32)

    def env_step(self, key: PRNGKey, env_state: Array, action: Array) -> EnvStep:
        """One real step. A concrete action outside ``[0, num_actions)`` is a ValueError; a
        traced one (under jit, unchecked: internal) gives reward NaN and observation -1,
        which :func:`pajax.episodes.run_episodes` rejects, instead of a clamped action's."""
        self.check_action(action)
        out = self.step(key, None, env_state, action)
        ok = (action >= 0) & (action < self.num_actions)
        return EnvStep(out.state, jnp.where(ok, out.obs, -1), jnp.where(ok, out.reward, jnp.nan),
                       jnp.zeros((), bool))

    def obs_valid(self, obs: Array) -> Array:
        """0 (hear left) or 1 (hear right)."""
        return (obs == 0) | (obs == 1)

    def update_belief(self, belief: Array, action: Array, obs: Array) -> Array:
        """Bayes rule for listen/no-op; uniform after opening a door. [2] -> [2]."""
        self.check_action(action)
        check(np.shape(obs) == (), "obs", f"must be one observation (0 or 1), got shape {np.shape(obs)}")
        dtype = jnp.result_type(obs)
        got = repr(obs) if is_concrete(obs) else str(dtype)
        check(jnp.issubdtype(dtype, jnp.integer), "obs",
              f"must be an integer observation, 0 (hear left) or 1 (hear right), got {got}")
        if is_concrete(obs):
            check(int(obs) in (0, 1), "obs", f"must be 0 (hear left) or 1 (hear right), got {obs!r}")
        likelihood = jnp.asarray(self.obs_table())[action, :, obs]
        posterior = belief * likelihood
        posterior = posterior / jnp.sum(posterior)
        opened = (action == OPEN_LEFT) | (action == OPEN_RIGHT)
        updated = jnp.where(opened, jnp.full((2,), 0.5, belief.dtype), posterior)
        if is_concrete(obs):
            return updated
        return jnp.where((obs == 0) | (obs == 1), updated, jnp.nan)  # inside jit: a bad obs gives a NaN belief

    # ------------------------------------------------------------------ GenerativeModel
    def sample_state(self, key: PRNGKey, ctx: Array) -> Array:
        return jax.random.categorical(key, jnp.log(ctx)).astype(jnp.int32)

    def step(self, key: PRNGKey, ctx, state: Array, action: Array) -> Step:
        reset_key, obs_key = jax.random.split(key)
        reward = jnp.asarray(self.reward_table())[state, action]
        opened = (action == OPEN_LEFT) | (action == OPEN_RIGHT)
        next_state = jnp.where(
            opened, jax.random.bernoulli(reset_key).astype(jnp.int32), state
        )
        p_left = jnp.asarray(self.obs_table())[action, state, 0]
        obs = jnp.where(jax.random.uniform(obs_key) < p_left, 0, 1).astype(jnp.int32)
        return Step(next_state, obs, reward)

    def is_terminal(self, ctx, state: Array) -> Array:
        return jnp.zeros((), bool)

    def valid_actions(self, ctx, state: Array) -> Array:
        return jnp.ones((self.num_actions,), bool)

    def rollout_action(self, key: PRNGKey, ctx, state: Array) -> Array:
        """Listen (``rollout_listen``) or a uniform action: every action is always valid,
        so an O(1) ``randint`` replaces the base class's O(A) Gumbel draw."""
        if self.rollout_listen:
            return jnp.asarray(LISTEN, jnp.int32)
        return jax.random.randint(key, (), 0, self.num_actions, jnp.int32)

    def obs_weight(self, ctx, state, action, next_state, obs) -> Array:
        return jnp.asarray(self.obs_table())[action, state, obs]

    # ------------------------------------------------------------------ ScoreHooks (PA-POMCPOW)
    def score_terms(self, ctx, node_belief: Array):
        """Finite-form E_b[r(s, a)] and exact expected entropy reduction, over all actions."""
        from pajax import scoring

        reward = scoring.expected_reward_finite(node_belief, jnp.asarray(self.reward_table()))
        info = scoring.info_gain_finite(node_belief, jnp.asarray(self.obs_table()))
        return scoring.ScoreTerms(
            reward=reward, info=info, valid=jnp.ones((self.num_actions,), bool)
        )
