"""PA-POMCPOW: POMCPOW with prioritised action widening (paper Algorithms 1 and 2).

POMCPOW whose action widening takes the next action from an ordered set E(h), computed by
a selection rule (:mod:`pajax.search.selection`) from the node belief the first time h is
visited (``simulate`` at h; a new leaf is valued by a rollout and scored only if it is
visited again):

* node belief: ``root_node_belief(ctx)`` at the root, ``update_node_belief(ctx, b_parent,
  a, o_h)`` below (the authors carried the belief down the path; we compute it once per
  node, when it is first needed, and keep it at the node);
* the score terms of the config's ``score`` family (:mod:`pajax.search.scores`): by
  default ``problem.score_terms(ctx, node_belief)``, normalised to [-1, 1] if
  ``normalize`` (the paper found it helps); a ``LinearScore`` combines the problem's
  ``score_features`` with weights ``params.score_weights``; then weighted by the run-time
  ``params.reward_weight`` and ``params.info_weight``;
* ``selection``: :class:`~pajax.search.selection.SubsetSelection` (|Lambda| actions per
  node, so no node holds more than |Lambda| children) or
  :class:`~pajax.search.selection.PrioritySelection` (all actions, a chunk per refill),
  or any :class:`~pajax.search.protocols.SelectionRule` (checked when the config is made);
  a stochastic rule (:class:`~pajax.search.selection.GumbelSelection`) also returns the
  log-probability of its draw and its gradient in the run-time parameters, recorded per
  scored node (:func:`selection_stats`, ``PAStats.selection``); a revising rule
  (:class:`~pajax.search.selection.DynamicSubset`) returns a revision that replaces a
  dominated child at a later visit, which the search applies (:func:`apply_revision`);
* ``next``: :func:`~pajax.search.selection.next_best` (E(h) in order) or
  :func:`~pajax.search.selection.next_uniform`, or any ``next(remaining, rng)``;
* ``below_root_actions``: ``ActionSet.VALID`` (default) selects among the score terms'
  ``valid`` actions at every node; ``ActionSet.ALL`` among every action below the root
  (the root keeps the terms' mask). The authors' selector did not do this: it scored
  ``actions(m, b)`` of the belief it carried, which excludes the cells near placed
  sensors (sisl/PA-POMCPOW.jl 67c56f1 ``src/pomdps/gaussianpomdp.jl``, ``action_values``).

What PA-POMCPOW keeps per node (node belief row, E(h), refill cursor, the revising and
stochastic records) is its own :class:`PANodes`, ``Tree.extra`` of each tree; its
statistics are its :class:`PAStats` entry of ``SearchStats.planner``.

Run-time parameters (:class:`PAParams`: Lambda's values, the term weights, task-field
overrides for the scoring hooks) are traced arrays: changing them never recompiles.
:func:`score_root` and :func:`score_node` are the device functions of one node;
:mod:`pajax.search.device` batches them.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Annotated, Any, Mapping, NamedTuple, cast

import jax
import jax.numpy as jnp
import numpy as np

from pajax import scoring
from pajax.checks import check_bool, check_number, is_concrete
from pajax.search import device, jsonform
from pajax.search.config import ActionSet, FinalRule, check
from pajax.search.parts import PlannerParts, SearchView, StepNeeds
from pajax.search.pomcpow import POMCPOWConfig, pomcpow_best_action, pomcpow_simulate, widening_allowed, with_final
from pajax.search.protocols import (
    NextRule,
    RevisingRule,
    ScoreFamily,
    SelectionRule,
    StochasticRule,
    conform,
)
from pajax.search.requests import Answer
from pajax.search.scores import SCORE_FAMILIES, PaperScore, check_family
from pajax.search.selection import (
    DONE,
    NEXT_RULES,
    SELECTION_OPTIONS,
    SELECTION_RULES,
    Revision,
    SubsetSelection,
    check_rule,
    next_best,
    rule_from_options,
)
from pajax.search.tree import HostRandom, RowStore, Tree
from pajax.types import dtype_of

__all__ = ["PANodes", "PAPOMCPOWConfig", "PAParams", "PAStats", "ScoreBatch", "ScoreRequest", "apply_revision",
           "SCORING_FIELDS", "prioritized_widen", "score_node", "score_root", "scoring_config",
           "selection_stats", "selection_totals"]


class PAParams(NamedTuple):
    """Run-time parameters of PA-POMCPOW (a pytree of arrays, traced in the scoring call).

    A ``None`` field is not a run-time parameter: the config's value is compiled in.
    ``PAParams()`` (all ``None``, the default) is how the committed results were made.
    A traced Lambda scores ``E[r] + lambda I`` with NumPy's rounding; compiled-in
    constants let XLA contract it into a fused multiply-add, which can move a score by an
    ulp and so break an exact tie the other way: ``PAParams(lambdas=config.lambdas)``
    plans like the default except for such ties.

    Attributes:
        lambdas: ``None`` or [L] float32 values of Lambda (L fixed by the config).
        reward_weight, info_weight: ``None`` or [] float32 weights of the (normalised)
            E[r] and I terms (``None`` = 1).
        task: ``None`` or ``{field: array}``: overrides of the problem's fields seen by
            its scoring hooks (``score_terms``, ``update_node_belief``), e.g. a shaped
            reward's weights.
        score_weights: ``None`` or the score family's weights (``config.score.
            weight_shape``, e.g. [2, F] of :class:`~pajax.search.scores.LinearScore`).
        temperature: ``None`` or [] > 0, the temperature of a stochastic selection rule.
    """

    lambdas: Any = None
    reward_weight: Any = None
    info_weight: Any = None
    task: Any = None
    score_weights: Any = None
    temperature: Any = None


class ScoreRequest(NamedTuple):
    """A scoring of one node. ``update``: the node belief is ``update_node_belief(belief in
    belief_row, action, obs in obs_row)`` (else the belief in ``belief_row`` itself, a
    refill); ``cursor``: the selection rule's refill cursor (``None``: first scoring);
    ``root``: the node is the root (a refill of E(root))."""

    belief_row: int
    action: int
    obs_row: int
    update: bool
    cursor: Any
    root: bool = False


class ScoreBatch(NamedTuple):
    """The host result of one batched scoring: node beliefs from row ``row0``, and per
    request the selected ``actions`` [K], which are usable (``ok`` [K]) and ``scores`` [K];
    ``extra``: a stochastic rule's ``{"log_prob": [n], "grad": ...}`` (else ``{}``)."""

    row0: int
    actions: np.ndarray
    ok: np.ndarray
    scores: np.ndarray
    extra: Any = None


@dataclasses.dataclass(frozen=True)
class PAPOMCPOWConfig(POMCPOWConfig):
    """PA-POMCPOW: POMCPOW whose action widening takes actions from the scored set E(h).

    Attributes:
        lambdas: the information weights Lambda (each >= 0): their number is static (the
            size of E(h) for the subset method), their values the default of the
            run-time ``PAParams.lambdas``. Default 0, 0.1, ..., 2.0 (21 values, the
            authors' README ``0:0.1:2.0``).
        selection: the SelectActions rule (default the subset method, random tie-break).
        next: the Next(E(h)) rule, ``next(remaining, rng) -> index`` (default
            :func:`~pajax.search.selection.next_best`).
        normalize: scale both score terms (a learnable score: each feature) to [-1, 1]
            over the valid actions first.
        score: the score family (:mod:`pajax.search.scores`): default the paper's
            :class:`~pajax.search.scores.PaperScore`; a
            :class:`~pajax.search.scores.LinearScore` learns weights over features.

    JSON form (:meth:`from_dict`, :meth:`to_dict`): POMCPOW's fields, ``lambdas`` a
    list, ``selection`` and ``score`` tagged dicts of the built-in parts (or a score's
    name, ``"paper"``), ``next`` a rule's name (``"best"``, ``"uniform"``; written
    ``"module:function"``); a spec may
    give the selection rule by its flat options instead (``method``, ``tie_break``,
    ``priority_chunk``, ``gumbel_k``, ``temperature``, ``record_grad``, ``dynamic``:
    :func:`~pajax.search.selection.rule_from_options`).
    """

    lambdas: tuple[float, ...] = tuple(0.1 * i for i in range(21))
    selection: Annotated[SelectionRule, SELECTION_RULES] = SubsetSelection()
    next: Annotated[NextRule, NEXT_RULES] = next_best
    normalize: bool = True
    score: Annotated[ScoreFamily, SCORE_FAMILIES] = PaperScore()

    @classmethod
    def from_dict(cls, data, field: str = ""):
        """The config of its JSON form ``data`` (see the class docstring), the selection
        rule given either as ``selection`` or by its flat options; ValueError naming the
        setting by its path in ``field`` (e.g. ``"planner"``)."""
        if not isinstance(data, Mapping):
            return jsonform.from_dict(cls, data, field)  # names what data should be
        jsonform.check_keys(cls, data, field, extra=SELECTION_OPTIONS)
        options = {k: data[k] for k in SELECTION_OPTIONS if k in data}
        data = {k: v for k, v in data.items() if k not in options}
        if options:
            if "selection" in data:
                raise ValueError(f"{jsonform.join(field, 'selection')}: give the rule or its options "
                                 f"{sorted(options)}, not both")
            rule = rule_from_options(options, field)
            if rule is not None:
                data["selection"] = rule
        return jsonform.from_dict(cls, data, field)

    def __post_init__(self):
        super().__post_init__()
        check(isinstance(self.lambdas, (tuple, list, np.ndarray)), "lambdas",
              f"must be a sequence of numbers, got {self.lambdas!r}")
        lambdas = tuple(check_number(x, f"lambdas[{i}]") for i, x in enumerate(self.lambdas))
        object.__setattr__(self, "lambdas", lambdas)
        check_bool(self.normalize, "normalize")
        check(len(lambdas) >= 1, "lambdas", "must not be empty")
        check(all(math.isfinite(x) and x >= 0.0 for x in lambdas), "lambdas", f"must be finite and >= 0, got {lambdas}")
        check_rule(self.selection)
        self.selection.check(lambdas)
        conform(self.next, NextRule, "next", "a function next(remaining, rng)")
        check_family(self.score)

    def parts(self) -> PlannerParts:
        return _PARTS[self.final]

    def default_params(self) -> PAParams:
        """No run-time parameters: the config's Lambda compiled in, weights 1."""
        return PAParams()

    def check_params(self, params: PAParams) -> PAParams:
        """``params`` with its arrays as float32, checked (ValueError names the field)."""
        check(isinstance(params, PAParams), "params", f"must be a PAParams, got {type(params).__name__}")
        shapes = {"lambdas": (len(self.lambdas),), "reward_weight": (), "info_weight": (),
                  "score_weights": self.score.weight_shape, "temperature": ()}
        stochastic = self.selection.stochastic
        given = params._asdict()
        out = {}
        for name, shape in shapes.items():
            value = given[name]
            if value is None:
                out[name] = None
                continue
            check(shape is not None, f"params.{name}",
                  f"is not used: the score {type(self.score).__name__} has no weights")
            check(name != "temperature" or stochastic, "params.temperature",
                  f"is only for a stochastic selection rule, not {type(self.selection).__name__}")
            check(np.shape(value) == shape, f"params.{name}", f"must have shape {shape}, got {np.shape(value)}")
            dtype = dtype_of(value)
            check(np.issubdtype(dtype, np.integer) or np.issubdtype(dtype, np.floating), f"params.{name}",
                  f"must be real numbers, got dtype {dtype}")
            if is_concrete(value):
                values = np.asarray(value, np.float64)
                check(bool(np.all(np.isfinite(values))), f"params.{name}", f"must be finite, got {values}")
                if name == "lambdas":
                    check(bool(np.all(values >= 0)), "params.lambdas", f"must be >= 0, got {values}")
                if name == "temperature":
                    check(bool(values > 0), "params.temperature", f"must be > 0, got {values}")
            out[name] = jnp.asarray(value, jnp.float32)
        if params.task is not None:
            check(isinstance(params.task, dict), "params.task",
                  f"must be a dict of field overrides, got {params.task!r}")
        return PAParams(task=params.task, **out)

    def resolved_params(self, params: PAParams) -> PAParams:
        """Every numeric field of ``params`` an array (``None`` -> the config's value, the
        weights 1), ``task`` dropped: the theta of a stochastic rule's gradients."""
        def value(got, default):
            return jnp.asarray(default if got is None else got, jnp.float32)

        weights = self.score.default_weights
        rule = self.selection
        temperature = cast(StochasticRule, rule).temperature if rule.stochastic else None
        return PAParams(
            lambdas=value(params.lambdas, self.lambdas), reward_weight=value(params.reward_weight, 1.0),
            info_weight=value(params.info_weight, 1.0),
            score_weights=None if weights is None else value(params.score_weights, weights),
            temperature=None if temperature is None else value(params.temperature, temperature),
        )


# ---------------------------------------------------------------------- device (one node)
# The config fields that the scoring calls (score_root, score_node) read; every other field
# steers the host search only.
SCORING_FIELDS = ("lambdas", "selection", "score", "normalize", "below_root_actions")


def scoring_config(config: PAPOMCPOWConfig) -> PAPOMCPOWConfig:
    """``config`` as the scoring calls see it, their compile key: :data:`SCORING_FIELDS`
    kept, every other field at its default. Configs that differ only in how the tree is
    searched (budget, c, widening, depth, Next, ...) then share the compiled scoring calls
    (a sweep over budgets compiles them once). A subclass is kept whole (its own members
    may read other fields)."""
    if type(config) is not PAPOMCPOWConfig:
        return config
    fields = vars(config)  # a frozen dataclass's own fields
    return PAPOMCPOWConfig(**{name: fields[name] for name in SCORING_FIELDS})


def _with_task(problem, task):
    return problem if task is None else device.with_fields(problem, task)


def _weighted(config: PAPOMCPOWConfig, params: PAParams, raw):
    """The score terms of the family's ``raw`` output under ``params``' weights."""
    terms = config.score.combine(raw, params.score_weights)
    if params.reward_weight is not None:
        terms = terms._replace(reward=terms.reward * params.reward_weight)
    if params.info_weight is not None:
        terms = terms._replace(info=terms.info * params.info_weight)
    return terms


def _finite(raw):
    """Raw score terms with 0 at the invalid actions (no NaN in a gradient through them)."""
    if not isinstance(raw, scoring.ScoreTerms):
        return raw
    return raw._replace(reward=jnp.where(raw.valid, raw.reward, 0.0), info=jnp.where(raw.valid, raw.info, 0.0))


def _select_stochastic(config: PAPOMCPOWConfig, params: PAParams, raw, cursor, salt):
    """A stochastic rule's draw, its log-probability and (``grad``) its gradient in
    theta (:meth:`PAPOMCPOWConfig.resolved_params`)."""
    rule, theta, raw = cast(StochasticRule, config.selection), config.resolved_params(params), _finite(raw)
    actions, ok, scores = rule.select(_weighted(config, theta, raw), theta.lambdas, cursor, salt,
                                      temperature=theta.temperature)

    def log_prob(theta):
        terms = _weighted(config, theta, raw)
        return rule.log_prob(terms, theta.lambdas, actions, ok, temperature=theta.temperature)

    if rule.grad:
        value, grad = jax.value_and_grad(log_prob)(theta)
        return actions, ok, scores, {"log_prob": value, "grad": grad}
    return actions, ok, scores, {"log_prob": log_prob(theta)}


def _select(problem, config: PAPOMCPOWConfig, params: PAParams, ctx, node_belief, cursor, salt, below_root=None):
    """E-candidates of one node belief: ``(actions [K] int32, ok [K] bool, scores [K],
    extra)`` (``extra``: a stochastic rule's log-probability record, else ``{}``).

    ``below_root`` ([] bool, ``None`` at the root): with ``below_root_actions=ALL`` every
    action of a node below the root is valid."""
    all_valid = below_root if below_root is not None and config.below_root_actions is ActionSet.ALL else None
    raw = config.score.raw(problem, ctx, node_belief, all_valid, config.normalize)
    if config.selection.stochastic:
        return _select_stochastic(config, params, raw, cursor, salt)
    terms = _weighted(config, params, raw)
    lambdas = jnp.asarray(config.lambdas, jnp.float32) if params.lambdas is None else params.lambdas
    return (*config.selection.select(terms, lambdas, cursor, salt), {})


def score_root(problem, config: PAPOMCPOWConfig, params: PAParams, ctx, salt):
    """Root node belief and its E-candidates (see :func:`_select`)."""
    problem = _with_task(problem, params.task)
    belief = problem.root_node_belief(ctx)
    cursor = tuple(jnp.zeros((), dtype) for dtype in config.selection.cursor_dtypes)
    return (belief,) + _select(problem, config, params, ctx, belief, cursor, salt)


def score_node(problem, config: PAPOMCPOWConfig, params: PAParams, ctx, belief, action, obs, update, cursor, salt,
               below_root):
    """Node belief (updated by ``(action, obs)`` where ``update``) and its E-candidates.

    Args:
        belief: the parent's node belief (``update``) or the node's own (a refill).
        action, obs: the edge into the node.
        update: [] bool.
        cursor: the selection rule's refill cursor (a tuple of [] arrays).
        salt: [] int, the node's random tie-break relabelling.
        below_root: [] bool, the node is not the root (read only with
            ``below_root_actions=ALL``).

    Returns:
        ``(node_belief, actions [K], ok [K], scores [K], extra)``.
    """
    problem = _with_task(problem, params.task)
    updated = problem.update_node_belief(ctx, belief, action, obs)
    belief = jax.tree_util.tree_map(lambda new, old: jnp.where(update, new, old), updated, belief)
    return (belief,) + _select(problem, config, params, ctx, belief, cursor, salt, below_root)


# ---------------------------------------------------------------------- host: the search state
def _salt(rng: HostRandom) -> int:
    """A tie-break salt from a tree's own host stream (one draw per scoring)."""
    return rng.below(2**31 - 1)


class PANodes:
    """PA-POMCPOW's own data of one tree (``Tree.extra``), per observation node ``h``
    (a key once ``h`` is scored):

    * ``belief_row[h]``: the row of h's node belief in the search's belief store;
    * ``actions[h]``: the E(h) entries not yet added as children;
    * ``cursor[h]``: the selection rule's refill cursor (:data:`~pajax.search.selection.DONE`:
      complete);
    * ``scorings``: the tree's scorings (new E(h) sets and refills);
    * what the revising and stochastic rules record: ``reserve[h]`` (a revising rule's
      replacements), ``revised[h]`` (revisions of h), ``revisions`` (the
      :class:`~pajax.search.selection.Revision` events in order) and ``selection_log``
      (``(h, actions [K], {log_prob, grad})`` per stochastic scoring).
    """

    __slots__ = ("belief_row", "actions", "cursor", "scorings", "reserve", "revised", "revisions", "selection_log")

    def __init__(self):
        self.belief_row: dict[int, int] = {}
        self.actions: dict[int, list[int]] = {}
        self.cursor: dict[int, Any] = {}
        self.scorings = 0
        self.reserve: dict[int, list[int]] = {}
        self.revised: dict[int, int] = {}
        self.revisions: list[Revision] = []
        self.selection_log: list[tuple[int, np.ndarray, dict]] = []


class PAStats(NamedTuple):
    """PA-POMCPOW's entry of :class:`pajax.search.stats.SearchStats` (``planner``), a
    :class:`~pajax.search.protocols.PlannerStats`.

    Attributes:
        scored_nodes: scorings of this tree (new E(h) sets and refills).
        scoring_calls, scoring_time_s: batched scoring calls of the search and their wall
            time (shared by the B episodes).
        selection: with a stochastic or revising selection rule, what a score-function
            estimator needs, ``{"nodes": [M], "actions": [M, K] (-1: no pick),
            "log_prob": [M], "grad": PAParams of [M, ...] gradients of log_prob (or
            None), "revisions": [Revision]}`` (see docs/learned_scores.md); else None.
    """

    scored_nodes: int
    scoring_calls: int
    scoring_time_s: float
    selection: dict | None = None

    def deterministic(self) -> dict[str, Any]:
        return {"scored_nodes": self.scored_nodes}

    def record(self) -> dict[str, int | float]:
        return {"scored_nodes": int(self.scored_nodes)}

    def calls(self) -> dict[str, tuple[float, int]]:
        return {"scoring": (float(self.scoring_time_s), int(self.scoring_calls))}


class _PAState:
    """PA-POMCPOW's part of one lockstep search: the node-belief store, the scoring call,
    and its call count and wall time (shared by the B episodes)."""

    def __init__(self, view: SearchView):
        self.score = device.gathered(view.problem, score_node, static=(scoring_config(view.config),))
        self.beliefs: RowStore | None = None
        self.calls, self.time = 0, 0.0


def _nodes(tree: Tree[PANodes]) -> PANodes:
    return tree.extra


def _record(tree: Tree[PANodes], h: int, answer: Answer, config: PAPOMCPOWConfig) -> None:
    """Records a scoring answer as (part of) E(h)."""
    out, i = answer
    nodes = _nodes(tree)
    if h not in nodes.belief_row:
        nodes.belief_row[h] = out.row0 + i
    actions = [a for a, ok in zip(out.actions[i].tolist(), out.ok[i].tolist()) if ok]
    rule = config.selection
    cursor = rule.cursor_after(actions, len(out.actions[i]), out.scores[i])
    if out.extra:
        picks = np.where(out.ok[i], out.actions[i], -1)
        nodes.selection_log.append((h, picks, jax.tree_util.tree_map(lambda x: x[i], out.extra)))
    if rule.revising:
        actions, reserve = cast(RevisingRule, rule).split(actions, len(config.lambdas))
        nodes.reserve.setdefault(h, []).extend(reserve)
    nodes.actions.setdefault(h, []).extend(actions)
    nodes.cursor[h] = cursor
    nodes.scorings += 1


def _start(view: SearchView, trees: list[Tree[PANodes]]) -> _PAState:
    """Scores the B roots in one call (Algorithm 1's E(root))."""
    config = cast(PAPOMCPOWConfig, view.config)
    config.score.check_problem(view.problem)
    state = _PAState(view)
    begin = time.perf_counter()
    salts = np.asarray([_salt(rng) for rng in view.rngs], np.int32)
    score_roots = device.mapped(view.problem, score_root, static=(scoring_config(config),))
    belief, actions, ok, scores, extra = device.to_host(score_roots(view.params, view.ctx, salts))
    state.time += time.perf_counter() - begin
    state.calls += 1
    state.beliefs = RowStore(belief)
    out = ScoreBatch(state.beliefs.append(belief), actions, ok, scores, extra)
    for b in np.flatnonzero(view.active).tolist():
        _record(trees[b], 0, Answer(out, b), config)
        if not _nodes(trees[b]).actions[0]:
            raise ValueError(f"beliefs: the score terms have no valid action at the root of episode {b}")
    return state


def _serve_scores(view: SearchView, state: _PAState, asked: list) -> list[Answer]:
    """One scoring call for the requesting trees only (scoring all actions is the expensive
    call): the request arrays are padded to one slot per tree slot, so one compiled call
    serves every round, and the device scores the ``len(asked)`` requests alone; answer
    ``j`` belongs to ``asked[j]``."""
    begin = time.perf_counter()
    n, count = view.num_slots, len(asked)
    rows = np.full(n, asked[0][0], np.int64)
    belief_rows, obs_rows = np.zeros(n, np.int64), np.zeros(n, np.int64)
    actions, update, below_root = np.zeros(n, np.int32), np.zeros(n, bool), np.zeros(n, bool)
    selection = cast(PAPOMCPOWConfig, view.config).selection
    cursor = [np.zeros(n, dtype) for dtype in selection.cursor_dtypes]
    salts = np.zeros(n, np.int32)
    for j, (b, req) in enumerate(asked):
        salts[j] = _salt(view.rngs[b])
        rows[j], belief_rows[j], obs_rows[j] = b, req.belief_row, max(req.obs_row, 0)
        actions[j], update[j], below_root[j] = req.action, req.update, not req.root
        for field, value in zip(cursor, selection.cursor_values(req.cursor)):
            field[j] = value
    assert state.beliefs is not None  # made by _start
    belief, chosen, ok, scores, extra = device.to_host(state.score(
        view.params, np.int32(count), rows, view.ctx, state.beliefs.gather(belief_rows), actions,
        view.rows.obs.gather(obs_rows), update, tuple(cursor), salts, below_root,
    ))
    belief = jax.tree_util.tree_map(lambda x: x[:count], belief)  # the padding's rows are zeros
    out = ScoreBatch(state.beliefs.append(belief), chosen, ok, scores, extra)
    state.calls += 1
    state.time += time.perf_counter() - begin
    return [Answer(out, j) for j in range(len(asked))]


# ---------------------------------------------------------------------- host: Algorithm 1
def _take_next(tree: Tree[PANodes], rng: HostRandom, config: PAPOMCPOWConfig, h: int) -> None:
    remaining = _nodes(tree).actions[h]
    if not remaining:
        return
    a = remaining.pop(config.next(remaining, rng))
    if not (config.check_repeat_act and (h, a) in tree.action_child):
        tree.add_action_node(h, a, config.init_v)


def _score_then_widen(tree: Tree[PANodes], rng: HostRandom, view: SearchView, state, h: int):
    nodes = _nodes(tree)
    ha = tree.parent[h]
    answer = yield ScoreRequest(nodes.belief_row[tree.node[ha]], tree.action[ha], tree.obs_row[h], True, None)
    if h not in nodes.actions:  # else a concurrent simulation's scoring of h came first
        _record(tree, h, answer, cast(PAPOMCPOWConfig, view.config))
    more = prioritized_widen(tree, rng, view, state, h)
    if more is not None:
        yield from more


def _refill_then_take(tree: Tree[PANodes], rng: HostRandom, view: SearchView, h: int):
    nodes = _nodes(tree)
    config = cast(PAPOMCPOWConfig, view.config)
    cursor = nodes.cursor[h]
    answer = yield ScoreRequest(nodes.belief_row[h], 0, -1, False, cursor, h == 0)
    if nodes.cursor[h] is cursor:  # else a concurrent simulation's refill of h came first
        _record(tree, h, answer, config)
    _take_next(tree, rng, config, h)


def apply_revision(tree: Tree[PANodes], h: int, rule: RevisingRule, init_v: float) -> Revision | None:
    """Asks the revising ``rule`` for a revision of ``h`` (given h's reserve and revision
    count) and applies it: the dominated child leaves ``h``'s children (its visits stay in
    N(h)), the reserve entries it used are taken, the replacement is added (n = 0, v =
    ``init_v``) and the :class:`~pajax.search.selection.Revision` recorded; returns it, or
    ``None`` if the rule revises nothing."""
    nodes = _nodes(tree)
    reserve = nodes.reserve.get(h)
    if not reserve:
        return None
    revise = rule.revise(tree, h, reserve, nodes.revised.get(h, 0))
    if revise is None:
        return None
    del reserve[:revise.used]
    tree.children[h].remove(revise.child)
    tree.add_action_node(h, revise.event.added, init_v)
    nodes.revised[h] = nodes.revised.get(h, 0) + 1
    nodes.revisions.append(revise.event)
    return revise.event


def prioritized_widen(tree: Tree[PANodes], rng: HostRandom, view: SearchView, state, h: int):
    """Algorithm 1's widening at ``h``: score on the first visit, then add Next(E(h)) while
    POMCPOW's widening test allows, refilling E(h) when it runs out and the rule can.

    Returns ``None`` or a generator of :class:`ScoreRequest` (see
    :func:`pajax.search.pomcpow.random_widen`). With ``tree_parallel > 1`` N(h) counts
    virtual visits, and two simulations may ask for the same scoring of h at once: the
    first answer is recorded, the later one dropped (a wasted scoring, never a duplicate
    E(h))."""
    config = cast(PAPOMCPOWConfig, view.config)
    nodes = _nodes(tree)
    if h not in nodes.actions:
        return _score_then_widen(tree, rng, view, state, h)
    if config.selection.revising:
        apply_revision(tree, h, cast(RevisingRule, config.selection), config.init_v)
    if not widening_allowed(len(tree.children[h]), tree.visits(h), config.k_action, config.alpha_action):
        return None
    if not nodes.actions[h] and nodes.cursor[h] is not DONE:
        return _refill_then_take(tree, rng, view, h)
    _take_next(tree, rng, config, h)
    return None


def _simulate(tree: Tree[PANodes], rng: HostRandom, view: SearchView, state, root_row: int):
    return pomcpow_simulate(tree, rng, view, state, root_row, widen_actions=prioritized_widen)


def selection_stats(tree: Tree[PANodes]) -> dict | None:
    """What a score-function estimator needs of one tree (``PAStats.selection``):
    ``None`` when the rule is neither stochastic nor revising."""
    nodes = _nodes(tree)
    if not nodes.selection_log and not nodes.revisions and not nodes.reserve:
        return None
    log = nodes.selection_log
    if log:
        records = [record for _, _, record in log]
        stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *records)
        node_ids = np.asarray([h for h, _, _ in log], np.int64)
        actions = np.stack([picks for _, picks, _ in log]).astype(np.int64)
    else:
        stacked, node_ids, actions = {}, np.zeros(0, np.int64), np.zeros((0, 0), np.int64)
    return {"nodes": node_ids, "actions": actions, "log_prob": stacked.get("log_prob"),
            "grad": stacked.get("grad"), "revisions": list(nodes.revisions)}


def selection_totals(stats) -> tuple[float, Any]:
    """``(sum log p, sum grad log p)`` of every E(h) draw recorded in ``stats`` (a sequence
    of :class:`~pajax.search.stats.SearchStats`, e.g. one episode's steps; ``None``
    entries and steps without a :class:`PAStats` skipped): the score-function term of an
    episode, ``grad`` a pytree like the run-time params (``None`` if no draw recorded a
    gradient)."""
    log_prob, grad = 0.0, None
    for s in stats:
        sel = s.planner.selection if s is not None and isinstance(s.planner, PAStats) else None
        if sel is None or sel["log_prob"] is None:
            continue
        log_prob += float(np.sum(sel["log_prob"], dtype=np.float64))
        if sel["grad"] is not None:
            step = jax.tree_util.tree_map(lambda x: np.sum(x, axis=0, dtype=np.float64), sel["grad"])
            grad = step if grad is None else jax.tree_util.tree_map(np.add, grad, step)
    return log_prob, grad


def _tree_stats(state: _PAState, b: int, tree: Tree[PANodes]) -> PAStats:
    return PAStats(scored_nodes=_nodes(tree).scorings, scoring_calls=state.calls, scoring_time_s=state.time,
                   selection=selection_stats(tree))


# PA steps never read a node's valid-action set (E(h) comes from the score terms).
PARTS = PlannerParts(
    simulate=_simulate,
    best_action=pomcpow_best_action,
    step_needs=StepNeeds(obs_weights=True, valid_sets=False),
    start=_start,
    handlers={ScoreRequest: _serve_scores},
    tree_stats=_tree_stats,
    tree_data=PANodes,
)
_PARTS = {final: with_final(PARTS, final) for final in FinalRule}  # each final rule's parts, made once
