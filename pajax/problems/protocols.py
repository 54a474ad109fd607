"""The roles of a problem, each a :class:`typing.Protocol`: what a task must implement.

A task is one object (a frozen dataclass subclassing :class:`pajax.problems.base.Problem`)
that plays several roles; each caller needs only some of them and checks those, **once,
when it is given the problem** (:func:`pajax.search.protocols.conform`, which raises
``PartError`` naming each missing member), never by probing during a run:

* :class:`Environment`, the real episode: ``reset``, ``env_step``, ``update_belief``,
  ``obs_valid*``, ``check_action*``. Checked by :func:`pajax.episodes.run_episodes`;
  :func:`pajax.search.plan` checks beliefs against ``reset``'s when the problem has this
  role.
* :class:`GenerativeModel`, what every planner samples from: ``check_beliefs*``,
  ``context*``, ``sample_state``, ``step``, ``is_terminal``, ``valid_actions``,
  ``root_valid_actions*``, ``obs_weight``. Checked by ``plan`` and by ``run_episodes`` (a
  policy's action is checked against the root's valid actions).
* :class:`PlannerHooks`, how the planners use the model: ``max_search_depth*`` (the
  capacity of a simulation state, which bounds a planner's default depth), ``rollout*``
  (the leaf estimate), ``rollout_action*``, ``obs_key*``. Checked by ``plan``.
* :class:`ScoreHooks`, PA-POMCPOW's node beliefs and score terms: ``root_node_belief*``,
  ``update_node_belief*``, ``score_terms``. Checked by its ``PaperScore`` family.
* :class:`FeatureHooks`, a learnable score's inputs: ``score_feature_names*``,
  ``score_features*``. Checked by the ``LinearScore`` family.
* :class:`ExperimentHooks`: ``check_feasible*``, ``action_class_features*`` (the
  experiments' ``validate`` and diagnostics).

``*``: :class:`~pajax.problems.base.Problem` has a default. Every role reads the two
static facts of :class:`ProblemFacts` (``num_actions``, ``discount``). A problem that only
plans (no real environment) implements :class:`GenerativeModel` alone and inherits
:class:`PlannerHooks` from :class:`Problem`. Methods are pure JAX functions of **one**
episode (one belief, one state, one action); :mod:`pajax.search.device` jits and vmaps them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Hashable, Protocol

import numpy as np

from pajax.types import Array, PRNGKey, PyTree

if TYPE_CHECKING:  # annotations only
    from pajax.problems.base import EnvStep, Step
    from pajax.scoring import ScoreFeatures, ScoreTerms

__all__ = [
    "Environment",
    "ExperimentHooks",
    "FeatureHooks",
    "GenerativeModel",
    "PlannerHooks",
    "ProblemFacts",
    "ScoreHooks",
]


class ProblemFacts(Protocol):
    """The static facts every role reads (a property or a class attribute each)."""

    @property
    def num_actions(self) -> int:
        """A, the size of the (fixed) action index space ``[0, A)``."""
        ...

    @property
    def discount(self) -> float:
        """gamma in (0, 1]."""
        ...


class Environment(ProblemFacts, Protocol):
    """The real episode, played by :func:`pajax.episodes.run_episodes`.

    A task implements ``reset``, ``env_step`` and ``update_belief``; ``obs_valid`` and
    ``check_action`` have defaults in :class:`Problem`. The true
    environment state may be much larger than a simulation state (the sensor task's is
    the whole field).
    """

    def reset(self, key: PRNGKey) -> tuple[PyTree, PyTree]:
        """A new episode: ``(env_state, initial belief)``."""
        ...

    def env_step(self, key: PRNGKey, env_state: PyTree, action: Array) -> EnvStep:
        """One real step of the true environment (check a concrete action with ``check_action``)."""
        ...

    def update_belief(self, belief: PyTree, action: Array, obs: Array) -> PyTree:
        """The agent's belief after a real ``(action, obs)``."""
        ...

    def obs_valid(self, obs: Array) -> Array:
        """[] bool: ``obs`` is one that ``env_step`` can give (computed inside jit)."""
        ...

    def check_action(self, action: Any, field: str = "action") -> None:
        """ValueError naming ``field`` unless a concrete ``action`` is legal."""
        ...


class GenerativeModel(ProblemFacts, Protocol):
    """What every planner samples from: the root context, states drawn from it and
    ``G(s, a) -> (s', o, r)``.

    A task implements ``sample_state``, ``step``, ``is_terminal``, ``valid_actions`` and
    ``obs_weight``; ``check_beliefs`` (default: no check of its own), ``context`` (default:
    the belief) and ``root_valid_actions`` (default: every action) have defaults in
    :class:`Problem`.
    """

    def check_beliefs(self, beliefs: PyTree) -> None:
        """Task-specific checks of B concrete beliefs (leaves ``[B, ...]``, what ``context``
        is given), ValueError naming ``beliefs`` and the episode; run by ``plan`` and the
        policies."""
        ...

    def context(self, belief: PyTree) -> PyTree:
        """What every simulation of one search shares (computed once per planning step)."""
        ...

    def sample_state(self, key: PRNGKey, ctx: PyTree) -> PyTree:
        """Draw s ~ b from the root context."""
        ...

    def step(self, key: PRNGKey, ctx: PyTree, state: PyTree, action: Array) -> Step:
        """The generative model G(s, a): ``Step(state, obs, reward)``."""
        ...

    def is_terminal(self, ctx: PyTree, state: PyTree) -> Array:
        """[] bool."""
        ...

    def valid_actions(self, ctx: PyTree, state: PyTree) -> Array:
        """[A] bool mask of the actions allowed in ``state``."""
        ...

    def root_valid_actions(self, ctx: PyTree) -> Array:
        """[A] bool mask of the actions allowed at the root."""
        ...

    def obs_weight(self, ctx: PyTree, state: PyTree, action: Array, next_state: PyTree, obs: Array) -> Array:
        """Z(o | s, a, s'), [] >= 0 (POMCPOW's particle weights)."""
        ...


class PlannerHooks(Protocol):
    """How the planners use the model: the search's capacity, the leaf estimate and
    observation matching. Every member has a default in :class:`Problem`.

    ``max_search_depth`` is the deepest search a simulation state holds (``None``: any;
    a planner's default depth stays within it, ``config.depth(discount, limit)``);
    ``rollout`` is the :class:`~pajax.search.protocols.LeafEstimate` (default: a
    discounted rollout of ``rollout_action``, a uniformly random valid action);
    ``obs_key`` the host key under which two observations are the same branch.
    """

    @property
    def max_search_depth(self) -> int | None:
        ...

    def rollout(self, key: PRNGKey, ctx: PyTree, state: PyTree, steps: Array, max_steps: int) -> Array:
        """The value of ``state`` with ``steps`` steps left, [] float32."""
        ...

    def rollout_action(self, key: PRNGKey, ctx: PyTree, state: PyTree) -> Array:
        """The default rollout's policy, [] int32."""
        ...

    def obs_key(self, obs: np.ndarray) -> Hashable:
        """Host-side key of an observation (exact match by default)."""
        ...


class ScoreHooks(Protocol):
    """PA-POMCPOW's node beliefs and the paper's score terms over every action
    (``PaperScore``). A task implements ``score_terms``; the node belief defaults to the
    belief (``root_node_belief``: the context; ``update_node_belief``: ``update_belief``)."""

    def root_node_belief(self, ctx: PyTree) -> PyTree:
        ...

    def update_node_belief(self, ctx: PyTree, node_belief: PyTree, action: Array, obs: Array) -> PyTree:
        ...

    def score_terms(self, ctx: PyTree, node_belief: PyTree) -> ScoreTerms:
        """``ScoreTerms(reward [A], info [A], valid [A])`` at a node."""
        ...


class FeatureHooks(Protocol):
    """The per-action features a learnable score reads (``LinearScore``); the default is
    the two score terms, ``("reward", "info")``."""

    @property
    def score_feature_names(self) -> tuple[str, ...]:
        ...

    def score_features(self, ctx: PyTree, node_belief: PyTree) -> ScoreFeatures:
        """``ScoreFeatures({name: [A]}, valid [A])`` for every name of ``score_feature_names``."""
        ...


class ExperimentHooks(Protocol):
    """What the experiments ask of a task; both have defaults (none) in :class:`Problem`.

    ``check_feasible()``: ValueError naming the field if the settings let an episode reach
    a state with no legal action (``pajax.experiment.runner.validate``);
    ``action_class_features(belief)``: ``[A, F]`` features under which equal actions are
    interchangeable, or ``None`` (``experiments.diagnostics``)."""

    def check_feasible(self) -> None:
        ...

    def action_class_features(self, belief: PyTree) -> Array | None:
        ...
