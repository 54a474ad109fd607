"""Host-side tree primitives on hand-built trees, against hand-computed values.

``pajax.search.tree``: ``HostRandom``, ``is_valid_action``, ``uniform_valid_action_host``,
``RowStore``, ``Tree.push_particle`` / ``sample_particle``, ``Tree.backup``,
``root_values``. Frequencies are compared with the exact probabilities by a chi-square
statistic at the 0.9999 quantile (a correct sampler fails one such check in 10,000 runs;
every seed is fixed, so a run is reproducible).
"""

import math

import numpy as np
import pytest
from scipy import stats

from pajax.search.tree import HostRandom, RowStore, Tree, is_valid_action, uniform_valid_action_host


def chi_square_ok(counts, probs):
    """Counts [K] against probabilities [K]; outcomes of probability 0 must never occur."""
    counts, probs = np.asarray(counts, np.float64), np.asarray(probs, np.float64)
    keep = probs > 0
    assert counts[~keep].sum() == 0, "an outcome of probability 0 occurred"
    expected = probs[keep] / probs[keep].sum() * counts.sum()
    statistic = ((counts[keep] - expected) ** 2 / expected).sum()
    return statistic < stats.chi2.ppf(0.9999, max(keep.sum() - 1, 1))


def packed(mask):
    return np.packbits(np.asarray(mask, bool))


# ------------------------------------------------------------------ HostRandom
def test_host_random_is_uniform_and_reproducible():
    rng = HostRandom([1, 2, 3])
    draws = [rng.uniform() for _ in range(5000)]  # crosses the 2048 refill twice
    again = HostRandom([1, 2, 3])
    assert draws == [again.uniform() for _ in range(5000)]
    assert draws != [HostRandom([1, 2, 4]).uniform() for _ in range(5000)]
    assert all(0.0 <= u < 1.0 for u in draws)
    counts = np.bincount([rng.below(7) for _ in range(14000)], minlength=7)
    assert len(counts) == 7 and chi_square_ok(counts, np.ones(7))
    assert {HostRandom(s).below(1) for s in range(50)} == {0}


# ------------------------------------------------------------------ valid actions
def test_is_valid_action_reads_the_packed_mask():
    rng = np.random.default_rng(0)
    for size in (1, 7, 8, 9, 37):
        mask = rng.random(size) < 0.5
        bits = packed(mask)
        assert [is_valid_action(bits, a) for a in range(size)] == mask.tolist()
        assert all(is_valid_action(None, a) for a in range(size))


@pytest.mark.parametrize(
    "num_actions, valid, exclude",
    [
        (40, range(40), ()),  # every action valid, nothing excluded (rejection path)
        (40, range(0, 40, 3), (3, 9)),  # rejection path with exclusions
        (40, (5, 17, 33), ()),  # few valid: the explicit list
        (64, range(64), set(range(1, 60))),  # many excluded: the explicit list
        (23, (0, 22), (22,)),  # one left
    ],
)
def test_uniform_valid_action_is_uniform_over_valid_minus_excluded(num_actions, valid, exclude):
    mask = np.zeros(num_actions, bool)
    mask[list(valid)] = True
    full = mask.all()
    bits = None if full else packed(mask)
    allowed = mask.copy()
    allowed[list(exclude)] = False
    rng = HostRandom([7, num_actions, len(exclude)])
    draws = [
        uniform_valid_action_host(rng, bits, num_actions, int(mask.sum()), set(exclude) if exclude else None)
        for _ in range(6000)
    ]
    counts = np.bincount(draws, minlength=num_actions)
    assert len(counts) == num_actions
    assert chi_square_ok(counts, allowed.astype(float))


def test_uniform_valid_action_is_minus_one_when_nothing_is_left():
    rng = HostRandom([3])
    mask = np.zeros(16, bool)
    mask[[2, 5]] = True
    assert uniform_valid_action_host(rng, packed(mask), 16, 2, {2, 5}) == -1
    assert uniform_valid_action_host(rng, packed(np.zeros(16, bool)), 16, 0) == -1
    assert uniform_valid_action_host(rng, None, 4, 4, {0, 1, 2, 3}) == -1
    assert uniform_valid_action_host(rng, packed(mask), 16, 2, {2}) == 5


# ------------------------------------------------------------------ RowStore
def test_row_store_grows_past_its_capacity_and_keeps_every_row():
    rng = np.random.default_rng(1)
    example = {"x": np.zeros((3, 2), np.float32), "flag": (np.zeros(3, bool), np.zeros((3, 4), np.int32))}
    store = RowStore(example, capacity=2)
    batches = []
    for _ in range(9):  # 27 rows into a store of capacity 2: several doublings
        batch = {
            "x": rng.standard_normal((3, 2)).astype(np.float32),
            "flag": (rng.random(3) < 0.5, rng.integers(-5, 5, (3, 4)).astype(np.int32)),
        }
        start = store.append(batch)
        assert start == 3 * len(batches)
        batches.append(batch)
    assert store.size == 27
    xs = np.concatenate([b["x"] for b in batches])
    flags = np.concatenate([b["flag"][0] for b in batches])
    ints = np.concatenate([b["flag"][1] for b in batches])
    rows = np.array([26, 0, 13, 2, 2, 25])
    got = store.gather(rows)
    np.testing.assert_array_equal(got["x"], xs[rows])
    np.testing.assert_array_equal(got["flag"][0], flags[rows])
    np.testing.assert_array_equal(got["flag"][1], ints[rows])
    assert got["x"].dtype == np.float32 and got["flag"][1].dtype == np.int32
    one = store.row(14)
    np.testing.assert_array_equal(one["x"], xs[14])
    np.testing.assert_array_equal(one["flag"][1], ints[14])
    assert bool(one["flag"][0]) == bool(flags[14])


# ------------------------------------------------------------------ particles
def _tree_with_particles(weights):
    tree = Tree(4, None, 4)
    for row, w in enumerate(weights):
        tree.push_particle(0, 100 + row, w)
    return tree


def test_sample_particle_frequencies_follow_the_weights():
    weights = [0.5, 0.0, 2.0, 1.0, 0.25, 0.0, 3.0]
    tree = _tree_with_particles(weights)
    np.testing.assert_allclose(np.diff([0.0] + tree.cum_weights[0]), weights)
    assert tree.particles[0] == [100 + i for i in range(len(weights))]
    rng = HostRandom([11])
    draws = [tree.sample_particle(0, rng) - 100 for _ in range(20000)]
    assert chi_square_ok(np.bincount(draws, minlength=len(weights)), weights)


def test_sample_particle_all_zero_weights_gives_the_last():
    tree = _tree_with_particles([0.0, 0.0, 0.0])
    rng = HostRandom([2])
    assert {tree.sample_particle(0, rng) for _ in range(50)} == {102}
    single = _tree_with_particles([0.0, 5.0])
    assert {single.sample_particle(0, rng) for _ in range(50)} == {101}


# ------------------------------------------------------------------ backup
def _chain():
    """Root h0 -a-> ha0 -> h1 -a-> ha1 -> h2, plus a sibling ha2 of ha0."""
    tree = Tree(3, None, 3)
    ha0 = tree.add_action_node(0, 1)
    h1 = tree.add_obs_node(ha0, 5, None, 3)
    ha1 = tree.add_action_node(h1, 2)
    ha2 = tree.add_action_node(0, 0)
    return tree, ha0, h1, ha1, ha2


def test_backup_discounted_returns_and_running_means():
    tree, ha0, h1, ha1, ha2 = _chain()
    gamma = 0.9
    returns0, returns1 = [], []
    for r0, r1, leaf in [(1.0, -2.0, 10.0), (0.5, 3.0, -4.0), (-1.0, 0.0, 2.5)]:
        tree.backup([(0, ha0, r0), (h1, ha1, r1)], leaf, gamma, skip_neg_inf=True)
        returns1.append(r1 + gamma * leaf)
        returns0.append(r0 + gamma * (r1 + gamma * leaf))
    tree.backup([(0, ha2, 7.0)], 1.0, gamma, skip_neg_inf=False)
    assert tree.n == [3, 3, 1] and tree.total_n == [4, 3]
    # Hand-computed: returns at ha1 are 7.0, -0.6, 2.25; at ha0 7.3, -0.04, 1.025.
    assert returns1 == pytest.approx([7.0, -0.6, 2.25]) and returns0 == pytest.approx([7.3, -0.04, 1.025])
    assert tree.v[ha1] == pytest.approx(np.mean(returns1), rel=1e-12)
    assert tree.v[ha0] == pytest.approx(np.mean(returns0), rel=1e-12)
    assert tree.v[ha2] == pytest.approx(7.0 + 0.9 * 1.0, rel=1e-12)
    values = tree.root_values()
    np.testing.assert_array_equal(values["action"], [1, 0])
    np.testing.assert_array_equal(values["n"], [3, 1])
    np.testing.assert_allclose(values["q"], [np.mean(returns0), 7.9], rtol=1e-12)
    arrays = tree.arrays()
    np.testing.assert_array_equal(arrays["obs_depth"], [0, 1])
    np.testing.assert_array_equal(arrays["obs_parent"], [-1, ha0])
    np.testing.assert_array_equal(arrays["act_node"], [0, h1, 0])


def test_backup_skip_neg_inf_keeps_minus_infinity_but_counts():
    tree, ha0, h1, ha1, ha2 = _chain()
    tree.v[ha0] = -math.inf
    tree.backup([(0, ha0, 1.0), (h1, ha1, 2.0)], 3.0, 0.5, skip_neg_inf=True)
    assert tree.v[ha0] == -math.inf and tree.n[ha0] == 1 and tree.total_n[0] == 1
    assert tree.v[ha1] == pytest.approx(2.0 + 0.5 * 3.0)
    tree.v[ha2] = 4.0  # a finite value is averaged whatever the flag
    tree.n[ha2] = 1
    tree.backup([(0, ha2, 0.0)], 2.0, 0.5, skip_neg_inf=True)
    tree.backup([(0, ha2, 0.0)], 8.0, 0.5, skip_neg_inf=False)
    assert tree.n[ha2] == 3 and tree.v[ha2] == pytest.approx((4.0 + 1.0 + 4.0) / 3)
