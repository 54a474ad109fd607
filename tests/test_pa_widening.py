"""PA-POMCPOW's prioritised widening, where the scores matter.

A small problem with 2,000 actions whose score terms (a function of the node belief, a
hash of the path) take few distinct values: thousands of exact ties, a few invalid
actions. After real searches (``plan(..., keep_tree=True)``) every node's children, in
insertion order, are compared with an independent float32 NumPy Algorithm 2 computed from
the node's path (edge actions from the tree, observations from its lookup):

* subset method, random tie-break: ties go to the lowest position of the relabelling
  ``a -> (a p + salt) mod A`` (``_relabel``). The salt is drawn per node by the search, so
  the test finds every salt under which the reference gives the node's children; there must
  be one per node, and no single salt may explain all nodes (per-node relabellings);
* subset method, index tie-break: the reference with ties to the lowest id, exactly;
* priority method across refills (``priority_chunk=3``): the full order by (score desc,
  id asc), exactly, with as many children and scorings as the widening schedule implies;
* ``next="uniform"``: the root's first two children over 300 episodes, uniform over E(h).

Plus the sensor task with ``node_capacity=2``: nodes deeper than 2 are scored with their
depth-2 ancestor's belief.
"""

import collections
import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shared import reset_batch
from scipy import stats

from pajax import scoring
from pajax.problems.base import Problem, Step
from pajax.scoring import ScoreTerms
from pajax.search import PAPOMCPOWConfig, PrioritySelection, SubsetSelection, TieBreak, next_uniform, plan
from pajax.search.selection import relabel as _relabel

BY_INDEX = SubsetSelection(TieBreak.INDEX)

SIZE = 2000
LAMBDAS = (0.0, 0.3, 1.0, 1.7)
_MOD = 1_000_003


@dataclasses.dataclass(frozen=True)
class ScoredChain(Problem):
    """2,000 actions; binary random observations; the belief is an int hash of the path.

    Score terms at node belief ``nb``, with ``u = (7a + nb) mod 3`` and ``w = (a // 3 + nb)
    mod 3``: reward ``(2 - u) / 2`` (0 .. 1), info ``3u / 4 + w / 4`` (0 .. 2), so no
    (reward, info) pair dominates; action invalid where ``(a + nb) mod 17 == 0``.
    Normalised, the terms are ``2 r - 1`` and ``i - 1``, exact in float32, and weigh the
    reward twice as much against the information as the raw terms do.
    """

    size: int = SIZE

    @property
    def num_actions(self):
        return self.size

    @property
    def discount(self):
        return 0.9

    def sample_state(self, key, ctx):
        return jnp.zeros((), jnp.int32)

    def step(self, key, ctx, state, action):
        obs = jax.random.bernoulli(key).astype(jnp.int32)
        return Step(state + 1, obs, jnp.zeros((), jnp.float32))

    def is_terminal(self, ctx, state):
        return jnp.zeros((), bool)

    def valid_actions(self, ctx, state):
        return jnp.ones((self.size,), bool)

    def obs_weight(self, ctx, state, action, next_state, obs):
        return jnp.ones((), jnp.float32)

    def rollout(self, key, ctx, state, steps, max_steps):
        return jnp.zeros((), jnp.float32)

    def obs_key(self, obs):
        return int(np.asarray(obs))

    def update_node_belief(self, ctx, node_belief, action, obs):
        return (node_belief * 31 + action * 7 + obs * 3 + 1) % _MOD

    def score_terms(self, ctx, node_belief):
        a = jnp.arange(self.size, dtype=jnp.int32)
        u, w = (a * 7 + node_belief) % 3, (a // 3 + node_belief) % 3
        reward = (2 - u).astype(jnp.float32) * 0.5
        info = u.astype(jnp.float32) * 0.75 + w.astype(jnp.float32) * 0.25
        return ScoreTerms(reward, info, (a + node_belief) % 17 != 0)


# ------------------------------------------------------------------ NumPy references
def np_terms(nb):
    a = np.arange(SIZE, dtype=np.int64)
    u, w = (a * 7 + nb) % 3, (a // 3 + nb) % 3
    reward = ((2 - u) * 0.5).astype(np.float32)
    info = (u * 0.75 + w * 0.25).astype(np.float32)
    return reward, info, (a + nb) % 17 != 0


def np_normalize(x, valid):
    low, high = x[valid].min(), x[valid].max()
    out = np.float32(2) * (x - low) / (high - low) - np.float32(1)
    return np.where(valid, out, np.float32(0)).astype(np.float32)


def np_scores(reward, info, valid, lam):
    return np.where(valid, reward + np.float32(lam) * info, -np.inf)


def node_beliefs(tree, root_belief):
    """{h: node belief hash}, following the edges (action, observation) from the root."""
    obs = {h: key for (_, key), h in tree.obs_child.items()}
    beliefs = {0: int(root_belief)}
    for h in range(1, tree.num_obs_nodes):  # a parent is created before its children
        ha = tree.parent[h]
        beliefs[h] = (beliefs[tree.node[ha]] * 31 + tree.action[ha] * 7 + obs[h] * 3 + 1) % _MOD
    return beliefs


def relabel_keys_all_salts():
    """[A, A]: row s is the position of every action in ``_relabel(A, s)``'s order."""
    order0 = np.asarray(_relabel(SIZE, 0))
    prime = int(order0[1])  # (1 * p + 0) mod A
    for salt in (0, 1, 777, SIZE - 1, 123_456_789):
        np.testing.assert_array_equal(np.asarray(_relabel(SIZE, salt)),
                                      (np.arange(SIZE) * prime + salt % SIZE) % SIZE)
    inverse = pow(prime, -1, SIZE)
    salts = np.arange(SIZE)[:, None]
    return ((np.arange(SIZE)[None, :] - salts) * inverse) % SIZE


def consistent_salts(children, nb, lambdas, keys, normalize=True):
    """Salts under which Algorithm 2 (normalised terms, ties to the lowest key) starts
    with ``children``; ``keys`` [S, A] gives each salt's tie-break key of every action."""
    reward, info, valid = np_terms(nb)
    if normalize:
        reward, info = np_normalize(reward, valid), np_normalize(info, valid)
    salts = np.arange(keys.shape[0])
    removed = np.zeros(SIZE, bool)
    for lam, child in zip(lambdas, children):
        row = np_scores(reward, info, valid & ~removed, lam)
        tied = np.flatnonzero(row == row.max())
        winners = tied[np.argmin(keys[np.ix_(salts, tied)], axis=1)]
        salts = salts[winners == child]
        removed[child] = True
    return set(salts.tolist())


def priority_reference(nb, lam):
    reward, info, valid = np_terms(nb)
    row = np_scores(np_normalize(reward, valid), np_normalize(info, valid), valid, lam)
    order = np.lexsort((np.arange(SIZE), -row))
    return order[: valid.sum()]


def widening_count(visits, k, alpha, available):
    """Children after ``visits`` visits when each allowed widening adds one action."""
    count = 0
    for n in range(visits):
        if count < available and count <= k * n**alpha:
            count += 1
    return count


def _run(config, beliefs, seed=0):
    keys = jax.random.split(jax.random.key(seed), len(beliefs))
    _, stats_ = plan(ScoredChain(), config, keys, jnp.asarray(beliefs, jnp.int32), keep_tree=True)
    return stats_


BASE = {"tree_queries": 80, "max_depth": 6, "k_action": 2.0, "alpha_action": 0.5, "k_observation": 2.0,
        "alpha_observation": 0.5}


# ------------------------------------------------------------------ subset method
def test_subset_random_tie_break_children_follow_per_node_relabellings():
    config = PAPOMCPOWConfig(lambdas=LAMBDAS, **BASE)
    beliefs = [12345, 12345, 999]  # two episodes with the same belief
    stats_ = _run(config, beliefs)
    keys = relabel_keys_all_salts()
    sets = []
    for s, root in zip(stats_, beliefs):
        tree = s.tree
        nbs = node_beliefs(tree, root)
        with_children = [h for h in range(tree.num_obs_nodes) if tree.children[h]]
        assert len(with_children) >= 5
        assert s.planner.scored_nodes == len(with_children)  # E(h) scored once per node
        for h in with_children:
            children = [tree.action[ha] for ha in tree.children[h]]
            assert len(children) <= len(LAMBDAS)
            found = consistent_salts(children, nbs[h], LAMBDAS, keys)
            assert found, f"node {h}: children {children} are no relabelled Algorithm 2"
            sets.append(found)
    assert len(sets) >= 15
    assert not set.intersection(*sets), "one relabelling explains every node"
    # The two episodes with equal beliefs drew different root relabellings.
    roots = [[s.tree.action[ha] for ha in s.tree.children[0]] for s in stats_[:2]]
    assert roots[0] != roots[1]


@pytest.mark.parametrize("normalize", [True, False])
def test_subset_index_tie_break_children_equal_the_reference(normalize):
    """Raw terms (0..2) and normalised ones (x - 1) give different E(h) for lambda > 0:
    both compared with the reference on the same terms."""
    config = PAPOMCPOWConfig(lambdas=LAMBDAS, selection=BY_INDEX, normalize=normalize, **BASE)
    beliefs = [4242, 77]
    index_keys = np.arange(SIZE)[None, :]

    def reference(nb, norm):
        reward, info, valid = np_terms(nb)
        if norm:
            reward, info = np_normalize(reward, valid), np_normalize(info, valid)
        removed, picks = np.zeros(SIZE, bool), []
        for lam in LAMBDAS:
            picks.append(int(np.argmax(np_scores(reward, info, valid & ~removed, lam))))
            removed[picks[-1]] = True
        return picks

    assert reference(4242, True) != reference(4242, False)  # normalising matters here
    for s, root in zip(_run(config, beliefs, seed=1), beliefs):
        tree = s.tree
        nbs = node_beliefs(tree, root)
        with_children = [h for h in range(tree.num_obs_nodes) if tree.children[h]]
        assert s.planner.scored_nodes == len(with_children) >= 5
        full = 0
        for h in with_children:
            children = [tree.action[ha] for ha in tree.children[h]]
            assert consistent_salts(children, nbs[h], LAMBDAS, index_keys, normalize) == {0}, h
            full += len(children) == len(LAMBDAS)
        assert full >= 2  # some nodes hold the whole E(h)
        # with |Lambda| = 4 < k_a sqrt(N) the root has all of E(h)
        assert len(tree.children[0]) == len(LAMBDAS)


def test_subset_next_uniform_draws_uniformly_from_e():
    """Root E(h) is fixed (index tie-break, one belief); over 300 episodes the first two
    children are a uniform ordered pair of E(h)."""
    config = PAPOMCPOWConfig(lambdas=LAMBDAS, selection=BY_INDEX, next=next_uniform,
                             **{**BASE, "tree_queries": 2})
    batch = 300
    stats_ = _run(config, [31337] * batch, seed=2)
    reward, info, valid = np_terms(31337)
    expected = []
    removed = np.zeros(SIZE, bool)
    reward, info = np_normalize(reward, valid), np_normalize(info, valid)
    for lam in LAMBDAS:  # Algorithm 2, ties to the lowest id
        row = np_scores(reward, info, valid & ~removed, lam)
        expected.append(int(np.argmax(row)))
        removed[expected[-1]] = True
    pairs = collections.Counter(tuple(s.tree.action[ha] for ha in s.tree.children[0][:2]) for s in stats_)
    cells = [(a, b) for a in expected for b in expected if a != b]
    assert set(pairs) <= set(cells)
    counts = np.array([pairs.get(c, 0) for c in cells])
    assert counts.sum() == batch
    assert counts.min() > 0
    statistic = ((counts - batch / 12) ** 2 / (batch / 12)).sum()
    assert statistic < stats.chi2.ppf(0.9999, 11)


# ------------------------------------------------------------------ priority method
def test_priority_children_follow_the_full_order_across_refills():
    chunk = 3
    config = PAPOMCPOWConfig(lambdas=(0.5,), selection=PrioritySelection(chunk=chunk),
                             **{**BASE, "tree_queries": 120})
    beliefs = [2024, 5]
    for s, root in zip(_run(config, beliefs, seed=3), beliefs):
        tree = s.tree
        nbs = node_beliefs(tree, root)
        with_children = [h for h in range(tree.num_obs_nodes) if tree.children[h]]
        for h in with_children:
            children = [tree.action[ha] for ha in tree.children[h]]
            np.testing.assert_array_equal(children, priority_reference(nbs[h], 0.5)[: len(children)],
                                          err_msg=f"node {h}")
        # Every allowed widening adds the next action: the root's count follows the schedule,
        # and a node is scored once per chunk of children (refills included).
        assert len(tree.children[0]) == widening_count(config.tree_queries, 2.0, 0.5, SIZE) > 4 * chunk
        assert s.planner.scored_nodes == sum(math.ceil(len(tree.children[h]) / chunk) for h in with_children)


@pytest.mark.parametrize("method", ["subset", "priority"])
def test_scores_decide_the_root_actions(method):
    """The same search with other score terms (a different belief) widens other actions:
    the children are not independent of the scores."""
    lambdas = LAMBDAS if method == "subset" else (1.0,)
    selection = BY_INDEX if method == "subset" else PrioritySelection()
    config = PAPOMCPOWConfig(lambdas=lambdas, selection=selection, **BASE)
    first = _run(config, [10, 11], seed=4)
    roots = [[s.tree.action[ha] for ha in s.tree.children[0]] for s in first]
    assert roots[0] != roots[1]
    for nb, children in zip((10, 11), roots):
        if method == "priority":
            np.testing.assert_array_equal(children, priority_reference(nb, 1.0)[: len(children)])


# ------------------------------------------------------------------ sensor task, capacity overflow
def test_sensor_nodes_deeper_than_node_capacity_use_the_ancestor_belief():
    from pajax.tasks.sensor_placement import SensorPlacement

    capacity = 2
    problem = SensorPlacement(height=6, width=6, length_scale=2.0, delta=1, horizon=6,
                              max_observations=20, path_capacity=10, node_capacity=capacity)
    lambdas = (0.0, 0.5, 1.0)
    config = PAPOMCPOWConfig(tree_queries=60, max_depth=8, lambdas=lambdas, selection=BY_INDEX,
                             k_action=1.0, alpha_action=0.0, k_observation=1.0, alpha_observation=0.0)
    keys = jax.random.split(jax.random.key(6), 2)
    _, beliefs = reset_batch(problem, keys)
    _, stats_ = plan(problem, config, keys, beliefs, keep_tree=True)

    @jax.jit
    def expected_e(belief, cells, codes, placed, count):
        nb = problem.root_node_belief(belief)
        for k in range(capacity):  # the path truncated at the node capacity
            action = jnp.where(placed[k], cells[k], cells[k] + problem.num_cells)
            updated = problem.update_node_belief(belief, nb, action, codes[k])
            nb = jax.tree_util.tree_map(lambda new, old, k=k: jnp.where(k < count, new, old), updated, nb)
        terms = scoring.normalize_terms(problem.score_terms(belief, nb))
        return scoring.select_subset(terms, jnp.asarray(lambdas, jnp.float32))

    deep = 0
    for b, s in enumerate(stats_):
        tree = s.tree
        belief = jax.tree_util.tree_map(lambda x, b=b: x[b], beliefs)
        codes = {h: key for (_, key), h in tree.obs_child.items()}
        for h in range(tree.num_obs_nodes):
            if not tree.children[h]:
                continue
            edges, node = [], h
            while node:
                ha = tree.parent[node]
                edges.append((tree.action[ha], codes[node]))
                node = tree.node[ha]
            edges = edges[::-1][:capacity] + [(0, 0)] * capacity
            cells = jnp.asarray([a % problem.num_cells for a, _ in edges[:capacity]], jnp.int32)
            placed = jnp.asarray([a < problem.num_cells for a, _ in edges[:capacity]])
            code = jnp.asarray([c for _, c in edges[:capacity]], jnp.int32)
            e = np.asarray(expected_e(belief, cells, code, placed, min(tree.depth[h], capacity)))
            children = [tree.action[ha] for ha in tree.children[h]]
            assert children == e[: len(children)].tolist(), (h, tree.depth[h])
            deep += tree.depth[h] > capacity
    assert deep >= 3


# ------------------------------------------------------------------ the relabelling itself
def _tied_block_winners(num_actions):
    """Over every salt, the winner of a tie among the upper half of the ids (the sensor
    task's observe actions at equal reward) under ``_relabel``: counts [A]."""
    order0 = np.asarray(_relabel(num_actions, 0))
    step = int(order0[1])  # the multiplier mod A: position i holds (i * step + salt) mod A
    for salt in (3, num_actions - 1):
        np.testing.assert_array_equal(np.asarray(_relabel(num_actions, salt)),
                                      (np.arange(num_actions) * step + salt) % num_actions)
    tied = np.arange(num_actions) >= num_actions // 2
    position = np.arange(num_actions)  # one walk per salt, along the relabelled order
    winner = np.full(num_actions, -1)
    while (winner < 0).any():
        hit = (winner < 0) & tied[position]
        winner[hit] = position[hit]
        position = (position + step) % num_actions
    return np.bincount(winner, minlength=num_actions)


@pytest.mark.parametrize("num_actions", [
    1250, 5000, 20000,  # the experiments' grids 25, 50 and 100
    pytest.param(72, marks=pytest.mark.xfail(strict=True, reason="7919 = -1 mod 72: the order is a rotation of "
                                             "the reversed ids; see docs/test_mutations.md")),
])
def test_random_relabelling_spreads_a_tied_half(num_actions):
    """Every tied action wins for some salt, none for more than 3x its uniform share."""
    counts = _tied_block_winners(num_actions)
    tied = counts[num_actions // 2:]
    uniform = num_actions / len(tied)
    assert (tied > 0).all() and tied.max() <= 3 * uniform, (tied.max(), uniform)


def test_relabel_rejects_action_counts_beyond_int32():
    with pytest.raises(ValueError, match="num_actions=300000 too large for the int32 relabelling"):
        _relabel(300_000, 0)
