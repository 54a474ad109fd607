"""The POMDP problem base class, :class:`Problem`: the defaults of a problem's roles, whose
contracts are the protocols of :mod:`pajax.problems.protocols` (the real environment, the
generative model, the planner hooks, the score hooks, the experiment hooks).

A problem is a frozen (hashable) dataclass whose methods are pure JAX functions of **one**
episode: one belief, one state, one action. The search (:mod:`pajax.search.device`) is the
only place that jits them and vmaps them over the ``B`` episodes of a lockstep batch, so a
problem never deals with batching. Actions are integers in ``[0, num_actions)``;
observations are fixed-shape arrays; states, beliefs and contexts are pytrees of fixed shape.

Four kinds of object flow through the interface:

* ``belief``: the agent's belief between real steps (``reset`` makes it, ``update_belief``
  conditions it on a real observation).
* ``ctx``: the *planning context*, ``context(belief)``, computed once per planning step and
  shared by every simulation of that step's search (for the GP task: the root posterior and
  its factors; for small problems: the belief itself).
* ``state``: a simulation state, drawn from the root by ``sample_state(key, ctx)`` and moved
  by ``step``. For the sensor task it holds only what a simulation touched (lazy sampling).
* ``node belief`` (PA-POMCPOW only): the root belief updated along a tree path,
  ``root_node_belief(ctx)`` then ``update_node_belief(ctx, nb, action, obs)`` per tree step,
  scored by ``score_terms(ctx, nb)`` over all actions at once (a learnable score reads
  ``score_features(ctx, nb)`` instead).

The real environment is separate (``reset``/``env_step``), because a task's true state may be
much larger than a simulation state (the sensor task's true state is the whole field):
:class:`~pajax.problems.protocols.Environment` and
:class:`~pajax.problems.protocols.GenerativeModel` are separate roles.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Hashable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pajax.checks import check, is_concrete
from pajax.types import Array, PRNGKey, PyTree

__all__ = ["Problem", "Step", "EnvStep", "uniform_valid_action"]


class Step(NamedTuple):
    """Output of the generative model ``G(s, a) -> (s', o, r)``."""

    state: PyTree  # next state s'
    obs: Array  # observation o, fixed shape
    reward: Array  # [] r(s, a, s')


class EnvStep(NamedTuple):
    """Output of one real environment step."""

    env_state: PyTree
    obs: Array
    reward: Array  # []
    done: Array  # [] bool


def uniform_valid_action(key: PRNGKey, valid: Array) -> Array:
    """A uniformly random index among ``valid`` ([A] bool); Gumbel-max, exact. Returns []."""
    noise = jax.random.gumbel(key, valid.shape)
    return jnp.argmax(jnp.where(valid, noise, -jnp.inf)).astype(jnp.int32)


@dataclasses.dataclass(frozen=True)
class Problem:
    """Base class of a POMDP: the defaults of its roles. Subclasses are frozen dataclasses
    of static settings.

    The roles and what a task must implement are the protocols of
    :mod:`pajax.problems.protocols`; this class implements none of the required members
    (``num_actions``, ``discount``; ``reset``, ``env_step``, ``update_belief``;
    ``sample_state``, ``step``, ``is_terminal``, ``valid_actions``, ``obs_weight``;
    ``score_terms`` for PA-POMCPOW), so a problem that lacks one is refused by name where
    its role is checked (``plan``, ``run_episodes``, a score family), before any work.
    What it gives, by role (the sections below): ``Environment``'s ``check_action`` and
    ``obs_valid``; ``GenerativeModel``'s ``check_beliefs``, ``context`` and
    ``root_valid_actions``; every ``PlannerHooks`` member (``max_search_depth``,
    ``rollout_action``, ``obs_key``, ``rollout``); ``ScoreHooks``' ``root_node_belief`` and
    ``update_node_belief``; both ``FeatureHooks`` members; both ``ExperimentHooks`` members.
    """

    # ------------------------------------------------------------------ Environment
    def check_action(self, action: Any, field: str = "action") -> None:
        """ValueError naming ``field`` unless a concrete ``action`` is one integer in
        ``[0, num_actions)`` (a traced one: only its shape and dtype are checked)."""
        check(np.ndim(action) == 0, field, f"must be one action (a scalar), got shape {np.shape(action)}")
        is_array = isinstance(action, (np.ndarray, np.generic, jax.Array))
        dtype = np.dtype(action.dtype) if is_array else np.result_type(action)
        check(np.issubdtype(dtype, np.integer) and not isinstance(action, (bool, np.bool_)), field,
              f"must be an integer action index, got {action!r}")
        if is_concrete(action):
            value = int(action)
            check(0 <= value < self.num_actions, field, f"must lie in [0, {self.num_actions}), got {value}")

    def obs_valid(self, obs: Array) -> Array:
        """[] bool: ``obs`` (one episode's real observation, traced under jit) is one that
        ``env_step`` can give. :func:`pajax.episodes.run_episodes` computes it inside the
        jitted environment step (one reduction) and raises a ValueError naming ``obs`` and
        the episode where it is False, before ``update_belief`` conditions on it. Default:
        every observation is (NaN and inf are caught for every problem)."""
        del obs
        return jnp.ones((), bool)

    # ------------------------------------------------------------------ GenerativeModel
    def check_beliefs(self, beliefs: PyTree) -> None:
        """Problem-specific checks of B concrete beliefs (leaves ``[B, ...]``, NumPy), run
        by :func:`pajax.search.plan` and the policies before any work; ValueError naming
        ``beliefs`` and the episode. Default: none (shapes, dtypes and finiteness are
        checked for every problem)."""
        del beliefs

    def context(self, belief: PyTree) -> PyTree:
        """What every simulation of one search shares (default: the belief itself)."""
        return belief

    def root_valid_actions(self, ctx: PyTree) -> Array:
        """[A] bool mask of the actions allowed at the root (default: all)."""
        return jnp.ones((self.num_actions,), bool)

    # ------------------------------------------------------------------ PlannerHooks
    @property
    def max_search_depth(self) -> int | None:
        """The deepest search the simulation states support (``None``: any depth)."""
        return None

    def rollout_action(self, key: PRNGKey, ctx: PyTree, state: PyTree) -> Array:
        """The rollout policy (default: uniformly random valid action)."""
        return uniform_valid_action(key, self.valid_actions(ctx, state))

    def obs_key(self, obs: np.ndarray) -> Hashable:
        """Host-side key under which two observations count as equal (exact match)."""
        return np.asarray(obs).tobytes()

    # ------------------------------------------------------------------ ScoreHooks, FeatureHooks
    def root_node_belief(self, ctx: PyTree) -> PyTree:
        """The belief at the root node (default: the context, i.e. the belief)."""
        return ctx

    def update_node_belief(
        self, ctx: PyTree, node_belief: PyTree, action: Array, obs: Array
    ) -> PyTree:
        """The node belief one tree step down (default: ``update_belief``)."""
        del ctx
        return self.update_belief(node_belief, action, obs)

    @property
    def score_feature_names(self) -> tuple[str, ...]:
        """The names of :meth:`score_features`' entries (default: the two score terms)."""
        return ("reward", "info")

    def score_features(self, ctx: PyTree, node_belief: PyTree) -> Any:
        """``pajax.scoring.ScoreFeatures`` at a node: ``{name: [A]}`` for every name of
        :attr:`score_feature_names` and the valid mask (the inputs of a learnable score,
        :class:`pajax.search.scores.LinearScore`). Default: ``reward`` and ``info`` of
        ``score_terms``."""
        from pajax.scoring import ScoreFeatures

        terms = self.score_terms(ctx, node_belief)
        return ScoreFeatures({"reward": terms.reward, "info": terms.info}, terms.valid)

    # ------------------------------------------------------------------ ExperimentHooks
    def check_feasible(self) -> None:
        """ValueError naming the field if the settings let an episode reach a state with no
        legal action before it ends (run by the experiments' ``validate``). Default: none."""

    def action_class_features(self, belief: PyTree) -> Array | None:
        """``[A, F]`` features of every action at ``belief`` (the belief a search plans
        from) such that actions with equal features are interchangeable there, their values
        equal up to what the features leave out; on a scale where a difference of about
        1e-3 is immaterial. :mod:`pajax.experiment.diagnostics` groups root actions into classes
        of equal (rounded) features. Default ``None``: the problem defines no classes."""
        del belief
        return None

    # ------------------------------------------------------------------ PlannerHooks: the leaf estimate
    def rollout(
        self, key: PRNGKey, ctx: PyTree, state: PyTree, steps: Array, max_steps: int
    ) -> Array:
        """The leaf estimate every planner uses: the value of ``state`` with ``steps``
        steps left, [] float32 (a new leaf is valued r + gamma * this).

        Default: the discounted return of ``rollout_action`` from ``state`` for ``steps``
        steps. ``steps`` ([] int) may vary per episode; ``max_steps`` (static) fixes the
        scan length. Stops early (masks the rest) once a state is terminal, as POMDPTools'
        ``RolloutSimulator`` does. Override for a cheaper task-specific rollout, another
        rollout policy or a value heuristic (the sensor task's ``leaf`` option); the
        planners only read the returned value.
        """

        def body(carry, key_t):
            state, ret, disc, alive = carry
            act_key, step_key = jax.random.split(key_t)
            alive = alive & ~self.is_terminal(ctx, state)
            action = self.rollout_action(act_key, ctx, state)
            out = self.step(step_key, ctx, state, action)
            ret = ret + jnp.where(alive, disc * out.reward, 0.0)
            state = jax.tree_util.tree_map(
                lambda new, old: jnp.where(alive, new, old), out.state, state
            )
            return (state, ret, disc * self.discount, alive), None

        alive = jnp.arange(max_steps) < steps
        keys = jax.random.split(key, max_steps)

        def masked_body(carry, xs):
            key_t, alive_t = xs
            state, ret, disc, alive_c = carry
            return body((state, ret, disc, alive_c & alive_t), key_t)

        init = (state, jnp.zeros((), jnp.float32), jnp.ones((), jnp.float32), True)
        (_, ret, _, _), _ = jax.lax.scan(masked_body, init, (keys, alive))
        return ret
