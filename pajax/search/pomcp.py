"""POMCP with BasicPOMCP.jl's semantics, one tree, driven by the batched search.

* A new observation node gets every valid action as a child (BasicPOMCP's
  ``insert_obs_node!``), represented implicitly: an untried child has n = 0 and v = 0 and
  is materialised only when first chosen, so creating a node costs O(1), not O(A).
* UCB: ``v + c sqrt(log N(h) / n)``; an untried child scores ``v = 0`` while
  ``N(h) <= 1`` (BasicPOMCP's quirk, its GitHub issues/21: on the second visit an untried action can
  lose to a tried one with v > 0 or tie with it), ``+inf`` otherwise.
  ``POMCPConfig(untried=UntriedRule.POMCPOW)`` scores untried children ``+inf`` always
  (POMCPOW's fix). Exact ties are broken uniformly (each untried action counts once) with the tree's
  own random stream.
* Observations are matched exactly through ``problem.obs_key``; an unseen one makes a new
  leaf valued by a rollout of ``steps - 1`` steps. Depth limit ``max_depth`` (default 20).
* A node's action set is ``valid_actions(ctx, s')`` of the state that created it
  (``root_valid_actions`` at the root); ``below_root_actions=ActionSet.ALL`` gives every
  action below the root, as BasicPOMCP's ``insert_obs_node!`` does for a problem that
  defines ``actions(m, s)`` only for its own state and belief types (it asks
  ``actions(pomdp, AOHistoryBelief(...))``, ``LeafNodeBelief`` since 2021, and POMDPs.jl's
  fallback answers ``actions(m)``).
  A node whose action set is empty is a leaf of value 0 (as in POMCPOW; BasicPOMCP would
  fail on the empty choice).
* The final action is the root action with the largest v, the last (highest action index)
  of tied ones winning, untried root actions counting with v = 0, as BasicPOMCP does.
"""

from __future__ import annotations

import dataclasses
import math

from pajax.checks import check_int
from pajax.search.config import (
    ActionSet,
    NoRunTimeParams,
    UntriedRule,
    check_finite_nonneg,
    check_tree_parallel,
    check_tree_queries,
)
from pajax.search.jsonform import JsonForm, enum_value
from pajax.search.parts import PlannerParts, SearchView, StepNeeds
from pajax.search.requests import RolloutRequest, StepRequest
from pajax.search.tree import HostRandom, Tree, is_valid_action, uniform_valid_action_host

__all__ = ["POMCPConfig", "TriedActions", "pomcp_best_action", "pomcp_select", "pomcp_simulate"]


@dataclasses.dataclass(frozen=True)
class POMCPConfig(JsonForm, NoRunTimeParams):
    """BasicPOMCP settings.

    Attributes:
        tree_queries: simulations per planning step (>= 1).
        max_depth: tree depth limit; rollouts run ``max_depth - depth - 1`` steps.
        c: UCB exploration constant (>= 0).
        untried: the :class:`~pajax.search.config.UntriedRule` (or its value):
            ``BASICPOMCP`` (default) keeps BasicPOMCP's rule that an untried action scores
            its initial value 0 while ``N(h) <= 1`` (so a tried action can be chosen again
            on the second visit, BasicPOMCP's GitHub issues/21); ``POMCPOW`` scores untried
            actions ``+inf`` always (the POMCPOW PR #31 fix). JSON: the old key
            ``untried_first`` (a bool, ``true`` for ``POMCPOW``) is still read.
        below_root_actions: the action set of the nodes below the root
            (:class:`~pajax.search.config.ActionSet` or its string value): ``VALID``
            (default) the node's ``valid_actions``, ``ALL`` every action (BasicPOMCP's
            ``insert_obs_node!`` with the authors' sensor POMDP, whose ``actions`` knows
            no ``AOHistoryBelief``). The root always uses ``root_valid_actions``.
        tree_parallel: simulations of one tree run concurrently (W >= 1, default 1: the
            sequential search), with virtual visits (see :mod:`pajax.search.driver`);
            changes the search, so its effect on quality must be measured.
    """

    tree_queries: int = 1000
    max_depth: int = 20
    c: float = 1.0
    untried: UntriedRule = UntriedRule.BASICPOMCP
    below_root_actions: ActionSet = ActionSet.VALID
    tree_parallel: int = 1

    JSON_ALIASES = {"untried_first": ("untried", {True: UntriedRule.POMCPOW, False: UntriedRule.BASICPOMCP})}

    def __post_init__(self):
        check_tree_queries(self.tree_queries)
        check_tree_parallel(self.tree_parallel)
        object.__setattr__(self, "below_root_actions",
                           enum_value(ActionSet, self.below_root_actions, "below_root_actions"))
        check_int(self.max_depth, "max_depth", 1)
        check_finite_nonneg(self.c, "c")
        object.__setattr__(self, "untried", enum_value(UntriedRule, self.untried, "untried"))

    def depth(self, discount: float, limit: int | None = None) -> int:
        """Depth limit of the search (BasicPOMCP: ``max_depth``, whatever ``limit``; its
        default 20 fits every registered task, and a problem whose states hold fewer
        steps is refused with what to set)."""
        del discount, limit
        return int(self.max_depth)

    def parts(self) -> PlannerParts:
        return PARTS if self.below_root_actions is ActionSet.VALID else PARTS_ALL_ACTIONS


class TriedActions:
    """The actions with a materialised child at node ``h`` (``in``, ``len``, iteration)."""

    __slots__ = ("tree", "h")

    def __init__(self, tree: Tree, h: int):
        self.tree, self.h = tree, h

    def __contains__(self, action: int) -> bool:
        return (self.h, action) in self.tree.action_child

    def __len__(self) -> int:
        return len(self.tree.children[self.h])

    def __iter__(self):
        return (self.tree.action[ha] for ha in self.tree.children[self.h])


def pomcp_select(tree: Tree, h: int, c: float, untried: UntriedRule, rng: HostRandom) -> int:
    """BasicPOMCP's UCB choice at ``h`` over tried and (implicit) untried children (the
    counts include in-flight virtual visits, :meth:`Tree.child_visits`); ``untried``:
    ``POMCPOW`` scores the implicit untried children ``+inf`` already at ``N(h) <= 1``.

    Returns:
        the chosen action-node id (a chosen untried action is materialised first); -1 if
        ``h`` has no valid action.
    """
    kids = tree.children[h]
    n, total = tree.child_visits(h)
    ltn = math.log(total) if total > 0 else -math.inf
    n_untried = tree.n_valid[h] - len(kids)
    v = tree.v
    best, ties = -math.inf, []
    for ha in kids:
        nn, vv = n[ha], v[ha]
        if nn == 0:
            score = vv if ltn <= 0 else math.inf
        else:
            score = vv + c * math.sqrt(ltn / nn) if ltn > 0 else vv
        if score > best:
            best, ties = score, [ha]
        elif score == best:
            ties.append(ha)
    n_tied_untried = 0
    untried_first = untried is UntriedRule.POMCPOW
    if n_untried > 0:
        untried_score = math.inf if (untried_first or ltn > 0) else 0.0
        if untried_score > best:
            best, ties, n_tied_untried = untried_score, [], n_untried
        elif untried_score == best:
            n_tied_untried = n_untried
    if not ties and not n_tied_untried:
        return -1
    pick = rng.below(len(ties) + n_tied_untried)
    if pick < len(ties):
        return ties[pick]
    action = uniform_valid_action_host(
        rng, tree.valid_bits[h], tree.num_actions, tree.n_valid[h], TriedActions(tree, h)
    )
    return tree.add_action_node(h, action, 0.0)


def pomcp_simulate(tree: Tree, rng: HostRandom, view: SearchView, state, root_row: int):
    """One POMCP simulation from the root state in ``root_row`` (a generator of requests).

    Same arguments and return value as :func:`pajax.search.pomcpow.pomcpow_simulate`
    (``state`` is unused); the depth limit is ``config.max_depth``.
    """
    del state
    config: POMCPConfig = view.config
    store = view.rows
    h, row, steps, path, value = 0, root_row, config.max_depth, [], 0.0
    if store.terminal[root_row]:
        return 0
    while steps > 0 and not store.terminal[row]:
        ha = pomcp_select(tree, h, config.c, config.untried, rng)
        if ha < 0:  # no valid action: a leaf of value 0, as in POMCPOW
            break
        tree.add_virtual_visit(h, ha)
        answer = yield StepRequest(row, tree.action[ha], -1, len(path))
        out, i = answer
        next_row = out.row0 + i
        path.append((h, ha, float(out.reward[i])))
        key = (ha, view.obs_key(out.obs[i]))
        child = tree.obs_child.get(key)
        if child is None:
            bits = out.valid_bits[i] if out.n_valid[i] < tree.num_actions else None
            child = tree.add_obs_node(ha, next_row, None if bits is None else bits.copy(), out.n_valid[i])
            tree.obs_child[key] = child
            tree.n_obs_children[ha] += 1
            tree.generated[ha].append(child)
            if steps - 1 > 0 and not store.terminal[next_row]:
                value = yield RolloutRequest(next_row, steps - 1)
            break
        h, row, steps = child, next_row, steps - 1
    tree.backup(path, float(value), view.discount, skip_neg_inf=False)
    return len(path)


def pomcp_best_action(tree: Tree) -> int:
    """Argmax of v over every root action (untried: v = 0), the last tied one winning."""
    best_v, best_a = -math.inf, -1
    tried = {}
    for ha in tree.children[0]:
        tried[tree.action[ha]] = tree.v[ha]
    n_untried = tree.n_valid[0] - len(tried)
    for a, value in tried.items():
        if value > best_v or (value == best_v and a > best_a):
            best_v, best_a = value, a
    if n_untried > 0 and 0.0 >= best_v:
        for a in range(tree.num_actions - 1, -1, -1):
            if a not in tried and is_valid_action(tree.valid_bits[0], a):
                if 0.0 > best_v or a > best_a:
                    best_v, best_a = 0.0, a
                break
    return best_a


PARTS = PlannerParts(simulate=pomcp_simulate, best_action=pomcp_best_action,
                     step_needs=StepNeeds(obs_weights=False, valid_sets=True))
# below_root_actions=ALL: no valid set computed, so every new node holds all actions.
PARTS_ALL_ACTIONS = dataclasses.replace(PARTS, step_needs=StepNeeds(obs_weights=False, valid_sets=False))
