"""The sensor-placement task against brute-force NumPy references."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pajax.search.device import with_fields
from pajax.tasks.sensor_placement import SensorEnvState, SensorPath, SensorPlacement, greedy_action

H = W = 6


@functools.cache
def _jit(problem, method):
    """``problem.method`` jitted, once per problem and method in this module: one compile of
    the whole function instead of one per operation (op by op it takes several times longer)."""
    return jax.jit(getattr(problem, method))


@pytest.fixture(scope="module")
def problem():
    return SensorPlacement(height=H, width=W, length_scale=2.0, delta=1, horizon=3,
                           max_observations=12, path_capacity=8, num_initial=2)


def _np_kernel(problem, cells_a, cells_b):
    ra, ca = np.divmod(np.asarray(cells_a), problem.width)
    rb, cb = np.divmod(np.asarray(cells_b), problem.width)
    r = np.hypot(ra[:, None] - rb[None, :], ca[:, None] - cb[None, :])
    return problem.variance * np.exp(-r / problem.length_scale)


def _np_posterior(problem, cells, values, query):
    """float64 mean and covariance of the latent field at ``query`` given noisy data."""
    cells = np.asarray(cells)
    noise = problem.noise_std**2
    k_oo = _np_kernel(problem, cells, cells) + noise * np.eye(len(cells))
    k_qo = _np_kernel(problem, query, cells)
    k_qq = _np_kernel(problem, query, query)
    mean = k_qo @ np.linalg.solve(k_oo, np.asarray(values, np.float64))
    cov = k_qq - k_qo @ np.linalg.solve(k_oo, k_qo.T)
    return mean, cov


def _chebyshev_blocked(problem, sensors):
    rows, cols = np.divmod(np.arange(problem.num_cells), problem.width)
    blocked = np.zeros(problem.num_cells, bool)
    for s in sensors:
        r, c = divmod(int(s), problem.width)
        blocked |= (np.abs(rows - r) <= problem.delta) & (np.abs(cols - c) <= problem.delta)
    return blocked


def test_reset_conditions_belief_on_known_cells(problem):
    env, belief = _jit(problem, "reset")(jax.random.key(3))
    cells = np.asarray(belief.gp.cells[: problem.num_initial])
    field = np.asarray(env.field)
    np.testing.assert_allclose(np.asarray(belief.gp.values[: problem.num_initial]), field[cells])
    mean, cov = _np_posterior(problem, cells, field[cells], np.arange(problem.num_cells))
    np.testing.assert_allclose(np.asarray(belief.gp.mean), mean, atol=2e-4)
    np.testing.assert_allclose(np.asarray(belief.gp.var), np.diag(cov), atol=2e-4)
    # The field is rounded to the observation resolution and clipped.
    codes = field / problem.obs_resolution
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-4)
    assert np.all(np.abs(field) <= problem.obs_clip + 1e-6)


def test_env_step_rewards_blocking_and_termination(problem):
    env, belief = _jit(problem, "reset")(jax.random.key(0))
    field = np.asarray(env.field)
    sensors, total = [], 0.0
    actions = [7, problem.num_cells + 20, 29]  # place, observe, place
    for t, a in enumerate(actions):
        out = _jit(problem, "env_step")(jax.random.key(t), env, jnp.int32(a))
        cell, place = a % problem.num_cells, a < problem.num_cells
        expected = field[cell] - problem.place_cost if place else 0.0
        assert float(out.reward) == pytest.approx(expected, abs=1e-6)
        assert int(out.obs) == round(field[cell] / problem.obs_resolution)
        total += float(out.reward)
        sensors += [cell] if place else []
        env, belief = out.env_state, _jit(problem, "update_belief")(belief, jnp.int32(a), out.obs)
        np.testing.assert_array_equal(np.asarray(env.blocked), _chebyshev_blocked(problem, sensors))
        np.testing.assert_array_equal(np.asarray(belief.blocked), np.asarray(env.blocked))
        assert not bool(out.done)
    free = int(np.flatnonzero(~np.asarray(env.blocked))[0])
    out = _jit(problem, "env_step")(jax.random.key(9), env, jnp.int32(free))
    assert bool(out.done)  # third placement reaches the horizon of 3


def test_env_step_counts_observations_and_ends_at_the_cap(problem):
    n = problem.num_cells
    env = SensorEnvState(field=jnp.linspace(-1.0, 1.0, n), blocked=jnp.zeros(n, bool),
                         num_placed=jnp.int32(0), num_obs=jnp.int32(problem.num_initial))
    observe = jnp.int32(n + 5)  # observing never blocks, so every step is valid
    for t in range(problem.max_observations - problem.num_initial):
        out = _jit(problem, "env_step")(jax.random.key(t), env, observe)
        env = out.env_state
        assert int(env.num_obs) == problem.num_initial + t + 1
        assert bool(out.done) == (t + 1 == problem.max_observations - problem.num_initial)


def test_update_belief_matches_direct_posterior(problem):
    env, belief = _jit(problem, "reset")(jax.random.key(1))
    cells = list(np.asarray(belief.gp.cells[: problem.num_initial]))
    for a in (problem.num_cells + 3, 14, problem.num_cells + 33):
        out = _jit(problem, "env_step")(jax.random.key(0), env, jnp.int32(a))
        env, belief = out.env_state, _jit(problem, "update_belief")(belief, jnp.int32(a), out.obs)
        cells.append(a % problem.num_cells)
    field = np.asarray(env.field)
    mean, cov = _np_posterior(problem, cells, field[cells], np.arange(problem.num_cells))
    np.testing.assert_allclose(np.asarray(belief.gp.mean), mean, atol=3e-4)
    np.testing.assert_allclose(np.asarray(belief.gp.var), np.diag(cov), atol=3e-4)


def test_lazy_simulation_draws_match_joint_gaussian(problem):
    """Two adjacent cells drawn in sequence by ``step`` have the joint posterior of the
    field: the second draw is conditioned on the first (covariance ~0.59)."""
    _, belief = _jit(problem, "reset")(jax.random.key(5))
    root_cells = np.asarray(belief.gp.cells[: problem.num_initial])
    root_values = np.asarray(belief.gp.values[: problem.num_initial])
    query = np.array([28, 29])  # neighbours, far from the known cells 12 and 2

    def draw_two(key):
        k1, k2 = jax.random.split(key)
        state = _jit(problem, "sample_state")(key, belief)
        out1 = _jit(problem, "step")(k1, belief, state, jnp.int32(query[0]))
        out2 = _jit(problem, "step")(k2, belief, out1.state, jnp.int32(problem.num_cells + query[1]))
        return jnp.stack([out1.obs, out2.obs]).astype(jnp.float32) * problem.obs_resolution

    n = 6000
    draws = np.asarray(jax.jit(jax.vmap(draw_two))(jax.random.split(jax.random.key(0), n)), np.float64)
    mean, cov = _np_posterior(problem, root_cells, root_values, query)
    # Draws are noisy observations, rounded to the resolution (variance + step^2 / 12).
    cov = cov + (problem.noise_std**2 + problem.obs_resolution**2 / 12) * np.eye(2)
    emp_mean, emp_cov = draws.mean(0), np.cov(draws.T)
    se = np.sqrt(np.diag(cov) / n)
    np.testing.assert_array_less(np.abs(emp_mean - mean), 4 * se + 0.01)
    # 5 standard errors of each sample (co)variance of a Gaussian pair
    var = np.diag(cov)
    cov_se = np.sqrt((np.outer(var, var) + cov**2) / n)
    assert abs(cov[0, 1]) > 5 * 5 * cov_se[0, 1]  # an independent second draw is far outside
    np.testing.assert_array_less(np.abs(emp_cov - cov), 5 * cov_se)


def test_valid_actions_match_brute_force(problem):
    _, belief = _jit(problem, "reset")(jax.random.key(2))
    out = _jit(problem, "env_step")(jax.random.key(0), *_jit(problem, "reset")(jax.random.key(2))[:1], jnp.int32(8))
    belief = _jit(problem, "update_belief")(belief, jnp.int32(8), out.obs)
    state = _jit(problem, "sample_state")(jax.random.key(0), belief)
    for a in (22, problem.num_cells + 1, 35):
        state = _jit(problem, "step")(jax.random.key(a), belief, state, jnp.int32(a)).state
    sensors = [8, 22, 35]
    blocked = _chebyshev_blocked(problem, sensors)
    expected = np.concatenate([~blocked, ~blocked])
    np.testing.assert_array_equal(np.asarray(jax.jit(problem.valid_actions)(belief, state)), expected)
    terms = jax.jit(problem.score_terms)(belief, state)  # jitted: op by op it takes ~7x longer
    np.testing.assert_array_equal(np.asarray(terms.valid), expected)


@pytest.mark.parametrize("height,width,delta", [(5, 7, 1), (7, 4, 2), (3, 3, 0)])
def test_path_exclusion_matches_brute_force_on_non_square_grids(height, width, delta):
    """valid_actions and the score terms' mask exclude the Chebyshev squares of the
    sensors placed along a path (masked slots and observe steps excluded)."""
    problem = SensorPlacement(height=height, width=width, length_scale=1.5, delta=delta, horizon=6,
                              max_observations=12, path_capacity=6, num_initial=1)
    _, belief = _jit(problem, "reset")(jax.random.key(4))
    valid_actions, score_terms = jax.jit(problem.valid_actions), jax.jit(problem.score_terms)  # ~7x faster
    rng = np.random.default_rng(height * 10 + width)
    for _ in range(5):
        cells = rng.integers(0, problem.num_cells, 6)
        placed, used = rng.uniform(size=6) < 0.6, int(rng.integers(0, 7))
        state = problem.empty_path().replace(
            cells=jnp.asarray(cells, jnp.int32), placed=jnp.asarray(placed),
            mask=jnp.asarray(np.arange(6) < used), count=jnp.int32(used))
        blocked = _chebyshev_blocked(problem, cells[:used][placed[:used]])
        expected = np.concatenate([~blocked, ~blocked])
        np.testing.assert_array_equal(np.asarray(valid_actions(belief, state)), expected)
        np.testing.assert_array_equal(np.asarray(score_terms(belief, state).valid), expected)


def test_rollout_action_is_uniform_over_valid(problem):
    _, belief = _jit(problem, "reset")(jax.random.key(4))
    state = _jit(problem, "sample_state")(jax.random.key(0), belief)
    state = _jit(problem, "step")(jax.random.key(1), belief, state, jnp.int32(14)).state
    valid = np.asarray(problem.valid_actions(belief, state))
    keys = jax.random.split(jax.random.key(7), 20000)
    actions = np.asarray(jax.jit(jax.vmap(problem.rollout_action, in_axes=(0, None, None)))(keys, belief, state))
    assert valid[actions].all()
    counts = np.bincount(actions, minlength=problem.num_actions)[valid]
    expected = len(actions) / valid.sum()
    chi2 = ((counts - expected) ** 2 / expected).sum()
    dof = valid.sum() - 1
    assert chi2 < dof + 5 * np.sqrt(2 * dof)


def test_rollout_actions_all_is_uniform_over_every_action(problem):
    """``rollout_actions="all"`` (the authors' rollouts): blocked placements too."""
    import dataclasses

    every = dataclasses.replace(problem, rollout_actions="all")
    _, belief = _jit(every, "reset")(jax.random.key(4))
    state = _jit(every, "sample_state")(jax.random.key(0), belief)
    state = _jit(every, "step")(jax.random.key(1), belief, state, jnp.int32(14)).state  # place at 14
    valid = np.asarray(every.valid_actions(belief, state))
    assert not valid.all()
    keys = jax.random.split(jax.random.key(7), 20000)
    actions = np.asarray(jax.jit(jax.vmap(every.rollout_action, in_axes=(0, None, None)))(keys, belief, state))
    counts = np.bincount(actions, minlength=every.num_actions)
    expected = len(actions) / every.num_actions
    chi2 = ((counts - expected) ** 2 / expected).sum()
    dof = every.num_actions - 1
    assert chi2 < dof + 5 * np.sqrt(2 * dof)
    assert (~valid[actions]).any()


def test_score_terms_use_the_node_posterior(problem):
    _, belief = _jit(problem, "reset")(jax.random.key(6))
    nb = problem.root_node_belief(belief)
    path = [(9, 4), (problem.num_cells + 20, -7)]  # (action, observation code)
    for a, code in path:
        nb = problem.update_node_belief(belief, nb, jnp.int32(a), jnp.int32(code))
    cells = list(np.asarray(belief.gp.cells[: problem.num_initial])) + [9, 20]
    values = list(np.asarray(belief.gp.values[: problem.num_initial])) + [0.4, -0.7]
    mean, cov = _np_posterior(problem, cells, values, np.arange(problem.num_cells))
    terms = problem.score_terms(belief, nb)
    n = problem.num_cells
    np.testing.assert_allclose(np.asarray(terms.reward[:n]), mean - problem.place_cost, atol=3e-4)
    np.testing.assert_allclose(np.asarray(terms.reward[n:]), 0.0)
    np.testing.assert_allclose(np.asarray(terms.info[:n]), np.diag(cov) - problem.noise_std,
                               atol=3e-4)
    np.testing.assert_array_equal(np.asarray(terms.valid[:n]), ~_chebyshev_blocked(problem, [9]))


def test_authors_score_form_uses_the_node_posterior(problem):
    """``score_form="authors"``: place mu - gamma sigma, observe -max(mu)(1 - gamma) over
    the valid cells, info sigma (both halves), against the float64 posterior."""
    import dataclasses

    authors = dataclasses.replace(problem, score_form="authors")
    _, belief = _jit(authors, "reset")(jax.random.key(6))
    nb = authors.root_node_belief(belief)
    for a, code in [(9, 4), (authors.num_cells + 20, -7)]:
        nb = authors.update_node_belief(belief, nb, jnp.int32(a), jnp.int32(code))
    cells = list(np.asarray(belief.gp.cells[: authors.num_initial])) + [9, 20]
    values = list(np.asarray(belief.gp.values[: authors.num_initial])) + [0.4, -0.7]
    mean, cov = _np_posterior(authors, cells, values, np.arange(authors.num_cells))
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    valid = ~_chebyshev_blocked(authors, [9])
    terms = authors.score_terms(belief, nb)
    n = authors.num_cells
    np.testing.assert_allclose(np.asarray(terms.reward[:n]), mean - authors.gamma * std, atol=2e-3)
    np.testing.assert_allclose(np.asarray(terms.reward[n:]), -mean[valid].max() * (1 - authors.gamma), atol=3e-4)
    np.testing.assert_allclose(np.asarray(terms.info[:n]), std, atol=2e-3)
    np.testing.assert_allclose(np.asarray(terms.info[n:]), std, atol=2e-3)
    np.testing.assert_array_equal(np.asarray(terms.valid), np.concatenate([valid, valid]))


def test_obs_weight_is_exact_match(problem):
    _, belief = _jit(problem, "reset")(jax.random.key(8))
    state = _jit(problem, "sample_state")(jax.random.key(0), belief)
    out = _jit(problem, "step")(jax.random.key(1), belief, state, jnp.int32(3))
    w_same = problem.obs_weight(belief, state, jnp.int32(3), out.state, out.obs)
    w_other = problem.obs_weight(belief, state, jnp.int32(3), out.state, out.obs + 1)
    assert float(w_same) == 1.0 and float(w_other) == 0.0


def test_greedy_places_at_best_unblocked_mean(problem):
    _, belief = _jit(problem, "reset")(jax.random.key(11))
    raw = greedy_action(problem, belief)
    assert raw.dtype == jnp.int32 and raw.shape == ()  # an action id, not a float
    action = int(raw)
    mean = np.asarray(belief.gp.mean)
    assert action < problem.num_cells and action == int(np.argmax(mean))
    belief = belief.replace(blocked=belief.blocked.at[action].set(True))
    second = int(greedy_action(problem, belief))
    assert second != action and mean[second] == np.sort(mean)[-2]


@pytest.mark.parametrize(
    "field, value",
    [("height", 0), ("delta", -1), ("gamma", 1.5), ("kernel", "cubic"), ("score_form", "x"),
     ("noise_std", -0.1), ("length_scale", 0.0), ("num_initial", 50), ("rollout_actions", "some"),
     ("leaf", "best")],
)
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SensorPlacement(**{field: value})


def test_bad_score_form_message_lists_the_forms():
    with pytest.raises(ValueError, match=r"^score_form must be one of \('paper', 'authors'\), got 'x'$"):
        SensorPlacement(score_form="x")


def test_incremental_rollout_matches_the_generic_rollout(problem):
    """The task's O(CK + K^2) rollout has the distribution of the base class's rollout."""
    from pajax.problems.base import Problem

    _, belief = _jit(problem, "reset")(jax.random.key(12))
    state = _jit(problem, "sample_state")(jax.random.key(0), belief)
    state = _jit(problem, "step")(jax.random.key(1), belief, state, jnp.int32(5)).state
    keys = jax.random.split(jax.random.key(3), 4000)

    def batched(rollout):
        # the state as an argument, not a constant of the program (XLA would fold it, slowly)
        call = jax.jit(jax.vmap(lambda k, ctx, s, steps: rollout(k, ctx, s, steps, 7), in_axes=(0, None, None, None)))
        return lambda k, ctx, steps: call(k, ctx, state, steps)

    fast, generic = batched(problem.rollout), batched(functools.partial(Problem.rollout, problem))
    a = np.asarray(fast(keys, belief, jnp.int32(6)))
    b = np.asarray(generic(keys, belief, jnp.int32(6)))
    # Both consume the keys the same way, so the draws agree up to float rounding (a
    # value on the edge of an observation-rounding step may round differently).
    assert np.mean(np.isclose(a, b, atol=1e-4)) > 0.99
    se = np.sqrt(a.var() / len(a) + b.var() / len(b))
    assert abs(a.mean() - b.mean()) < 4 * se
    # A rollout of 0 steps returns 0, and terminal states stop the return: one observation
    # short of the cap, six steps return exactly what one step returns (the same keys);
    # with the horizon reached, nothing.
    np.testing.assert_array_equal(np.asarray(fast(keys, belief, jnp.int32(0))), 0.0)
    last_obs = belief.replace(num_obs=jnp.int32(problem.max_observations - 1 - int(state.count)))
    done = belief.replace(num_placed=jnp.int32(problem.horizon))
    assert not bool(problem.is_terminal(last_obs, state)) and bool(problem.is_terminal(done, state))
    for rollout in (fast, generic):
        one, six = np.asarray(rollout(keys, last_obs, jnp.int32(1))), np.asarray(rollout(keys, last_obs, jnp.int32(6)))
        np.testing.assert_array_equal(six, one)
        assert np.any(one != 0.0)  # some first steps placed a sensor
        assert np.any(np.asarray(rollout(keys, belief, jnp.int32(1))) != a)  # uncapped: later steps count
        np.testing.assert_array_equal(np.asarray(rollout(keys, done, jnp.int32(6))), 0.0)


def _path(problem, cells, values, placed):
    """A SensorPath of ``path_capacity`` slots holding the given points (values on the grid
    of the observation resolution)."""
    k, n = problem.path_capacity, len(cells)
    pad = lambda x, dtype: jnp.asarray(np.concatenate([np.asarray(x, dtype), np.zeros(k - n, dtype)]))  # noqa: E731
    codes = np.round(np.asarray(values, np.float64) / problem.obs_resolution)
    return SensorPath(cells=pad(cells, np.int32), codes=pad(codes, np.int32), placed=pad(placed, bool),
                      mask=jnp.asarray(np.arange(k) < n), count=jnp.int32(n))


def _np_belief_posterior(problem, belief, cells, values):
    """float64 mean [N] and covariance [N, N] given the belief's data and more points."""
    n = int(belief.gp.count)
    all_cells = np.concatenate([np.asarray(belief.gp.cells[:n]), np.asarray(cells, int)]).astype(int)
    all_values = np.concatenate([np.asarray(belief.gp.values[:n], np.float64), np.asarray(values, np.float64)])
    return _np_posterior(problem, all_cells, all_values, np.arange(problem.num_cells))


def _np_leaf_value(problem, belief, cells, values, placed, steps, exclusion=True):
    """The "value" leaf estimate by brute force: the float64 posterior, then a greedy loop."""
    mean, _ = _np_belief_posterior(problem, belief, cells, values)
    blocked = np.asarray(belief.blocked) | _chebyshev_blocked(problem, np.asarray(cells)[np.asarray(placed, bool)])
    h = min(steps, problem.horizon - int(belief.num_placed) - int(np.sum(placed)),
            problem.max_observations - int(belief.num_obs) - len(cells))
    value = 0.0
    for j in range(max(h, 0)):
        gain = np.where(blocked, -np.inf, mean - problem.place_cost)
        best = int(np.argmax(gain))
        if gain[best] <= 0:
            break
        value += problem.gamma**j * gain[best]
        blocked = blocked | (_chebyshev_blocked(problem, [best]) if exclusion else np.arange(len(blocked)) == best)
    return value


def test_value_leaf_matches_a_brute_force_greedy_sum(problem):
    """``leaf="value"``: the discounted sum of the best remaining posterior means minus the
    cost, each outside delta of the earlier ones, capped by steps, placements and
    observations left, against a float64 posterior and a Python loop."""
    _, belief = _jit(problem, "reset")(jax.random.key(4))
    cells, values, placed = [14, 3, 22], [2.0, 0.7, 1.6], [False, True, False]
    state = _path(problem, cells, values, placed)
    checked, excluded = 0, 0
    # the cost is a traced argument: one compiled leaf for both costs
    leaf = jax.jit(lambda ctx, steps, cost: with_fields(dataclasses.replace(problem, leaf="value", horizon=5),
                                                        {"place_cost": cost}).rollout(
        jax.random.key(0), ctx, state, steps, 7))
    for cost in (0.0, 1.0):
        valued = dataclasses.replace(problem, leaf="value", horizon=5, place_cost=cost)
        for num_placed, num_obs, steps in [(0, 2, 7), (0, 2, 2), (0, 2, 1), (0, 2, 0), (3, 2, 7), (0, 7, 7),
                                           (4, 2, 7)]:
            ctx = belief.replace(num_placed=jnp.int32(num_placed), num_obs=jnp.int32(num_obs))
            got = float(leaf(ctx, jnp.int32(steps), jnp.float32(cost)))
            want = _np_leaf_value(valued, ctx, cells, values, placed, steps)
            assert got == pytest.approx(want, abs=2e-4), (cost, num_placed, num_obs, steps)
            checked += want > 0
            excluded += abs(want - _np_leaf_value(valued, ctx, cells, values, placed, steps, exclusion=False)) > 1e-2
    assert checked >= 8 and excluded >= 2  # the cases value something, and the exclusion matters
    # On a larger grid the greedy picks run over the top M = horizon (2 delta + 1)^2 = 27 of
    # 144 cells only; with many cells worth placing they give the full loop's value.
    big = SensorPlacement(height=12, width=12, length_scale=3.0, delta=1, horizon=3, max_observations=12,
                          path_capacity=8, num_initial=2, leaf="value", place_cost=-0.5)
    _, big_belief = _jit(big, "reset")(jax.random.key(9))
    big_state = _path(big, [30, 31, 100], [1.9, 1.7, 1.1], [False, False, False])
    got = float(jax.jit(lambda ctx: big.rollout(jax.random.key(0), ctx, big_state, jnp.int32(7), 7))(big_belief))
    mean, _ = _np_belief_posterior(big, big_belief, [30, 31, 100], [1.9, 1.7, 1.1])
    assert np.sum(mean + 0.5 > 0) > 27  # more cells worth a placement than the top M
    assert got == pytest.approx(_np_leaf_value(big, big_belief, [30, 31, 100], [1.9, 1.7, 1.1],
                                               [False, False, False], 7), abs=2e-4)
    # A terminal leaf (observation cap reached) is worth nothing.
    full = belief.replace(num_obs=jnp.int32(problem.max_observations - 3))
    assert float(dataclasses.replace(problem, leaf="value", place_cost=0.0).rollout(
        jax.random.key(0), full, state, jnp.int32(7), 7)) == 0.0


def _np_greedy_rollout(problem, belief, cells, values, placed, key, steps, max_steps, tested):
    """The greedy rollout by brute force: at each step the float64 posterior given the belief
    and the path so far, the valid cell of highest mean, place if mean > cost, and a draw
    with the rollout's normal variate. Where two cells' means (or the mean and the cost, or
    a value and a rounding edge) are within 1e-4, it follows ``tested`` (the actions and
    codes under test) and counts the case. Returns (return, actions, codes, ambiguous)."""
    cells, values, placed = list(cells), list(values), list(placed)
    test_actions, test_codes = tested
    n, res = problem.num_cells, problem.obs_resolution
    ret, disc, actions, codes, ambiguous = 0.0, 1.0, [], [], 0
    for t, key_t in enumerate(jax.random.split(key, max_steps)):
        num_placed = int(belief.num_placed) + sum(placed)
        if (t >= steps or num_placed >= problem.horizon or len(cells) >= problem.path_capacity
                or int(belief.num_obs) + len(cells) >= problem.max_observations):
            break
        z = float(jax.random.normal(jax.random.split(key_t)[1], (), jnp.float32))
        mean, cov = _np_belief_posterior(problem, belief, cells, values)
        blocked = np.asarray(belief.blocked) | _chebyshev_blocked(problem, [c for c, p in zip(cells, placed) if p])
        gain = np.where(blocked, -np.inf, mean - problem.place_cost)
        cell, mine = int(np.argmax(gain)), int(test_actions[t]) % n
        if cell != mine and gain[cell] - gain[mine] < 1e-4:
            cell, ambiguous = mine, ambiguous + 1
        place = bool(gain[cell] > 0)
        if abs(gain[cell]) < 1e-4:
            place, ambiguous = bool(test_actions[t] < n), ambiguous + 1
        y = (mean[cell] + np.sqrt(cov[cell, cell] + problem.noise_std**2) * z) / res
        code = int(np.clip(np.round(y), -30, 30))
        if abs(abs(y - np.floor(y)) - 0.5) < 1e-3 and abs(int(test_codes[t]) - code) <= 1:
            code, ambiguous = int(test_codes[t]), ambiguous + 1
        ret += disc * (code * res - problem.place_cost if place else 0.0)
        disc *= problem.gamma
        actions.append(cell if place else cell + n)
        codes.append(code)
        cells, values, placed = cells + [cell], values + [code * res], placed + [place]
    return ret, actions, codes, ambiguous


def test_greedy_rollout_matches_a_brute_force_loop(problem):
    """``leaf="greedy"``: the rollout's actions, draws and return against a Python loop that
    conditions a float64 GP on the belief and the path at every step."""
    _, belief = _jit(problem, "reset")(jax.random.key(6))
    cells, values, placed = [9], [1.3], [False]
    state = _path(problem, cells, values, placed)
    keys = jax.random.split(jax.random.key(8), 12)
    total_ambiguous, total_steps, kinds = 0, 0, set()
    # the cost and the count placed are traced arguments: one compiled rollout (and one
    # trace) for the three settings
    def run(method, cost, num_placed):
        greedy = with_fields(dataclasses.replace(problem, leaf="greedy"), {"place_cost": cost})
        ctx = belief.replace(num_placed=num_placed)
        return jax.vmap(lambda k: getattr(greedy, method)(k, ctx, state, jnp.int32(6), 7))(keys)

    trace = jax.jit(functools.partial(run, "rollout_trace"))
    rollout = jax.jit(functools.partial(run, "rollout"))
    for cost, num_placed in ((1.0, 0), (0.0, 0), (0.0, 1)):
        greedy = dataclasses.replace(problem, leaf="greedy", place_cost=cost)
        ctx = belief.replace(num_placed=jnp.int32(num_placed))
        args = (jnp.float32(cost), jnp.int32(num_placed))
        rets, actions, codes = (np.asarray(x) for x in trace(*args))
        np.testing.assert_array_equal(rets, np.asarray(rollout(*args)))
        for b, key in enumerate(keys):
            want, want_actions, want_codes, ambiguous = _np_greedy_rollout(
                greedy, ctx, cells, values, placed, key, 6, 7, (actions[b], codes[b]))
            steps = len(want_actions)
            np.testing.assert_array_equal(actions[b][:steps], want_actions)
            np.testing.assert_array_equal(actions[b][steps:], -1)
            np.testing.assert_array_equal(codes[b][:steps], want_codes)
            assert rets[b] == pytest.approx(want, abs=1e-4)
            total_ambiguous, total_steps = total_ambiguous + ambiguous, total_steps + steps
            kinds |= {a < problem.num_cells for a in want_actions}
    assert kinds == {True, False} and total_steps > 100 and total_ambiguous <= 3


def test_reset_traces_on_a_fresh_small_grid():
    """The field factor is built on the host even when reset is first called under jit."""
    small = SensorPlacement(height=5, width=7, length_scale=1.3)
    env, belief = jax.jit(small.reset)(jax.random.key(0))
    assert env.field.shape == (35,) and bool(jnp.all(jnp.isfinite(belief.gp.mean)))


def _np_subset(reward, info, valid, lambdas, order):
    """Algorithm 2 in float32 NumPy, ties to the lowest position in ``order`` (a permutation)."""
    reward, info, valid = (np.asarray(x)[order] for x in (reward, info, valid))
    available, picks = valid.copy(), []
    for lam in np.asarray(lambdas, np.float32):
        pick = int(np.argmax(np.where(available, reward + lam * info, -np.inf)))
        picks.append(int(order[pick]))
        available[pick] = False
    return picks


def test_pa_tie_break_index_matches_select_subset_and_random_spreads():
    """Three episodes with the same belief: with ``tie_break="index"`` each root E(h) is
    Algorithm 2 with ties to the lowest id; with ``"random"`` it is Algorithm 2 with ties to
    the lowest position of ``_relabel(A, salt)`` for some salt, and the episodes (own
    salts) disagree: a salt fixed for every node would make them equal.

    A 5 x 7 grid (A = 70), not the 6 x 6 fixture: for A = 72 the relabelling multiplier
    7919 is -1 mod A, so the "random" order is a rotation of the reversed ids and half the
    salts resolve the tied observe actions to the same one (see docs/test_mutations.md)."""
    from pajax import scoring
    from pajax.search import PAPOMCPOWConfig, SubsetSelection, TieBreak, plan
    from pajax.search.selection import relabel as _relabel

    problem = SensorPlacement(height=5, width=7, length_scale=2.0, delta=1, horizon=3,
                              max_observations=12, path_capacity=8, num_initial=2)
    keys = jax.random.split(jax.random.key(21), 3)
    _, beliefs = jax.jit(jax.vmap(problem.reset))(keys)  # jitted: one compile, not one per operation
    beliefs = jax.tree_util.tree_map(lambda x: jnp.stack([x[0]] * 3), beliefs)
    lambdas = (0.0, 0.5, 1.0, 1.5)

    def root_actions(tie_break):
        # |Lambda| simulations: each widens the root by its next E(h) action (the root's E(h)
        # is what the test compares), and fewer nodes below the root are scored
        cfg = PAPOMCPOWConfig(tree_queries=len(lambdas), max_depth=8, lambdas=lambdas,
                              selection=SubsetSelection(tie_break=TieBreak(tie_break)))
        _, stats = plan(problem, cfg, keys, beliefs)
        return [list(s.root_actions) for s in stats]

    by_index, by_random = root_actions("index"), root_actions("random")
    assert by_random == root_actions("random")  # same keys, same relabelling
    belief = jax.tree_util.tree_map(lambda x: x[0], beliefs)
    terms = jax.jit(lambda b: scoring.normalize_terms(problem.score_terms(b, problem.root_node_belief(b))))(belief)
    reward, info, valid = (np.asarray(x) for x in terms)
    expected = _np_subset(reward, info, valid, lambdas, np.arange(problem.num_actions))
    orders = {salt: np.asarray(_relabel(problem.num_actions, salt)) for salt in range(problem.num_actions)}
    by_salt = {salt: _np_subset(reward, info, valid, lambdas, order) for salt, order in orders.items()}
    assert len({tuple(e) for e in by_salt.values()}) > 10  # the scores are heavily tied
    for idx, rnd in zip(by_index, by_random):
        assert len(idx) == len(rnd) == len(lambdas)
        assert idx == expected
        assert any(rnd == e for e in by_salt.values()), rnd
    assert len({tuple(r) for r in by_random}) == 3, by_random
