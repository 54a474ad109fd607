"""Selection rules on hand-built trees, and node particle weights after real searches.

Part 1: ``max_ucb`` (POMCPOW.jl's MaxUCB), ``pomcp_select`` (BasicPOMCP's UCB, with its
rule that an untried action scores 0 while N(h) <= 1), ``widening_allowed`` and the final
criteria, against hand-computed scores (``/work/shared/reference/algorithms.md`` sections
1.6 and 2.3) and, for ties, against the uniform distribution over many seeds.

Part 2: after ``plan(..., keep_tree=True)`` of POMCPOW on light-dark, every particle
weight stored in a node is recomputed in float64 NumPy as Z(o_h | s, a, s') from the
node's own observation (read back from the tree's observation lookup) and the particle's
state (known exactly where the root belief is a point and the moves are deterministic).
"""

import dataclasses
import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shared import reset_batch
from scipy import stats

from pajax.beliefs.gaussian import GaussianBelief
from pajax.problems import LightDark, Tiger
from pajax.problems.light_dark import DECLARE
from pajax.search import FinalRule, PAPOMCPOWConfig, POMCPConfig, POMCPOWConfig, UntriedRule, plan
from pajax.search.pomcp import pomcp_best_action, pomcp_select
from pajax.search.pomcpow import _ucb_2020, max_tries_best_action, max_ucb, pomcpow_best_action, widening_allowed
from pajax.search.tree import HostRandom, Tree

BASIC = UntriedRule.BASICPOMCP  # POMCP's default rule


def chi_square_ok(counts, probs):
    counts, probs = np.asarray(counts, np.float64), np.asarray(probs, np.float64)
    keep = probs > 0
    assert counts[~keep].sum() == 0, "an outcome of probability 0 occurred"
    expected = probs[keep] / probs[keep].sum() * counts.sum()
    return ((counts[keep] - expected) ** 2 / expected).sum() < stats.chi2.ppf(0.9999, max(keep.sum() - 1, 1))


def make_tree(children, total_n, num_actions=None, valid=None):
    """Root with children ``[(action, n, v), ...]`` in insertion order and N(root) = total_n."""
    num_actions = num_actions or max([a for a, _, _ in children] + [0]) + 1
    mask = np.ones(num_actions, bool) if valid is None else np.asarray(valid, bool)
    bits = None if mask.all() else np.packbits(mask)
    tree = Tree(num_actions, bits, int(mask.sum()))
    for action, n, v in children:
        ha = tree.add_action_node(0, action)
        tree.n[ha], tree.v[ha] = n, v
    tree.total_n[0] = total_n
    return tree


def ucb_reference(n, v, total, c):
    """MaxUCB scores in float64 NumPy: v if v is infinite, +inf if n = 0, else UCB."""
    n, v = np.asarray(n, np.float64), np.asarray(v, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ucb = v + c * np.sqrt(np.log(total) / n)
    return np.where(np.isinf(v), v, np.where(n == 0, np.inf, ucb))


# ------------------------------------------------------------------ MaxUCB
def test_max_ucb_hand_computed():
    # N = 20, c = 1: 1 + sqrt(ln 20 / 10) = 1.5473, 0.5 + sqrt(ln 20 / 2) = 1.7239,
    # 1.2 + sqrt(ln 20 / 8) = 1.8119 (with sqrt(N) for ln N the second would win: 1.9953).
    tree = make_tree([(0, 10, 1.0), (1, 2, 0.5), (2, 8, 1.2)], 20)
    assert max_ucb(tree, 0, 1.0, HostRandom([0])) == 2
    # N = 6, c = 3: -1 + 3 sqrt(ln 6) = 3.0157, 3 sqrt(ln 6 / 2) = 2.8395,
    # 0.6 + 3 sqrt(ln 6 / 3) = 2.9185 (with ln n / N the third would win: 1.8837).
    tree = make_tree([(0, 1, -1.0), (1, 2, 0.0), (2, 3, 0.6)], 6)
    assert max_ucb(tree, 0, 3.0, HostRandom([0])) == 0
    # c = 0: plain argmax of v; n = 0: +inf; v = +inf beats n = 0? both +inf: a tie.
    tree = make_tree([(0, 4, 0.3), (1, 1, 0.9), (2, 9, 0.1)], 14)
    assert max_ucb(tree, 0, 0.0, HostRandom([0])) == 1
    tree = make_tree([(0, 4, 5.0), (1, 0, -3.0), (2, 9, 7.0)], 13)
    assert max_ucb(tree, 0, 1.0, HostRandom([0])) == 1  # untried: +inf
    tree = make_tree([(0, 4, 5.0), (1, 3, -math.inf), (2, 0, -math.inf)], 7)
    assert max_ucb(tree, 0, 100.0, HostRandom([0])) == 0  # -inf stays -inf even at n = 0
    tree = make_tree([(0, 4, 50.0), (1, 3, math.inf)], 7)
    assert max_ucb(tree, 0, 1.0, HostRandom([0])) == 1
    assert max_ucb(make_tree([], 0), 0, 1.0, HostRandom([0])) == -1


def test_max_ucb_matches_the_numpy_formula_on_random_trees():
    rng = np.random.default_rng(3)
    checked = 0
    for trial in range(400):
        k = int(rng.integers(1, 7))
        n = rng.integers(0 if trial % 4 == 0 else 1, 30, k)
        v = np.round(rng.normal(0, 2, k), 3)
        total = int(n.sum() + rng.integers(0, 3))
        c = float(rng.choice([0.5, 1.0, 10.0]))
        tree = make_tree([(a, int(n[a]), float(v[a])) for a in range(k)], total)
        scores = ucb_reference(n, v, total, c)
        best = np.flatnonzero(scores == scores.max())
        got = max_ucb(tree, 0, c, HostRandom([trial]))
        assert got in best.tolist(), (n, v, total, c, got)
        checked += len(best) == 1
    assert checked > 300


def test_max_ucb_breaks_exact_ties_uniformly():
    tree = make_tree([(0, 3, 1.0), (1, 3, 1.0), (2, 5, 0.2), (3, 3, 1.0), (4, 0, -math.inf)], 14)
    counts = np.bincount([max_ucb(tree, 0, 2.0, HostRandom([seed])) for seed in range(3000)], minlength=5)
    assert chi_square_ok(counts, [1, 1, 0, 1, 0])
    untried = make_tree([(0, 3, 1.0), (1, 0, 0.0), (2, 0, 0.0)], 3)  # two untried: +inf ties
    counts = np.bincount([max_ucb(untried, 0, 1.0, HostRandom([s])) for s in range(2000)], minlength=3)
    assert chi_square_ok(counts, [0, 1, 1])


def test_ucb_2020_rule_hand_computed():
    # POMCPOW.jl's MaxUCB before PR #31 (algorithms.md 1.6): an untried child scores its v
    # while ln N(h) <= 0, then +inf if v = -inf, else v + c * inf; a tried child its UCB.
    assert _ucb_2020(0.5, 0, 0.0, 1.0) == 0.5  # N(h) = 1: ln N = 0
    assert _ucb_2020(0.5, 0, 0.5, 1.0) == math.inf  # 0 < ln N < 1
    assert _ucb_2020(-math.inf, 0, 1.0, 1.0) == math.inf
    assert _ucb_2020(-math.inf, 0, 0.0, 1.0) == -math.inf  # the first rule wins
    assert _ucb_2020(-math.inf, 3, 1.0, 1.0) == -math.inf  # tried: -inf + UCB term
    assert math.isnan(_ucb_2020(2.0, 0, 1.0, 0.0))  # c = 0: v + 0 * inf
    # 1 + 2 sqrt(ln 20 / 4) = 1 + 2 sqrt(0.748933) = 2.730818
    assert _ucb_2020(1.0, 4, math.log(20), 2.0) == pytest.approx(2.730818, abs=1e-6)


def test_max_ucb_2020_rule_prefers_a_tried_child_on_the_second_visit():
    # N(h) = 1: the untried child scores its v = 0, below the tried child's 0.4 (today's
    # rule: +inf, the untried child); N(h) = 2: the untried child scores +inf under both.
    tree = make_tree([(0, 1, 0.4), (1, 0, 0.0)], 1)
    assert max_ucb(tree, 0, 1.0, HostRandom([0]), untried=UntriedRule.BASICPOMCP) == 0
    assert max_ucb(tree, 0, 1.0, HostRandom([0]), untried=UntriedRule.POMCPOW) == 1
    tree.total_n[0] = 2
    assert max_ucb(tree, 0, 1.0, HostRandom([0]), untried=UntriedRule.BASICPOMCP) == 1
    # every child tried, N = 20: the same UCB as today's rule (1.8119 beats 1.7239, 1.5473)
    tree = make_tree([(0, 10, 1.0), (1, 2, 0.5), (2, 8, 1.2)], 20)
    assert max_ucb(tree, 0, 1.0, HostRandom([0]), untried=UntriedRule.BASICPOMCP) == 2


# ------------------------------------------------------------------ BasicPOMCP UCB
def test_pomcp_select_hand_computed_with_every_child_tried():
    tree = make_tree([(0, 10, 1.0), (1, 2, 0.5), (2, 8, 1.2)], 20)
    assert pomcp_select(tree, 0, 1.0, BASIC, HostRandom([0])) == 2
    tree = make_tree([(0, 1, -1.0), (1, 2, 0.0), (2, 3, 0.6)], 6)
    assert pomcp_select(tree, 0, 3.0, BASIC, HostRandom([0])) == 0
    assert tree.num_action_nodes == 3  # nothing materialised


def test_pomcp_untried_action_scores_zero_while_root_visited_at_most_once():
    # N(h) = 1: a tried action with v = 3 beats the untried ones (v = 0): BasicPOMCP #21.
    tree = make_tree([(1, 1, 3.0)], 1, num_actions=4)
    assert pomcp_select(tree, 0, 5.0, BASIC, HostRandom([0])) == 0
    assert tree.num_action_nodes == 1
    # ... unless untried=POMCPOW: then an untried action (+inf) is materialised.
    rng = HostRandom([1])
    ha = pomcp_select(tree, 0, 5.0, UntriedRule.POMCPOW, rng)
    assert ha == 1 and tree.action[ha] in (0, 2, 3) and tree.n[ha] == 0 and tree.v[ha] == 0.0
    assert tree.children[0] == [0, 1] and tree.action_child[(0, tree.action[ha])] == ha
    # N(h) = 1 and v < 0: the untried actions (score 0) win, uniformly.
    picks = []
    for seed in range(3000):
        tree = make_tree([(1, 1, -0.5)], 1, num_actions=4)
        ha = pomcp_select(tree, 0, 5.0, BASIC, HostRandom([seed]))
        assert ha == 1
        picks.append(tree.action[ha])
    assert chi_square_ok(np.bincount(picks, minlength=4), [1, 0, 1, 1])
    # N(h) = 2: untried actions score +inf, tried ones v + c sqrt(ln 2 / n).
    tree = make_tree([(1, 2, 30.0)], 2, num_actions=4)
    assert tree.action[pomcp_select(tree, 0, 1.0, BASIC, HostRandom([0]))] in (0, 2, 3)


def test_pomcp_ties_count_each_untried_action_once():
    """N(h) = 1, one tried child at v = 0 and three untried (v = 0) of which one invalid:
    a tie of 1 + 2 actions, each chosen with probability 1/3."""
    valid = [True, True, True, False]
    picks = []
    for seed in range(3000):
        tree = make_tree([(1, 1, 0.0)], 1, num_actions=4, valid=valid)
        picks.append(tree.action[pomcp_select(tree, 0, 2.0, BASIC, HostRandom([seed]))])
    assert chi_square_ok(np.bincount(picks, minlength=4), [1, 1, 1, 0])
    # With every action tried: ties among tried children only (c = 0).
    picks = []
    for seed in range(2000):
        tree = make_tree([(0, 2, 1.0), (1, 3, 0.5), (2, 1, 1.0)], 6, num_actions=3)
        picks.append(pomcp_select(tree, 0, 0.0, BASIC, HostRandom([seed])))
    assert chi_square_ok(np.bincount(picks, minlength=3), [1, 0, 1])


def test_pomcp_select_matches_the_numpy_formula_on_random_trees():
    rng = np.random.default_rng(4)
    for trial in range(300):
        k = int(rng.integers(1, 6))
        n = rng.integers(1, 20, k)
        v = np.round(rng.normal(0, 1, k), 3)
        total = int(n.sum())
        tree = make_tree([(a, int(n[a]), float(v[a])) for a in range(k)], total, num_actions=k)
        scores = v + np.sqrt(np.log(total) / n) if total > 1 else v.astype(np.float64)
        best = np.flatnonzero(scores == scores.max())
        assert pomcp_select(tree, 0, 1.0, tuple(UntriedRule)[trial % 2], HostRandom([trial])) in best.tolist()


def test_pomcp_select_tried_unvisited_child_and_no_valid_action():
    # A materialised child with n = 0 scores its v while N(h) <= 1, +inf after.
    tree = make_tree([(0, 0, 2.0), (1, 1, 1.0)], 1, num_actions=3)
    assert pomcp_select(tree, 0, 1.0, BASIC, HostRandom([0])) == 0  # 2.0 > 1.0 > 0 (untried)
    tree = make_tree([(0, 0, -5.0), (1, 3, 9.0)], 3, num_actions=2)
    assert pomcp_select(tree, 0, 1.0, BASIC, HostRandom([0])) == 0
    # No valid action and no child: -1, nothing materialised.
    tree = make_tree([], 0, num_actions=4, valid=[False] * 4)
    assert pomcp_select(tree, 0, 1.0, BASIC, HostRandom([0])) == -1 and tree.num_action_nodes == 0


# ------------------------------------------------------------------ widening and final actions
@pytest.mark.parametrize(
    "n_children, visits, k, alpha, expected",
    [
        (0, 0, 10.0, 0.5, True),  # 0 <= 0: the first visit always widens
        (1, 0, 10.0, 0.5, False),
        (10, 1, 10.0, 0.5, True),  # 10 <= 10 sqrt(1)
        (11, 1, 10.0, 0.5, False),
        (20, 4, 10.0, 0.5, True),  # 20 <= 10 sqrt(4)
        (21, 4, 10.0, 0.5, False),
        (2, 4, 1.0, 0.5, True),
        (3, 4, 1.0, 0.5, False),
        (3, 8, 1.5, 1 / 3, True),  # 1.5 * 8^(1/3) = 3
        (3, 1000, 2.0, 0.1, True),  # 2 * 1000^0.1 = 3.99
        (4, 1000, 2.0, 0.1, False),
        (5, 0, 5.0, 0.0, True),  # alpha = 0: k * 0^0 = k
        (6, 0, 5.0, 0.0, False),
    ],
)
def test_widening_allowed(n_children, visits, k, alpha, expected):
    assert bool(widening_allowed(n_children, visits, k, alpha)) is expected


def test_pomcpow_best_action_is_max_q_last_tie_wins():
    tree = make_tree([(4, 3, 1.0), (0, 9, 2.5), (7, 1, -1.0), (2, 2, 2.5), (5, 6, 0.0)], 21)
    assert pomcpow_best_action(tree) == 2  # inserted after 0, same v
    assert pomcpow_best_action(make_tree([(3, 1, -math.inf), (1, 1, -math.inf)], 2)) == 1
    assert pomcpow_best_action(make_tree([], 0)) == -1
    with pytest.raises(ValueError, match="^a root action value is NaN$"):  # the whole message
        pomcpow_best_action(make_tree([(0, 1, 1.0), (1, 1, math.nan)], 2))


def test_max_tries_best_action_is_most_visited_last_tie_wins():
    # (action, n, v): the most visited wins whatever its value; among ties the last inserted.
    tree = make_tree([(4, 3, 1.0), (0, 9, -2.5), (7, 1, 5.0), (2, 9, -3.0), (5, 6, 0.0)], 28)
    assert max_tries_best_action(tree) == 2
    assert pomcpow_best_action(tree) == 7  # the same tree under MaxQ
    assert max_tries_best_action(make_tree([(3, 2, -math.inf), (1, 1, 0.0)], 3)) == 3
    assert max_tries_best_action(make_tree([], 0)) == -1
    with pytest.raises(ValueError, match="^a root action value is NaN$"):
        max_tries_best_action(make_tree([(0, 5, 1.0), (1, 1, math.nan)], 6))


@pytest.mark.parametrize("cls", [POMCPOWConfig, PAPOMCPOWConfig])
def test_final_rule_picks_the_planners_best_action(cls):
    assert cls().final is FinalRule.MAX_Q and cls().parts().best_action is pomcpow_best_action
    config = cls(final="max_tries")
    assert config.final is FinalRule.MAX_TRIES and config.parts().best_action is max_tries_best_action
    assert config.parts().simulate is cls().parts().simulate
    with pytest.raises(ValueError, match="final must be a FinalRule or one of"):
        cls(final="most_visited")


@pytest.mark.parametrize("cls", [POMCPConfig, POMCPOWConfig])
def test_max_depth_one_is_allowed_and_zero_is_not(cls):
    assert cls(max_depth=1).max_depth == 1
    with pytest.raises(ValueError, match=f"^{re.escape('max_depth must be an integer >= 1, got 0')}$"):
        cls(max_depth=0)


def test_pomcp_best_action_counts_untried_root_actions_at_zero():
    # Tried 3 (v = 2) then 1 (v = 2): the highest action index wins, not the last inserted.
    assert pomcp_best_action(make_tree([(3, 1, 2.0), (1, 1, 2.0)], 2, num_actions=6)) == 3
    # Tried 1 (v = 0) and 3 (v = -1); untried 0, 2, 4, 5 at v = 0: the last tied is 5.
    assert pomcp_best_action(make_tree([(1, 1, 0.0), (3, 1, -1.0)], 2, num_actions=6)) == 5
    # Only negative values tried: an untried action (v = 0) wins, the highest valid one.
    valid = [True, True, True, True, False, False]
    assert pomcp_best_action(make_tree([(1, 1, -0.5), (3, 1, -1.0)], 2, num_actions=6, valid=valid)) == 2
    # Tried 2 at v = 0 with untried 0, 1 (valid) and 3 (valid): 3.
    assert pomcp_best_action(make_tree([(2, 1, 0.0)], 1, num_actions=4)) == 3
    # Tried the highest valid action at v = 0: it wins the tie with the untried ones.
    assert pomcp_best_action(make_tree([(3, 1, 0.0), (0, 1, -2.0)], 2, num_actions=6, valid=valid)) == 3
    # A positive value beats every untried action; every action tried: plain argmax.
    assert pomcp_best_action(make_tree([(0, 1, 0.1)], 1, num_actions=5)) == 0
    assert pomcp_best_action(make_tree([(0, 1, -3.0), (1, 1, -2.0), (2, 1, -2.5)], 3)) == 1


# ------------------------------------------------------------------ particle weights after plan
def _obs_of_nodes(tree):
    """{h: float32 observation of node h} from the lookup (ha, obs_key) -> h."""
    return {h: float(np.frombuffer(key, np.float32)[0]) for (_, key), h in tree.obs_child.items()}


def _z_light_dark(problem, obs, position):
    """float64 Z(o | s') = N(o; s', |s' - light| + floor)."""
    return stats.norm.pdf(obs, position, abs(position - problem.light) + problem.noise_floor)


def _weights(tree, h):
    """Node h's particle weights and their rounding bound (differences of float64 sums)."""
    cum = np.asarray(tree.cum_weights[h], np.float64)
    return np.diff(np.concatenate([[0.0], cum])), 4 * np.finfo(np.float64).eps * cum


def _edge_actions(tree, h):
    actions = []
    while h != 0:
        ha = tree.parent[h]
        actions.append(tree.action[ha])
        h = tree.node[ha]
    return actions[::-1]


LD_CONFIG = POMCPOWConfig(tree_queries=250, max_depth=6, c=20.0, k_observation=2.0, alpha_observation=0.1)


def test_pomcpow_node_weights_equal_z_on_deterministic_light_dark():
    """Root belief a point at x = -3 (variance 1e-10), deterministic moves: the state of
    every particle of node h is the position the path to h leads to, so each stored
    weight must equal N(o_h; x_h, sigma(x_h)) for the node's own observation o_h."""
    problem = LightDark()
    batch = 2
    beliefs = GaussianBelief(mean=jnp.full((batch, 1), -3.0), cov=jnp.full((batch, 1, 1), 1e-10))
    _, stats_ = plan(problem, LD_CONFIG, jax.random.split(jax.random.key(4), batch), beliefs, keep_tree=True)
    moves = (-10, -1, 0, 1, 10)
    for s in stats_:
        tree = s.tree
        obs = _obs_of_nodes(tree)
        assert set(obs) == set(range(1, tree.num_obs_nodes))  # every node has its observation
        pushed = 0
        for h in range(1, tree.num_obs_nodes):
            path = _edge_actions(tree, h)
            position, done = -3, False
            for a in path:
                if not done and a != DECLARE:
                    position = min(max(position + moves[a], -problem.radius), problem.radius)
                done |= a == DECLARE
            weights, rounding = _weights(tree, h)
            assert len(weights) == len(tree.particles[h]) >= 1
            expected = _z_light_dark(problem, obs[h], position)
            assert np.all(np.abs(weights - expected) <= 2e-5 * expected + rounding), (h, path, weights, expected)
            if not done and tree.depth[h] < LD_CONFIG.max_depth:
                # one particle at creation plus one per descent into h, each backed up at h
                assert len(weights) == 1 + tree.total_n[h], h
            pushed += len(weights) - 1
        assert pushed > 100  # many particles pushed into existing children


def test_pomcpow_node_weights_are_z_of_some_position_on_light_dark():
    """The usual prior (uniform on [-30, 30]): a particle's state is not known from the
    tree, but its weight must be N(o_h; x, sigma(x)) for one of the 121 positions x."""
    problem = LightDark()
    batch = 2
    _, beliefs = reset_batch(problem, jax.random.split(jax.random.key(0), batch))
    _, stats_ = plan(problem, LD_CONFIG, jax.random.split(jax.random.key(5), batch), beliefs, keep_tree=True)
    positions = np.arange(-problem.radius, problem.radius + 1, dtype=np.float64)
    checked = 0
    for s in stats_:
        tree = s.tree
        obs = _obs_of_nodes(tree)
        for h in range(1, tree.num_obs_nodes):
            candidates = _z_light_dark(problem, obs[h], positions)  # [121]
            for w, rounding in zip(*_weights(tree, h)):
                close = np.abs(w - candidates) <= 2e-5 * candidates + rounding
                assert close.any(), (h, w, obs[h])
                checked += 1
    assert checked > 300


# ------------------------------------------------------------------ rarely taken paths of a real search
def _tiger_beliefs(p_left, batch=2):
    return jnp.tile(jnp.asarray([p_left, 1.0 - p_left], jnp.float32), (batch, 1))


@dataclasses.dataclass(frozen=True)
class _DeadEndTiger(Tiger):
    """No action is valid once the tiger is on the right (state 1), which is not terminal."""

    def valid_actions(self, ctx, state):
        return jnp.broadcast_to(state == 0, (self.num_actions,))


@pytest.mark.parametrize("config", [POMCPConfig(tree_queries=60, max_depth=4),
                                    POMCPOWConfig(tree_queries=60, max_depth=4)])
def test_node_without_valid_actions_is_a_leaf(config):
    """A node created by a state without valid actions gets no child and is never backed
    up (a leaf of value 0); the search goes on (POMCP used to raise IndexError here)."""
    _, stats_ = plan(_DeadEndTiger(), config, jax.random.split(jax.random.key(8), 2), _tiger_beliefs(0.5),
                     keep_tree=True)
    for s in stats_:
        tree = s.tree
        assert tree.total_n[0] == config.tree_queries
        dead = [h for h in range(1, tree.num_obs_nodes) if tree.n_valid[h] == 0]
        assert dead, "no dead-end node was created"
        assert all(not tree.children[h] and tree.total_n[h] == 0 for h in dead)
        arrays = tree.arrays()
        sums = np.zeros(tree.num_obs_nodes, np.int64)
        np.add.at(sums, arrays["act_node"], arrays["act_n"])
        np.testing.assert_array_equal(sums, arrays["obs_total_n"])


@dataclasses.dataclass(frozen=True)
class _TerminalRightTiger(Tiger):
    """The tiger on the right (state 1) is terminal."""

    def is_terminal(self, ctx, state):
        return state == 1


def test_terminal_root_samples_count_as_simulations_without_a_descent():
    config = POMCPOWConfig(tree_queries=80, max_depth=3)
    keys = jax.random.split(jax.random.key(9), 2)
    _, stats_ = plan(_TerminalRightTiger(), config, keys, _tiger_beliefs(0.5), keep_tree=True)
    for s in stats_:
        descended = s.tree.total_n[0]
        assert s.simulations == 80 and 20 < descended < 60  # about half the root samples are terminal
        assert s.mean_depth * s.simulations >= descended  # terminal samples count with depth 0
    with pytest.raises(ValueError, match="every sampled root state of episode 0 was terminal"):
        plan(_TerminalRightTiger(), config, keys, _tiger_beliefs(0.0))


@dataclasses.dataclass(frozen=True)
class _MaskedTiger(Tiger):
    def root_valid_actions(self, ctx):
        return jnp.asarray([True, False, True, True, False, True])


def test_pomcpow_without_action_widening_or_repeat_checks():
    """``enable_action_pw=False``: every valid action on a node's first visit, in index
    order. ``check_repeat_obs=False``: each generated observation makes its own child, so
    with Tiger's two observations an action node ends up with more than two children."""
    config = POMCPOWConfig(tree_queries=60, max_depth=3, enable_action_pw=False, check_repeat_obs=False)
    _, stats_ = plan(_MaskedTiger(num_extra_actions=3), config, jax.random.split(jax.random.key(10), 2),
                     _tiger_beliefs(0.5), keep_tree=True)
    for s in stats_:
        tree = s.tree
        assert s.root_actions.tolist() == [0, 2, 3, 5]
        for h in range(1, tree.num_obs_nodes):
            assert [tree.action[ha] for ha in tree.children[h]] in ([], list(range(6)))
        assert not tree.obs_child
        assert max(tree.n_obs_children) > 2
        assert all(len(set(g)) == len(g) == tree.n_obs_children[ha] for ha, g in enumerate(tree.generated))


def test_plan_argument_errors():
    from pajax.search import PAPOMCPOWConfig

    beliefs = _tiger_beliefs(0.5)
    keys = jax.random.split(jax.random.key(0), 2)
    with pytest.raises(ValueError, match=r"config must be a planner config \(POMCPConfig, .*\), got dict"):
        plan(Tiger(), {"c": 1.0}, keys, beliefs)
    with pytest.raises(ValueError, match=r"keys must be a non-empty \[B\] batch of keys"):
        plan(Tiger(), POMCPConfig(), keys[:0], beliefs[:0])
    with pytest.raises(ValueError, match=r"active must have shape \(2,\), got \(3,\)"):
        plan(Tiger(), PAPOMCPOWConfig(), keys, beliefs, active=np.ones(3, bool))
