"""The dynamic subset: E(h) revised from the action values, exactly when the rule says.

Rule (``DynamicSubset``): among the children with ``n >= min_visits``, ``b`` of highest
Q; a child ``a`` is dominated when ``Q(b) - Q(a) > margin (1/sqrt(n_a) + 1/sqrt(n_b))``;
the dominated child of lowest Q is replaced by the first reserve action.
"""

from __future__ import annotations

import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pajax.experiment.registry import make_planner
from pajax.experiment.runner import validate
from pajax.problems import Tiger
from pajax.search import DynamicSubset, GumbelSelection, PAPOMCPOWConfig, PrioritySelection, SubsetSelection, plan
from pajax.search.prioritized import PANodes, apply_revision
from pajax.search.tree import Tree

RULE = DynamicSubset(reserve=2, min_visits=4, margin=1.0, max_revisions=2)


def _tree(stats, reserve=(3, 4)):
    """A root with children for actions 0, 1, ... with the given (n, q); a reserve."""
    tree = Tree(6, None, 6, extra=PANodes())
    for a, (n, q) in enumerate(stats):
        ha = tree.add_action_node(0, a)
        tree.n[ha], tree.v[ha] = n, q
        tree.total_n[0] += n
    tree.extra.reserve[0] = list(reserve)
    return tree


def _revise(rule, tree):
    """The rule's revision of the root, applied by PA-POMCPOW; the rule alone edits nothing."""
    before = (list(tree.children[0]), list(tree.extra.reserve[0]), tree.num_action_nodes)
    proposal = rule.revise(tree, 0, tree.extra.reserve[0], tree.extra.revised.get(0, 0))
    assert (list(tree.children[0]), list(tree.extra.reserve[0]), tree.num_action_nodes) == before
    event = apply_revision(tree, 0, rule, 0.0)
    assert event == (None if proposal is None else proposal.event)
    return event


# n = 16 and n = 4: the threshold is 1.0 * (1/4 + 1/2) = 0.75, exactly representable.
@pytest.mark.parametrize("stats, expected", [
    ([(16, 0.0), (4, -0.75), (9, 0.0)], -1),  # a gap equal to the threshold: no revision
    ([(16, 0.0), (4, -0.75 - 1e-9), (9, 0.0)], 1),  # just above it: child 1
    ([(16, 0.0), (3, -50.0), (9, 0.0)], -1),  # too few visits to be dominated
    ([(16, 0.0), (4, -1.0), (3, 9.0)], 1),  # an under-visited child is not the best
    ([(3, 9.0), (4, -1.0)], -1),  # one eligible child: nothing to compare
    ([(16, 0.0), (4, -1.0), (16, -2.0)], 2),  # two dominated: the lower Q goes (gap 2 > 0.5)
    ([(16, -1.0), (16, -1.0), (3, 5.0)], -1),  # ties at the top are not dominated
])
def test_dominated_child_exactly_when_the_rule_says(stats, expected):
    tree = _tree(stats)
    assert RULE.dominated(tree, 0)[0] == expected
    event = _revise(RULE, tree)
    if expected < 0:
        assert event is None and tree.children[0] == list(range(len(stats))) and tree.extra.reserve[0] == [3, 4]
        return
    assert event.removed == expected and event.added == 3
    assert (event.n, event.q) == stats[expected]
    assert event.best_q - event.q > RULE.margin * (1 / math.sqrt(event.n) + 1 / math.sqrt(event.best_n))
    kept = [ha for ha in range(len(stats)) if ha != expected]
    assert tree.children[0][:-1] == kept and tree.action[tree.children[0][-1]] == 3
    new = tree.children[0][-1]
    assert (tree.n[new], tree.v[new]) == (0, 0.0)
    assert tree.extra.reserve[0] == [4] and tree.extra.revised[0] == 1 and tree.extra.revisions == [event]


def test_revisions_stop_at_max_revisions_and_with_the_reserve():
    tree = _tree([(16, 0.0), (4, -5.0), (4, -6.0), (4, -7.0)], reserve=(1, 4, 5))
    first = _revise(RULE, tree)
    assert (first.removed, first.added) == (3, 4)  # reserve action 1 is already a child: skipped
    second = _revise(RULE, tree)
    assert (second.removed, second.added) == (2, 5)
    assert _revise(RULE, tree) is None  # max_revisions = 2, although child 1 is dominated
    assert RULE.dominated(tree, 0)[0] == 1
    unlimited = DynamicSubset(reserve=2, min_visits=4, margin=1.0, max_revisions=10)
    assert tree.extra.reserve[0] == [] and _revise(unlimited, tree) is None  # the reserve is used up


def test_margin_inf_never_revises_and_a_zero_margin_revises_any_lower_q():
    assert DynamicSubset(margin=math.inf, min_visits=1).dominated(_tree([(1, 0.0), (1, -1e9)]), 0)[0] == -1
    assert DynamicSubset(margin=0.0, min_visits=1).dominated(_tree([(1, 0.0), (1, -1e-9)]), 0)[0] == 1


@pytest.mark.parametrize("kwargs, message", [
    ({"base": PrioritySelection()}, "base must be a SubsetSelection or a GumbelSelection"),
    ({"reserve": 0}, "reserve must be an integer >= 1"),
    ({"min_visits": 1.5}, "min_visits must be an integer >= 1"),
    ({"margin": -1.0}, "margin must be a number >= 0"),
    ({"margin": math.nan}, "margin must be a number >= 0"),
])
def test_bad_settings_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DynamicSubset(**kwargs)


# ---------------------------------------------------------------------- inside the search
PROBLEM = Tiger(num_extra_actions=20)  # 20 useless no-ops: reward -1 like listening, no information


def _plan(selection, batch=2, sims=150):
    config = PAPOMCPOWConfig(tree_queries=sims, lambdas=(0.0, 0.5, 1.0), max_depth=6, selection=selection)
    keys = jax.random.split(jax.random.key(7), batch)
    return plan(PROBLEM, config, keys, jnp.full((batch, 2), 0.5, jnp.float32), keep_tree=True)


def test_revisions_in_a_search_follow_the_rule():
    rule = DynamicSubset(reserve=4, min_visits=5, margin=2.0, max_revisions=3)
    _, stats = _plan(rule)
    events = [e for s in stats for e in s.planner.selection["revisions"]]
    assert len(events) >= 4  # the rule fires in this search
    for s in stats:
        tree = s.tree
        per_node: dict = {}
        events = s.planner.selection["revisions"]
        for i, e in enumerate(events):
            assert e.n >= rule.min_visits and e.best_n >= rule.min_visits
            assert e.best_q - e.q > rule.margin * (1 / math.sqrt(e.n) + 1 / math.sqrt(e.best_n))
            kids = [tree.action[ha] for ha in tree.children[e.node]]
            assert e.removed not in kids  # never re-added
            removed_later = [f.removed for f in events[i + 1:] if f.node == e.node]
            assert (e.added in kids) != (e.added in removed_later)  # a child unless revised out later
            per_node[e.node] = per_node.get(e.node, 0) + 1
        assert all(count <= rule.max_revisions for count in per_node.values())
        assert len(tree.children[0]) <= 3  # a revision swaps a child: E(root) keeps |Lambda| actions


@pytest.mark.parametrize("base", [SubsetSelection(), GumbelSelection(k=3, grad=False)])
def test_a_rule_that_never_fires_plans_as_its_base(base):
    """margin = inf: E(h) and every choice as the base rule's (the reserve is only kept)."""
    lambdas = (0.0, 0.5, 1.0) if isinstance(base, SubsetSelection) else (1.0,)
    config = PAPOMCPOWConfig(tree_queries=80, lambdas=lambdas, max_depth=5, selection=base)
    keys = jax.random.split(jax.random.key(2), 3)
    beliefs = jnp.full((3, 2), 0.5, jnp.float32)
    a_base, s_base = plan(PROBLEM, config, keys, beliefs)
    never = DynamicSubset(base=base, reserve=3, margin=math.inf)
    a_dyn, s_dyn = plan(PROBLEM, PAPOMCPOWConfig(tree_queries=80, lambdas=lambdas, max_depth=5, selection=never),
                        keys, beliefs)
    np.testing.assert_array_equal(a_base, a_dyn)
    assert [s.deterministic() for s in s_base] == [s.deterministic() for s in s_dyn]
    assert all(not s.planner.selection["revisions"] for s in s_dyn)


def test_spec_forms_build_the_rules():
    config = make_planner("sensor_placement", "pa_pomcpow", 50, lambdas=[1.0], method="gumbel", gumbel_k=4,
                          temperature=0.5, dynamic={"reserve": 2, "margin": 1.5},
                          score={"name": "linear", "features": ["reward", "info", "std"]})
    assert config.selection == DynamicSubset(base=GumbelSelection(k=4, temperature=0.5), reserve=2, margin=1.5)
    assert config.score.features == ("reward", "info", "std")
    assert make_planner("sensor_placement", "pa_pomcpow", 50, dynamic={}).selection == DynamicSubset()
    for bad, message in [({"temperature": 1.0}, "planner.temperature: only for method='gumbel'"),
                         ({"dynamic": {"margin": -1}}, "planner.dynamic.margin must be a number >= 0"),
                         ({"dynamic": [1]}, "planner.dynamic: expected a dict"),
                         ({"score": "learned"}, "planner.score: expected 'paper' or"),
                         ({"lambdas": [1.0], "method": "gumbel", "gumbel_k": 0}, "planner.gumbel_k must be"),
                         ({"method": "priority", "dynamic": {}}, "planner.dynamic.base must be")]:
        with pytest.raises(ValueError, match=message):
            make_planner("sensor_placement", "pa_pomcpow", 50, **bad)


def test_a_spec_with_an_unknown_feature_fails_validation():
    planner = {"name": "pa_pomcpow", "score": {"name": "linear", "features": ["reward", "info", "nope"]}}
    with pytest.raises(ValueError, match=re.escape("planner.score.features ['nope'] not among SensorPlacement")):
        validate({"name": "sensor_placement", "grid": 25}, planner, 10)
    planner["score"]["features"] = ["reward", "info", "sensor_distance"]
    settings = validate({"name": "sensor_placement", "grid": 25}, planner, 10)
    assert settings["planner"]["score"]["features"] == ["reward", "info", "sensor_distance"]
