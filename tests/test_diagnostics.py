"""pajax.experiment.diagnostics: Spearman against SciPy, entropy against NumPy, and the
agreement of repeated searches on problems whose answer is known."""

import functools
import math
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats as scipy_stats

from pajax.experiment import diagnostics
from pajax.problems import Tiger
from pajax.problems.tiger import OPEN_RIGHT
from pajax.search import POMCPOWConfig


@pytest.mark.filterwarnings("ignore:An input array is constant")
def test_spearman_matches_scipy_with_ties():
    rng = np.random.default_rng(0)
    for n in (3, 4, 7, 25):
        for _ in range(20):
            x = rng.integers(0, 4, n).astype(float)  # many ties
            y = x + rng.normal(0, 1.5, n)
            expected = scipy_stats.spearmanr(x, y).statistic
            got = diagnostics.spearman(x, y)
            if np.isnan(expected):
                assert math.isnan(got)
            else:
                assert got == pytest.approx(expected, abs=1e-12)


def test_spearman_nan_cases():
    assert math.isnan(diagnostics.spearman([1.0, 2.0], [2.0, 1.0]))  # < 3 pairs
    assert math.isnan(diagnostics.spearman([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]))  # constant
    with pytest.raises(ValueError, match="x, y"):
        diagnostics.spearman([1.0, 2.0, 3.0], [1.0, 2.0])


def test_rank_correlation_uses_the_shared_actions_only():
    rng = np.random.default_rng(1)
    actions_a = rng.permutation(30)[:18]
    actions_b = rng.permutation(30)[:20]
    q_a, q_b = rng.normal(size=18), rng.normal(size=20)
    rho, shared = diagnostics.rank_correlation(actions_a, q_a, actions_b, q_b)
    common = sorted(set(actions_a.tolist()) & set(actions_b.tolist()))
    qa = {a: q for a, q in zip(actions_a.tolist(), q_a)}
    qb = {a: q for a, q in zip(actions_b.tolist(), q_b)}
    assert shared == len(common) >= 3
    assert rho == pytest.approx(scipy_stats.spearmanr([qa[a] for a in common], [qb[a] for a in common]).statistic)
    rho, shared = diagnostics.rank_correlation([1, 2], [0.0, 1.0], [2, 1, 5], [3.0, 1.0, 0.0])
    assert shared == 2 and math.isnan(rho)


def test_visit_entropy_matches_numpy():
    rng = np.random.default_rng(2)
    for _ in range(10):
        counts = rng.integers(0, 50, rng.integers(1, 30))
        counts[0] += 1
        p = counts / counts.sum()
        expected = -np.sum(np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0))
        assert diagnostics.visit_entropy(counts) == pytest.approx(expected, abs=1e-12)
    assert diagnostics.visit_entropy([0, 9, 0]) == 0.0
    assert diagnostics.visit_entropy([4, 4, 4, 4]) == pytest.approx(math.log(4))
    assert math.isnan(diagnostics.visit_entropy([0, 0]))
    with pytest.raises(ValueError, match="counts"):
        diagnostics.visit_entropy([1, -1])


def _belief_after_listens(n, batch):
    b = np.array([0.5, 0.5])
    for _ in range(n):  # each listen heard the tiger on the left
        b = b * np.array([0.85, 0.15])
        b = b / b.sum()
    return jnp.tile(jnp.asarray(b, jnp.float32), (batch, 1))


def test_searches_that_must_agree():
    """Tiger (gamma 0.5, listening rollouts) after 3 consistent listens: 1,000 simulations
    resolve 'open right' (tests/test_search.py), so both searches choose it and rank the
    three actions alike (open right > listen > open left)."""
    problem = Tiger(gamma=0.5, rollout_listen=True)
    config = POMCPOWConfig(c=50.0)
    records = diagnostics.plan_agreement(problem, config, [0, 1, 2], beliefs=_belief_after_listens(3, 3))
    for r in records:
        assert r["agree"] and r["chosen"] == [OPEN_RIGHT, OPEN_RIGHT]
        assert r["shared_actions"] == 3 and r["rank_correlation"] == pytest.approx(1.0)
        assert all(0.0 <= h <= math.log(3) for h in r["root_entropy"])
        assert r["class_rank_correlation"] is None and r["shared_classes"] is None  # Tiger: no classes
        assert r["root_classes"] is None and r["class_resolution"] is None


def test_searches_that_cannot_agree():
    """One simulation adds one uniformly random root action of 10,003 and chooses it: two
    independent searches share at most one action, so they (almost surely) differ and have
    no rank correlation; all visits on one action: entropy 0."""
    problem = Tiger(num_extra_actions=10_000)
    records = diagnostics.plan_agreement(problem, POMCPOWConfig(tree_queries=1), list(range(6)), repeats=3)
    for r in records:
        assert not r["agree"] and len(set(r["chosen"])) == 3
        assert r["rank_correlation"] is None and r["shared_actions"] <= 1
        assert r["root_entropy"] == [0.0, 0.0, 0.0] and len(r["pairs"]) == 3


def test_first_search_is_the_seeds_first_step():
    from pajax.episodes import run_episodes

    problem = Tiger(num_extra_actions=50)
    config = POMCPOWConfig(tree_queries=30)
    records = diagnostics.plan_agreement(problem, config, [3, 4])
    episodes = run_episodes(problem, config, [3, 4], max_steps=1)
    assert [r["chosen"][0] for r in records] == [e.actions[0] for e in episodes]
    assert [r["max_depth"][0] for r in records] == [e.stats[0].max_depth for e in episodes]


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="repeats"):
        diagnostics.plan_agreement(Tiger(), POMCPOWConfig(tree_queries=2), [0], repeats=1)

    class Policy:
        def act(self, problem, keys, beliefs):
            return jnp.zeros(len(keys), jnp.int32)

    with pytest.raises(ValueError, match="config"):
        diagnostics.plan_agreement(Tiger(), Policy(), [0])
    with pytest.raises(ValueError, match="class_resolution"):
        diagnostics.plan_agreement(Tiger(), POMCPOWConfig(tree_queries=2), [0], class_resolution=-1.0)


# ---------------------------------------------------------------------- class rank correlation


def _search(actions, n, q):
    """A hand-built search: what :func:`diagnostics.agreement` reads of a SearchStats."""
    return SimpleNamespace(action=int(actions[int(np.argmax(n))]), root_actions=np.asarray(actions),
                           root_n=np.asarray(n), root_q=np.asarray(q, np.float64), max_depth=1)


def test_class_rank_correlation_sees_agreeing_classes_through_noisy_ties():
    """6 classes of 8 actions; both searches' Q are the class level (spaced 0.01) plus noise of
    std 1 that sums to 0 within each class: the class means are the levels in both, so the
    class rho is 1, while the plain rho over the 48 actions is noise."""
    rng = np.random.default_rng(3)
    classes = np.repeat(np.arange(6), 8)[rng.permutation(48)]  # [A] class ids, shuffled
    levels = 0.01 * rng.permutation(6)
    searches = []
    for _ in range(2):
        noise = rng.normal(size=48)
        for c in range(6):
            noise[classes == c] -= noise[classes == c].mean()
        order = rng.permutation(48)  # insertion order differs between the searches
        searches.append(_search(order, np.full(48, 5), (levels[classes] + noise)[order]))
    record = diagnostics.agreement(searches, classes)
    assert record["class_rank_correlation"] == pytest.approx(1.0)
    assert record["shared_classes"] == 6 and record["root_classes"] == [6, 6]
    assert abs(record["rank_correlation"]) < 0.4 and record["shared_actions"] == 48
    reversed_b = _search(searches[1].root_actions, searches[1].root_n,
                         (-levels[classes] + noise)[order])  # class order reversed in one search
    rho, shared = diagnostics.class_rank_correlation(searches[0], reversed_b, classes)
    assert shared == 6 and rho == pytest.approx(-1.0)


def test_class_values_are_visit_weighted_means():
    classes = np.array([0, 0, 1, 2, 1, 2, 3])  # 7 actions, 4 classes
    values = diagnostics.class_values([4, 1, 2, 0, 6], [3, 1, 2, 0, 4], [1.0, 5.0, -2.0, 9.0, 0.5], classes)
    # class 1: actions 4 (n 3, Q 1) and 2 (n 2, Q -2); class 0: actions 1 (n 1, Q 5) and 0 (n 0);
    # class 3: action 6 (n 4, Q 0.5); class 2: no root action
    assert values == pytest.approx({1: (3 * 1.0 + 2 * -2.0) / 5, 0: 5.0, 3: 0.5})
    assert diagnostics.class_values([0], [0], [9.0], classes) == {}  # no visits: no value


def test_fewer_than_three_shared_classes_give_none():
    classes = np.array([0, 0, 0, 1, 1, 2, 2])
    a = _search([0, 1, 2, 3], [2, 2, 2, 2], [0.1, 0.2, 0.3, 0.4])  # classes 0, 1
    b = _search([2, 1, 0, 4, 5], [2, 2, 2, 2, 2], [0.3, 0.1, 0.2, 0.5, 0.6])  # classes 0, 1, 2
    record = diagnostics.agreement([a, b], classes)
    assert record["class_rank_correlation"] is None and record["shared_classes"] == 2
    assert record["root_classes"] == [2, 3]
    assert record["rank_correlation"] is not None and record["shared_actions"] == 3
    none = diagnostics.agreement([a, b])
    assert none["class_rank_correlation"] is None and none["shared_classes"] is None and none["root_classes"] is None
    assert {k: v for k, v in none.items() if not k.endswith("classes") and k != "class_rank_correlation"} == {
        k: v for k, v in record.items() if not k.endswith("classes") and k != "class_rank_correlation"}


def test_action_classes_round_to_the_resolution():
    features = np.array([[1.0, 0.0], [1.0, 4e-4], [1.0, -4e-4], [1.0, 6e-4], [0.0, 0.0], [1.0, 0.0]])
    assert diagnostics.action_classes(features, 1e-3).tolist() == [1, 1, 1, 2, 0, 1]
    assert len(set(diagnostics.action_classes(features, 1e-9).tolist())) == 5
    with pytest.raises(ValueError, match="features"):
        diagnostics.action_classes(np.zeros(3))
    with pytest.raises(ValueError, match="features"):
        diagnostics.action_classes(np.array([[np.nan]]))
    with pytest.raises(ValueError, match="resolution"):
        diagnostics.action_classes(features, 0.0)


def _posterior_float64(problem, cells, values):
    """The GP posterior (mean, std) of every cell, float64 NumPy, from the kernel's formula
    ``variance exp(-r / length_scale)`` and the noise variance."""
    rows, cols = np.divmod(np.arange(problem.num_cells), problem.width)
    xy = np.stack([rows, cols], axis=1).astype(np.float64)

    def kernel(a, b):
        r = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
        return problem.variance * np.exp(-r / problem.length_scale)

    k_xc = kernel(xy, xy[cells])
    gram = kernel(xy[cells], xy[cells]) + problem.noise_std ** 2 * np.eye(len(cells))
    mean = k_xc @ np.linalg.solve(gram, values)
    var = problem.variance - np.einsum("nc,nc->n", k_xc, np.linalg.solve(gram, k_xc.T).T)
    return mean, np.sqrt(var)


@functools.cache
def _sensor_problem():
    from pajax.tasks.sensor_placement import SensorPlacement

    return SensorPlacement(height=9, width=9, length_scale=2.0, variance=2.0)


def _sensor_belief(cells, values):
    """The 9x9 problem's belief after observing ``values`` at ``cells`` (two each)."""
    from pajax.beliefs import gp as gpb
    from pajax.tasks.sensor_placement import SensorBelief

    problem = _sensor_problem()
    gp = gpb.condition_many(gpb.init_belief(problem.prior, 4), jnp.asarray(cells), jnp.asarray(values, jnp.float32))
    return SensorBelief(gp=gp, blocked=jnp.zeros(problem.num_cells, bool), num_placed=jnp.int32(0),
                        num_obs=jnp.int32(len(cells)))


def test_sensor_class_features_group_cells_of_equal_posterior():
    """9x9 grid, prior variance 2, two observations symmetric about the middle row and column:
    the hook's features are the float64 posterior in prior-std units, and its classes are the
    classes of that posterior (so the mirror images of a cell share its class)."""
    problem = _sensor_problem()
    cells, values = np.array([4 * 9 + 2, 4 * 9 + 6]), np.array([0.7, 0.7])
    features = np.asarray(problem.action_class_features(_sensor_belief(cells, values)))
    mean, std = _posterior_float64(problem, cells, values)
    scale = np.sqrt(problem.variance)
    assert features.shape == (2 * problem.num_cells, 3)
    np.testing.assert_array_equal(features[:, 0], np.repeat([1.0, 0.0], problem.num_cells))
    np.testing.assert_allclose(features[:, 1], np.tile(mean / scale, 2), atol=2e-6)
    np.testing.assert_allclose(features[:, 2], np.tile(std / scale, 2), atol=3e-5)  # float32 at std 0.035
    expected = np.stack([np.repeat([1.0, 0.0], problem.num_cells), np.tile(mean / scale, 2),
                         np.tile(std / scale, 2)], axis=1)
    got = diagnostics.action_classes(features)
    want = diagnostics.action_classes(expected)
    same_got, same_want = got[:, None] == got[None, :], want[:, None] == want[None, :]
    np.testing.assert_array_equal(same_got, same_want)  # the same partition
    rows, cols = np.divmod(np.arange(81), 9)
    for mirror in ((8 - rows) * 9 + cols, rows * 9 + 8 - cols):  # about the middle row, column
        np.testing.assert_array_equal(got[:81], got[mirror])
        np.testing.assert_array_equal(got[81:], got[81 + mirror])
    assert 2 * 15 <= len(set(got.tolist())) < 2 * 81  # ties merged, not everything


def test_belief_classes_come_from_the_problems_hook():
    """[B] beliefs: one class array per belief from the sensor task's features; Tiger has no
    hook, so no classes."""
    problem = _sensor_problem()
    beliefs = [_sensor_belief(np.array([38, 42]), np.array([0.7, 0.7])),
               _sensor_belief(np.array([0, 80]), np.array([0.5, -0.3]))]
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *beliefs)
    classes = diagnostics.belief_classes(problem, batch, 1e-3)
    partitions = []
    for got, belief in zip(classes, beliefs):
        want = diagnostics.action_classes(problem.action_class_features(belief), 1e-3)
        partitions.append(got[:, None] == got[None, :])
        np.testing.assert_array_equal(partitions[-1], want[:, None] == want[None, :])
    assert len(classes) == 2 and not np.array_equal(*partitions)
    assert diagnostics.belief_classes(Tiger(), _belief_after_listens(1, 2), 1e-3) is None
