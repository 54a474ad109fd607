"""The parametric score family: the paper's score is one member; LinearScore learns weights
over per-action features, carried in the run-time params (traced: no recompiles)."""

from __future__ import annotations

import dataclasses
import re

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shared import reset_batch

from pajax.beliefs import gp as gpb
from pajax.grids import distance_to
from pajax.problems import Tiger
from pajax.scoring import ScoreFeatures, ScoreTerms
from pajax.search import (
    GumbelSelection,
    LinearScore,
    PAParams,
    PaperScore,
    PAPOMCPOWConfig,
    PrioritySelection,
    SubsetSelection,
    TieBreak,
    plan,
)
from pajax.tasks.sensor_placement import SensorPlacement
from pajax.tasks.wildfire import Wildfire

NUM_EXTRA = 60


def _keys(batch=1, seed=0):
    return jax.random.split(jax.random.key(seed), batch)


def _tiger_beliefs(batch=1):
    return jnp.full((batch, 2), 0.5, jnp.float32)


# ---------------------------------------------------------------------- the paper's member
@pytest.mark.parametrize("selection", [SubsetSelection(), SubsetSelection(tie_break=TieBreak.INDEX)])
def test_linear_score_with_identity_weights_plans_as_the_paper_score(selection):
    """LinearScore(("reward", "info"), identity) gives the paper's terms exactly: the
    same searches, bit for bit (the sensor task, PA-POMCPOW planner, budget and batch of
    tests/test_determinism.py, whose episodes compile the same search)."""
    from test_determinism import BUDGET, TASKS

    from pajax.experiment.registry import build

    _, problem, planner = build(TASKS["sensor"], {"name": "pa_pomcpow"}, BUDGET)
    keys = _keys(2, seed=4)
    _, beliefs = reset_batch(problem, keys)
    paper = dataclasses.replace(planner, selection=selection)
    assert isinstance(paper.score, PaperScore)
    linear = dataclasses.replace(paper, score=LinearScore())
    a_paper, s_paper = plan(problem, paper, keys, beliefs)
    a_linear, s_linear = plan(problem, linear, keys, beliefs)
    np.testing.assert_array_equal(a_paper, a_linear)
    assert [s.deterministic() for s in s_paper] == [s.deterministic() for s in s_linear]
    assert s_paper[0].planner.selection is None  # deterministic rules record nothing


def test_identity_weights_and_bad_families():
    assert LinearScore(("info", "mean", "reward")).weights == ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
    cases = [
        (lambda: LinearScore(("mean",)), "score.features needs 'reward' and 'info'"),
        (lambda: LinearScore(("reward", "reward")), "score.features has repeats"),
        (lambda: LinearScore(("reward", "info"), weights=((1.0,), (0.0,))), "score.weights must have shape (2, 2)"),
        (lambda: LinearScore(("reward", "info"), weights=((1.0, np.nan), (0.0, 1.0))), "score.weights must be finite"),
        (lambda: PAPOMCPOWConfig(score="paper"), "score must be a score family"),
    ]
    for build, message in cases:
        with pytest.raises(ValueError, match=re.escape(message)):
            build()


def test_unknown_feature_is_named_before_any_scoring():
    config = PAPOMCPOWConfig(tree_queries=5, lambdas=(0.0, 1.0), score=LinearScore(("reward", "info", "mean")))
    with pytest.raises(ValueError, match=re.escape("score.features ['mean'] not among Tiger's score features")):
        plan(Tiger(), config, _keys(), _tiger_beliefs())


# ---------------------------------------------------------------------- weights as run-time data
def _feature_values(num_actions, weights):
    """Feature f0 = weights[a % 4], f1 = 3 - f0: which action is first depends on the
    score weights (exactly representable values)."""
    f0 = weights[jnp.arange(num_actions) % 4]
    return {"f0": f0, "f1": 3.0 - f0}


@dataclasses.dataclass(frozen=True)
class _FeatureTiger(Tiger):
    """Tiger with useless actions and two features from an array-valued field."""

    num_extra_actions: int = NUM_EXTRA
    weights: jax.Array = dataclasses.field(default_factory=lambda: jnp.asarray([0.0, 1.0, 2.0, 3.0]))
    features_fn: object = _feature_values

    @property
    def score_feature_names(self):
        return ("f0", "f1")

    def score_features(self, ctx, node_belief):
        return ScoreFeatures(self.features_fn(self.num_actions, self.weights), jnp.ones((self.num_actions,), bool))


def _first_root_action(problem, config, params):
    _, stats = plan(problem, config, _keys(), _tiger_beliefs(), params=params, keep_tree=True)
    tree = stats[0].tree
    return tree.action[tree.children[0][0]]


def test_score_weights_and_temperature_change_without_recompiling():
    """Score weights that each make another action first, and a stochastic rule's
    temperature and weights; a retrace raises (chex)."""
    counted = chex.assert_max_traces(n=2)(lambda num_actions, weights: _feature_values(num_actions, weights))
    problem = _FeatureTiger(features_fn=counted)
    score = LinearScore(("f0", "f1"), weights=((1.0, 0.0), (0.0, 0.0)))
    config = PAPOMCPOWConfig(tree_queries=30, lambdas=(0.0,), selection=PrioritySelection(chunk=4), max_depth=3,
                             score=score)
    # normalised: f0 -> w scaled to [-1, 1], f1 -> its negation; w = weights[a % 4].
    cases = [((1.0, 0.0), 3), ((0.0, 1.0), 0), ((-1.0, 0.0), 0), ((2.0, 1.0), 3)]
    for (w0, w1), expected in cases:
        params = PAParams(score_weights=np.asarray([[w0, w1], [0.0, 0.0]], np.float32))
        assert _first_root_action(problem, config, params) == expected, (w0, w1)

    counted_gumbel = chex.assert_max_traces(n=2)(lambda num_actions, weights: _feature_values(num_actions, weights))
    problem = _FeatureTiger(features_fn=counted_gumbel)
    config = dataclasses.replace(config, selection=GumbelSelection(k=3))
    for tau, w0 in [(1.0, 1.0), (0.01, -1.0), (5.0, 0.3)]:
        params = PAParams(score_weights=np.asarray([[w0, 0.0], [0.0, 0.0]], np.float32), temperature=np.float32(tau))
        _, stats = plan(problem, config, _keys(), _tiger_beliefs(), params=params)
        grad = stats[0].planner.selection["grad"]
        assert grad.score_weights.shape == (stats[0].planner.scored_nodes, 2, 2)
        assert np.all(np.isfinite(grad.score_weights)) and np.all(np.isfinite(grad.temperature))


@pytest.mark.parametrize("params, message", [
    (PAParams(score_weights=np.ones((2, 3))), "params.score_weights must have shape (2, 2), got (2, 3)"),
    (PAParams(score_weights=np.full((2, 2), np.inf)), "params.score_weights must be finite"),
])
def test_bad_score_weights_are_named(params, message):
    config = PAPOMCPOWConfig(tree_queries=5, lambdas=(0.0, 1.0), score=LinearScore())
    with pytest.raises(ValueError, match=re.escape(message)):
        plan(Tiger(), config, _keys(), _tiger_beliefs(), params=params)


def test_paper_score_takes_no_weights():
    with pytest.raises(ValueError, match=re.escape("params.score_weights is not used: the score PaperScore")):
        PAPOMCPOWConfig(lambdas=(0.0, 1.0)).check_params(PAParams(score_weights=np.eye(2)))


# ---------------------------------------------------------------------- the tasks' features
def _np_distance(marked):
    """float64 brute force: Euclidean distance of every cell to the nearest marked one."""
    cells = np.argwhere(marked)
    grid = np.indices(marked.shape).reshape(2, -1).T
    return np.sqrt(((grid[:, None, :] - cells[None, :, :]) ** 2).sum(-1)).min(1).reshape(marked.shape)


def test_distance_to_matches_brute_force():
    marked = np.random.default_rng(0).random((7, 9)) < 0.1
    marked[3, 4] = True
    distance, any_marked = distance_to(jnp.asarray(marked))
    np.testing.assert_allclose(distance, _np_distance(marked), rtol=1e-6)
    assert bool(any_marked) and not bool(distance_to(jnp.zeros((3, 3), bool))[1])


def test_sensor_features():
    problem = SensorPlacement(height=9, width=8, length_scale=2.0, delta=1)
    _, belief = problem.reset(jax.random.key(1))
    node = problem.update_node_belief(belief, problem.root_node_belief(belief), jnp.int32(20), jnp.int32(5))
    node = problem.update_node_belief(belief, node, jnp.int32(problem.num_cells + 50), jnp.int32(-3))
    out = jax.jit(problem.score_features)(belief, node)
    assert set(out.values) == set(problem.score_feature_names)
    terms = jax.jit(problem.score_terms)(belief, node)
    np.testing.assert_array_equal(out.values["reward"], terms.reward)
    np.testing.assert_array_equal(out.values["info"], terms.info)
    np.testing.assert_array_equal(out.valid, terms.valid)
    mean, var = gpb.condition_path(belief.gp, node.cells, problem._path_values(node), node.mask)
    n = problem.num_cells
    for name, half in [("mean", mean), ("std", np.sqrt(var))]:
        np.testing.assert_allclose(out.values[name], np.concatenate([half, half]), rtol=1e-6)
    np.testing.assert_array_equal(out.values["place"], np.r_[np.ones(n), np.zeros(n)])
    # One sensor placed at cell 20 (row 2, column 4), delta 1: blocked rows 1-3, columns 3-5.
    blocked = np.zeros((9, 8), bool)
    blocked[1:4, 3:6] = True
    expected = _np_distance(blocked).reshape(-1)
    np.testing.assert_allclose(out.values["sensor_distance"], np.r_[expected, expected], rtol=1e-6)
    assert not np.any(np.asarray(out.valid)[:n][blocked.reshape(-1)])


def test_wildfire_features_rebuild_the_shaped_reward():
    problem = Wildfire()
    _, belief = problem.reset(jax.random.key(0))
    out = jax.jit(problem.score_features)(belief, problem.root_node_belief(belief))
    terms = jax.jit(problem.score_terms)(belief, problem.root_node_belief(belief))
    assert set(out.values) == set(problem.score_feature_names)
    np.testing.assert_array_equal(out.values["reward"], terms.reward)
    np.testing.assert_array_equal(out.values["info"], terms.info)
    rebuilt = problem.theta * out.values["fire_distance"] + problem.beta * out.values["zone_distance"]
    np.testing.assert_allclose(rebuilt, terms.reward, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(out.values["noise_std"], problem.noise_std(out.values["fire_distance"]), rtol=1e-6)


def test_default_features_are_the_score_terms():
    problem = Tiger()
    belief = jnp.asarray([0.7, 0.3], jnp.float32)
    out = problem.score_features(belief, belief)
    terms = problem.score_terms(belief, belief)
    assert isinstance(terms, ScoreTerms) and tuple(out.values) == ("reward", "info")
    np.testing.assert_array_equal(out.values["info"], terms.info)


def test_linear_score_features_are_float32_whatever_their_type():
    """A problem may return integer, boolean or half-precision features (a count, a flag,
    a stored map): LinearScore scores them as float32 values, normalized or not."""
    class Mixed:
        def score_features(self, ctx, node_belief):
            values = {"count": jnp.asarray([0, 3, 1], jnp.int32), "flag": jnp.asarray([True, False, True]),
                      "half": jnp.asarray([0.5, -2.0, 1.0], jnp.float16)}
            return ScoreFeatures(values, jnp.ones(3, bool))

    for features in (("count", "flag"), ("half", "flag"), ("half",)):
        score = LinearScore(features, weights=(tuple(1.0 for _ in features), tuple(0.0 for _ in features)))
        for normalize in (False, True):
            raw = score.raw(Mixed(), None, None, None, normalize=normalize)
            assert raw.values.dtype == jnp.float32, (features, normalize)
    raw = LinearScore(("count", "flag", "half"), weights=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))).raw(
        Mixed(), None, None, None, normalize=False)
    np.testing.assert_array_equal(raw.values, [[0.0, 3.0, 1.0], [1.0, 0.0, 1.0], [0.5, -2.0, 1.0]])
