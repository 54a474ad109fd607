"""Action scores and SelectActions against independent NumPy references."""

import dataclasses
import json
import re

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pajax import scoring as sc
from pajax.scoring import NO_ACTION, ScoreTerms

LAMBDAS = np.arange(20, dtype=np.float32) * 0.1
_SELECT = jax.jit(sc.select_subset, static_argnames=("pool_size",))
_SELECT_BATCHED = jax.jit(jax.vmap(sc.select_subset, in_axes=(0, None)))
# One compiled call per shape (eagerly, every operation compiles a program of its own).
_EXACT = jax.jit(sc.select_subset_exact)
_NORMALIZE = jax.jit(sc.normalize_terms)


# ------------------------------------------------------------------ references
def ref_subset(reward, info, valid, lambdas):
    """Algorithm 2 (subset method), float32 NumPy, ties -> lowest index."""
    reward, info = np.asarray(reward, np.float32), np.asarray(info, np.float32)
    available, picks = np.asarray(valid, bool).copy(), []
    for lam in np.asarray(lambdas, np.float32):
        if not available.any():
            picks.append(NO_ACTION)
            continue
        pick = int(np.argmax(np.where(available, reward + lam * info, -np.inf)))
        picks.append(pick)
        available[pick] = False
    return np.array(picks)


def ref_priority(reward, info, valid, lam):
    scores = np.asarray(reward, np.float32) + np.float32(lam) * np.asarray(info, np.float32)
    order = [a for a in np.argsort(-scores, kind="stable") if valid[a]]
    return np.array(order + [NO_ACTION] * (len(scores) - len(order)))


def ref_entropy(p):
    p = p[p > 0]
    return -np.sum(p * np.log(p))


def terms_of(reward, info, valid=None):
    valid = np.ones(len(reward), bool) if valid is None else valid
    return ScoreTerms(jnp.asarray(reward, jnp.float32), jnp.asarray(info, jnp.float32),
                      jnp.asarray(valid))


def smooth_field(rng, size, scale):
    noise = rng.standard_normal((size, size))
    freq = np.fft.fftfreq(size)
    filt = np.exp(-(freq[:, None] ** 2 + freq[None, :] ** 2) * scale**2 * 20)
    field = np.real(np.fft.ifft2(np.fft.fft2(noise) * filt))
    return ((field - field.mean()) / field.std()).ravel()


def gp_like_terms(rng, size=40, saturate=False):
    """Place/observe terms of a sensor-style task on a smooth random field."""
    mean = smooth_field(rng, size, rng.uniform(3, 10))
    var = np.exp(smooth_field(rng, size, rng.uniform(3, 10)))
    var = np.minimum(3 * var / var.max(), 1.0) if saturate else var / var.max()
    reward = np.concatenate([mean - 1.0, np.zeros_like(mean)])
    return _NORMALIZE(terms_of(reward, np.concatenate([var, var]) - 0.1))


# ------------------------------------------------------------------ terms
def test_expected_rewards_match_numpy():
    rng = np.random.default_rng(0)
    probs = rng.dirichlet(np.ones(4))
    table = rng.standard_normal((4, 6))
    np.testing.assert_allclose(sc.expected_reward_finite(jnp.asarray(probs, jnp.float32),
                                                         jnp.asarray(table, jnp.float32)),
                               probs @ table, rtol=1e-5, atol=1e-6)
    mean, a_mat, off = rng.standard_normal(3), rng.standard_normal((6, 3)), rng.standard_normal(6)
    np.testing.assert_allclose(sc.expected_reward_linear(*(jnp.asarray(x, jnp.float32)
                                                           for x in (mean, a_mat, off))),
                               a_mat @ mean + off, rtol=1e-5, atol=1e-6)
    field, cells = rng.standard_normal(5), np.array([0, 4, 4, 2])
    weight, offset = np.array([1.0, 1.0, 0.0, 2.0]), np.array([-1.0, -1.0, 0.0, 0.5])
    got = sc.expected_reward_gp(jnp.asarray(field, jnp.float32), jnp.asarray(cells),
                                jnp.asarray(offset, jnp.float32), jnp.asarray(weight, jnp.float32))
    np.testing.assert_allclose(got, weight * field[cells] + offset, rtol=1e-6)


def test_info_gain_finite_matches_enumeration():
    rng = np.random.default_rng(1)
    probs = rng.dirichlet(np.ones(5))
    obs_model = rng.dirichlet(np.ones(3) * 0.5, size=(4, 5))  # [A, S, O]
    obs_model[0] = 1.0 / 3  # uninformative action
    expected = []
    for a in range(4):
        gain = ref_entropy(probs)
        for o in range(3):
            p_o = np.sum(probs * obs_model[a, :, o])
            gain -= p_o * ref_entropy(probs * obs_model[a, :, o] / p_o)
        expected.append(gain)
    got = jax.jit(sc.info_gain_finite)(jnp.asarray(probs, jnp.float32), jnp.asarray(obs_model, jnp.float32))
    np.testing.assert_allclose(got, expected, atol=2e-5)
    assert abs(float(got[0])) < 1e-5


def test_info_gain_linear_gaussian_matches_numpy_logdets():
    rng = np.random.default_rng(2)
    root = rng.standard_normal((3, 3))
    cov = root @ root.T + 0.2 * np.eye(3)
    h = rng.standard_normal((5, 2, 3))
    noise = rng.uniform(0.1, 2.0, (5, 2))
    r = np.stack([np.diag(n) for n in noise])
    expected = []
    for a in range(5):
        post = cov - cov @ h[a].T @ np.linalg.inv(h[a] @ cov @ h[a].T + r[a]) @ h[a] @ cov
        expected.append(np.linalg.slogdet(cov)[1] - np.linalg.slogdet(post)[1])
    got = sc.info_gain_linear_gaussian(*(jnp.asarray(x, jnp.float32) for x in (cov, h, r)))
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-4)


def ref_normalize(x, valid):
    """float64 min-max scaling of the valid entries to [-1, 1]; constant -> 0, invalid -> 0.

    A float32 range below the smallest normal float32 counts as constant: XLA on CPU
    flushes subnormal results to zero.
    """
    x, valid = np.asarray(x, np.float64), np.asarray(valid, bool)
    low, high = x[valid].min(), x[valid].max()
    if not np.float32(high) - np.float32(low) >= np.finfo(np.float32).tiny:
        return np.zeros_like(x)
    return np.where(valid, 2 * (x - low) / (high - low) - 1, 0.0)


def test_info_gain_gp_and_normalisation():
    var = np.array([0.5, 1.0, 0.2, 0.7])
    np.testing.assert_allclose(sc.info_gain_gp(jnp.asarray(var), 0.1), var - 0.1, rtol=1e-6)
    valid = np.array([True, True, False, True])
    out = sc.normalize_terms(terms_of(var, np.full(4, 3.0), valid))
    kept = var[valid]
    np.testing.assert_allclose(np.asarray(out.reward)[valid],
                               2 * (kept - kept.min()) / (kept.max() - kept.min()) - 1, rtol=1e-6)
    np.testing.assert_array_equal(out.info, 0.0)  # constant term: 0, not NaN


def test_normalize_terms_scales_both_terms_like_numpy():
    reward = np.array([3.0, -1.0, 7.0, 0.0, 100.0, 5.0])
    info = np.array([0.2, 0.9, -0.4, 0.5, 50.0, 0.1])
    valid = np.array([True, True, True, True, False, True])  # the outlier is masked
    out = sc.normalize_terms(terms_of(reward, info, valid))
    # hand-computed: reward range [-1, 7], info range [-0.4, 0.9] over the valid actions
    np.testing.assert_allclose(out.reward, [0.0, -1.0, 1.0, -0.75, 0.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(out.info, [2 * 0.6 / 1.3 - 1, 1.0, -1.0, 2 * 0.9 / 1.3 - 1, 0.0, 2 * 0.5 / 1.3 - 1],
                               atol=1e-6)
    np.testing.assert_array_equal(out.valid, valid)
    rng = np.random.default_rng(21)
    for _ in range(5):
        reward, info = rng.normal(0, 3, 50), rng.uniform(-2, 5, 50)
        valid = rng.random(50) < 0.7
        out = sc.normalize_terms(terms_of(reward, info, valid))
        r32, i32 = np.float32(reward), np.float32(info)
        np.testing.assert_allclose(out.reward, ref_normalize(r32, valid), atol=2e-6)
        np.testing.assert_allclose(out.info, ref_normalize(i32, valid), atol=2e-6)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, width=32), min_size=1, max_size=30), st.integers(0, 2**31))
def test_normalized_terms_lie_in_unit_interval(values, seed):
    rng = np.random.default_rng(seed)
    valid = rng.random(len(values)) < 0.8
    valid[0] = True
    info = rng.standard_normal(len(values)).astype(np.float32)
    out = sc.normalize_terms(terms_of(values, info, valid))
    for term, raw in ((out.reward, np.float32(values)), (out.info, info)):
        term = np.asarray(term)
        assert np.all(np.isfinite(term)) and np.all(np.abs(term) <= 1.0)
        np.testing.assert_allclose(term, ref_normalize(raw, valid), atol=1e-5)


# ------------------------------------------------------------------ selection
def random_instance(rng, kind, size):
    if kind == "ties":  # few distinct values -> many exact ties
        reward, info = rng.integers(0, 3, size) / 2, rng.integers(0, 3, size) / 2
    elif kind == "equal":
        reward, info = np.ones(size), np.ones(size)
    elif kind == "frontier":  # every action on the (I, E[r]) frontier: adversarial
        info = np.sort(rng.uniform(0, 1, size))
        reward = np.sqrt(1 - info**2) + rng.normal(0, 1e-3, size)
    else:
        reward, info = rng.standard_normal(size), rng.standard_normal(size)
    valid = rng.random(size) < rng.choice([1.0, 0.5, 0.01])
    valid[rng.integers(size)] = True
    return terms_of(reward, info, valid)


@pytest.mark.parametrize("kind", ["iid", "ties", "equal", "frontier"])
@pytest.mark.parametrize("pool_size", [4, 128])
def test_select_subset_is_exact(kind, pool_size):
    rng = np.random.default_rng(["iid", "ties", "equal", "frontier"].index(kind) + pool_size)
    for trial in range(10):
        size = int(rng.choice([5, 3000]))  # few shapes: few compilations
        terms = random_instance(rng, kind, size)
        lambdas = jnp.asarray(np.sort(rng.uniform(0, 2, 3)), jnp.float32)
        if trial % 2:
            lambdas = jnp.asarray(LAMBDAS)
        got = np.asarray(_SELECT(terms, lambdas, pool_size=pool_size))
        np.testing.assert_array_equal(got, ref_subset(*terms, lambdas), err_msg=f"{kind} {trial}")


def test_select_subset_is_exact_on_gp_like_terms():
    rng = np.random.default_rng(5)
    for trial in range(12):
        terms = gp_like_terms(rng, size=int(rng.choice([30, 60])), saturate=trial % 3 == 0)
        got = np.asarray(_SELECT(terms, jnp.asarray(LAMBDAS)))
        np.testing.assert_array_equal(got, ref_subset(*terms, LAMBDAS))
        np.testing.assert_array_equal(got, _EXACT(terms, jnp.asarray(LAMBDAS)))


@settings(max_examples=25, deadline=None)
# the sizes, Lambda counts and pool of test_select_subset_is_exact[*-4]: its compiled calls;
# more weights than actions (5 x 20) and fewer (3,000 x 3), a pool smaller than Lambda (4 < 20)
@given(st.sampled_from([5, 3000]), st.sampled_from([3, 20]), st.integers(0, 2**31))
def test_selected_actions_are_distinct_and_valid(size, num_lambdas, seed):
    rng = np.random.default_rng(seed)
    terms = random_instance(rng, "ties" if seed % 2 else "iid", size)
    lambdas = jnp.asarray(rng.uniform(0, 2, num_lambdas), jnp.float32)
    picks = np.asarray(_SELECT(terms, lambdas, pool_size=4))
    chosen = picks[picks != NO_ACTION]
    assert len(set(chosen.tolist())) == len(chosen) == min(num_lambdas, int(terms.valid.sum()))
    assert np.all(np.asarray(terms.valid)[chosen])
    assert np.all(picks[len(chosen):] == NO_ACTION)


def test_select_subset_batched_matches_looped_and_compiles_once():
    rng = np.random.default_rng(8)
    batch = [gp_like_terms(rng, size=30, saturate=b == 1) for b in range(6)]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *batch)
    chex.clear_trace_counter()
    select = jax.jit(chex.assert_max_traces(sc.select_subset, n=1))
    looped = np.stack([select(t, jnp.asarray(LAMBDAS)) for t in batch])
    # the batched call of the tie-heavy test below (6 x 1800 actions): one compiled program
    batched = _SELECT_BATCHED(stacked, jnp.asarray(LAMBDAS))
    np.testing.assert_array_equal(batched, looped)
    np.testing.assert_array_equal(looped, np.stack([ref_subset(*t, LAMBDAS) for t in batch]))


def test_select_subset_exact_with_thousands_of_identical_pairs():
    rng = np.random.default_rng(12)
    for trial in range(4):
        size = 6000
        reward, info = rng.standard_normal(size) * 0.1, rng.standard_normal(size) * 0.1
        tied = rng.random(size) < 0.5  # thousands of copies of the best pair
        reward[tied], info[tied] = 0.3, 0.3
        if trial % 2:  # and a constant reward half, like the sensor task's observe actions
            reward[size // 2:] = 0.3
        terms = terms_of(reward, info, rng.random(size) < 0.9)
        got = np.asarray(_SELECT(terms, jnp.asarray(LAMBDAS), pool_size=768))
        np.testing.assert_array_equal(got, ref_subset(*terms, LAMBDAS), err_msg=str(trial))


def test_selection_scores_round_like_numpy():
    """Near-ties at the last bit: XLA may fuse r + lam * i into an FMA; we must not."""
    rng = np.random.default_rng(13)
    info = rng.uniform(-1, 1, 4000).astype(np.float32)
    lambdas = np.float32([0.7, 0.7, 0.3, 0.7, 1.1])
    reward = (-np.float32(0.7) * info).astype(np.float32)  # score at 0.7 is 0 up to rounding
    terms = terms_of(reward, info)
    expected = ref_subset(*terms, lambdas)
    np.testing.assert_array_equal(_EXACT(terms, lambdas), expected)
    np.testing.assert_array_equal(_SELECT(terms, jnp.asarray(lambdas), pool_size=256), expected)


@pytest.mark.parametrize("rounds, max_rounds", [(1, 1), pytest.param(1, 4, marks=pytest.mark.slow),
                                                pytest.param(2, 4, marks=pytest.mark.slow)])
def test_select_subset_exact_on_every_path(rounds, max_rounds):
    """One round and no retries forces the full-loop fallback; retries the while_loop."""
    rng = np.random.default_rng(14 + rounds + max_rounds)
    select = jax.jit(sc.select_subset, static_argnames=("pool_size", "rounds", "max_rounds"))
    for trial in range(6):
        kind = ["iid", "ties", "frontier"][trial % 3]
        terms = random_instance(rng, kind, 3000) if trial < 3 else gp_like_terms(rng, size=40)
        got = select(terms, jnp.asarray(LAMBDAS), pool_size=64, rounds=rounds,
                     max_rounds=max_rounds)
        np.testing.assert_array_equal(got, ref_subset(*terms, LAMBDAS), err_msg=f"{kind}")


def ref_subset_ranked(reward, info, valid, lambdas, ranks):
    """Algorithm 2, float32 NumPy, ties -> lowest rank; returns the picks' ranks."""
    order = np.argsort(ranks)  # position i holds the action of rank i
    picks = ref_subset(*(np.asarray(x)[order] for x in (reward, info, valid)), lambdas)
    return np.where(picks >= 0, np.asarray(ranks)[order][np.maximum(picks, 0)], picks)


@pytest.mark.parametrize("kind", ["ties", "equal", "iid"])
def test_select_subset_ranked_breaks_ties_by_rank(kind):
    rng = np.random.default_rng(["ties", "equal", "iid"].index(kind) + 40)
    select = jax.jit(sc.select_subset_ranked)
    for trial in range(6):
        terms = random_instance(rng, kind, int(rng.choice([7, 3000])))
        ranks = rng.permutation(terms.reward.shape[0]).astype(np.int32)
        got = np.asarray(select(terms, jnp.asarray(LAMBDAS), jnp.asarray(ranks)))
        np.testing.assert_array_equal(got, ref_subset_ranked(*terms, LAMBDAS, ranks))
    identity = np.arange(terms.reward.shape[0], dtype=np.int32)  # ranks = ids: the plain loop
    np.testing.assert_array_equal(select(terms, jnp.asarray(LAMBDAS), jnp.asarray(identity)),
                                  ref_subset(*terms, LAMBDAS))


def test_select_subset_ranked_rejects_mismatched_ranks():
    terms = terms_of([0.0, 1.0, 2.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="ranks"):
        sc.select_subset_ranked(terms, jnp.asarray(LAMBDAS), jnp.arange(2))


def test_select_subset_with_more_than_32_lambdas_is_exact():
    """|Lambda| > 32 runs the greedy loop as a scan (the authors' 0:0.01:1 has 101 values)."""
    rng = np.random.default_rng(18)
    lambdas = jnp.asarray(np.round(np.arange(0, 1.01, 0.01), 2), jnp.float32)  # 101 values
    exact, pruned = _EXACT, _SELECT
    for kind, size in (("ties", 300), ("iid", 3000)):
        terms = random_instance(rng, kind, size)
        expected = ref_subset(*terms, lambdas)
        np.testing.assert_array_equal(exact(terms, lambdas), expected)
        np.testing.assert_array_equal(pruned(terms, lambdas, pool_size=256), expected)


def test_select_subset_unsorted_lambdas_are_exact():
    rng = np.random.default_rng(15)
    lambdas = jnp.asarray(rng.permutation(LAMBDAS))
    for trial in range(4):  # the size of test_select_subset_is_exact_on_gp_like_terms: its compiled call
        terms = gp_like_terms(rng, size=30, saturate=trial % 2 == 0)
        np.testing.assert_array_equal(_SELECT(terms, lambdas), ref_subset(*terms, lambdas))


def test_select_subset_vmapped_matches_looped_on_tie_heavy_terms():
    rng = np.random.default_rng(16)
    batch = [gp_like_terms(rng, size=30, saturate=b % 2 == 0) for b in range(6)]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *batch)
    batched = _SELECT_BATCHED(stacked, jnp.asarray(LAMBDAS))
    looped = np.stack([ref_subset(*t, LAMBDAS) for t in batch])
    np.testing.assert_array_equal(batched, looped)


def test_select_priority_by_blocks_equals_full_order():
    rng = np.random.default_rng(17)
    terms = random_instance(rng, "ties", 3000)  # A > 4 k W: the block path
    ref = ref_priority(*terms, 0.7)
    step = jax.jit(sc.select_priority, static_argnames="k")
    taken, chunks = np.zeros(3000, bool), []
    for _ in range(6):
        chunk = np.asarray(step(terms, 0.7, k=8, exclude=jnp.asarray(taken)))
        chunks.append(chunk)
        taken[chunk[chunk != NO_ACTION]] = True
    np.testing.assert_array_equal(np.concatenate(chunks), ref[:48])


def test_select_priority_lazily_equals_full_order():
    rng = np.random.default_rng(9)
    terms = random_instance(rng, "ties", 300)
    ref = ref_priority(*terms, 0.7)
    np.testing.assert_array_equal(sc.priority_order(terms, 0.7), ref)
    taken = np.zeros(300, bool)
    chunks = []
    step = jax.jit(sc.select_priority, static_argnames="k")
    for _ in range(40):  # ask for the next 8 until exhausted
        chunk = np.asarray(step(terms, 0.7, k=8, exclude=jnp.asarray(taken)))
        chunks.append(chunk)
        taken[chunk[chunk != NO_ACTION]] = True
    lazily = np.concatenate(chunks)[:300]
    np.testing.assert_array_equal(lazily, ref)


# ------------------------------------------------------------------ gradients
def test_score_gradients_match_finite_differences():
    with jax.enable_x64(True):
        rng = np.random.default_rng(10)
        reward, info = jnp.asarray(rng.standard_normal(7)), jnp.asarray(rng.standard_normal(7))
        valid = jnp.asarray(rng.random(7) < 0.8).at[0].set(True)

        @jax.jit  # one compiled call (eagerly, every operation compiles its own)
        def best_score(lam, reward, info):
            return jnp.max(sc.action_scores(ScoreTerms(reward, info, valid), lam))

        grads = jax.grad(best_score, argnums=(0, 1, 2))(0.6, reward, info)
        eps = 1e-6
        fd_lam = (best_score(0.6 + eps, reward, info) - best_score(0.6 - eps, reward, info)) / (2 * eps)
        np.testing.assert_allclose(grads[0], fd_lam, rtol=1e-6)
        for k in range(7):
            bump = jnp.zeros(7).at[k].set(eps)
            fd_r = (best_score(0.6, reward + bump, info) - best_score(0.6, reward - bump, info)) / (2 * eps)
            np.testing.assert_allclose(grads[1][k], fd_r, atol=1e-6)


def test_soft_select_limits_and_gradients():
    with jax.enable_x64(True):
        rng = np.random.default_rng(11)
        terms = ScoreTerms(jnp.asarray(rng.standard_normal(12)), jnp.asarray(rng.standard_normal(12)),
                           jnp.asarray(rng.random(12) < 0.9).at[0].set(True))
        lambdas = jnp.asarray([0.1, 0.5, 1.0, 1.5])
        hard = ref_subset(*terms, lambdas)
        cold = np.asarray(sc.soft_select(terms, lambdas, 1e-4))
        np.testing.assert_allclose(cold.sum(1), 1.0, rtol=1e-9)
        np.testing.assert_array_equal(cold.argmax(1), hard)
        assert np.all(cold[:, ~np.asarray(terms.valid)] == 0)

        @jax.jit
        def objective(lambdas, reward):
            rows = sc.soft_select(ScoreTerms(reward, terms.info, terms.valid), lambdas, 0.3)
            return jnp.sum(rows @ terms.info)

        g_lam, g_rew = jax.grad(objective, argnums=(0, 1))(lambdas, terms.reward)
        eps = 1e-6
        for k in range(4):
            bump = jnp.zeros(4).at[k].set(eps)
            fd = (objective(lambdas + bump, terms.reward) - objective(lambdas - bump, terms.reward)) / (2 * eps)
            np.testing.assert_allclose(g_lam[k], fd, rtol=1e-5, atol=1e-8)
        bump = jnp.zeros(12).at[3].set(eps)
        fd = (objective(lambdas, terms.reward + bump) - objective(lambdas, terms.reward - bump)) / (2 * eps)
        np.testing.assert_allclose(g_rew[3], fd, rtol=1e-5, atol=1e-8)


def test_gp_form_gradient_wrt_length_scale():
    gp_mod = pytest.importorskip("pajax.beliefs.gp")
    kernels = pytest.importorskip("pajax.kernels")
    cells = jnp.asarray([3, 17, 30], jnp.int32)
    values = jnp.asarray([0.8, -0.4, 1.1], jnp.float32)
    prior = gp_mod.grid_gp("exponential", height=6, width=6, length_scale=2.0, noise_std=0.1)
    place = jnp.arange(36, dtype=jnp.int32)

    def soft_best_reward(length_scale):
        table = kernels.offset_table(kernels.get_kernel("exponential"),
                                     kernels.KernelParams(jnp.float32(1.0), length_scale), 6, 6)
        gp = dataclasses.replace(prior, table=table)
        mean, var = gp_mod.posterior_mean_var(gp, cells, values, jnp.ones(3, bool))
        terms = ScoreTerms(sc.expected_reward_gp(mean, place, jnp.full(36, -1.0)),
                           sc.info_gain_gp(var[place], 0.1), jnp.ones(36, bool))
        rows = sc.soft_select(terms, jnp.asarray([0.0, 1.0]), 0.5)
        return jnp.sum(rows @ terms.reward)

    # compiled (op by op every operation, and each of its derivatives, compiles on its own)
    grad = jax.jit(jax.grad(soft_best_reward))(jnp.float32(2.0))
    value = jax.jit(soft_best_reward)
    eps = 1e-2
    fd = (value(jnp.float32(2.0 + eps)) - value(jnp.float32(2.0 - eps))) / (2 * eps)
    assert np.isfinite(grad) and abs(float(grad)) > 1e-4
    np.testing.assert_allclose(grad, fd, rtol=2e-2, atol=1e-4)


# ------------------------------------------------------------------ bad input
def test_bad_input_raises_naming_the_argument():
    terms = terms_of(np.arange(4.0), np.ones(4))
    with pytest.raises(ValueError, match="same shape"):
        sc.select_subset(ScoreTerms(terms.reward, jnp.ones(3), terms.valid), LAMBDAS)
    with pytest.raises(ValueError, match="terms.reward"):
        sc.select_subset(terms_of([0.0, np.nan, 1.0], np.ones(3)), LAMBDAS)
    with pytest.raises(ValueError, match="lambdas"):
        sc.select_subset(terms, jnp.zeros(0))
    with pytest.raises(ValueError, match="lambdas"):
        sc.select_subset(terms, jnp.asarray([0.5, -0.1]))
    with pytest.raises(ValueError, match="masked"):
        sc.select_subset(terms_of(np.arange(4.0), np.ones(4), np.zeros(4, bool)), LAMBDAS)
    with pytest.raises(ValueError, match="masked"):
        sc.select_priority(terms, 0.5, 2, exclude=jnp.ones(4, bool))
    with pytest.raises(ValueError, match="lam"):
        sc.action_scores(terms, -1.0)
    with pytest.raises(ValueError, match="k must"):
        sc.select_priority(terms, 0.5, 0)
    with pytest.raises(ValueError, match="temperature"):
        sc.soft_select(terms, LAMBDAS, 0.0)
    with pytest.raises(ValueError, match="probs"):
        sc.info_gain_finite(jnp.asarray([0.5, 0.6]), jnp.ones((2, 2, 2)) / 2)
    with pytest.raises(ValueError, match="obs_cov"):
        sc.info_gain_linear_gaussian(jnp.eye(2), jnp.ones((3, 1, 2)), jnp.ones((3, 2, 2)))
    with pytest.raises(ValueError, match="action_cells"):
        sc.expected_reward_gp(jnp.zeros(4), jnp.asarray([0, 4]), jnp.zeros(2))


@pytest.mark.parametrize("call, message", [
    (lambda: sc.action_scores(ScoreTerms(jnp.zeros(0), jnp.zeros(0), jnp.zeros(0, bool)), 1.0),
     "terms.reward must be a non-empty [A] vector, got (0,)"),
    (lambda: sc.action_scores(ScoreTerms(jnp.zeros(3), jnp.zeros(3), jnp.zeros(3)), 1.0),
     "terms.valid must be boolean, got float32"),
    (lambda: sc.action_scores(ScoreTerms(jnp.zeros(3), jnp.zeros(2), jnp.zeros(3, bool)), 1.0),
     "terms.reward, terms.info and terms.valid must have the same shape [A], got (3,), (2,), (3,)"),
    (lambda: sc.action_scores(terms_of(np.zeros(3), np.zeros(3)), jnp.ones(2)), "lam must be a scalar, got shape (2,)"),
    (lambda: sc.expected_reward_finite(jnp.ones((2, 2)), jnp.ones((2, 3))),
     "probs must be [S] and reward_table [S, A]"),
    (lambda: sc.expected_reward_finite(jnp.ones(2) / 2, jnp.ones((3, 3))), "reward_table has 3 states, probs 2"),
    (lambda: sc.expected_reward_linear(jnp.ones((2, 1)), jnp.ones((3, 2)), jnp.ones(3)),
     "mean must be [D], a_matrix [A, D] and offset [A]"),
    (lambda: sc.expected_reward_linear(jnp.ones(2), jnp.ones((3, 4)), jnp.ones(3)), "a_matrix is (3, 4), mean (2,)"),
    (lambda: sc.expected_reward_linear(jnp.ones(2), jnp.ones((3, 2)), jnp.ones(4)), "offset is (4,), a_matrix (3, 2)"),
    (lambda: sc.expected_reward_gp(jnp.ones((2, 2)), jnp.zeros(2, jnp.int32), jnp.zeros(2)),
     "mean must be [N] and action_cells [A]"),
    (lambda: sc.expected_reward_gp(jnp.ones(4), jnp.zeros(2, jnp.int32), jnp.zeros(3)),
     "action_offset is (3,), expected [A]"),
    (lambda: sc.expected_reward_gp(jnp.ones(4), jnp.zeros(2, jnp.int32), jnp.zeros(2), jnp.ones(5)),
     "action_weight is (5,), expected [A]"),
    (lambda: sc.info_gain_finite(jnp.ones((2, 2)), jnp.ones((2, 2, 2))), "probs must be [S] and obs_model [A, S, O]"),
    (lambda: sc.info_gain_finite(jnp.ones(2) / 2, jnp.ones((2, 3, 2)) / 2), "obs_model is (2, 3, 2), probs (2,)"),
    (lambda: sc.info_gain_linear_gaussian(jnp.eye(2), jnp.ones((3, 2)), jnp.ones((3, 1, 1))),
     "cov must be [D, D], obs_matrix [A, M, D] and obs_cov [A, M, M]"),
    (lambda: sc.info_gain_linear_gaussian(jnp.eye(3), jnp.ones((3, 1, 2)), jnp.ones((3, 1, 1))),
     "cov is (3, 3), obs_matrix (3, 1, 2)"),
    (lambda: sc.info_gain_gp(jnp.ones((2, 2)), 0.1), "var_at_action must be [A], got (2, 2)"),
    (lambda: sc.info_gain_gp(jnp.ones(3), jnp.ones(2)), "noise_std must be [] or [A], got (2,)"),
    (lambda: sc.select_priority(terms_of(np.zeros(3), np.zeros(3)), 0.5, 1, exclude=jnp.zeros(2, bool)),
     "exclude must be [A] like terms.valid, got (2,)"),
    (lambda: sc.soft_select(terms_of(np.zeros(3), np.zeros(3)), LAMBDAS, jnp.ones(2)),
     "temperature must be a scalar, got shape (2,)"),
])
def test_shape_errors_name_the_argument(call, message):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):  # the whole message
        call()


@pytest.mark.parametrize("call, message", [
    (lambda: sc.priority_order(terms_of(np.zeros(3), np.zeros(3)), -1.0),
     "lam must be non-negative (the paper's Lambda is non-negative)"),
    (lambda: sc.expected_reward_linear(jnp.ones(2), jnp.ones(3), jnp.ones(3)),
     "mean must be [D], a_matrix [A, D] and offset [A]"),
    (lambda: sc.expected_reward_linear(jnp.ones(2), jnp.ones((3, 2)), jnp.ones((3, 1))),
     "mean must be [D], a_matrix [A, D] and offset [A]"),
    (lambda: sc.expected_reward_linear(jnp.asarray([1.0, np.nan]), jnp.ones((3, 2)), jnp.ones(3)),
     "mean contains NaN or inf"),
    (lambda: sc.expected_reward_gp(jnp.zeros(4), jnp.asarray([0, 4]), jnp.zeros(2)),
     "action_cells must lie in [0, 4)"),
])
def test_value_errors_name_the_argument(call, message):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        call()


def test_finite_terms_accept_zero_probabilities():
    """A certain belief and a noiseless sensor hold zeros, which are valid probabilities:
    a perfect sensor gains the whole entropy, a certain belief gains nothing."""
    probs = jnp.asarray([0.25, 0.75], jnp.float32)
    perfect = jnp.asarray([np.eye(2), np.full((2, 2), 0.5)], jnp.float32)  # [A, S, O]
    got = sc.info_gain_finite(probs, perfect)
    np.testing.assert_allclose(got, [ref_entropy(np.asarray(probs)), 0.0], atol=1e-6)
    certain = jnp.asarray([1.0, 0.0], jnp.float32)
    np.testing.assert_allclose(sc.info_gain_finite(certain, perfect), [0.0, 0.0], atol=1e-6)
    table = jnp.asarray([[1.0, -2.0], [5.0, 7.0]], jnp.float32)  # [S, A]
    np.testing.assert_allclose(sc.expected_reward_finite(certain, table), [1.0, -2.0])


def test_support_layout_hand_computed():
    """5 weights, 3 supports at 0, 2, 4: each weight's neighbouring supports and its
    fractional position between them (0 at a support, 1/2 halfway)."""
    from pajax.scoring.select import _support_layout

    layout = _support_layout(5, 3)
    np.testing.assert_array_equal(layout.positions, [0, 2, 4])
    np.testing.assert_array_equal(layout.is_support, [True, False, True, False, True])
    np.testing.assert_array_equal(layout.left, [0, 0, 1, 1, 2])
    np.testing.assert_array_equal(layout.right, [0, 1, 1, 2, 2])
    np.testing.assert_array_equal(layout.frac, [0.0, 0.5, 0.0, 0.5, 0.0])


def test_block_priority_ranks_by_the_largest_margin_over_the_picks():
    """Two weights with pick scores t = (10, 0), blocks of 4 ids. Block 0 may beat pick 0
    by 1, block 1 pick 1 by 2, block 2 is cleared for both (its best margin -1 is mapped
    to -2), block 3 is empty; an unknown pick score (-inf) makes every block needed."""
    from pajax.scoring.select import _block_priority

    upper = jnp.asarray([[11.0, 3.0, 5.0, 0.0], [-5.0, 2.0, -1.0, 0.0]], jnp.float32)  # [L, nb]
    some = jnp.asarray([True, True, True, False])
    picks = jnp.asarray([0, 1], jnp.int32)
    got = _block_priority(upper, upper, some, picks, jnp.asarray([10.0, 0.0]), 4)
    np.testing.assert_array_equal(got, [1.0, 2.0, -2.0, -np.inf])
    unknown = _block_priority(upper, upper, some, picks, jnp.asarray([10.0, -np.inf]), 4)
    np.testing.assert_array_equal(unknown, [np.inf, np.inf, np.inf, -np.inf])


def test_block_bounds_hand_computed():
    """Weights (0, 1/2, 1), supports at 0 and 1, three blocks: block 0 holds the actions
    (reward, info) (1/4, 1/8) and (1/8, 3/8), block 1 holds (1/2, 0), block 2 is empty.
    At the supports both bounds are the block maxima; at 1/2 ``exact`` is the box corner
    and ``upper`` the chord plus the slack, relative to the largest finite block maximum
    (1/2) plus 1 x 3/8. The empty block is -inf in both."""
    from pajax.scoring.select import _SLACK, _block_bounds, _BlockStats, _support_layout

    stats = _BlockStats(some=jnp.asarray([True, True, False]), reward_max=jnp.asarray([0.25, 0.5, -np.inf]),
                        info_max=jnp.asarray([0.375, 0.0, 0.0]),
                        hull=jnp.asarray([[0.25, 0.5, -np.inf], [0.5, 0.5, -np.inf]]))  # [S, nb]
    upper, exact = _block_bounds(stats, jnp.asarray([0.0, 0.5, 1.0]), _support_layout(3, 2))
    slack = _SLACK * (0.5 + 0.375)
    np.testing.assert_allclose(exact, [[0.25, 0.5, -np.inf], [0.4375, 0.5, -np.inf], [0.5, 0.5, -np.inf]])
    np.testing.assert_allclose(upper, [[0.25, 0.5, -np.inf], [0.375 + slack, 0.5, -np.inf], [0.5, 0.5, -np.inf]],
                               rtol=0, atol=1e-7)


def test_outside_may_win_only_for_an_uncleared_block_outside_the_pool():
    """One weight, pick 1 (block 0) with score t = 10, blocks of 4 ids: block 1 is cleared by
    its bound (9 < 10), block 2 by an exact tie that starts after the pick, unless its exact
    maximum is 11. Only an uncleared block outside the pool may win; the pick's own block
    (never cleared) is pooled."""
    from pajax.scoring.select import _outside_may_win

    picks, best = jnp.asarray([1], jnp.int32), jnp.asarray([10.0])
    upper = jnp.asarray([[11.0, 9.0, 12.0]])  # [L, nb]
    tied, beats = jnp.asarray([[10.0, 9.0, 10.0]]), jnp.asarray([[10.0, 9.0, 11.0]])
    pool_0, pool_02 = jnp.asarray([True, False, False]), jnp.asarray([True, False, True])
    assert not bool(_outside_may_win(upper, tied, picks, best, pool_0, 4))
    assert bool(_outside_may_win(upper, beats, picks, best, pool_0, 4))
    assert not bool(_outside_may_win(upper, beats, picks, best, pool_02, 4))


def test_masked_everything_inside_jit_returns_sentinel():
    terms = terms_of(np.arange(300.0), np.ones(300), np.zeros(300, bool))
    np.testing.assert_array_equal(jax.jit(sc.select_subset)(terms, LAMBDAS), NO_ACTION)
    np.testing.assert_array_equal(jax.jit(sc.select_priority, static_argnums=2)(terms, 0.5, 3),
                                  NO_ACTION)


@pytest.mark.slow  # end-to-end script run; CI runs it with -m slow
def test_benchmark_quick_prints_json_last():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "experiments.bench_scoring", "--quick"],
                         capture_output=True, text=True, check=True, timeout=600)
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    assert figures["score_select_us"]["N625"] > 0 and figures["update_us"]["N625_n60"] > 0
    assert figures["floor_update_pass_us"]["N625_n60"] > 0 and figures["floor_one_score_pass_us"]["N625"] > 0
    assert figures["floor_dispatch_us"] > 0
