"""pajax.problems: the POMDP interface and small classic problems.

A problem's roles are the protocols of :mod:`pajax.problems.protocols` (``Environment``,
``GenerativeModel``, ``PlannerHooks``, ``ScoreHooks``, ``FeatureHooks``,
``ExperimentHooks``), each listing what a task must implement; :class:`Problem` is the
base class that gives their defaults.

A problem is a frozen dataclass whose methods are pure JAX functions of one episode; the
search jits and vmaps them. A minimal problem (a noisy coin you may guess or peek at)::

    import dataclasses, jax, jax.numpy as jnp
    from pajax.problems import Problem, Step, EnvStep

    @dataclasses.dataclass(frozen=True)
    class Coin(Problem):           # state: 0/1; actions: 0 peek, 1 say 0, 2 say 1
        num_actions = 3
        discount = 0.9
        def reset(self, key):
            return jax.random.bernoulli(key).astype(jnp.int32), jnp.full((2,), 0.5)
        def sample_state(self, key, ctx):   # ctx = belief = [P(0), P(1)]
            return jax.random.categorical(key, jnp.log(ctx)).astype(jnp.int32)
        def step(self, key, ctx, s, a):
            flip = jax.random.bernoulli(key, 0.2)
            obs = jnp.where(a == 0, s ^ flip, 0).astype(jnp.int32)
            reward = jnp.where(a == 0, -1.0, jnp.where(a - 1 == s, 10.0, -10.0))
            return Step(s, obs, reward)
        def env_step(self, key, s, a):
            out = self.step(key, None, s, a)
            return EnvStep(s, out.obs, out.reward, a > 0)
        def update_belief(self, b, a, o):
            like = jnp.where(a == 0, jnp.where(jnp.arange(2) == o, 0.8, 0.2), 0.5)
            return b * like / jnp.sum(b * like)
        def is_terminal(self, ctx, s): return jnp.zeros((), bool)
        def valid_actions(self, ctx, s): return jnp.ones((3,), bool)
        def obs_weight(self, ctx, s, a, sp, o):
            return jnp.where(a == 0, jnp.where(o == sp, 0.8, 0.2), 1.0)

    from pajax.search import POMCPOWConfig, plan
    keys = jax.random.split(jax.random.key(0), 4)
    actions, stats = plan(Coin(), POMCPOWConfig(), keys, jnp.full((4, 2), 0.5))

Add ``score_terms`` (a ``pajax.scoring.ScoreTerms``, the ``ScoreHooks`` role) to use PA-POMCPOW.
"""

from pajax.problems.bandit import ScoredBandit
from pajax.problems.base import EnvStep, Problem, Step, uniform_valid_action
from pajax.problems.light_dark import LightDark, LightDarkState
from pajax.problems.protocols import (
    Environment,
    ExperimentHooks,
    FeatureHooks,
    GenerativeModel,
    PlannerHooks,
    ProblemFacts,
    ScoreHooks,
)
from pajax.problems.tiger import Tiger

__all__ = ["EnvStep", "Environment", "ExperimentHooks", "FeatureHooks", "GenerativeModel", "LightDark",
           "LightDarkState", "PlannerHooks", "Problem", "ProblemFacts", "ScoreHooks", "ScoredBandit", "Step", "Tiger",
           "uniform_valid_action"]
