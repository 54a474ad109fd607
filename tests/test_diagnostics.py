"""experiments.diagnostics: Spearman against SciPy, entropy against NumPy, and the
agreement of repeated searches on problems whose answer is known."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats as scipy_stats

from experiments import diagnostics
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
