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
  or any rule with the same interface;
  a stochastic rule (:class:`~pajax.search.selection.GumbelSelection`) also returns the
  log-probability of its draw and its gradient in the run-time parameters, recorded per
  scored node (:func:`selection_stats`, ``SearchStats.selection``); a revising rule
  (:class:`~pajax.search.selection.DynamicSubset`) replaces dominated children at later
  visits;
* ``next``: :func:`~pajax.search.selection.next_best` (E(h) in order) or
  :func:`~pajax.search.selection.next_uniform`, or any ``next(remaining, rng)``;
* ``below_root_actions``: ``ActionSet.VALID`` (default) selects among the score terms'
  ``valid`` actions at every node; ``ActionSet.ALL`` among every action below the root
  (the root keeps the terms' mask). The authors' selector did not do this: it scored
  ``actions(m, b)`` of the belief it carried, which excludes the cells near placed
  sensors (sisl/PA-POMCPOW.jl 67c56f1 ``src/pomdps/gaussianpomdp.jl``, ``action_values``).

Run-time parameters (:class:`PAParams`: Lambda's values, the term weights, task-field
overrides for the scoring hooks) are traced arrays: changing them never recompiles.
:func:`score_root` and :func:`score_node` are the device functions of one node;
:mod:`pajax.search.device` batches them.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from pajax import scoring
from pajax.checks import check_bool, check_number, is_concrete
from pajax.search import device
from pajax.search.config import ActionSet, check
from pajax.search.parts import PlannerParts, SearchView, StepNeeds
from pajax.search.pomcpow import POMCPOWConfig, pomcpow_best_action, pomcpow_simulate, widening_allowed
from pajax.search.requests import Answer
from pajax.search.scores import PaperScore, check_family
from pajax.search.selection import DONE, SubsetSelection, next_best
from pajax.search.tree import HostRandom, RowStore, Tree

__all__ = ["PAPOMCPOWConfig", "PAParams", "ScoreBatch", "ScoreRequest", "bucket_size", "prioritized_widen",
           "score_node", "score_root", "selection_stats"]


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
    """

    lambdas: tuple[float, ...] = tuple(0.1 * i for i in range(21))
    selection: Any = SubsetSelection()
    next: Callable = next_best
    normalize: bool = True
    score: Any = PaperScore()

    def __post_init__(self):
        super().__post_init__()
        check(isinstance(self.lambdas, (tuple, list, np.ndarray)), "lambdas",
              f"must be a sequence of numbers, got {self.lambdas!r}")
        lambdas = tuple(check_number(x, f"lambdas[{i}]") for i, x in enumerate(self.lambdas))
        object.__setattr__(self, "lambdas", lambdas)
        check_bool(self.normalize, "normalize")
        check(len(lambdas) >= 1, "lambdas", "must not be empty")
        check(all(math.isfinite(x) and x >= 0.0 for x in lambdas), "lambdas", f"must be finite and >= 0, got {lambdas}")
        for name in ("check", "size", "select", "cursor_values", "cursor_after"):
            check(callable(getattr(self.selection, name, None)), "selection",
                  f"must be a selection rule (see pajax.search.selection), got {self.selection!r}")
        self.selection.check(lambdas)
        if getattr(self.selection, "stochastic", False):
            check(callable(getattr(self.selection, "log_prob", None)), "selection",
                  f"is stochastic but has no log_prob: {self.selection!r}")
        check(callable(self.next), "next", f"must be a function next(remaining, rng), got {self.next!r}")
        check_family(self.score)

    def parts(self) -> PlannerParts:
        return PARTS

    def default_params(self) -> PAParams:
        """No run-time parameters: the config's Lambda compiled in, weights 1."""
        return PAParams()

    def check_params(self, params: PAParams) -> PAParams:
        """``params`` with its arrays as float32, checked (ValueError names the field)."""
        if not isinstance(params, PAParams):
            raise ValueError(f"params must be a PAParams, got {type(params).__name__}")
        shapes = {"lambdas": (len(self.lambdas),), "reward_weight": (), "info_weight": (),
                  "score_weights": self.score.weight_shape, "temperature": ()}
        stochastic = getattr(self.selection, "stochastic", False)
        out = {}
        for name, shape in shapes.items():
            value = getattr(params, name)
            if value is None:
                out[name] = None
                continue
            check(shape is not None, f"params.{name}",
                  f"is not used: the score {type(self.score).__name__} has no weights")
            check(name != "temperature" or stochastic, "params.temperature",
                  f"is only for a stochastic selection rule, not {type(self.selection).__name__}")
            check(np.shape(value) == shape, f"params.{name}", f"must have shape {shape}, got {np.shape(value)}")
            dtype = value.dtype if hasattr(value, "dtype") else np.asarray(value).dtype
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
        def value(name, default):
            got = getattr(params, name)
            return jnp.asarray(default if got is None else got, jnp.float32)

        weights = self.score.default_weights
        temperature = getattr(self.selection, "temperature", None)
        return PAParams(
            lambdas=value("lambdas", self.lambdas), reward_weight=value("reward_weight", 1.0),
            info_weight=value("info_weight", 1.0),
            score_weights=None if weights is None else value("score_weights", weights),
            temperature=None if temperature is None else value("temperature", temperature),
        )


# ---------------------------------------------------------------------- device (one node)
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
    rule, theta, raw = config.selection, config.resolved_params(params), _finite(raw)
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
    if getattr(config.selection, "stochastic", False):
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
def bucket_size(count: int, batch: int) -> int:
    """The padded size of a scoring call for ``count`` of ``batch`` episodes: the next of
    1, 2, 3, 4, 6, 8, 12, 16, ... (powers of two and 1.5x powers of two), capped at
    ``batch``. At most ``2 log2(B) + 1`` shapes are ever compiled, and padding wastes at
    most a third of a call (a padded entry costs a full scoring)."""
    if count <= 2:
        return min(max(count, 1), batch)
    power = 1 << ((count - 1).bit_length() - 1)  # power < count <= 2 * power
    size = power * 3 // 2 if count <= power * 3 // 2 else 2 * power
    return min(size, batch)


def _salt(rng: HostRandom) -> int:
    """A tie-break salt from a tree's own host stream (one draw per scoring)."""
    return rng.below(2**31 - 1)


class _PAState:
    """PA-POMCPOW's part of one lockstep search: the node-belief store, the scoring call,
    and its call count and wall time (shared by the B episodes)."""

    def __init__(self, view: SearchView):
        self.score = device.gathered(view.problem, score_node, static=(view.config,))
        self.beliefs: RowStore | None = None
        self.calls, self.time = 0, 0.0


def _record(tree: Tree, h: int, answer: Answer, config: PAPOMCPOWConfig) -> None:
    """Records a scoring answer as (part of) E(h)."""
    out, i = answer
    if tree.belief_row[h] < 0:
        tree.belief_row[h] = out.row0 + i
    actions = [a for a, ok in zip(out.actions[i].tolist(), out.ok[i].tolist()) if ok]
    rule = config.selection
    cursor = rule.cursor_after(actions, len(out.actions[i]), out.scores[i])
    if out.extra:
        picks = np.where(out.ok[i], out.actions[i], -1)
        tree.selection_log.append((h, picks, jax.tree_util.tree_map(lambda x: x[i], out.extra)))
    split = getattr(rule, "split", None)
    if split is not None:
        actions, reserve = split(actions, len(config.lambdas))
        tree.pa_reserve.setdefault(h, []).extend(reserve)
    if tree.pa_actions[h] is None:
        tree.pa_actions[h] = []
    tree.pa_actions[h].extend(actions)
    tree.pa_cursor[h] = cursor
    tree.scorings += 1


def _start(view: SearchView, trees: list[Tree]) -> _PAState:
    """Scores the B roots in one call (Algorithm 1's E(root))."""
    view.config.score.check_problem(view.problem)
    state = _PAState(view)
    begin = time.perf_counter()
    salts = np.asarray([_salt(rng) for rng in view.rngs], np.int32)
    score_roots = device.mapped(view.problem, score_root, static=(view.config,))
    belief, actions, ok, scores, extra = device.to_host(score_roots(view.params, view.ctx, salts))
    state.time += time.perf_counter() - begin
    state.calls += 1
    state.beliefs = RowStore(belief)
    out = ScoreBatch(state.beliefs.append(belief), actions, ok, scores, extra)
    for b in np.flatnonzero(view.active).tolist():
        _record(trees[b], 0, Answer(out, b), view.config)
        if not trees[b].pa_actions[0]:
            raise ValueError(f"beliefs: the score terms have no valid action at the root of episode {b}")
    return state


def _serve_scores(view: SearchView, state: _PAState, asked: list) -> list[Answer]:
    """One scoring call for the requesting trees only, padded by :func:`bucket_size`
    (scoring all actions is the expensive call); answer ``j`` belongs to ``asked[j]``."""
    begin = time.perf_counter()
    n = bucket_size(len(asked), view.num_slots)
    rows = np.full(n, asked[0][0], np.int64)
    belief_rows, obs_rows = np.zeros(n, np.int64), np.zeros(n, np.int64)
    actions, update, below_root = np.zeros(n, np.int32), np.zeros(n, bool), np.zeros(n, bool)
    selection = view.config.selection
    cursor = [np.zeros(n, dtype) for dtype in selection.cursor_dtypes]
    salts = np.zeros(n, np.int32)
    for j, (b, req) in enumerate(asked):
        salts[j] = _salt(view.rngs[b])
        rows[j], belief_rows[j], obs_rows[j] = b, req.belief_row, max(req.obs_row, 0)
        actions[j], update[j], below_root[j] = req.action, req.update, not req.root
        for field, value in zip(cursor, selection.cursor_values(req.cursor)):
            field[j] = value
    belief, chosen, ok, scores, extra = device.to_host(state.score(
        view.params, rows, view.ctx, state.beliefs.gather(belief_rows), actions,
        view.rows.obs.gather(obs_rows), update, tuple(cursor), salts, below_root,
    ))
    out = ScoreBatch(state.beliefs.append(belief), chosen, ok, scores, extra)
    state.calls += 1
    state.time += time.perf_counter() - begin
    return [Answer(out, j) for j in range(len(asked))]


# ---------------------------------------------------------------------- host: Algorithm 1
def _take_next(tree: Tree, rng: HostRandom, config: PAPOMCPOWConfig, h: int) -> None:
    remaining = tree.pa_actions[h]
    if not remaining:
        return
    a = remaining.pop(config.next(remaining, rng))
    if not (config.check_repeat_act and (h, a) in tree.action_child):
        tree.add_action_node(h, a, config.init_v)


def _score_then_widen(tree: Tree, rng: HostRandom, view: SearchView, state, h: int):
    ha = tree.parent[h]
    answer = yield ScoreRequest(tree.belief_row[tree.node[ha]], tree.action[ha], tree.obs_row[h], True, None)
    if tree.pa_actions[h] is None:  # else a concurrent simulation's scoring of h came first
        _record(tree, h, answer, view.config)
    more = prioritized_widen(tree, rng, view, state, h)
    if more is not None:
        yield from more


def _refill_then_take(tree: Tree, rng: HostRandom, view: SearchView, h: int):
    cursor = tree.pa_cursor[h]
    answer = yield ScoreRequest(tree.belief_row[h], 0, -1, False, cursor, h == 0)
    if tree.pa_cursor[h] is cursor:  # else a concurrent simulation's refill of h came first
        _record(tree, h, answer, view.config)
    _take_next(tree, rng, view.config, h)


def prioritized_widen(tree: Tree, rng: HostRandom, view: SearchView, state, h: int):
    """Algorithm 1's widening at ``h``: score on the first visit, then add Next(E(h)) while
    POMCPOW's widening test allows, refilling E(h) when it runs out and the rule can.

    Returns ``None`` or a generator of :class:`ScoreRequest` (see
    :func:`pajax.search.pomcpow.random_widen`). With ``tree_parallel > 1`` N(h) counts
    virtual visits, and two simulations may ask for the same scoring of h at once: the
    first answer is recorded, the later one dropped (a wasted scoring, never a duplicate
    E(h))."""
    config: PAPOMCPOWConfig = view.config
    if tree.pa_actions[h] is None:
        return _score_then_widen(tree, rng, view, state, h)
    revise = getattr(config.selection, "revise", None)
    if revise is not None:
        revise(tree, h, config.init_v)
    if not widening_allowed(len(tree.children[h]), tree.visits(h), config.k_action, config.alpha_action):
        return None
    if not tree.pa_actions[h] and tree.pa_cursor[h] is not DONE:
        return _refill_then_take(tree, rng, view, h)
    _take_next(tree, rng, config, h)
    return None


def _simulate(tree: Tree, rng: HostRandom, view: SearchView, state, root_row: int):
    return pomcpow_simulate(tree, rng, view, state, root_row, widen_actions=prioritized_widen)


def selection_stats(tree: Tree) -> dict | None:
    """What a score-function estimator needs of one tree (``SearchStats.selection``):
    ``None`` when the rule is neither stochastic nor revising."""
    if not tree.selection_log and not tree.revisions and not tree.pa_reserve:
        return None
    log = tree.selection_log
    if log:
        records = [record for _, _, record in log]
        stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *records)
        nodes = np.asarray([h for h, _, _ in log], np.int64)
        actions = np.stack([picks for _, picks, _ in log]).astype(np.int64)
    else:
        stacked, nodes, actions = {}, np.zeros(0, np.int64), np.zeros((0, 0), np.int64)
    return {"nodes": nodes, "actions": actions, "log_prob": stacked.get("log_prob"),
            "grad": stacked.get("grad"), "revisions": list(tree.revisions)}


def _tree_stats(state: _PAState, b: int, tree: Tree) -> dict:
    return {"scored_nodes": tree.scorings, "scoring_calls": state.calls, "scoring_time_s": state.time,
            "selection": selection_stats(tree)}


# PA steps never read a node's valid-action set (E(h) comes from the score terms).
PARTS = PlannerParts(
    simulate=_simulate,
    best_action=pomcpow_best_action,
    step_needs=StepNeeds(obs_weights=True, valid_sets=False),
    start=_start,
    handlers={ScoreRequest: _serve_scores},
    tree_stats=_tree_stats,
)
