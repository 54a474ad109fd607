"""Benchmark: GP rank-one update and score-all-actions + SelectActions (subset method).

(a) ``pajax.beliefs.gp.condition`` at N = 625, 2,500, 10,000 cells after n = 10 and 60
    observations, jitted with the belief donated (its buffers are updated in place; each
    repeat gets a fresh copy, made outside the timed region); (b) the sensor task's
    scoring of all 2N actions (place: reward mu - 1,
    observe: reward 0; info var - sigma_o; normalised) plus ``select_subset`` with
    Lambda = 0, 0.1, ..., 1.9, and the naive direct formulation (an [L, A] score matrix and
    an argmax loop with removal) for comparison. Each for one belief and per belief under
    vmap over B = 32; the same with ``select_subset_ranked`` (the plain loop, ties by a
    random rank: what PA-POMCPOW runs with ``tie_break="random"``), one belief;
    (c) ``select_priority`` with k = 16 (one lambda); (d) floors, the least work each
    figure needs: the update's one pass over the factors (``proj @ factors``, [C] x [C, N],
    which reads every factor), and one score pass over the 2N actions with the max and the
    lowest id at the max (one round of SelectActions; without pruning it makes |Lambda|
    such rounds), and one call of a jitted
    scalar ``x + 1`` (the cost of any device call here). Times are medians
    of jitted calls after warm-up (microseconds). The synthetic beliefs are GP posteriors
    after 10-60 random observations under the sensor task's prior
    (``make_problem(side).prior``), with its noise and Lambda (most cells near the prior
    variance: many exact ties).

Usage: ``python -m experiments.bench_scoring [--quick]``. Prints a markdown table and, as
the last line, one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from pajax import scoring
from pajax.beliefs import gp as gpb
from pajax.experiment.sensor_config import make_planner, make_problem

__all__ = ["main", "naive_subset", "score_and_select"]

# The sensor experiments' settings (pajax/experiment/sensor_config.py).
LAMBDAS = np.asarray(make_planner("pa_pomcpow", 1).lambdas, np.float32)
NOISE_STD = float(make_problem().noise_std)
BATCH = 32


def score_and_select(mean, var, lambdas, select=scoring.select_subset):
    """Sensor-task terms of all 2N actions, normalised, then the subset selection."""
    num_cells = mean.shape[0]
    cells = jnp.concatenate([jnp.arange(num_cells), jnp.arange(num_cells)])
    is_place = jnp.arange(2 * num_cells) < num_cells
    reward = scoring.expected_reward_gp(
        mean, cells, jnp.where(is_place, -1.0, 0.0), is_place.astype(mean.dtype)
    )
    info = scoring.info_gain_gp(var[cells], NOISE_STD)
    terms = scoring.normalize_terms(scoring.ScoreTerms(reward, info, jnp.ones_like(is_place)))
    return select(terms, lambdas)


def naive_subset(terms, lambdas):
    """The direct formulation: [L, A] score matrix, argmax, remove, repeat."""
    scores = jnp.where(terms.valid[None], terms.reward[None] + lambdas[:, None] * terms.info[None],
                       -jnp.inf)
    removed = jnp.zeros(terms.reward.shape, bool)
    picks = []
    for j in range(lambdas.shape[0]):
        pick = jnp.argmax(jnp.where(removed, -jnp.inf, scores[j]))
        picks.append(pick)
        removed = removed.at[pick].set(True)
    return jnp.stack(picks)


def _median_us(fn, *args, repeats):
    return _median_fresh_us(fn, lambda: args, repeats=repeats)


def _median_fresh_us(fn, make_args, repeats):
    """Median time of ``fn(*make_args())``; ``make_args`` runs outside the timed region."""
    jax.block_until_ready(fn(*make_args()))
    times = []
    for _ in range(repeats):
        args = jax.block_until_ready(make_args())
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e6)


def _copy(tree):
    return jax.tree.map(jnp.copy, tree)


def _belief(key, side, num_obs):
    """GP posterior after ``num_obs`` noisy observations of a field drawn from the prior."""
    prior = make_problem(side).prior
    field_key, cell_key, noise_key = jax.random.split(key, 3)
    field = gpb.sample_field(field_key, prior).reshape(-1)
    cells = jax.random.choice(cell_key, side * side, (num_obs,), replace=False)
    values = field[cells] + NOISE_STD * jax.random.normal(noise_key, (num_obs,))
    belief = gpb.init_belief(prior, capacity=num_obs + 1)
    return gpb.condition_many(belief, cells, values)


def _stack(trees):
    return jax.tree.map(lambda *x: jnp.stack(x), *trees)


def bench_floors(side, num_obs, repeats):
    """(update floor, one-pass floor) in us: one pass over the [C, N] factors; one score
    pass over the 2N actions reduced as one SelectActions round reduces it (the max, then
    the lowest id at the max: on XLA's CPU backend ``jnp.argmax`` costs 2-4x more)."""
    belief = _belief(jax.random.key(side * 1000 + num_obs), side, num_obs)
    proj = belief.factors[:, side * side // 2 + 1]
    matvec = jax.jit(lambda p, f: p @ f)
    update_floor = _median_us(matvec, proj, belief.factors, repeats=repeats)
    reward = jnp.concatenate([belief.mean - 1.0, jnp.zeros_like(belief.mean)])
    info = jnp.concatenate([belief.var, belief.var])
    ids = jnp.arange(reward.shape[0], dtype=jnp.int32)

    def one_round(r, i, lam):
        row = r + lam * i
        return jnp.min(jnp.where(row == jnp.max(row), ids, ids.shape[0]))

    one_pass = jax.jit(one_round)
    pass_floor = _median_us(one_pass, reward, info, jnp.float32(0.5), repeats=repeats)
    return update_floor, pass_floor


def bench_update(side, num_obs, repeats):
    keys = jax.random.split(jax.random.key(side * 1000 + num_obs), BATCH)
    beliefs = [_belief(k, side, num_obs) for k in keys[:4]]
    beliefs = beliefs + beliefs[:1] * (BATCH - 4)  # same shapes; values do not matter
    cell, value = jnp.int32(side * side // 2 + 1), jnp.float32(0.3)
    one_fn = jax.jit(gpb.condition, donate_argnums=0)
    one = _median_fresh_us(one_fn, lambda: (_copy(beliefs[0]), cell, value), repeats=repeats)
    batched = jax.jit(jax.vmap(gpb.condition, in_axes=(0, None, None)), donate_argnums=0)
    stacked = _stack(beliefs)
    per = _median_fresh_us(batched, lambda: (_copy(stacked), cell, value),
                           repeats=max(repeats // 4, 5)) / BATCH
    return one, per


def bench_scoring(side, repeats):
    keys = jax.random.split(jax.random.key(side), 4)
    beliefs = [_belief(k, side, 60) for k in keys]
    means = jnp.stack([b.mean for b in beliefs] * (BATCH // 4))
    variances = jnp.stack([b.var for b in beliefs] * (BATCH // 4))
    lambdas = jnp.asarray(LAMBDAS)
    fast = jax.jit(score_and_select)
    naive = jax.jit(lambda m, v, lam: score_and_select(m, v, lam, select=naive_subset))
    exact = np.stack([np.asarray(naive(m, v, lambdas)) for m, v in zip(means[:4], variances[:4])])
    assert np.array_equal(exact, np.stack([fast(m, v, lambdas) for m, v in zip(means[:4],
                                                                               variances[:4])]))
    one = float(np.median([_median_us(fast, means[k], variances[k], lambdas, repeats=repeats)
                           for k in range(4)]))
    one_naive = _median_us(naive, means[0], variances[0], lambdas, repeats=max(repeats // 4, 5))
    batched = jax.jit(jax.vmap(score_and_select, in_axes=(0, 0, None)))
    per = _median_us(batched, means, variances, lambdas, repeats=max(repeats // 8, 5)) / BATCH
    priority = jax.jit(lambda m, v: score_and_select(
        m, v, None, select=lambda t, _: scoring.select_priority(t, 0.5, 16)))
    one_priority = _median_us(priority, means[0], variances[0], repeats=repeats)
    ranks = jnp.asarray(np.random.default_rng(side).permutation(2 * side * side), jnp.int32)
    ranked = jax.jit(lambda m, v, lam: score_and_select(
        m, v, lam, select=lambda t, lam: scoring.select_subset_ranked(t, lam, ranks)))
    one_ranked = _median_us(ranked, means[0], variances[0], lambdas, repeats=repeats)
    return one, per, one_naive, one_priority, one_ranked


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N = 625 only, few repeats")
    args = parser.parse_args(argv)
    sides = [25] if args.quick else [25, 50, 100]
    repeats = 10 if args.quick else 200
    result = {"update_us": {}, "update_vmap32_per_belief_us": {}, "score_select_us": {},
              "score_select_vmap32_per_belief_us": {}, "naive_score_select_us": {},
              "naive_over_fast_ratio": {}, "score_priority16_us": {},
              "score_select_ranked_us": {}, "floor_update_pass_us": {}, "floor_one_score_pass_us": {}}
    rows = []
    for side in sides:
        n_cells = side * side
        for num_obs in (60,) if args.quick else (10, 60):
            one, per = bench_update(side, num_obs, repeats)
            result["update_us"][f"N{n_cells}_n{num_obs}"] = round(one, 1)
            result["update_vmap32_per_belief_us"][f"N{n_cells}_n{num_obs}"] = round(per, 1)
            rows.append(f"| condition | {n_cells} | n={num_obs} | {one:.1f} | {per:.1f} | |")
        update_floor, pass_floor = bench_floors(side, 60, repeats)
        result["floor_update_pass_us"][f"N{n_cells}_n60"] = round(update_floor, 1)
        result["floor_one_score_pass_us"][f"N{n_cells}"] = round(pass_floor, 1)
        rows.append(f"| floor: one pass over the factors (n=60) | {n_cells} | | {update_floor:.1f} | | |")
        rows.append(f"| floor: one selection round (A={2 * n_cells}) | {n_cells} | | {pass_floor:.1f} | | |")
        one, per, naive, priority, ranked = bench_scoring(side, repeats)
        result["score_priority16_us"][f"N{n_cells}"] = round(priority, 1)
        result["score_select_ranked_us"][f"N{n_cells}"] = round(ranked, 1)
        result["score_select_us"][f"N{n_cells}"] = round(one, 1)
        result["score_select_vmap32_per_belief_us"][f"N{n_cells}"] = round(per, 1)
        result["naive_score_select_us"][f"N{n_cells}"] = round(naive, 1)
        result["naive_over_fast_ratio"][f"N{n_cells}"] = round(naive / one, 2)
        rows.append(f"| score+select (A={2 * n_cells}, L=20) | {n_cells} | | {one:.1f} | "
                    f"{per:.1f} | {naive:.1f} |")
        rows.append(f"| score+select_subset_ranked (L=20) | {n_cells} | | {ranked:.1f} | | |")
        rows.append(f"| score+select_priority (k=16) | {n_cells} | | {priority:.1f} | | |")
    tiny = jax.jit(lambda x: x + 1)
    result["floor_dispatch_us"] = round(_median_us(tiny, jnp.float32(1.0), repeats=max(repeats, 100)), 1)
    rows.append(f"| floor: one jitted call of x + 1 | | | {result['floor_dispatch_us']:.1f} | | |")
    result["device"] = jax.devices()[0].device_kind
    result["load_avg_1min"] = round(os.getloadavg()[0], 2)  # includes this run
    print("| what | N | | one belief (us) | per belief, vmap 32 (us) | naive (us) |")
    print("|---|---|---|---|---|---|")
    print("\n".join(rows))
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
