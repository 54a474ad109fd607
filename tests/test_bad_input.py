"""Bad input never passes silently: every public entry point raises a ValueError naming the
field, and what cannot be checked inside jit (non-finite beliefs and observations) is
caught by the host, naming the episode and the step.

Each case is input that an earlier version of the code accepted (or crashed on with another
error): a planner, a belief or an action that is wrong in one way only.
"""

from __future__ import annotations

import dataclasses
import itertools
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shared import cached, reset_batch

from pajax import PAParams, PAPOMCPOWConfig, POMCPConfig, POMCPOWConfig, plan, run_episodes
from pajax.beliefs import gp as gpb
from pajax.experiment import runner
from pajax.policies import FunctionPolicy
from pajax.problems import EnvStep, LightDark, Problem, Step, Tiger
from pajax.tasks.sensor_placement import SensorPlacement, greedy_action
from pajax.tasks.wildfire import Wildfire

PLANNERS = [POMCPConfig(tree_queries=8, max_depth=3), POMCPOWConfig(tree_queries=8, max_depth=3),
            PAPOMCPOWConfig(tree_queries=8, max_depth=3, lambdas=(0.0, 1.0))]


def _keys(n, seed=0):
    return jax.random.split(jax.random.key(seed), n)


@pytest.fixture(scope="module")
def sensor():
    problem = SensorPlacement(height=5, width=5, length_scale=1.5, delta=1, horizon=3, path_capacity=4,
                              node_capacity=3)
    _, beliefs = reset_batch(problem, _keys(2))
    return problem, beliefs


@pytest.fixture(scope="module")
def searched_sensor():
    """The sensor task, budget and batch of tests/test_determinism.py (whose episodes compile
    the same searches) and its three planners."""
    from test_determinism import BUDGET, PLANNERS, TASKS

    from pajax.experiment.registry import build

    built = [build(TASKS["sensor"], {"name": name}, BUDGET) for name in PLANNERS]
    problem = built[0][1]
    _, beliefs = reset_batch(problem, _keys(2))
    return problem, beliefs, {type(config).__name__: config for _, _, config in built}


# ------------------------------------------------------------------------------ plan
@pytest.mark.parametrize("name", ["POMCPConfig", "POMCPOWConfig", "PAPOMCPOWConfig"])
def test_plan_rejects_a_sensor_belief_with_a_nan_mean(searched_sensor, name):
    """The reported probe: every planner returned actions (the integer observation code
    turned NaN into an ordinary number)."""
    problem, beliefs, configs = searched_sensor
    config = configs[name]
    bad = beliefs.replace(gp=beliefs.gp.replace(mean=beliefs.gp.mean.at[1, 3].set(jnp.nan)))
    with pytest.raises(ValueError, match=r"^beliefs contain NaN or inf in episode\(s\) \[1\]$"):
        plan(problem, config, _keys(2), bad)
    plan(problem, config, _keys(2), beliefs)  # the same call with the belief intact runs


@pytest.mark.parametrize("beliefs, message", [
    (np.full((2, 3), 1 / 3, np.float32), r"beliefs must have shape \[B, 2\], got \[2, 3\]"),
    (np.ones((2, 2), np.int32), r"beliefs must be floating-point \(float32\), got int32"),
    (np.zeros((2, 2), np.float32), r"beliefs must be probabilities >= 0 summing to 1; episode\(s\) \[0, 1\]"),
    (np.array([[0.5, 0.5], [1.5, -0.5]], np.float32), r"summing to 1; episode\(s\) \[1\] are not"),
    (np.array([[0.5, 0.5], [np.nan, 0.5]], np.float32), r"beliefs contain NaN or inf in episode\(s\) \[1\]"),
    ((np.full((2, 2), 0.5, np.float32),), r"beliefs must have the structure of Tiger.reset's belief"),
])
def test_plan_rejects_malformed_tiger_beliefs(beliefs, message):
    with pytest.raises(ValueError, match=message):
        plan(Tiger(), POMCPOWConfig(tree_queries=4), _keys(2), beliefs)


def test_plan_rejects_bad_keys_and_active():
    beliefs = np.full((2, 2), 0.5, np.float32)
    with pytest.raises(ValueError, match=r"^keys must be a non-empty \[B\] batch of keys"):
        plan(Tiger(), POMCPConfig(tree_queries=2), np.array([0, 1]), beliefs)
    with pytest.raises(ValueError, match=r"^active must be a bool mask, got dtype float64"):
        plan(Tiger(), POMCPConfig(tree_queries=2), _keys(2), beliefs, active=np.array([1.0, 0.0]))


def test_a_policy_checks_its_beliefs(sensor):
    problem, beliefs = sensor
    bad = beliefs.replace(gp=beliefs.gp.replace(var=beliefs.gp.var.at[0, 0].set(jnp.inf)))
    with pytest.raises(ValueError, match=r"beliefs contain NaN or inf in episode\(s\) \[0\]"):
        FunctionPolicy(greedy_action).act(problem, _keys(2), bad)
    with pytest.raises(ValueError, match="^fn must be a function"):
        FunctionPolicy("greedy")


# ---------------------------------------------------------------------- inside jit
def _all_finite(tree) -> bool:
    return all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(tree)
               if np.issubdtype(np.asarray(x).dtype, np.inexact))


def test_condition_under_jit_marks_a_bad_cell_or_value(sensor):
    """Inside jit nothing can raise: an out-of-range cell (read clamped by the old code)
    marks the posterior (its values buffer NaN), an infinite value leaves no finite mean;
    plan then rejects the belief."""
    problem, beliefs = sensor
    one = jax.tree_util.tree_map(lambda x: x[0], beliefs.gp)
    condition = jax.jit(gpb.condition)
    for cell in (10**6, -1):
        assert np.all(np.isnan(np.asarray(condition(one, cell, 0.5).values))), cell
    assert not np.any(np.isfinite(np.asarray(condition(one, 3, np.inf).mean)))
    assert _all_finite(condition(one, 3, 0.5))
    many = jax.jit(gpb.condition_many)
    assert not _all_finite(many(one, jnp.array([3, 25]), jnp.array([0.1, 0.2])))
    assert _all_finite(many(one, jnp.array([3, 24]), jnp.array([0.1, 0.2])))
    poisoned = jax.vmap(condition, in_axes=(0, None, None))(beliefs.gp, 10**6, 0.5)
    with pytest.raises(ValueError, match=r"beliefs contain NaN or inf in episode\(s\) \[0, 1\]"):
        plan(problem, PLANNERS[1], _keys(2), beliefs.replace(gp=poisoned))


@dataclasses.dataclass(frozen=True)
class NanObservation(Problem):
    """Episodes whose reset draws ``bad`` observe NaN at step ``bad_step`` (the belief
    adds up the observations); the planning model is harmless."""

    bad_step: int = 2
    num_actions = 2
    discount = 0.9

    def reset(self, key):
        return (jnp.int32(0), jax.random.bernoulli(key)), jnp.zeros((1,), jnp.float32)

    def env_step(self, key, env_state, action):
        t, bad = env_state
        obs = jnp.where(bad & (t == self.bad_step), jnp.nan, 1.0).astype(jnp.float32)
        return EnvStep((t + 1, bad), obs, jnp.float32(0.0), jnp.zeros((), bool))

    def update_belief(self, belief, action, obs):
        return belief + obs

    def sample_state(self, key, ctx):
        return (jnp.int32(0), jnp.zeros((), bool))

    def step(self, key, ctx, state, action):
        return Step(state, jnp.float32(1.0), jnp.float32(0.0))

    def is_terminal(self, ctx, state):
        return jnp.zeros((), bool)

    def valid_actions(self, ctx, state):
        return jnp.ones((2,), bool)

    def obs_weight(self, ctx, state, action, next_state, obs):
        return jnp.float32(1.0)


def _first_action(problem, belief):
    return jnp.int32(0)


@pytest.mark.parametrize("config", [POMCPOWConfig(tree_queries=4, max_depth=2), FunctionPolicy(_first_action)],
                         ids=["planner", "policy"])
def test_run_episodes_names_the_episode_and_step_of_a_nan_observation(config):
    """Under jit + vmap a NaN observation silently turned the belief into NaN."""
    problem = NanObservation()
    seeds = list(range(10, 16))
    bad = [b for b, s in enumerate(seeds)
           if bool(problem.reset(jax.random.fold_in(jax.random.key(s), 0))[0][1])]
    assert 0 < len(bad) < len(seeds)  # some episodes go bad, some do not
    expected = f"obs contains NaN or inf in episode(s) {bad} (seed(s) {[seeds[b] for b in bad]}) at step 2"
    with pytest.raises(ValueError, match="^" + re.escape(expected) + "$"):
        run_episodes(problem, config, seeds, max_steps=4)
    good = [s for b, s in enumerate(seeds) if b not in bad]
    assert [r.steps for r in run_episodes(problem, config, good, max_steps=4)] == [4] * len(good)


def test_greedy_on_a_fully_blocked_grid_raises_at_that_step():
    """The old code placed on a blocked cell (action 0) and counted its reward; Greedy now
    returns -1 (no action) there, which run_episodes refuses."""
    problem = SensorPlacement(height=5, width=5, length_scale=1.0, delta=4)
    with pytest.raises(ValueError, match=r"^config \(a policy\) chose action\(s\) \[-1\] outside \[0, 50\) in "
                                         r"episode\(s\) \[0\] \(seed\(s\) \[0\]\) at step 1$"):
        run_episodes(problem, FunctionPolicy(greedy_action), [0], 4)


def test_a_searching_planner_without_a_legal_action_names_the_step():
    problem = SensorPlacement(height=5, width=5, length_scale=1.0, delta=4)
    with pytest.raises(ValueError, match=r"no valid action at the root of episode\(s\) \[0\] \(run_episodes, step 1\)"):
        run_episodes(problem, POMCPOWConfig(tree_queries=4, max_depth=2), [0], 4)


@pytest.mark.parametrize("seeds, message", [
    ([2**32], r"^keys_or_seeds\[0\] must be a seed in \[0, 4294967295\], got 4294967296$"),
    ([0, -1], r"^keys_or_seeds\[1\] must be a seed in \[0, 4294967295\], got -1$"),
    ([0.5], r"^keys_or_seeds must be \[B\] keys or \[B\] integer seeds"),
    ([], r"^keys_or_seeds must be \[B\] keys or \[B\] integer seeds \(B >= 1\)"),
])
def test_run_episodes_rejects_seeds_that_would_wrap_or_are_not_seeds(seeds, message):
    """Seed 2**32 ran the same episode as seed 0 through the API."""
    with pytest.raises(ValueError, match=message):
        run_episodes(Tiger(), POMCPConfig(tree_queries=2), seeds, 1)


@pytest.mark.parametrize("max_steps", [2.5, True, "3", 0])
def test_run_episodes_rejects_a_non_integer_step_limit(max_steps):
    with pytest.raises(ValueError, match="^max_steps must be an integer >= 1"):
        run_episodes(Tiger(), POMCPConfig(tree_queries=2), [0], max_steps)


# ---------------------------------------------------------------------------- env_step
@cached
def _env_states():
    """Built once per process, each reset (and the sensor's step) one compiled call rather
    than one compile per operation."""
    tiger = Tiger()
    sensor = SensorPlacement(height=5, width=5, length_scale=1.5, delta=1)
    # one sensor at the centre, cell 12
    sensor_env = jax.jit(sensor.env_step)(None, jax.jit(sensor.reset)(jax.random.key(0))[0], jnp.int32(12)).env_state
    light = LightDark()
    fire = Wildfire(height=12, width=12, zone_size=3, fire_size=2, counter_init=5)
    return [(tiger, jax.jit(tiger.reset)(jax.random.key(0))[0]), (sensor, sensor_env),
            (light, jax.jit(light.reset)(jax.random.key(0))[0]), (fire, jax.jit(fire.reset)(jax.random.key(0))[0])]


@pytest.mark.parametrize("index", range(4), ids=["tiger", "sensor", "light_dark", "wildfire"])
def test_env_step_rejects_actions_outside_the_action_space(index):
    problem, env_state = _env_states()[index]
    n = problem.num_actions
    for action, message in [(-1, rf"must lie in \[0, {n}\), got -1"), (n, rf"must lie in \[0, {n}\), got {n}"),
                            (1.5, "must be an integer action index"), (True, "must be an integer action index"),
                            (np.array([1]), "must be one action")]:
        with pytest.raises(ValueError, match="^action " + message):
            problem.env_step(jax.random.key(1), env_state, action)


def test_sensor_env_step_rejects_a_blocked_cell():
    problem, env_state = _env_states()[1]
    blocked = np.flatnonzero(np.asarray(env_state.blocked))
    assert 12 in blocked and 6 in blocked and 0 not in blocked
    for action in (6, problem.num_cells + 18):  # place at, or observe, a cell next to the sensor at 12
        with pytest.raises(ValueError, match=r"^action \d+ targets cell \d+, which is within delta=1"):
            problem.env_step(None, env_state, jnp.int32(action))
    problem.env_step(None, env_state, jnp.int32(0))  # a free cell is fine


def test_update_belief_under_jit_turns_an_impossible_observation_into_nan():
    """Under vmap an out-of-range observation was clamped (Tiger) or read as a value of
    2e8 (the sensor task's code 2**31 - 1), silently; now the belief is NaN (Tiger) or
    marked (the sensor task), which plan and run_episodes reject."""
    from pajax.episodes import env_calls

    _, _, update = env_calls(Tiger())
    out = np.asarray(update(jnp.full((2, 2), 0.5), jnp.zeros(2, jnp.int32), jnp.array([1, 5], jnp.int32)))
    assert np.all(np.isfinite(out[0])) and np.all(np.isnan(out[1]))
    sensor = SensorPlacement(height=5, width=5, length_scale=1.5, delta=1)
    _, beliefs = reset_batch(sensor, _keys(2))
    _, _, update = env_calls(sensor)
    out = update(beliefs, jnp.array([3, 4], jnp.int32), jnp.array([30, 2**31 - 1], jnp.int32))
    first, second = (jax.tree_util.tree_map(lambda x: x[b], out) for b in (0, 1))
    assert _all_finite(first) and not _all_finite(second)


def test_update_belief_rejects_an_observation_outside_its_set():
    with pytest.raises(ValueError, match=r"^obs must be 0 \(hear left\) or 1 \(hear right\), got 5"):
        Tiger().update_belief(jnp.full((2,), 0.5), 0, 5)
    sensor = SensorPlacement(height=5, width=5, length_scale=1.5, delta=1)
    _, belief = sensor.reset(jax.random.key(0))
    with pytest.raises(ValueError, match=r"^obs must be a code in \[-30, 30\], got 31"):
        sensor.update_belief(belief, jnp.int32(3), jnp.int32(31))


# ---------------------------------------------------------------- problems and configs
@pytest.mark.parametrize("make, field", [
    (lambda: SensorPlacement(height=25.0), "height"), (lambda: SensorPlacement(height=True), "height"),
    (lambda: SensorPlacement(horizon="10"), "horizon"), (lambda: SensorPlacement(place_cost=np.nan), "place_cost"),
    (lambda: SensorPlacement(variance=True), "variance"),
    (lambda: Tiger(num_extra_actions=1.5), "num_extra_actions"),
    (lambda: Tiger(listen_accuracy="0.8"), "listen_accuracy"),
    (lambda: Tiger(rollout_listen=1), "rollout_listen"), (lambda: Tiger(tiger_reward=np.inf), "tiger_reward"),
    (lambda: LightDark(radius=2.5), "radius"), (lambda: LightDark(gamma="0.9"), "gamma"),
    (lambda: Wildfire(height=40.0), "height"), (lambda: Wildfire(fire_size=True), "fire_size"),
    (lambda: Wildfire(theta="-1"), "theta"), (lambda: Wildfire(obs_key_resolution=True), "obs_key_resolution"),
])
def test_problems_reject_wrong_types(make, field):
    with pytest.raises(ValueError, match=f"^{field}"):
        make()


@pytest.mark.parametrize("cls", [POMCPOWConfig, PAPOMCPOWConfig])
@pytest.mark.parametrize("field, value", [
    ("tree_queries", 2.7), ("max_depth", 2.7), ("max_depth", True), ("max_depth", "3"), ("k_action", True), ("c", "1"),
    ("eps", "0.1"),
    ("alpha_observation", False), ("enable_action_pw", 1), ("check_repeat_obs", "yes"), ("init_v", "0"),
])
def test_configs_reject_wrong_types(cls, field, value):
    with pytest.raises(ValueError, match=f"^{field} must"):
        cls(**{field: value})


@pytest.mark.parametrize("kwargs, field", [({"tree_queries": 2.7}, "tree_queries"), ({"max_depth": 2.5}, "max_depth"),
                                           ({"untried": True}, "untried"), ({"c": True}, "c")])
def test_pomcp_config_rejects_wrong_types(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field} must"):
        POMCPConfig(**kwargs)


@pytest.mark.parametrize("kwargs, field", [({"lambdas": (0.0, "1")}, r"lambdas\[1\]"), ({"lambdas": 0.5}, "lambdas"),
                                           ({"normalize": 1}, "normalize")])
def test_pa_config_rejects_wrong_types(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field} must"):
        PAPOMCPOWConfig(**kwargs)


# ------------------------------------------------------------------- feasibility
def _fewest_blocking_placements(height, width, delta, limit):
    """Brute force: the fewest legal sensors (pairwise Chebyshev distance > delta, as
    placements one after another must be) whose exclusion squares cover the grid."""
    cells = [(i, j) for i in range(height) for j in range(width)]
    for k in range(1, limit + 1):
        for sensors in itertools.combinations(cells, k):
            legal = all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) > delta for a, b in itertools.combinations(sensors, 2))
            if legal and all(any(max(abs(c[0] - s[0]), abs(c[1] - s[1])) <= delta for s in sensors) for c in cells):
                return k
    return None


@pytest.mark.parametrize("height, width, delta", [(4, 4, 1), (5, 5, 1), (5, 6, 1), (6, 6, 2), (3, 7, 1), (5, 5, 4)])
def test_check_feasible_accepts_exactly_the_horizons_no_placement_run_can_exhaust(height, width, delta):
    fewest = _fewest_blocking_placements(height, width, delta, limit=6)
    kwargs = dict(height=height, width=width, length_scale=1.0, delta=delta, max_observations=50)
    SensorPlacement(horizon=fewest, **kwargs).check_feasible()  # the last placement ends the episode
    with pytest.raises(ValueError, match=rf"^delta {delta} lets {fewest} placement\(s\) block every cell"):
        SensorPlacement(horizon=fewest + 1, **kwargs).check_feasible()
    # The episode also ends after max_observations - num_initial steps.
    SensorPlacement(horizon=fewest + 1, num_initial=2, **{**kwargs, "max_observations": fewest + 2}).check_feasible()


def test_validate_rejects_a_delta_that_leaves_no_legal_action():
    """The reported probe: δ = 24 on 25×25 passed validate, then the planners crashed at step 2."""
    with pytest.raises(ValueError, match=r"^task\.delta 24 lets 1 placement\(s\) block every cell of the 25x25 grid"):
        runner.validate({"name": "sensor_placement", "grid": 25, "delta": 24}, {"name": "pomcpow"}, 10)
    runner.validate({"name": "sensor_placement", "grid": 25}, {"name": "pomcpow"}, 10)


@pytest.mark.parametrize("task, budget, message", [
    ({"grid": 25.5}, 10, r"^task\.grid: expected an integer, got 25\.5"),
    ({"grid": "25"}, 10, r"^task\.grid: expected an integer, got '25'"),
    ({"grid": True}, 10, r"^task\.grid: expected an integer, got True"),
    ({"grid": np.True_}, 10, r"^task\.grid: expected an integer, got np\.True_"),  # became a 1x1 grid
    ({"grid": 25.0}, 10, r"^task\.grid: expected an integer, got 25\.0"),  # 25 under another point id
    ({"grid": float("nan")}, 10, r"^task\.grid: expected an integer, got nan"),
    ({"grid": float("inf")}, 10, r"^task\.grid: expected an integer, got inf"),  # was an OverflowError
    ({"grid": None}, 10, r"^task\.grid: expected an integer, got None"),  # was a TypeError
    ({"grid": 25}, 2.7, r"^budget: expected a positive integer, got 2\.7"),  # tree_queries 2.7 ran 2 simulations
    ({"grid": 25}, True, r"^budget: expected a positive integer, got True"),
])
def test_validate_rejects_a_grid_or_budget_that_is_not_an_integer(task, budget, message):
    """The reported grid 25.5, "25", true (25, 25, 1) and tree_queries 2.7 (2 simulations)
    were fixed with the new runner (4dce764); NumPy's bool, 25.0, NaN, inf, None since."""
    with pytest.raises(ValueError, match=message):
        runner.validate({"name": "sensor_placement", **task}, {"name": "pomcpow"}, budget)


def test_validate_takes_a_numpy_integer_grid():
    assert runner.validate({"name": "sensor_placement", "grid": np.int64(25)}, {"name": "pomcpow"}, 10)["task"][
        "height"] == 25


# ------------------------------------------------------------ probes beyond the reported defects
@pytest.mark.parametrize("task, planner, message", [
    ("sensor_placement", {"name": "pomcp"}, r"^task must be a table/object \(dict\), got 'sensor_placement'"),
    ({"name": "sensor_placement"}, "pomcp", r"^planner must be a table/object \(dict\), got 'pomcp'"),
    ({"name": "sensor_placement"}, {"name": "pa_pomcpow", "lambdas": 0.5},
     r"^planner\.lambdas must be a sequence of numbers"),  # the config's check, named by its path in the point
])
def test_validate_names_a_point_that_is_not_a_table_or_lambdas_that_are_not_a_list(task, planner, message):
    """Were 'dictionary update sequence element #0 ...' and "'float' object is not iterable"."""
    with pytest.raises(ValueError, match=message):
        runner.validate(task, planner, 10)


def test_params_are_checked_for_every_planner():
    """A config without run-time parameters ignored them; a bool weight counted as 1."""
    beliefs = np.full((2, 2), 0.5, np.float32)
    pa = PAPOMCPOWConfig(tree_queries=2, max_depth=2, lambdas=(0.0, 1.0))
    for params, message in [(PAParams(info_weight=True), r"^params\.info_weight must be real numbers, got dtype bool"),
                            (PAParams(lambdas=np.array(["a", "b"])), r"^params\.lambdas must be real numbers")]:
        with pytest.raises(ValueError, match=message):
            plan(Tiger(), pa, _keys(2), beliefs, params=params)
    plan(Tiger(), pa, _keys(2), beliefs, params=PAParams(lambdas=np.array([0, 1]), reward_weight=np.float32(2)))
    for config in PLANNERS[:2]:
        with pytest.raises(ValueError, match=rf"^params must be None: {type(config).__name__} takes no run-time"):
            plan(Tiger(), config, _keys(2), beliefs, params=PAParams())
        with pytest.raises(ValueError, match=rf"^params must be None: {type(config).__name__} takes no run-time"):
            run_episodes(Tiger(), config, [0], 1, params=PAParams())
    with pytest.raises(ValueError, match=r"^params must be None for a policy"):
        run_episodes(Tiger(), FunctionPolicy(_first_action), [0], 1, params=PAParams())


def test_problem_keep_tree_and_a_policy_action_are_checked():
    """A string problem raised AttributeError; keep_tree took any value; a policy's float
    action was truncated to an integer."""
    beliefs = np.full((2, 2), 0.5, np.float32)
    with pytest.raises(ValueError, match=r"^problem must be a Problem \(the GenerativeModel and PlannerHooks roles, "
                                         r"pajax\.problems\.protocols\), got str without num_actions, discount, "):
        plan("tiger", PLANNERS[0], _keys(2), beliefs)
    with pytest.raises(ValueError, match=r"^problem must be a Problem \(the Environment role, pajax\.problems\."
                                         r"protocols\), got NoneType without num_actions, discount, reset, env_step, "
                                         r"update_belief"):
        run_episodes(None, PLANNERS[0], [0], 1)
    with pytest.raises(ValueError, match=r"^keep_tree must be a bool, got 'yes'"):
        plan(Tiger(), PLANNERS[0], _keys(2), beliefs, keep_tree="yes")
    with pytest.raises(ValueError, match=r"^keep_tree must be a bool, got 1"):
        run_episodes(Tiger(), PLANNERS[0], [0], 1, keep_tree=1)
    with pytest.raises(ValueError, match=r"^fn must return an integer action, got float32"):
        run_episodes(Tiger(), FunctionPolicy(lambda problem, belief: jnp.float32(1.7)), [0], 1)


# ------------------------------------------------- at the edges: sizes, jit, observations
def test_a_grid_beyond_the_cell_cap_is_refused_before_anything_is_allocated():
    """Grid 5000 ran to 3.8 GB in a minute with no message."""
    with pytest.raises(ValueError, match=r"^height x width must be at most 1,000,000 cells \(MAX_CELLS\), got 5000 x "
                                         r"5000 = 25,000,000 \(one episode's GP belief alone would hold about "
                                         r"5\.2 GB\)$"):
        SensorPlacement(height=5000, width=5000)
    with pytest.raises(ValueError, match=r"^task\.grid: height x width must be at most 1,000,000 cells"):
        runner.validate({"name": "sensor_placement", "grid": 5000}, {"name": "pomcpow"}, 10)


def test_the_runner_estimate_grows_with_the_grid_and_the_budget():
    small = runner.estimate({"name": "sensor_placement", "grid": 10}, {"name": "pomcpow"}, 10)
    grid = runner.estimate({"name": "sensor_placement", "grid": 40}, {"name": "pomcpow"}, 10)
    budget = runner.estimate({"name": "sensor_placement", "grid": 10}, {"name": "pomcpow"}, 10**5)
    greedy = runner.estimate({"name": "sensor_placement", "grid": 10}, {"name": "greedy"}, 10)
    assert small["bytes_per_episode"] < grid["bytes_per_episode"] and grid["field"] == "task.grid"
    assert small["bytes_per_episode"] < budget["bytes_per_episode"] and budget["field"] == "budget"
    assert budget["simulations_per_episode"] == 10**5 * 48 and greedy["simulations_per_episode"] == 0


def test_a_sweep_batch_beyond_the_memory_cap_is_refused_naming_batch_size(tmp_path, monkeypatch):
    from pajax import sweep

    monkeypatch.setenv("PAJAX_SWEEP_MEMORY", "2e8")  # a 100 MB cap
    raw = {"name": "big", "runner": "pajax.experiment.runner:run", "tasks": [{"name": "sensor_placement", "grid": 200}],
           "planners": [{"name": "pomcpow"}], "budgets": [10], "seeds": {"start": 0, "count": 8}, "batch_size": 8,
           "output": str(tmp_path / "big.jsonl")}
    spec = sweep.parse_spec(raw)
    with pytest.raises(sweep.SpecError, match=r"\): batch_size: one batch of 8 episode\(s\) needs about [0-9.]+ MB "
                                              r"\([0-9.]+ MB per episode, estimated from task\.grid\), over the cap of "
                                              r"100 MB \(50% of \$PAJAX_SWEEP_MEMORY, 200 MB\); batch_size 2 would "
                                              r"fit$"):
        sweep.check_points(spec, sweep.grid_points(spec))
    sweep.check_points(sweep.parse_spec({**raw, "batch_size": 2}), sweep.grid_points(spec))


def test_make_problem_refuses_a_delta_that_one_placement_uses_to_block_the_grid():
    """make_problem(25, delta=1000) was accepted: no legal action after the first step."""
    from pajax.experiment.sensor_config import make_problem

    with pytest.raises(ValueError, match=r"^task\.delta 1000 lets 1 placement\(s\) block every cell of the 25x25 grid"):
        make_problem(25, delta=1000)
    assert make_problem(25, delta=1000, horizon=1).delta == 1000  # the placement ends the episode
    assert make_problem(10, delta=3).delta == 3  # a few placements can block it: the runner's validate refuses


@pytest.fixture(scope="module")
def sensor_env():
    problem = SensorPlacement(height=5, width=5, length_scale=1.5, delta=1)
    env, belief = problem.reset(jax.random.key(0))
    return problem, problem.env_step(None, env, jnp.int32(12)).env_state, belief  # a sensor at the centre


def test_sensor_env_step_under_jit_marks_a_bad_action_or_a_non_finite_value(sensor_env):
    """Under jit action 2N + 5 returned reward 0 and cell 5's observation, action -1 placed a
    sensor at the last cell, and a NaN value became the valid code 0."""
    from pajax.tasks.sensor_placement import INVALID_CODE

    problem, env, _ = sensor_env
    step = jax.jit(problem.env_step)
    n = problem.num_cells
    for action in (2 * n + 5, -1, 6, n + 18):  # outside [0, 2N) or at a cell next to the sensor at 12
        out = step(None, env, jnp.int32(action))
        assert np.isnan(float(out.reward)) and int(out.obs) == INVALID_CODE, action
        assert not bool(problem.obs_valid(out.obs))
    out = step(None, env.replace(field=env.field.at[3].set(jnp.nan)), jnp.int32(n + 3))
    assert int(out.obs) == INVALID_CODE
    good = step(None, env, jnp.int32(0))
    eager = problem.env_step(None, env, 0)
    assert (int(good.obs), float(good.reward)) == (int(eager.obs), float(eager.reward))
    assert bool(problem.obs_valid(good.obs))


def test_sensor_update_belief_under_jit_marks_the_int32_minimum_and_a_bad_action(sensor_env):
    """-2**31 passed the old abs(obs) <= limit check (abs(INT_MIN) == INT_MIN) and pushed a
    posterior mean to 2e8, unmarked."""
    problem, _, belief = sensor_env
    update = jax.jit(problem.update_belief)
    assert _all_finite(update(belief, jnp.int32(3), jnp.int32(30)))
    for action, obs in ((3, -(2**31)), (3, 31), (-1, 0), (2 * problem.num_cells + 5, 0)):
        assert not _all_finite(update(belief, jnp.int32(action), jnp.int32(obs))), (action, obs)
    with pytest.raises(ValueError, match=r"^obs must be a code in \[-30, 30\], got -2147483648$"):
        problem.update_belief(belief, 3, jnp.int32(-(2**31)))


@pytest.mark.parametrize("obs", [float("nan"), float("inf"), 0.0])
def test_tiger_update_belief_names_a_non_integer_observation(obs):
    """Were "cannot convert float NaN to integer" and an OverflowError (and JAX's "Indexer
    must have integer or boolean type" under jit)."""
    with pytest.raises(ValueError, match=rf"^obs must be an integer observation, 0 \(hear left\) or 1 \(hear right\), "
                                         rf"got {obs!r}$"):
        Tiger().update_belief(jnp.full((2,), 0.5), 0, obs)
    with pytest.raises(ValueError, match=r"^obs must be an integer observation, .* got float32\n"):
        jax.jit(Tiger().update_belief)(jnp.full((2,), 0.5), 0, jnp.float32(obs))


def test_tiger_env_step_under_jit_marks_an_action_outside_the_action_space():
    """Action 7 read the reward table clamped (+10, a made-up observation)."""
    step = jax.jit(Tiger().env_step)
    for action in (7, -1):
        out = step(jax.random.key(0), jnp.int32(0), jnp.int32(action))
        assert np.isnan(float(out.reward)) and int(out.obs) == -1 and not bool(Tiger().obs_valid(out.obs))
    good = step(jax.random.key(0), jnp.int32(0), jnp.int32(2))
    assert float(good.reward) == 10.0 and bool(Tiger().obs_valid(good.obs))
    with pytest.raises(ValueError, match=r"^config \(a policy\) chose action\(s\) \[7\] outside \[0, 3\)"):
        run_episodes(Tiger(), FunctionPolicy(lambda problem, belief: jnp.int32(7)), [0], 1)  # the public path


def test_greedy_under_jit_returns_no_action_for_a_nan_belief_or_a_blocked_grid(sensor):
    """Returned cell 0 (a blocked cell) for both; the public path refuses both."""
    problem, beliefs = sensor
    greedy = jax.jit(jax.vmap(greedy_action, in_axes=(None, 0)), static_argnums=0)
    nan = beliefs.replace(gp=beliefs.gp.replace(mean=beliefs.gp.mean.at[:, 0].set(jnp.nan)))
    blocked = beliefs.replace(blocked=jnp.ones_like(beliefs.blocked))
    assert np.asarray(greedy(problem, nan)).tolist() == [-1, -1]
    assert np.asarray(greedy(problem, blocked)).tolist() == [-1, -1]
    assert np.all(np.asarray(greedy(problem, beliefs)) >= 0)
    with pytest.raises(ValueError, match=r"^beliefs contain NaN or inf in episode\(s\) \[0, 1\]$"):
        FunctionPolicy(greedy_action).act(problem, _keys(2), nan)


@dataclasses.dataclass(frozen=True)
class NanTiger(Tiger):
    """Tiger whose environment hears NaN."""

    def env_step(self, key, env_state, action):
        return super().env_step(key, env_state, action)._replace(obs=jnp.float32(jnp.nan))


@dataclasses.dataclass(frozen=True)
class MinCodeSensor(SensorPlacement):
    """The sensor task whose environment returns the code -2**31."""

    def env_step(self, key, env_state, action):
        return super().env_step(key, env_state, action)._replace(obs=jnp.int32(-(2**31)))


@dataclasses.dataclass(frozen=True)
class NanFieldSensor(SensorPlacement):
    """The sensor task whose true field is NaN."""

    def reset(self, key):
        env, belief = super().reset(key)
        return env.replace(field=jnp.full_like(env.field, jnp.nan)), belief


@pytest.mark.parametrize("problem, message", [
    (NanTiger(), r"obs contains NaN or inf"),  # was JAX's "Indexer must have integer or boolean type"
    (MinCodeSensor(height=5, width=5, length_scale=1.5, delta=1),  # ran on with a mean of 2e8
     r"obs is not an observation MinCodeSensor can give \(MinCodeSensor\.obs_valid; the first: -2147483648\)"),
    (NanFieldSensor(height=5, width=5, length_scale=1.5, delta=1),  # NaN became the valid code 0
     r"obs is not an observation NanFieldSensor can give \(NanFieldSensor\.obs_valid; the first: -2147483648\)"),
], ids=["tiger_nan", "sensor_int32_min", "sensor_nan_field"])
def test_run_episodes_names_an_invalid_observation_and_its_episode(problem, message):
    policy = FunctionPolicy(greedy_action if isinstance(problem, SensorPlacement) else _first_action)
    with pytest.raises(ValueError, match=rf"^{message} in episode\(s\) \[0, 1\] \(seed\(s\) \[3, 4\]\) at step 0$"):
        run_episodes(problem, policy, [3, 4], 2)


# ------------------------------------------------- the shared checks (pajax.checks)
@pytest.mark.parametrize("value", [3.0, np.float64(3.0), True, "3", None])
def test_a_count_is_never_a_float_a_bool_or_a_string(value):
    """check_positive_int took 3.0 unless ``strict``; the grid sizes, a GP belief's capacity
    and the fit's steps all go through it."""
    from pajax.checks import check_positive_int

    with pytest.raises(ValueError, match=rf"^capacity must be a positive integer, got {re.escape(repr(value))}$"):
        check_positive_int(value, "capacity")
    with pytest.raises(ValueError, match=r"^capacity must be a positive integer"):
        gpb.init_belief(gpb.grid_gp("exponential", height=2, width=2, length_scale=1.0, noise_std=0.1), value)
    assert check_positive_int(np.int64(3), "capacity") == 3 and check_positive_int(0, "n", minimum=0) == 0


def test_an_interval_and_a_choice_name_the_field():
    from pajax.checks import check_in, check_one_of

    assert check_in(1, "gamma", 0, 1, low_open=True) == 1.0 and check_one_of("a", "form", ("a", "b")) == "a"
    for value in (0.0, 1.5, "0.5", True, float("nan")):
        with pytest.raises(ValueError, match=r"^gamma must (lie in \(0, 1\]|be a finite number), got "):
            check_in(value, "gamma", 0, 1, low_open=True)
    with pytest.raises(ValueError, match=r"^level must lie in \(0, 1\), got 1\.0$"):
        check_in(1.0, "level", 0, 1, low_open=True, high_open=True)
    with pytest.raises(ValueError, match=r"^form must be one of \('a', 'b'\), got 'c'$"):
        check_one_of("c", "form", ("a", "b"))
