"""POMCPOW with POMCPOW.jl's semantics, one tree, driven by the batched search.

Follows POMCPOW.jl's ``src/solver2.jl``; where
the code and the paper differ we follow the code:

* depth ``min(max_depth, ceil(log eps / log gamma))`` (gamma = 1: ``max_depth``); at
  ``d <= 0`` or a terminal state the value is 0 (no estimate at the cutoff);
* action widening while ``|C(h)| <= k_a N(h)^alpha_a`` through an action generator
  (default :func:`random_widen`: one uniform valid action; a repeat adds nothing when
  ``check_repeat_act``);
* MaxUCB: ``v`` if ``v`` is infinite, ``+inf`` if ``n == 0``, else
  ``v + c sqrt(log N(h) / n)``; exact ties broken uniformly with the tree's stream
  (``untried=UntriedRule.BASICPOMCP``: the rule before POMCPOW.jl PR #31, see
  :func:`max_ucb`);
* observation widening while ``n_children(ha) <= k_o n(ha)^alpha_o``: a generated
  observation equal (``obs_key``) to an existing child's reuses it (``check_repeat_obs``);
  ``generated[ha]`` keeps one entry per generated observation;
* a new node is valued ``r + gamma * rollout(s', d - 1)``; otherwise the code (not the
  paper) **re-draws** a child uniformly from ``generated[ha]`` (the entry just pushed
  included), pushes the fresh ``(s', r)`` into it with weight ``Z(o_child | s, a, s')``,
  then **resamples a stored (s', r) pair** by weight and uses that pair's stored r (the
  paper recomputes R(s, a, s'));
* backup ``n += 1``, ``N += 1``, ``v += (R - v) / n`` unless ``v == -inf``;
* final action by MaxQ: the largest v, the **last** tied child (insertion order) winning
  (``final=FinalRule.MAX_TRIES``: MaxTries, the largest n, same tie rule).

Our choices where the references are silent: a node's action set is fixed at creation,
``valid_actions(ctx, s')`` of the state that created it (``root_valid_actions`` at the
root), as BasicPOMCP's ``LeafNodeBelief`` (``below_root_actions=ActionSet.ALL``: every
action below the root, as POMCPOW.jl does for a problem whose ``actions(m, s)`` knows only
its own belief type); a node whose action set is empty is a leaf of value 0; ``obs_key``
must only identify observations with equal ``obs_weight`` (the default exact match does),
because a matched child's weight is computed with the new observation.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from pajax.checks import check_bool, check_int, check_number
from pajax.search.config import (
    ActionSet,
    FinalRule,
    NoRunTimeParams,
    UntriedRule,
    check,
    check_finite_nonneg,
    check_tree_parallel,
    check_tree_queries,
)
from pajax.search.jsonform import JsonForm, enum_value
from pajax.search.parts import PlannerParts, SearchView, StepNeeds
from pajax.search.requests import RolloutRequest, StepRequest
from pajax.search.tree import HostRandom, Tree, uniform_valid_action_host

__all__ = ["POMCPOWConfig", "max_tries_best_action", "max_ucb", "pomcpow_best_action", "pomcpow_simulate",
           "random_widen", "widening_allowed", "with_final"]


@dataclasses.dataclass(frozen=True)
class POMCPOWConfig(JsonForm, NoRunTimeParams):
    """POMCPOW.jl settings (its code defaults).

    Attributes:
        tree_queries: simulations per planning step (>= 1).
        max_depth: depth cap (``None``: unbounded, the code's ``typemax(Int)``).
        eps: the search depth is ``min(max_depth, ceil(log eps / log gamma))``.
        c: MaxUCB constant.
        k_action, alpha_action: action widening while ``|C(h)| <= k_a N(h)^alpha_a``.
        k_observation, alpha_observation: observation widening, same form per action node.
        check_repeat_obs: reuse an existing child when a generated observation repeats.
        check_repeat_act: never add the same action twice to a node.
        enable_action_pw: ``False`` adds every valid action on the first visit.
        init_v: initial Q of a new action node.
        untried: the :class:`~pajax.search.config.UntriedRule` (or its value):
            ``POMCPOW`` (default): MaxUCB scores an untried child (n = 0) ``+inf``,
            POMCPOW.jl since PR #31 (commit cdba2d4, 2021-12-08). ``BASICPOMCP``: the rule
            before it, which the authors' 2020 scripts ran with: an untried child scores
            its value v (``init_v``, 0) while ``N(h) <= 1`` (so on a node's second visit a
            tried child with v > 0 beats an untried one), ``+inf`` after that
            (POMCPOW.jl ``src/criteria.jl`` before cdba2d4; see :func:`max_ucb`). JSON:
            the old key ``untried_value_2020`` (a bool, ``true`` for ``BASICPOMCP``) is
            still read.
        below_root_actions: the action set of the nodes below the root
            (:class:`~pajax.search.config.ActionSet`, or its string value):
            ``VALID`` (default) the node's ``valid_actions``, ``ALL`` every action (what
            POMCPOW.jl widens over below the root when the problem's ``actions(m, s)``
            does not know a ``StateBelief``, as the authors' sensor POMDP,
            ``src/pomdps/gaussianpomdp.jl`` at sisl/PA-POMCPOW.jl 67c56f1). The root
            always uses ``root_valid_actions``.
        final: the :class:`~pajax.search.config.FinalRule` (or its value) that picks the
            action after the search: ``MAX_Q`` (default, POMCPOW.jl's ``MaxQ``) or
            ``MAX_TRIES`` (the most visited root child).
        tree_parallel: simulations of one tree run concurrently (W >= 1, default 1: the
            sequential search), with virtual visits that MaxUCB and both widening tests
            count (see :mod:`pajax.search.driver`); changes the search, so its effect on
            quality must be measured.
    """

    tree_queries: int = 1000
    max_depth: int | None = None
    eps: float = 0.01
    c: float = 1.0
    k_action: float = 10.0
    alpha_action: float = 0.5
    k_observation: float = 10.0
    alpha_observation: float = 0.5
    check_repeat_obs: bool = True
    check_repeat_act: bool = True
    enable_action_pw: bool = True
    init_v: float = 0.0
    untried: UntriedRule = UntriedRule.POMCPOW
    below_root_actions: ActionSet = ActionSet.VALID
    tree_parallel: int = 1
    final: FinalRule = FinalRule.MAX_Q

    JSON_ALIASES = {"untried_value_2020": ("untried", {True: UntriedRule.BASICPOMCP, False: UntriedRule.POMCPOW})}

    def __post_init__(self):
        check_tree_queries(self.tree_queries)
        check_tree_parallel(self.tree_parallel)
        object.__setattr__(self, "below_root_actions",
                           enum_value(ActionSet, self.below_root_actions, "below_root_actions"))
        for name, value in (("check_repeat_obs", self.check_repeat_obs), ("check_repeat_act", self.check_repeat_act),
                            ("enable_action_pw", self.enable_action_pw)):
            check_bool(value, name)
        object.__setattr__(self, "untried", enum_value(UntriedRule, self.untried, "untried"))
        object.__setattr__(self, "final", enum_value(FinalRule, self.final, "final"))
        if self.max_depth is not None:
            check_int(self.max_depth, "max_depth", 1)
        check(0.0 < check_number(self.eps, "eps") < 1.0, "eps", f"must lie in (0, 1), got {self.eps}")
        check_finite_nonneg(self.c, "c")
        for name, value in (("k_action", self.k_action), ("alpha_action", self.alpha_action),
                            ("k_observation", self.k_observation), ("alpha_observation", self.alpha_observation)):
            check_finite_nonneg(value, name)
        check_number(self.init_v, "init_v", allow_inf=True)

    def depth(self, discount: float, limit: int | None = None) -> int:
        """``min(max_depth, ceil(log eps / log gamma))``; gamma = 1 gives ``max_depth``.

        ``max_depth=None`` (the default, POMCPOW.jl's unbounded ``typemax(Int)``) on a
        problem whose simulation states hold at most ``limit`` steps (its
        ``max_search_depth``, e.g. the sensor task's ``path_capacity``): the problem's
        capacity is the cap, ``min(limit, ceil(log eps / log gamma))`` (gamma = 1:
        ``limit``), with a warning where it cuts the eps horizon. A ``max_depth`` that is
        set is never changed (the driver refuses one above ``limit``, naming it).

        Raises:
            ValueError: gamma = 1 with ``max_depth=None`` and no ``limit`` (the depth
                would be infinite).
        """
        horizon = None if discount >= 1.0 else math.ceil(math.log(self.eps) / math.log(discount))
        if self.max_depth is not None:
            return int(self.max_depth if horizon is None else min(self.max_depth, horizon))
        if limit is None:
            if horizon is None:
                raise ValueError("max_depth must be set when the discount is 1")
            return int(horizon)
        if horizon is None or horizon > limit:
            eps_depth = "unbounded (discount 1)" if horizon is None else f"{horizon}"
            warnings.warn(f"{type(self).__name__}: max_depth=None searches to the problem's max_search_depth "
                          f"{limit} (the eps horizon: {eps_depth}); set max_depth to choose the depth", stacklevel=3)
            return int(limit)
        return int(horizon)

    def parts(self) -> PlannerParts:
        return _PARTS[self.below_root_actions, self.final]


def widening_allowed(n_children: int, visits: int, k: float, alpha: float) -> bool:
    """POMCPOW's progressive-widening test ``n_children <= k * visits^alpha``."""
    return n_children <= k * visits**alpha


def _ucb_2020(vv: float, nn: int, ltn: float, c: float) -> float:
    """POMCPOW.jl's MaxUCB score before PR #31: ``v`` if ``n == 0 and log N(h) <= 0``,
    ``+inf`` if ``n == 0 and v == -inf``, else ``v + c sqrt(log N(h) / n)`` in IEEE
    arithmetic (n = 0: ``v + c * inf``, which is NaN for c = 0, never chosen)."""
    if nn == 0 and ltn <= 0.0:
        return vv
    if nn == 0 and vv == -math.inf:
        return math.inf
    if nn == 0:
        return vv + c * math.inf
    return vv + c * math.sqrt(ltn / nn)


def max_ucb(tree: Tree, h: int, c: float, rng: HostRandom, untried: UntriedRule = UntriedRule.POMCPOW) -> int:
    """MaxUCB at ``h`` over its children (see the module docstring); -1 if none.

    ``untried=UntriedRule.BASICPOMCP``: score with POMCPOW.jl's rule before PR #31
    (:func:`_ucb_2020`: an untried child scores its v while ``N(h) <= 1``) instead of
    today's (``POMCPOW``: an untried child scores ``+inf`` unless its v is infinite). The
    counts include in-flight virtual visits (:meth:`Tree.child_visits`).
    """
    kids = tree.children[h]
    n, total = tree.child_visits(h)
    ltn = math.log(total) if total > 0 else 0.0
    v = tree.v
    untried_2020 = untried is UntriedRule.BASICPOMCP
    best, ties = -math.inf, []
    for ha in kids:
        vv, nn = v[ha], n[ha]
        if untried_2020:
            score = _ucb_2020(vv, nn, ltn, c)
        elif math.isinf(vv):
            score = vv
        elif nn == 0:
            score = math.inf
        else:
            score = vv + c * math.sqrt(ltn / nn)
        if score > best:
            best, ties = score, [ha]
        elif score == best:
            ties.append(ha)
    if not ties:
        return kids[-1] if kids else -1
    return ties[rng.below(len(ties))] if len(ties) > 1 else ties[0]


def random_widen(tree: Tree, rng: HostRandom, view: SearchView, state, h: int):
    """POMCPOW.jl's default ``next_action``: adds at most one uniformly random valid action
    to ``h`` (every valid action on the first visit without action widening).

    A widening rule returns ``None`` when it is done, or a generator of requests that the
    simulation runs to completion first (see :mod:`pajax.search.prioritized`).
    """
    del state
    config: POMCPOWConfig = view.config
    kids = tree.children[h]
    if not config.enable_action_pw:
        if not kids:
            bits = tree.valid_bits[h]
            mask = np.ones(tree.num_actions, bool) if bits is None else np.unpackbits(bits)[: tree.num_actions]
            for a in np.flatnonzero(mask).tolist():
                tree.add_action_node(h, a, config.init_v)
        return None
    if widening_allowed(len(kids), tree.visits(h), config.k_action, config.alpha_action):
        a = uniform_valid_action_host(rng, tree.valid_bits[h], tree.num_actions, tree.n_valid[h])
        if a >= 0 and not (config.check_repeat_act and (h, a) in tree.action_child):
            tree.add_action_node(h, a, config.init_v)
    return None


def _new_obs_node(tree: Tree, ha: int, out, i: int) -> int:
    bits = out.valid_bits[i].copy() if out.n_valid[i] < tree.num_actions else None
    return tree.add_obs_node(ha, out.row0 + i, bits, out.n_valid[i])


def pomcpow_simulate(tree: Tree, rng: HostRandom, view: SearchView, state, root_row: int,
                     widen_actions=random_widen):
    """One POMCPOW simulation from the root state in ``root_row`` (a generator of requests).

    Args:
        tree: this episode's tree.
        rng: this tree's host random stream.
        view: what the planner may read of the search (config, rows, obs_key, discount,
            depth).
        state: the planner's search state (passed to ``widen``).
        root_row: the row of s ~ b.
        widen_actions: the action-widening rule, ``widen_actions(tree, rng, view, state, h)`` (see
            :func:`random_widen`).

    Returns (via ``StopIteration``): the number of tree levels simulated.
    """
    config: POMCPOWConfig = view.config
    store = view.rows
    if store.terminal[root_row]:
        return 0
    h, row, d, path, value = 0, root_row, view.depth, [], 0.0
    while d > 0 and not store.terminal[row]:
        requests = widen_actions(tree, rng, view, state, h)
        if requests is not None:
            yield from requests
        ha = max_ucb(tree, h, config.c, rng, config.untried)
        if ha < 0:
            break
        generated = tree.generated[ha]
        widen = widening_allowed(tree.n_obs_children[ha], tree.action_visits(ha), config.k_observation,
                                 config.alpha_observation)
        pick = rng.below(len(generated) + 1) if widen else rng.below(len(generated))
        child = generated[pick] if pick < len(generated) else -1
        tree.add_virtual_visit(h, ha)
        answer = yield StepRequest(row, tree.action[ha], tree.obs_row[child] if child >= 0 else -1, len(path))
        out, i = answer
        fresh = out.row0 + i
        weight = float(out.w_child[i])
        if widen:
            key = (ha, view.obs_key(out.obs[i]))
            matched = tree.obs_child.get(key) if config.check_repeat_obs else None
            if matched is None:
                new = _new_obs_node(tree, ha, out, i)
                tree.push_particle(new, fresh, float(out.w_gen[i]))
                if config.check_repeat_obs:
                    tree.obs_child[key] = new
                tree.n_obs_children[ha] += 1
                generated.append(new)
                path.append((h, ha, float(out.reward[i])))
                if d - 1 > 0 and not store.terminal[fresh]:
                    value = yield RolloutRequest(fresh, d - 1)
                break
            generated.append(matched)
            if child < 0:
                child, weight = matched, float(out.w_gen[i])
        tree.push_particle(child, fresh, weight)
        row = tree.sample_particle(child, rng)
        path.append((h, ha, store.reward[row]))
        h, d = child, d - 1
    tree.backup(path, float(value), view.discount, skip_neg_inf=True)
    return len(path)


def _last_best_root_child(tree: Tree, key) -> int:
    """The action of the root child with the largest ``key(ha)``, the last tied one
    (insertion order) winning; -1 without children. Refuses a NaN value v, as POMCPOW.jl's
    ``select_best`` does for every criterion."""
    best, best_a = -math.inf, -1
    for ha in tree.children[0]:
        if math.isnan(tree.v[ha]):
            raise ValueError("a root action value is NaN")
        value = key(ha)
        if value >= best:
            best, best_a = value, tree.action[ha]
    return best_a


def pomcpow_best_action(tree: Tree) -> int:
    """MaxQ at the root: the child with the largest v, the last tied one winning."""
    return _last_best_root_child(tree, tree.v.__getitem__)


def max_tries_best_action(tree: Tree) -> int:
    """MaxTries at the root: the child with the most visits n, the last tied one winning
    (POMCPOW.jl ``select_best(::MaxTries, ...)``)."""
    return _last_best_root_child(tree, tree.n.__getitem__)


def with_final(parts: PlannerParts, final: FinalRule) -> PlannerParts:
    """``parts`` whose final-action rule is ``final`` (POMCPOW's and PA-POMCPOW's)."""
    if final is FinalRule.MAX_Q:
        return parts
    return dataclasses.replace(parts, best_action=max_tries_best_action)


PARTS = PlannerParts(simulate=pomcpow_simulate, best_action=pomcpow_best_action,
                     step_needs=StepNeeds(obs_weights=True, valid_sets=True))
# below_root_actions=ALL: the step does not compute s''s valid set, so every new node's
# action set is all actions (StepBatch.n_valid = num_actions); the root keeps its own.
PARTS_ALL_ACTIONS = dataclasses.replace(PARTS, step_needs=StepNeeds(obs_weights=True, valid_sets=False))
# Every (action set, final rule) pair's parts, made once.
_PARTS = {(actions, final): with_final(PARTS if actions is ActionSet.VALID else PARTS_ALL_ACTIONS, final)
          for actions in ActionSet for final in FinalRule}
