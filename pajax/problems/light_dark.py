"""A 1-D light-dark POMDP with continuous observations.

We use the variant of the POMCPOW paper (Sunberg & Kochenderfer, ICAPS 2018, section 5.2;
``simple_lightdark.jl`` in zsunberg/ContinuousPOMDPTreeSearchExperiments.jl), not
POMDPModels.jl's ``LightDark1D``, because the paper reports POMCP and POMCPOW on it
(Table 1: POMCPOW 56.1, POMCP -7.1). Constants, all from that source:

* state: integer position in ``[-60, 60]`` plus a terminal flag;
* actions: moves ``-10, -1, +1, +10`` (reward -1, position clamped to ``[-60, 60]``) and
  ``0`` = "declare" (index 2): +100 if the position is 0, else -100, then terminal;
* observation: ``o ~ N(s', sigma(s'))`` with ``sigma(x) = |x - 10| + 1e-4`` (the light is at
  ``x = 10``);
* initial state uniform on ``{-30, ..., 30}``; gamma = 0.95.

The agent's belief is a Gaussian (``pajax.beliefs.gaussian.GaussianBelief``, D = 1),
initially the moments of the uniform prior (mean 0, variance (61^2 - 1)/12). The noise
depends on the state, so the update is moment-matched (assumed-density): the observation
is treated as ``x + v`` with ``Var(v) = E_b[(x - 10)^2]``, then a Kalman update. Planning
states are drawn from the belief and rounded to the integer grid.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.stats as jstats

from pajax.checks import check_in, check_int, check_number, check_positive_float
from pajax.problems.base import EnvStep, Problem, Step
from pajax.types import Array, PRNGKey

__all__ = ["LightDark", "LightDarkState", "DECLARE"]

DECLARE = 2
_MOVES = (-10, -1, 0, 1, 10)


class LightDarkState(NamedTuple):
    """A light-dark state: ``position`` [] int32 and ``done`` [] bool (declared)."""

    position: Array
    done: Array


@dataclasses.dataclass(frozen=True)
class LightDark(Problem):
    """The POMCPOW paper's 1-D light-dark problem (constants in the module docstring)."""

    radius: int = 60
    light: float = 10.0
    noise_floor: float = 1e-4
    init_half_width: int = 30
    gamma: float = 0.95
    goal_reward: float = 100.0
    move_reward: float = -1.0

    def __post_init__(self):
        check_int(self.radius, "radius", 1)
        check_int(self.init_half_width, "init_half_width", 0, self.radius)
        for name, value in (("light", self.light), ("goal_reward", self.goal_reward),
                            ("move_reward", self.move_reward)):
            check_number(value, name)
        check_positive_float(self.noise_floor, "noise_floor")
        check_in(self.gamma, "gamma", 0, 1, low_open=True)

    @property
    def num_actions(self) -> int:
        return len(_MOVES)

    @property
    def discount(self) -> float:
        return float(self.gamma)

    def _moves(self) -> Array:
        return jnp.asarray(_MOVES, jnp.int32)

    def noise_std(self, position: Array) -> Array:
        """sigma(x) = |x - light| + noise_floor."""
        return jnp.abs(position.astype(jnp.float32) - self.light) + self.noise_floor

    def _move(self, position: Array, action: Array) -> Array:
        return jnp.clip(position + self._moves()[action], -self.radius, self.radius)

    def _reward(self, position: Array, action: Array) -> Array:
        declare_reward = jnp.where(position == 0, self.goal_reward, -self.goal_reward)
        return jnp.where(action == DECLARE, declare_reward, self.move_reward).astype(jnp.float32)

    def _initial_belief(self):
        from pajax.beliefs.gaussian import GaussianBelief

        width = 2 * self.init_half_width + 1
        var = (width**2 - 1) / 12.0
        return GaussianBelief(mean=jnp.zeros((1,), jnp.float32), cov=jnp.full((1, 1), var, jnp.float32))

    # ------------------------------------------------------------------ Environment (pajax.problems.protocols)
    def reset(self, key: PRNGKey):
        position = jax.random.randint(key, (), -self.init_half_width, self.init_half_width + 1)
        return LightDarkState(position.astype(jnp.int32), jnp.zeros((), bool)), self._initial_belief()

    def env_step(self, key: PRNGKey, env_state: LightDarkState, action: Array) -> EnvStep:
        self.check_action(action)
        out = self.step(key, None, env_state, action)
        return EnvStep(out.state, out.obs, out.reward, out.state.done)

    def update_belief(self, belief, action: Array, obs: Array):
        """Shift by the move, then a moment-matched Kalman update on ``obs``; declare: unchanged."""
        self.check_action(action)
        from pajax.beliefs.gaussian import GaussianBelief, kalman_update

        shift = jnp.where(action == DECLARE, 0, self._moves()[action]).astype(jnp.float32)
        moved = GaussianBelief(mean=belief.mean + shift, cov=belief.cov)
        noise_var = self._expected_noise_var(moved.mean[0], moved.cov[0, 0])
        updated = kalman_update(
            moved,
            jnp.ones((1, 1), jnp.float32),
            jnp.reshape(noise_var, (1, 1)),
            jnp.reshape(obs.astype(jnp.float32), (1,)),
            jnp.zeros((1,), jnp.float32),
        )
        keep = action == DECLARE
        return jax.tree_util.tree_map(lambda old, new: jnp.where(keep, old, new), belief, updated)

    def _expected_noise_var(self, mean: Array, var: Array) -> Array:
        """E_b[sigma(x)^2] for x ~ N(mean, var), up to the tiny noise-floor cross term."""
        return (mean - self.light) ** 2 + var + self.noise_floor**2

    # ------------------------------------------------------------------ GenerativeModel
    def sample_state(self, key: PRNGKey, ctx) -> LightDarkState:
        draw = ctx.mean[0] + jnp.sqrt(ctx.cov[0, 0]) * jax.random.normal(key)
        position = jnp.clip(jnp.round(draw), -self.radius, self.radius).astype(jnp.int32)
        return LightDarkState(position, jnp.zeros((), bool))

    def step(self, key: PRNGKey, ctx, state: LightDarkState, action: Array) -> Step:
        reward = self._reward(state.position, action)
        declare = action == DECLARE
        position = jnp.where(declare, state.position, self._move(state.position, action))
        next_state = LightDarkState(position.astype(jnp.int32), state.done | declare)
        obs = position.astype(jnp.float32) + self.noise_std(position) * jax.random.normal(key)
        return Step(next_state, obs, reward)

    def is_terminal(self, ctx, state: LightDarkState) -> Array:
        return state.done

    def valid_actions(self, ctx, state) -> Array:
        return jnp.ones((self.num_actions,), bool)

    def rollout_action(self, key: PRNGKey, ctx, state) -> Array:
        """A uniform action (all are always valid; O(1) instead of a Gumbel draw)."""
        return jax.random.randint(key, (), 0, self.num_actions, jnp.int32)

    def obs_weight(self, ctx, state, action, next_state, obs) -> Array:
        """The Gaussian likelihood N(o; s', sigma(s'))."""
        position = next_state.position
        return jstats.norm.pdf(obs, position.astype(jnp.float32), self.noise_std(position))

    # ------------------------------------------------------------------ ScoreHooks (PA-POMCPOW)
    def score_terms(self, ctx, node_belief):
        """E_b[r(s, a)] (declare: Gaussian mass of the cell 0) and linear-Gaussian info gain."""
        from pajax import scoring

        mean, var = node_belief.mean[0], node_belief.cov[0, 0]
        std = jnp.sqrt(jnp.maximum(var, 1e-12))
        p_goal = jstats.norm.cdf((0.5 - mean) / std) - jstats.norm.cdf((-0.5 - mean) / std)
        declare_value = self.goal_reward * (2.0 * p_goal - 1.0)
        is_declare = jnp.arange(self.num_actions) == DECLARE
        reward = jnp.where(is_declare, declare_value, self.move_reward)
        moved_means = mean + self._moves().astype(jnp.float32)
        noise_var = self._expected_noise_var(moved_means, var)
        info = scoring.info_gain_linear_gaussian(
            node_belief.cov,
            jnp.ones((self.num_actions, 1, 1), jnp.float32),
            noise_var[:, None, None],
        )
        info = jnp.where(is_declare, 0.0, info)
        return scoring.ScoreTerms(
            reward=reward.astype(jnp.float32),
            info=info.astype(jnp.float32),
            valid=jnp.ones((self.num_actions,), bool),
        )

