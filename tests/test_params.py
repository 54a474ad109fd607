"""Run-time parameters reach the planner as data: no recompiles, bounded cache, checks.

``plan(..., params=PAParams(...))`` passes Lambda, the score-term weights and task-field
overrides to the scoring as traced arrays; a problem's array-valued fields are data too.
"""

from __future__ import annotations

import dataclasses
import re

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pajax.problems import Tiger
from pajax.scoring import ScoreTerms
from pajax.search import PAParams, PAPOMCPOWConfig, PrioritySelection, device, plan

NUM_EXTRA = 200  # useless actions beyond Tiger's three
SIMS = 60


def _terms(num_actions, reward_row, info_row):
    return ScoreTerms(reward=reward_row, info=info_row, valid=jnp.ones((num_actions,), bool))


def _weighted_terms(num_actions, weights):
    """Action a scores ``reward = weights[a % 4]``, ``info = 3 - weights[a % 4]``: which
    action is first depends on lambda (exactly representable values, no rounding)."""
    reward = weights[jnp.arange(num_actions) % 4]
    return _terms(num_actions, reward, 3.0 - reward)


@dataclasses.dataclass(frozen=True)
class _WeightedTiger(Tiger):
    """Tiger with useless actions whose scores come from an array-valued field."""

    num_extra_actions: int = NUM_EXTRA
    weights: jax.Array = dataclasses.field(default_factory=lambda: jnp.asarray([0.0, 1.0, 2.0, 3.0]))
    terms_fn: object = _weighted_terms

    def score_terms(self, ctx, node_belief):
        return self.terms_fn(self.num_actions, self.weights)


def _belief(batch=1):
    return jnp.full((batch, 2), 0.5, jnp.float32)


def _keys(batch=1, seed=0):
    return jax.random.split(jax.random.key(seed), batch)


def _first_root_action(problem, config, params):
    _, stats = plan(problem, config, _keys(), _belief(), params=params, keep_tree=True)
    tree = stats[0].tree
    return tree.action[tree.children[0][0]]


def test_lambda_weights_and_task_fields_change_without_recompiling():
    """Values that each make another action score first; a retrace raises (chex)."""
    # Traced twice at most: the root scoring and one node-scoring shape (B = 1).
    counted = chex.assert_max_traces(n=2)(lambda num_actions, weights: _weighted_terms(num_actions, weights))
    problem = _WeightedTiger(terms_fn=counted)
    config = PAPOMCPOWConfig(tree_queries=SIMS, lambdas=(1.0,), selection=PrioritySelection(chunk=4), max_depth=4)
    up, down = jnp.asarray([0.0, 1.0, 2.0, 3.0]), jnp.asarray([3.0, 2.0, 1.0, 0.0])

    def params(lam, reward_weight=1.0, info_weight=1.0, weights=up):
        return PAParams(lambdas=np.asarray([lam]), reward_weight=np.float32(reward_weight),
                        info_weight=np.float32(info_weight), task={"weights": weights})

    # score(a) = w + lam (3 - w) with w = weights[a % 4]: lam < 1 favours w = 3, lam > 1
    # favours w = 0; the lowest id wins ties.
    cases = [
        (params(0.0), 3),
        (params(2.0), 0),
        (params(0.5, reward_weight=0.0), 0),  # info only: w = 0 is best
        (params(2.0, info_weight=0.0), 3),  # reward only: w = 3 is best
        (params(0.0, weights=down), 0),  # a task field overridden at run time
    ]
    for value, expected in cases:
        assert _first_root_action(problem, config, value) == expected, value
    # An array-valued task field is data: another array, the same compiled code.
    other = dataclasses.replace(problem, weights=jnp.asarray([0.0, 3.0, 1.0, 2.0]))
    assert _first_root_action(other, config, params(0.0, weights=other.weights)) == 1
    assert _first_root_action(other, config, params(0.0, weights=jnp.asarray([0.0, 1.0, 3.0, 2.0]))) == 2


def test_params_none_is_the_config_compiled_in():
    problem = Tiger()
    config = PAPOMCPOWConfig(tree_queries=SIMS, lambdas=(0.0, 1.0))
    assert config.default_params() == PAParams()
    a, _ = plan(problem, config, _keys(3), _belief(3))
    b, _ = plan(problem, config, _keys(3), _belief(3), params=None)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("params, message", [
    (PAParams(lambdas=np.asarray([0.0, 1.0, 2.0])), "params.lambdas must have shape (2,), got (3,)"),  # config: 2
    (PAParams(lambdas=np.asarray([0.0, -1.0])), "params.lambdas must be >= 0, got [ 0. -1.]"),
    (PAParams(lambdas=np.asarray([0, -1])), "params.lambdas must be >= 0, got [ 0. -1.]"),  # ints: as float64
    (PAParams(lambdas=np.asarray([0.0, np.nan])), "params.lambdas must be finite, got [ 0. nan]"),
    (PAParams(reward_weight=np.asarray([1.0, 2.0])), "params.reward_weight must have shape (), got (2,)"),
    (PAParams(info_weight=np.inf), "params.info_weight must be finite, got inf"),
    (PAParams(task=[1, 2]), "params.task must be a dict of field overrides, got [1, 2]"),
    ({"lambdas": [0.0, 1.0]}, "params must be a PAParams, got dict"),
])
def test_bad_params_name_the_field(params, message):
    config = PAPOMCPOWConfig(tree_queries=5, lambdas=(0.0, 1.0))
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):  # the whole message
        plan(Tiger(), config, _keys(), _belief(), params=params)


def test_checked_params_are_float32_whatever_their_input_type():
    config = PAPOMCPOWConfig(tree_queries=5, lambdas=(0.0, 1.0))
    checked = config.check_params(PAParams(lambdas=np.asarray([0, 2]), reward_weight=1, info_weight=np.float64(0.5)))
    for value, expected in [(checked.lambdas, [0.0, 2.0]), (checked.reward_weight, 1.0), (checked.info_weight, 0.5)]:
        assert value.dtype == jnp.float32  # one compiled signature for ints, floats and float64
        np.testing.assert_array_equal(value, expected)


def test_unknown_task_field_is_named():
    config = PAPOMCPOWConfig(tree_queries=5, lambdas=(1.0,), selection=PrioritySelection(chunk=2))
    with pytest.raises(ValueError, match="params.task"):
        plan(_WeightedTiger(), config, _keys(), _belief(), params=PAParams(task={"nope": jnp.zeros(2)}))


def test_compiled_calls_cache_is_bounded(monkeypatch):
    """Many distinct static configs never hold more than CACHE_SIZE compiled entries."""
    monkeypatch.setattr(device, "CACHE_SIZE", 6)
    problem = Tiger()
    seen = set()
    for i in range(3):
        config = PAPOMCPOWConfig(tree_queries=2, lambdas=(0.0, 1.0 + i), max_depth=2)
        plan(problem, config, _keys(), _belief())
        assert len(device._CACHE) <= 6
        seen |= set(device._CACHE)
    assert len(seen) > 6  # entries were evicted


def test_search_settings_share_the_compiled_scoring_calls():
    """The scoring calls are keyed by the fields they read (SCORING_FIELDS): configs that
    differ in budget, c, widening or depth add no scoring entry; other lambdas do."""
    from pajax.search.prioritized import SCORING_FIELDS, score_node, score_root, scoring_config

    def scoring_entries():
        return {key for key in device._CACHE if key[1] in (score_node, score_root)}

    problem = Tiger()
    base = PAPOMCPOWConfig(tree_queries=8, lambdas=(0.0, 1.0), max_depth=2)
    plan(problem, base, _keys(), _belief())
    before = scoring_entries()
    assert before
    for other in (dataclasses.replace(base, tree_queries=9, c=3.0, k_action=2.0, max_depth=3),
                  dataclasses.replace(base, alpha_action=0.1, init_v=1.0)):
        assert other != base and scoring_config(other) == scoring_config(base)
        plan(problem, other, _keys(), _belief())
        assert scoring_entries() == before
    plan(problem, dataclasses.replace(base, lambdas=(0.0, 2.0)), _keys(), _belief())
    assert scoring_entries() > before
    assert all(getattr(scoring_config(base), name) == getattr(base, name) for name in SCORING_FIELDS)


def _request(problem, scale, shared, ctx, x):
    return {"sum": shared * scale + jnp.sum(ctx) * x, "row": ctx[0] + 0 * x}


def test_gathered_serves_any_request_count_with_one_compiled_call():
    """``gathered`` computes the first ``count`` requests (row ``rows[j]`` of ctx, entry j of
    the args), leaves zeros after them, and one compiled call serves every count."""
    call = device.gathered(Tiger(), _request, static=(2.0,))
    ctx = np.arange(12, dtype=np.float32).reshape(4, 3)  # B = 4 episodes
    rows, xs = np.array([2, 0, 3, 3, 1], np.int64), np.array([1.0, -2.0, 0.5, 3.0, 4.0], np.float32)
    for count in (1, 3, 5, 0):
        out = device.to_host(call(np.float32(1.5), np.int32(count), rows, ctx, xs))
        expected = 1.5 * 2.0 + ctx[rows].sum(axis=1) * xs
        np.testing.assert_allclose(out["sum"][:count], expected[:count], rtol=1e-6)
        np.testing.assert_array_equal(out["row"][:count], ctx[rows, 0][:count])
        assert not out["sum"][count:].any() and not out["row"][count:].any()
    (jitted,) = [v for k, v in device._CACHE.items() if k[:2] == ("gathered", _request)]
    assert jitted._cache_size() == 1
    with pytest.raises(ValueError, match="count"):
        call(np.float32(1.5), np.int32(6), rows, ctx, xs)  # more requests than slots


def test_split_problem_keeps_arrays_as_data():
    problem = _WeightedTiger()
    static, arrays = device.split_problem(problem)
    assert set(arrays) == {"weights"} and static.weights is None
    hash(static)  # the jit-cache key is hashable although the problem holds an array
    rebuilt = device.with_fields(static, arrays)
    np.testing.assert_array_equal(rebuilt.weights, problem.weights)
