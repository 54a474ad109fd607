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

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from pajax.beliefs.gaussian import GaussianBelief
from pajax.problems import LightDark
from pajax.problems.light_dark import DECLARE
from pajax.search import POMCPOWConfig, plan
from pajax.search.pomcp import pomcp_best_action, pomcp_select
from pajax.search.pomcpow import max_ucb, pomcpow_best_action, widening_allowed
from pajax.search.tree import HostRandom, Tree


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


# ------------------------------------------------------------------ BasicPOMCP UCB
def test_pomcp_select_hand_computed_with_every_child_tried():
    tree = make_tree([(0, 10, 1.0), (1, 2, 0.5), (2, 8, 1.2)], 20)
    assert pomcp_select(tree, 0, 1.0, False, HostRandom([0])) == 2
    tree = make_tree([(0, 1, -1.0), (1, 2, 0.0), (2, 3, 0.6)], 6)
    assert pomcp_select(tree, 0, 3.0, False, HostRandom([0])) == 0
    assert tree.num_action_nodes == 3  # nothing materialised


def test_pomcp_untried_action_scores_zero_while_root_visited_at_most_once():
    # N(h) = 1: a tried action with v = 3 beats the untried ones (v = 0): BasicPOMCP #21.
    tree = make_tree([(1, 1, 3.0)], 1, num_actions=4)
    assert pomcp_select(tree, 0, 5.0, False, HostRandom([0])) == 0
    assert tree.num_action_nodes == 1
    # ... unless untried_first: then an untried action (+inf) is materialised.
    rng = HostRandom([1])
    ha = pomcp_select(tree, 0, 5.0, True, rng)
    assert ha == 1 and tree.action[ha] in (0, 2, 3) and tree.n[ha] == 0 and tree.v[ha] == 0.0
    assert tree.children[0] == [0, 1] and tree.action_child[(0, tree.action[ha])] == ha
    # N(h) = 1 and v < 0: the untried actions (score 0) win, uniformly.
    picks = []
    for seed in range(3000):
        tree = make_tree([(1, 1, -0.5)], 1, num_actions=4)
        ha = pomcp_select(tree, 0, 5.0, False, HostRandom([seed]))
        assert ha == 1
        picks.append(tree.action[ha])
    assert chi_square_ok(np.bincount(picks, minlength=4), [1, 0, 1, 1])
    # N(h) = 2: untried actions score +inf, tried ones v + c sqrt(ln 2 / n).
    tree = make_tree([(1, 2, 30.0)], 2, num_actions=4)
    assert tree.action[pomcp_select(tree, 0, 1.0, False, HostRandom([0]))] in (0, 2, 3)


def test_pomcp_ties_count_each_untried_action_once():
    """N(h) = 1, one tried child at v = 0 and three untried (v = 0) of which one invalid:
    a tie of 1 + 2 actions, each chosen with probability 1/3."""
    valid = [True, True, True, False]
    picks = []
    for seed in range(3000):
        tree = make_tree([(1, 1, 0.0)], 1, num_actions=4, valid=valid)
        picks.append(tree.action[pomcp_select(tree, 0, 2.0, False, HostRandom([seed]))])
    assert chi_square_ok(np.bincount(picks, minlength=4), [1, 1, 1, 0])
    # With every action tried: ties among tried children only (c = 0).
    picks = []
    for seed in range(2000):
        tree = make_tree([(0, 2, 1.0), (1, 3, 0.5), (2, 1, 1.0)], 6, num_actions=3)
        picks.append(pomcp_select(tree, 0, 0.0, False, HostRandom([seed])))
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
        assert pomcp_select(tree, 0, 1.0, bool(trial % 2), HostRandom([trial])) in best.tolist()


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
    with pytest.raises(ValueError, match="NaN"):
        pomcpow_best_action(make_tree([(0, 1, 1.0), (1, 1, math.nan)], 2))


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
    _, beliefs = jax.vmap(problem.reset)(jax.random.split(jax.random.key(0), batch))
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
