"""Tree-parallel search (``tree_parallel = W > 1``): W simulations of one tree per round,
spread by virtual visits (pajax.search.driver, pajax.search.tree)."""

import dataclasses

import numpy as np
import pytest
from test_search import DECISION_TIGER, DECISION_TIGER_WIDE, PLANNERS, _belief_after_listens, _check_counts, _keys

from pajax.episodes import run_episodes
from pajax.experiment.registry import make_planner
from pajax.problems import Tiger
from pajax.problems.tiger import LISTEN, OPEN_RIGHT
from pajax.search import PAPOMCPOWConfig, POMCPConfig, POMCPOWConfig, UntriedRule, plan
from pajax.search.pomcp import pomcp_select
from pajax.search.pomcpow import max_ucb
from pajax.search.tree import HostRandom, Tree


def _parallel(name, workers, **changes):
    return dataclasses.replace(PLANNERS[name], tree_parallel=workers, **changes)


# The three tests below search the same Tiger with 12 slots (3 trees x 4 workers, 6 x 2), so
# they share one set of compiled calls.
WIDE_TIGER = Tiger(num_extra_actions=20)


@pytest.mark.parametrize("name", list(PLANNERS))
def test_every_tree_gets_tree_queries_simulations_and_no_virtual_visit_is_left(name):
    config = _parallel(name, 4, tree_queries=50)  # 13 rounds, the last one of 2 workers
    _, stats = plan(WIDE_TIGER, config, _keys(3), _belief_after_listens(1, 3), keep_tree=True)
    for s in stats:
        assert s.simulations == 50
        assert s.tree.total_n[0] == 50
        _check_counts(s.tree)
        assert s.tree.virtual_n == {} and s.tree.virtual_total == {}


@pytest.mark.parametrize("name", ["pomcp", "pomcpow", "pa_subset"])
def test_same_keys_same_actions_and_trees(name):
    config = _parallel(name, 4, tree_queries=60)
    problem = WIDE_TIGER
    runs = [plan(problem, config, _keys(3, 9), _belief_after_listens(1, 3), keep_tree=True) for _ in range(2)]
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert [s.deterministic() for s in runs[0][1]] == [s.deterministic() for s in runs[1][1]]
    for first, second in zip(runs[0][1], runs[1][1]):
        for field, values in first.tree.arrays().items():
            np.testing.assert_array_equal(values, second.tree.arrays()[field], err_msg=field)


@pytest.mark.parametrize("name", ["pomcp", "pomcpow", "pa_priority"])
def test_episode_same_alone_and_in_a_batch(name):
    config = _parallel(name, 2, tree_queries=41)  # 21 rounds, the last one of 1 worker
    problem = WIDE_TIGER
    seeds = [11, 12, 13, 14, 15, 16]
    batch = run_episodes(problem, config, seeds, max_steps=3)
    alone = run_episodes(problem, config, [seeds[3]], max_steps=3)[0]
    assert alone.actions == batch[3].actions and alone.rewards == batch[3].rewards
    assert [s.deterministic() for s in alone.stats] == [s.deterministic() for s in batch[3].stats]
    assert len({tuple(r.actions) for r in batch}) > 1  # the episodes really differ


def _two_tried_children():
    """A root with two tried children (n = 1 each): Q = 1.0 and 0.9, N = 2."""
    tree = Tree(2, None, 2, virtual_visits=True)
    best, second = tree.add_action_node(0, 0, 1.0), tree.add_action_node(0, 1, 0.9)
    tree.n[best] = tree.n[second] = 1
    tree.total_n[0] = 2
    return tree, best, second


@pytest.mark.parametrize("select", [
    lambda tree: max_ucb(tree, 0, 1.0, HostRandom(0)),
    lambda tree: pomcp_select(tree, 0, 1.0, UntriedRule.BASICPOMCP, HostRandom(0)),
])
def test_a_virtual_visit_diverts_the_next_selection(select):
    """UCB: 1 + sqrt(log 2) beats 0.9 + sqrt(log 2); with a virtual visit of the best child
    in flight, 1 + sqrt(log 3 / 2) = 1.74 loses to 0.9 + sqrt(log 3) = 1.95. Removed by
    the backup of its path, the visit leaves the best child first again."""
    tree, best, second = _two_tried_children()
    assert select(tree) == best
    tree.add_virtual_visit(0, best)
    assert tree.visits(0) == 3 and tree.action_visits(best) == 2 and tree.n[best] == 1
    assert select(tree) == second
    tree.backup([(0, best, 0.0)], 1.0, 1.0, skip_neg_inf=False)
    assert tree.virtual_n == {} and tree.virtual_total == {} and tree.n[best] == 2


def test_virtual_visits_widen_a_node_for_a_second_worker(monkeypatch):
    """POMCPOW, k_a = 1: a fresh root allows one child at N = 0 and a second at N = 1. Two
    concurrent workers: the second sees the first's virtual visit, widens and takes the
    new child; without virtual visits both descend into the one child."""
    config = POMCPOWConfig(tree_queries=2, tree_parallel=2, k_action=1.0, alpha_action=0.5)
    problem = Tiger(num_extra_actions=1000)

    def root_n():
        _, stats = plan(problem, config, _keys(1, 3), _belief_after_listens(0, 1))
        return sorted(stats[0].root_n.tolist())

    assert root_n() == [1, 1]
    monkeypatch.setattr(Tree, "add_virtual_visit", lambda self, h, ha: None)
    monkeypatch.setattr(Tree, "_remove_virtual_visits", lambda self, path: None)
    assert root_n() == [2]


def test_pa_scores_a_node_once_when_workers_reach_it_together():
    """Subset selection never refills, so each scored node is recorded once: concurrent
    workers' scorings of one node keep the first answer (E(h) is not extended twice)."""
    # 3 trees x 4 workers: the compiled calls of test_tiger_decided_at_four_workers[pa_subset]
    config = _parallel("pa_subset", 4, tree_queries=48)
    _, stats = plan(DECISION_TIGER_WIDE, config, _keys(3), _belief_after_listens(0, 3), keep_tree=True)
    for s in stats:
        tree = s.tree
        assert tree.extra.scorings == len(tree.extra.actions) > 1
        assert s.planner.scoring_calls > 1
        for h, remaining in tree.extra.actions.items():
            actions = remaining + [tree.action[ha] for ha in tree.children[h]]
            assert len(actions) == len(set(actions)) <= len(config.lambdas)


@pytest.mark.parametrize("name", list(PLANNERS))
def test_tiger_decided_at_four_workers(name):
    config = _parallel(name, 4)
    problem = DECISION_TIGER_WIDE if name.startswith("pa_") else DECISION_TIGER
    actions, stats = plan(problem, config, _keys(3), _belief_after_listens(0, 3))
    assert np.all(actions == LISTEN), actions
    assert all(s.simulations == config.tree_queries for s in stats)
    actions, _ = plan(problem, config, _keys(3, 1), _belief_after_listens(3, 3))
    assert np.all(actions == OPEN_RIGHT), actions


@pytest.mark.parametrize("make", [POMCPConfig, POMCPOWConfig, PAPOMCPOWConfig])
@pytest.mark.parametrize("value", [0, -2, 2.0, 1.5, True, "4", None])
def test_bad_tree_parallel_names_the_field(make, value):
    with pytest.raises(ValueError, match="tree_parallel"):
        make(tree_parallel=value)


def test_spec_planner_dict_takes_tree_parallel():
    assert make_planner("sensor_placement", "pa_pomcpow", 100, tree_parallel=4).tree_parallel == 4
    assert make_planner("sensor_placement", "pomcp", 100).tree_parallel == 1
    with pytest.raises(ValueError, match="tree_parallel"):
        make_planner("sensor_placement", "pomcpow", 100, tree_parallel=0)
