"""Per-episode run-time params: ``PerEpisode(params)`` gives each episode of one lockstep
batch its own params (a leading ``[B]`` axis), and episode b searches exactly as a run with
its row shared.

Each episode's search does not depend on its batch, and the per-episode scoring calls
slice their row on the device inside the same ``lax.map`` (not a vmap) as the shared ones,
so the comparisons are bit for bit: actions, rewards and every tree statistic but the
wall times and the batch's scoring-call count (shared by the batch's episodes).
"""

from __future__ import annotations

import dataclasses
import re

import jax
import numpy as np
import pytest

from pajax.episodes import run_episodes
from pajax.learn import TrainConfig, Trainer, evolution_strategies
from pajax.learn.loop import es_batch
from pajax.problems import ScoredBandit, Tiger
from pajax.search import (
    GumbelSelection,
    LinearScore,
    PAParams,
    PAPOMCPOWConfig,
    PerEpisode,
    POMCPConfig,
    PrioritySelection,
    plan,
)

# One lambda, E(h) refilled an action at a time: the params set the order of the widening.
TIGER_CONFIG = PAPOMCPOWConfig(tree_queries=40, lambdas=(1.0,), selection=PrioritySelection(chunk=1), max_depth=4)
TIGER_PARAMS = [  # three Lambdas and term weights that order Tiger's actions differently
    PAParams(lambdas=np.asarray([1.0]), reward_weight=np.float32(1.0), info_weight=np.float32(1.0)),
    PAParams(lambdas=np.asarray([0.0]), reward_weight=np.float32(-1.0), info_weight=np.float32(1.0)),
    PAParams(lambdas=np.asarray([0.0]), reward_weight=np.float32(0.0), info_weight=np.float32(1.0)),  # all tie
]
BANDIT = ScoredBandit(steps=2)
WEIGHTS = [[[-0.5, 0.0], [0.0, 0.0]], [[2.0, -1.0], [0.0, 0.0]], [[-1.0, 3.0], [0.0, 0.0]]]
BATCH_FIELDS = ("time_s", "scoring_time_s", "scoring_calls", "tree")  # of the batch, not the episode


def _bandit_config():
    score = LinearScore(("f0", "f1"), weights=((0.0, 0.0), (0.0, 0.0)))
    return PAPOMCPOWConfig(tree_queries=2, max_depth=1, lambdas=(1.0,), normalize=False,
                           selection=GumbelSelection(k=2, temperature=0.5, grad=True), score=score)


def _stacked(rows) -> PerEpisode:
    return PerEpisode(jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *rows))


def _stats_dict(stats, skip=BATCH_FIELDS) -> dict:
    """The stats' fields and its planner entry's (``planner.NAME``), less ``skip``."""
    out = {f.name: getattr(stats, f.name) for f in dataclasses.fields(stats) if f.name not in skip + ("planner",)}
    if stats.planner is not None:
        own = stats.planner._asdict()
        out.update({f"planner.{k}": v for k, v in own.items() if k not in skip})
    return out


def _assert_same_tree(a, b) -> None:
    """Two pytrees (dicts, NamedTuples, arrays, None) equal leaf by leaf, bit for bit."""
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _assert_same_episode(got, want, skip=BATCH_FIELDS) -> None:
    assert (got.actions, got.rewards, got.steps) == (want.actions, want.rewards, want.steps)
    assert got.total_reward == want.total_reward and got.discounted_return == want.discounted_return
    for s, t in zip(got.stats, want.stats, strict=True):
        _assert_same_tree(_stats_dict(s, skip), _stats_dict(t, skip))


def _per_episode_against_alone(problem, config, seeds, rows, max_steps):
    """The batch with ``PerEpisode(rows)`` against each episode alone with its row."""
    batch = run_episodes(problem, config, seeds, max_steps, params=_stacked(rows))
    alone = [run_episodes(problem, config, seeds[b:b + 1], max_steps, params=rows[b])[0] for b in range(len(seeds))]
    for got, want in zip(batch, alone, strict=True):
        _assert_same_episode(got, want)
    return alone


def test_tiger_each_episode_searches_with_its_own_lambdas():
    """The same seed three times: the episodes differ only through their params."""
    alone = _per_episode_against_alone(Tiger(), TIGER_CONFIG, np.asarray([5, 5, 5]), TIGER_PARAMS, 3)
    roots = {(tuple(r.stats[0].root_actions.tolist()), tuple(r.stats[0].root_q.tolist())) for r in alone}
    assert len(roots) == 3  # the check has power: a row-0-for-all bug would fail it


def test_bandit_score_weights_and_recorded_gradients_per_episode():
    """A learnable score's weights per episode; the Gumbel draws' log p and its gradient
    (``PAStats.selection``) are each episode's own."""
    rows = [PAParams(score_weights=np.asarray(w, np.float32)) for w in WEIGHTS]
    alone = _per_episode_against_alone(BANDIT, _bandit_config(), np.asarray([20_000, 20_000, 20_000]), rows,
                                       BANDIT.steps)
    log_probs = {float(r.stats[0].planner.selection["log_prob"][0]) for r in alone}
    assert len(log_probs) == 3


def test_per_episode_equal_to_the_shared_value_is_the_shared_run():
    seeds = np.asarray([1, 2, 3])
    params = TIGER_PARAMS[1]
    shared = run_episodes(Tiger(), TIGER_CONFIG, seeds, 3, params=params)
    per = run_episodes(Tiger(), TIGER_CONFIG, seeds, 3, params=_stacked([params] * 3))
    for got, want in zip(per, shared, strict=True):
        _assert_same_episode(got, want, skip=("time_s", "scoring_time_s", "tree"))  # the same batch: calls too


@pytest.mark.parametrize("workers", [1, 2])
def test_plan_with_per_episode_params_matches_plan_alone(workers):
    """Also tree-parallel: the W workers of tree b read row b."""
    config = dataclasses.replace(TIGER_CONFIG, tree_parallel=workers)
    keys = jax.random.split(jax.random.key(3), 3)
    beliefs = np.asarray([[0.5, 0.5], [0.8, 0.2], [0.3, 0.7]], np.float32)
    actions, stats = plan(Tiger(), config, keys, beliefs, params=_stacked(TIGER_PARAMS))
    for b in range(3):
        one, alone = plan(Tiger(), config, keys[b:b + 1], beliefs[b:b + 1], params=TIGER_PARAMS[b])
        assert actions[b] == one[0]
        _assert_same_tree(_stats_dict(stats[b]), _stats_dict(alone[0]))


@pytest.mark.parametrize("params, message", [
    (PerEpisode(PAParams(lambdas=np.zeros((2, 2)))),
     "params.lambdas (per episode) must have a leading axis of size B = 3, got shape (2, 2)"),
    (PerEpisode(PAParams(lambdas=np.zeros((3, 1)), info_weight=np.ones(4))),
     "params.info_weight (per episode) must have a leading axis of size B = 3, got shape (4,)"),
    (PerEpisode(PAParams(lambdas=np.zeros((3, 1)), task={"weights": 1.0})),
     "params.task['weights'] (per episode) must have a leading axis of size B = 3, got shape ()"),
    (PerEpisode(PAParams(lambdas=np.asarray([[1.0], [np.nan], [1.0]]))),
     "params.lambdas must be finite, got [nan] (per-episode params, episode 1)"),
    (PerEpisode(PAParams(lambdas=np.asarray([[1.0], [1.0], [-1.0]]))),
     "params.lambdas must be >= 0, got [-1.] (per-episode params, episode 2)"),
    (PerEpisode(PAParams(lambdas=np.zeros((3, 3)))),
     "params.lambdas must have shape (1,), got (3,) (per-episode params, episode 0)"),
    (PerEpisode(PAParams()), "params PerEpisode needs array leaves with a leading [B] axis, got PAParams("),
    (PerEpisode({"lambdas": np.zeros((3, 1))}), "params must be a PAParams, got dict (per-episode params, episode 0)"),
])
def test_bad_per_episode_params_name_the_field(params, message):
    for run in (lambda: plan(Tiger(), TIGER_CONFIG, jax.random.split(jax.random.key(0), 3),
                             np.full((3, 2), 0.5, np.float32), params=params),
                lambda: run_episodes(Tiger(), TIGER_CONFIG, [0, 1, 2], 2, params=params)):
        with pytest.raises(ValueError, match=f"^{re.escape(message)}"):
            run()


def test_a_planner_without_params_refuses_per_episode_params():
    with pytest.raises(ValueError, match=re.escape("params must be None: POMCPConfig takes no run-time")):
        run_episodes(Tiger(), POMCPConfig(tree_queries=4), [0, 1], 1, params=PerEpisode(np.zeros((2, 1))))


# ---------------------------------------------------------------------- no recompiles
def test_per_episode_values_change_without_recompiling():
    traces = []

    def score_terms(self, ctx, node_belief):  # a Python side effect: runs only while tracing
        traces.append(1)
        return Tiger.score_terms(self, ctx, node_belief)

    counted = dataclasses.make_dataclass("CountedTiger", [], bases=(Tiger,), frozen=True,
                                         namespace={"score_terms": score_terms})
    problem, seeds = counted(), [0, 1, 2]
    run_episodes(problem, TIGER_CONFIG, seeds, 2, params=_stacked(TIGER_PARAMS))
    traced = len(traces)
    assert traced >= 1
    for rows in (TIGER_PARAMS[::-1], [TIGER_PARAMS[2]] * 3, TIGER_PARAMS[1:] + TIGER_PARAMS[:1]):
        run_episodes(problem, TIGER_CONFIG, seeds, 2, params=_stacked(rows))
    assert len(traces) == traced
    # The counter can fail: Lambda compiled into the config does retrace.
    run_episodes(problem, dataclasses.replace(TIGER_CONFIG, lambdas=(0.5,)), seeds, 2,
                 params=_stacked(TIGER_PARAMS))
    assert len(traces) > traced


# ---------------------------------------------------------------------- ES in one lockstep batch
def test_es_batch_layout():
    thetas, seeds = es_batch(np.asarray([1.0, 2.0]), np.asarray([[0.5, 0.0], [0.0, 0.25]]), np.asarray([7, 8, 9, 10]))
    np.testing.assert_array_equal(seeds, [7, 8, 7, 8, 9, 10, 9, 10])
    np.testing.assert_array_equal(thetas, [[1.5, 2.0]] * 2 + [[0.5, 2.0]] * 2 + [[1.0, 2.25]] * 2 + [[1.0, 1.75]] * 2)
    assert thetas.dtype == np.float32


def test_es_one_batch_equals_one_batch_per_side():
    """The single per-episode batch gives the estimate that one batch per side gave."""
    config = TrainConfig(estimator="es", pairs=3, pair_batch=2, sigma=0.5)
    trainer = Trainer(BANDIT, dataclasses.replace(_bandit_config(), selection=GumbelSelection(k=2, temperature=0.5)),
                      config, max_steps=BANDIT.steps)
    theta = np.asarray([-0.5, 0.0])
    calls = []

    def counted(*args, **kwargs):
        calls.append(1)
        return run_episodes(*args, **kwargs)

    trainer.run = counted
    est = trainer.estimate(theta.astype(np.float32), 4)
    assert len(calls) == 1
    noise, sides = config.noise(4, 2), {1: [], -1: []}
    for j, chunk in enumerate(np.split(config.seeds(4), config.pairs)):
        for sign, out in sides.items():
            params = trainer.space.params((theta + sign * config.sigma * noise[j]).astype(np.float32))
            out.append([r.total_reward for r in run_episodes(BANDIT, trainer.planner, chunk, BANDIT.steps,
                                                             params=params)])
    want = evolution_strategies(np.asarray(sides[1]), np.asarray(sides[-1]), noise, config.sigma)
    assert est.episodes == want.episodes == 12
    np.testing.assert_array_equal(est.grad, want.grad)
    np.testing.assert_array_equal(est.se, want.se)
    assert (est.mean_return, est.se_return) == (want.mean_return, want.se_return)
    assert np.any(est.grad != 0)  # the returns did differ between the sides


# ---------------------------------------------------------------------- a small sensor grid
@pytest.mark.slow  # an 8x8 sensor task compiles
def test_sensor_grid_score_weights_per_episode():
    """8x8 sensor placement, a learnable score: the batch with three weight sets against
    three runs of the same batch with each set shared (the same compiled shapes)."""
    from pajax.experiment.learn_config import CONFIGS
    from pajax.experiment.registry import build

    smoke = CONFIGS["smoke"]
    entry, problem, planner = build(smoke["task"], {**smoke["planner"], "record_grad": False}, smoke["budget"])
    base = np.asarray(planner.score.weights, np.float32)
    rows = [PAParams(score_weights=base), PAParams(score_weights=base[::-1].copy()),
            PAParams(score_weights=base * np.float32(-2.0))]
    seeds, max_steps = np.asarray([90_000, 90_001, 90_002]), entry.max_steps(problem)
    batch = run_episodes(problem, planner, seeds, max_steps, params=_stacked(rows))
    for b, params in enumerate(rows):
        shared = run_episodes(problem, planner, seeds, max_steps, params=params)
        _assert_same_episode(batch[b], shared[b], skip=BATCH_FIELDS)
    assert len({tuple(r.actions) for r in batch}) > 1
