"""Stochastic SelectActions: Plackett–Luce draws of E(h) and their exact log-probabilities.

References are float64 NumPy: the probability of every ordered draw by enumeration, the
empirical frequencies of Gumbel-top-k draws against it (chi-square), the tau -> 0 limit,
and gradients against central finite differences of the float64 log-probability.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from pajax import scoring
from pajax.problems import Tiger
from pajax.scoring import ScoreTerms
from pajax.search import GumbelSelection, LinearScore, PAParams, PAPOMCPOWConfig, plan
from pajax.search.prioritized import selection_totals

LOGITS = np.asarray([0.3, -1.2, 1.5, 0.0, 0.8])
VALID = np.asarray([True, True, True, False, True])  # action 3 is never drawn


def _np_log_prob(logits, valid, picks) -> float:
    """float64 Plackett–Luce: sum_j [l(a_j) - log sum_{remaining} exp l]."""
    left = valid.copy()
    total = 0.0
    for a in picks:
        total += logits[a] - np.log(np.sum(np.exp(logits[left])))
        left[a] = False
    return total


def _draws(valid, k):
    return list(itertools.permutations(np.flatnonzero(valid).tolist(), k))


def _jax_log_prob(logits, valid, picks, k):
    actions = np.full(k, -1, np.int32)
    actions[: len(picks)] = picks
    ok = np.arange(k) < len(picks)
    return scoring.plackett_luce_log_prob(jnp.asarray(logits, jnp.float32), jnp.asarray(valid), actions, ok)


@pytest.mark.parametrize("k", [2, 3])
def test_log_prob_matches_enumeration(k):
    total = 0.0
    for picks in _draws(VALID, k):
        exact = _np_log_prob(LOGITS, VALID, picks)
        got = float(_jax_log_prob(LOGITS, VALID, picks, k))
        np.testing.assert_allclose(got, exact, rtol=1e-5, atol=1e-6)
        total += np.exp(exact)
    np.testing.assert_allclose(total, 1.0, rtol=1e-12)  # the enumeration is a distribution


def test_log_prob_counts_only_the_usable_prefix():
    """Picks past the valid actions (ok False) add nothing: 4 valid actions, K = 6."""
    order = [2, 4, 0, 1]
    got = _jax_log_prob(LOGITS, VALID, order, 6)
    np.testing.assert_allclose(float(got), _np_log_prob(LOGITS, VALID, order), rtol=1e-5)


@pytest.mark.parametrize("k", [2, 3])
def test_gumbel_top_k_frequencies_match_the_exact_probabilities(k):
    draws = 20_000
    keys = jax.random.split(jax.random.key(k), draws)
    picks = jax.vmap(lambda key: scoring.gumbel_top_k(key, LOGITS, jnp.asarray(VALID), k))(keys)
    picks = np.asarray(picks)
    assert not np.any(picks == 3) and np.all(picks >= 0)
    outcomes = _draws(VALID, k)
    index = {o: i for i, o in enumerate(outcomes)}
    counts = np.bincount([index[tuple(row)] for row in picks.tolist()], minlength=len(outcomes))
    expected = draws * np.exp([_np_log_prob(LOGITS, VALID, o) for o in outcomes])
    assert expected.min() > 5  # the chi-square approximation holds
    p_value = stats.chisquare(counts, expected).pvalue
    assert p_value > 1e-4, p_value  # a false alarm rate of 1e-4 (k = 3 at this key: p = 5e-4)
    # The test can fail: the same counts against the probabilities of other logits.
    other = draws * np.exp([_np_log_prob(LOGITS[::-1], VALID, o) for o in outcomes])
    assert stats.chisquare(counts, other * draws / other.sum()).pvalue < 1e-6


def test_draws_past_the_valid_actions_are_no_action():
    picks = scoring.gumbel_top_k(jax.random.key(0), LOGITS, jnp.asarray(VALID), 5)
    assert sorted(np.asarray(picks)[:4].tolist()) == [0, 1, 2, 4]
    assert int(picks[4]) == scoring.NO_ACTION


def test_small_temperature_is_the_deterministic_top_k():
    rng = np.random.default_rng(0)
    reward, info = rng.normal(size=40), rng.normal(size=40)  # distinct scores
    valid = rng.random(40) > 0.2
    terms = ScoreTerms(jnp.asarray(reward, jnp.float32), jnp.asarray(info, jnp.float32), jnp.asarray(valid))
    lam = jnp.asarray([0.7], jnp.float32)
    order = np.asarray(scoring.priority_order(terms, lam[0]))[:6]
    rule = GumbelSelection(k=6)
    for salt in range(5):
        for tau in (1e-4, 1e-6):
            actions, ok, _ = rule.select(terms, lam, (), salt, temperature=tau)
            np.testing.assert_array_equal(np.asarray(actions), order)
            assert bool(np.all(ok))
        hot, _, _ = rule.select(terms, lam, (), salt, temperature=10.0)  # a hot draw differs
        assert not np.array_equal(np.asarray(hot), order)


# ---------------------------------------------------------------------- gradients
FEATURES = np.random.default_rng(1).normal(size=(3, 6))  # [F, A]
FEATURE_VALID = np.asarray([True, True, False, True, True, True])
PICKS = [4, 0, 5]


def _np_theta_log_prob(weights, lam, tau):
    """float64: LinearScore heads, PL over (w_r phi + lam w_i phi) / tau."""
    reward, info = weights @ FEATURES
    return _np_log_prob((reward + lam * info) / tau, FEATURE_VALID, PICKS)


def _jax_theta_log_prob(weights, lam, tau):
    rule = GumbelSelection(k=3)
    reward, info = jnp.asarray(weights) @ jnp.asarray(FEATURES, jnp.float32)
    terms = ScoreTerms(reward, info, jnp.asarray(FEATURE_VALID))
    return rule.log_prob(terms, jnp.reshape(lam, (1,)), jnp.asarray(PICKS), jnp.ones(3, bool), temperature=tau)


def _central(fn, x, eps=1e-6):
    x = np.asarray(x, np.float64)
    grad = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        up, down = x.copy(), x.copy()
        up[i] += eps
        down[i] -= eps
        grad[i] = (fn(up) - fn(down)) / (2 * eps)
    return grad


def test_log_prob_gradients_match_finite_differences():
    weights = np.asarray([[0.5, -0.3, 0.2], [0.1, 0.4, -0.6]])
    lam, tau = 0.8, 0.7
    g_w, g_lam, g_tau = jax.grad(_jax_theta_log_prob, argnums=(0, 1, 2))(
        jnp.asarray(weights, jnp.float32), jnp.float32(lam), jnp.float32(tau))
    np.testing.assert_allclose(g_w, _central(lambda w: _np_theta_log_prob(w, lam, tau), weights), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(g_lam, _central(lambda x: _np_theta_log_prob(weights, x, tau), lam), rtol=1e-4)
    np.testing.assert_allclose(g_tau, _central(lambda x: _np_theta_log_prob(weights, lam, x), tau), rtol=1e-4)


# ---------------------------------------------------------------------- inside the search
def _tiger_config(**kwargs):
    return PAPOMCPOWConfig(tree_queries=40, lambdas=(1.0,), max_depth=4, **kwargs)


def test_search_records_each_scored_node_and_the_root_record_is_exact():
    """Per scored node: the draw, its log-probability and grad log p w.r.t. the params;
    at the root (node belief = the belief) both are recomputed from scratch here."""
    problem = Tiger(num_extra_actions=6)
    config = _tiger_config(selection=GumbelSelection(k=4, temperature=0.5), score=LinearScore())
    keys = jax.random.split(jax.random.key(3), 2)
    beliefs = jnp.asarray([[0.5, 0.5], [0.8, 0.2]], jnp.float32)
    _, stats = plan(problem, config, keys, beliefs)

    def root_log_prob(weights, lam, tau, belief, picks):
        terms = scoring.normalize_terms(problem.score_terms(belief, belief))
        reward, info = weights @ jnp.stack([terms.reward, terms.info])
        return GumbelSelection(k=4).log_prob(ScoreTerms(reward, info, terms.valid), lam, picks, picks >= 0,
                                             temperature=tau)

    # one compiled call for both episodes (op by op, every operation compiles on its own)
    root_value_and_grad = jax.jit(jax.value_and_grad(root_log_prob, argnums=(0, 1, 2)))
    for b in range(2):
        sel = stats[b].planner.selection
        assert sel["nodes"][0] == 0 and len(sel["nodes"]) == stats[b].planner.scored_nodes
        assert sel["actions"].shape == (len(sel["nodes"]), 4)
        picks = sel["actions"][0]
        theta = (jnp.eye(2, dtype=jnp.float32), jnp.ones(1, jnp.float32), jnp.float32(0.5))
        value, (g_w, g_lam, g_tau) = root_value_and_grad(*theta, beliefs[b], jnp.asarray(picks))
        np.testing.assert_allclose(sel["log_prob"][0], value, rtol=1e-5)
        np.testing.assert_allclose(sel["grad"].score_weights[0], g_w, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(sel["grad"].lambdas[0], g_lam, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(sel["grad"].temperature[0], g_tau, rtol=1e-4, atol=1e-6)
        assert np.all(sel["log_prob"] <= 0)
    # An episode's score-function term: the sums over its steps' records.
    log_prob, grad = selection_totals([stats[0], None, stats[0]])
    np.testing.assert_allclose(log_prob, 2 * np.sum(stats[0].planner.selection["log_prob"], dtype=np.float64))
    np.testing.assert_allclose(grad.score_weights, 2 * np.sum(stats[0].planner.selection["grad"].score_weights, axis=0),
                               rtol=1e-6)
    assert grad.task is None and selection_totals([None]) == (0.0, None)


def test_recorded_draw_pads_with_minus_one_past_the_valid_actions():
    """Tiger has 3 actions, the draw k = 4 slots: each record holds a permutation of the
    3 actions, then -1 (no pick)."""
    config = _tiger_config(selection=GumbelSelection(k=4, grad=False))
    _, stats = plan(Tiger(), config, jax.random.split(jax.random.key(4), 1), jnp.full((1, 2), 0.5, jnp.float32))
    actions = stats[0].planner.selection["actions"]
    assert len(actions) == stats[0].planner.scored_nodes > 0
    np.testing.assert_array_equal(np.sort(actions[:, :3], axis=1), np.tile([0, 1, 2], (len(actions), 1)))
    np.testing.assert_array_equal(actions[:, 3], -1)


def test_stochastic_search_depends_only_on_the_key():
    problem = Tiger(num_extra_actions=6)
    config = _tiger_config(selection=GumbelSelection(k=3, grad=False))
    keys = jax.random.split(jax.random.key(5), 3)
    beliefs = jnp.full((3, 2), 0.5, jnp.float32)
    a1, s1 = plan(problem, config, keys, beliefs)
    a2, s2 = plan(problem, config, keys[1:], beliefs[1:])  # another batch
    np.testing.assert_array_equal(a1[1:], a2)
    for x, y in zip(s1[1:], s2):
        assert x.deterministic() == y.deterministic()
        np.testing.assert_array_equal(x.planner.selection["actions"], y.planner.selection["actions"])
        assert x.planner.selection["grad"] is None
    assert s1[0].planner.selection["actions"].tolist() != s1[1].planner.selection["actions"].tolist()  # keys differ


@pytest.mark.parametrize("params, message", [
    (PAParams(temperature=np.float32(0.0)), "params.temperature must be > 0"),
    (PAParams(temperature=np.ones(2)), "params.temperature must have shape ()"),
])
def test_bad_temperature_is_named(params, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        plan(Tiger(), _tiger_config(selection=GumbelSelection(k=2)), jax.random.split(jax.random.key(0), 1),
             jnp.full((1, 2), 0.5, jnp.float32), params=params)


def test_temperature_needs_a_stochastic_rule_and_gumbel_one_lambda():
    with pytest.raises(ValueError, match="params.temperature is only for a stochastic selection rule, not Subset"):
        PAPOMCPOWConfig(lambdas=(0.0, 1.0)).check_params(PAParams(temperature=1.0))
    with pytest.raises(ValueError, match="lambdas needs exactly one value for the Gumbel"):
        PAPOMCPOWConfig(lambdas=(0.0, 1.0), selection=GumbelSelection())
    with pytest.raises(ValueError, match="temperature must be a finite number > 0"):
        GumbelSelection(temperature=0.0)
