"""The driver composes planners it does not know: a new planner, selection rule and Next
rule written here, outside ``pajax/search``, run through ``plan`` unchanged."""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import pytest
from _rules import OneShotRule

from pajax.problems import Tiger
from pajax.scoring import ScoreTerms
from pajax.search import PAPOMCPOWConfig, PlannerParts, StepNeeds, plan
from pajax.search.config import NoRunTimeParams
from pajax.search.requests import RolloutRequest, StepRequest

NUM_EXTRA = 40


@dataclasses.dataclass(frozen=True)
class _RankedTiger(Tiger):
    """Tiger with useless actions; action a scores ``reward = a / A``, ``info = 0``."""

    num_extra_actions: int = NUM_EXTRA

    def score_terms(self, ctx, node_belief):
        ids = jnp.arange(self.num_actions, dtype=jnp.float32)
        return ScoreTerms(reward=ids / self.num_actions, info=jnp.zeros_like(ids),
                          valid=jnp.ones((self.num_actions,), bool))


@dataclasses.dataclass(frozen=True)
class _WorstFirst(OneShotRule):
    """A selection rule the search code has never seen: the K lowest-scoring actions."""

    k: int = 5

    def size(self, num_lambdas):
        return self.k

    def select(self, terms, lambdas, cursor, salt):
        scores = terms.reward + lambdas[0] * terms.info
        order = jnp.argsort(scores)[: self.k].astype(jnp.int32)
        return order, terms.valid[order], scores[order]


def _next_last(remaining, rng):
    """A Next rule: the last remaining entry of E(h)."""
    del rng
    return len(remaining) - 1


def _keys(batch, seed=0):
    return jax.random.split(jax.random.key(seed), batch)


def test_user_selection_and_next_rules_need_no_search_edit():
    problem = _RankedTiger()
    config = PAPOMCPOWConfig(tree_queries=40, lambdas=(1.0,), selection=_WorstFirst(k=5), next=_next_last,
                             max_depth=3)
    _, stats = plan(problem, config, _keys(2), jnp.full((2, 2), 0.5), keep_tree=True)
    for s in stats:
        tree = s.tree
        root = [tree.action[ha] for ha in tree.children[0]]
        # E(root) = the 5 lowest scores, ids 0..4 in ascending score; Next takes the last.
        assert root == [4, 3, 2, 1, 0][: len(root)] and len(root) == 5


# ---------------------------------------------------------------------- a new planner
class CountRequest(NamedTuple):
    """A planner-specific request: how many trees asked in this round (served in one call)."""

    tree: int


def _serve_counts(view, state, asked):
    state["calls"] += 1
    return [len(asked)] * len(asked)


def _one_step_simulate(tree, rng, view, state, root_row):
    """A flat Monte Carlo planner: one uniformly random root action, one model step, a
    rollout, backed up; it asks the driver for a step and a rollout and its own handler
    for a count."""
    if view.rows.terminal[root_row]:
        return 0
    asked = yield CountRequest(len(tree.children[0]))
    state["asked"].append(asked)
    action = rng.below(view.num_actions)
    ha = tree.action_child.get((0, action))
    if ha is None:
        ha = tree.add_action_node(0, action)
    answer = yield StepRequest(root_row, action, -1, 0)
    out, i = answer
    value = 0.0
    if view.depth > 1 and not view.rows.terminal[out.row0 + i]:
        value = yield RolloutRequest(out.row0 + i, view.depth - 1)
    tree.backup([(0, ha, float(out.reward[i]))], value, view.discount, skip_neg_inf=False)
    return 1


def _most_visited(tree):
    kids = tree.children[0]
    return tree.action[max(kids, key=lambda ha: tree.n[ha])] if kids else -1


class CountStats(NamedTuple):
    """The flat planner's own statistics entry (a PlannerStats)."""

    scoring_calls: int

    def deterministic(self):
        return {}

    def record(self):
        return {}

    def calls(self):
        return {"count": (0.0, self.scoring_calls)}


@dataclasses.dataclass(frozen=True)
class FlatMonteCarloConfig(NoRunTimeParams):
    tree_queries: int = 30
    max_depth: int = 4
    tree_parallel: int = 1

    def depth(self, discount, limit=None):
        return self.max_depth

    def parts(self):
        return PlannerParts(
            simulate=_one_step_simulate,
            best_action=_most_visited,
            step_needs=StepNeeds(obs_weights=False, valid_sets=False),
            start=lambda view, trees: {"calls": 0, "asked": []},
            handlers={CountRequest: _serve_counts},
            tree_stats=lambda state, b, tree: CountStats(state["calls"]),
        )


def test_a_new_planner_is_a_module_not_a_driver_edit():
    batch = 3
    actions, stats = plan(Tiger(), FlatMonteCarloConfig(), _keys(batch), jnp.full((batch, 2), 0.5), keep_tree=True)
    assert actions.shape == (batch,)
    for s in stats:
        assert s.simulations == 30 and s.tree.total_n[0] == 30
        assert s.planner.scoring_calls == 30  # one handler call per lockstep round, all trees at once
        assert int(s.action) == _most_visited(s.tree)
        q = {s.tree.action[ha]: s.tree.v[ha] for ha in s.tree.children[0]}
        assert all(math.isfinite(v) for v in q.values())


def test_unserved_request_types_are_named():
    class Unknown(NamedTuple):
        x: int

    def simulate(tree, rng, view, state, root_row):
        yield Unknown(0)
        return 0

    @dataclasses.dataclass(frozen=True)
    class Broken(NoRunTimeParams):
        tree_queries: int = 1
        tree_parallel: int = 1

        def depth(self, discount, limit=None):
            return 2

        def parts(self):
            return PlannerParts(simulate=simulate, best_action=lambda tree: 0,
                                step_needs=StepNeeds(False, False))

    with pytest.raises(TypeError, match="Unknown"):
        plan(Tiger(), Broken(), _keys(1), jnp.full((1, 2), 0.5))


def test_plan_rejects_a_non_planner_config():
    with pytest.raises(ValueError, match="config"):
        plan(Tiger(), {"tree_queries": 3}, _keys(1), jnp.full((1, 2), 0.5))
