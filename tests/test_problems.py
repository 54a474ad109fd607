"""Tiger and light-dark against float64 NumPy references and Monte Carlo."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats as sps

from pajax.problems import LightDark, LightDarkState, Tiger
from pajax.problems.tiger import LISTEN, OPEN_LEFT, OPEN_RIGHT


def _np_entropy(p):
    p = np.asarray(p, np.float64)
    nz = p[p > 0]
    return -np.sum(nz * np.log(nz))


def test_tiger_belief_update_matches_bayes():
    tiger = Tiger()
    rng = np.random.default_rng(0)
    for _ in range(20):
        p = rng.uniform(0.01, 0.99)
        belief = np.array([p, 1 - p])
        obs = int(rng.integers(2))
        like = np.where(np.arange(2) == obs, 0.85, 0.15)
        expected = belief * like / np.sum(belief * like)
        got = tiger.update_belief(jnp.asarray(belief, jnp.float32), jnp.asarray(LISTEN), jnp.asarray(obs))
        np.testing.assert_allclose(got, expected, rtol=1e-5)
        opened = tiger.update_belief(jnp.asarray(belief, jnp.float32), jnp.asarray(OPEN_LEFT), jnp.asarray(obs))
        np.testing.assert_allclose(opened, [0.5, 0.5])


def test_tiger_step_monte_carlo():
    tiger = Tiger(num_extra_actions=2)
    n = 20000
    keys = jax.random.split(jax.random.key(1), n)
    step = jax.jit(jax.vmap(tiger.step, in_axes=(0, None, None, None)))
    listen = step(keys, None, jnp.asarray(0), jnp.asarray(LISTEN))
    assert np.all(np.asarray(listen.state) == 0)
    assert np.all(np.asarray(listen.reward) == -1.0)
    assert abs(np.mean(np.asarray(listen.obs) == 0) - 0.85) < 0.01
    opened = step(keys, None, jnp.asarray(1), jnp.asarray(OPEN_LEFT))
    assert np.all(np.asarray(opened.reward) == 10.0)
    assert abs(np.mean(np.asarray(opened.state)) - 0.5) < 0.015
    assert abs(np.mean(np.asarray(opened.obs)) - 0.5) < 0.015
    wrong = step(keys[:10], None, jnp.asarray(1), jnp.asarray(OPEN_RIGHT))
    assert np.all(np.asarray(wrong.reward) == -100.0)
    noop = step(keys, None, jnp.asarray(1), jnp.asarray(4))
    assert np.all(np.asarray(noop.state) == 1) and np.all(np.asarray(noop.reward) == -1.0)
    assert abs(np.mean(np.asarray(noop.obs)) - 0.5) < 0.015
    assert tiger.num_actions == 5


def test_tiger_obs_weight_is_the_observation_probability():
    tiger = Tiger()
    for s in (0, 1):
        for o in (0, 1):
            w = float(tiger.obs_weight(None, jnp.asarray(s), jnp.asarray(LISTEN), jnp.asarray(s), jnp.asarray(o)))
            assert w == pytest.approx(0.85 if o == s else 0.15)


def test_tiger_score_terms_brute_force():
    tiger = Tiger(num_extra_actions=1)
    belief = np.array([0.7, 0.3])
    terms = tiger.score_terms(None, jnp.asarray(belief, jnp.float32))
    rewards = np.array([[-1, -100, 10, -1], [-1, 10, -100, -1]], np.float64)
    np.testing.assert_allclose(terms.reward, belief @ rewards, rtol=1e-5)
    gains = []
    for a in range(4):
        acc = 0.85 if a == LISTEN else 0.5
        like = np.array([[acc, 1 - acc], [1 - acc, acc]])  # [S, O]
        p_obs = belief @ like
        post = [belief * like[:, o] / p_obs[o] for o in range(2)]
        gains.append(_np_entropy(belief) - sum(p_obs[o] * _np_entropy(post[o]) for o in range(2)))
    np.testing.assert_allclose(terms.info, gains, atol=1e-5)
    assert np.all(np.asarray(terms.valid))


def test_tiger_rejects_bad_settings():
    with pytest.raises(ValueError, match="listen_accuracy"):
        Tiger(listen_accuracy=1.5)
    with pytest.raises(ValueError, match="num_extra_actions"):
        Tiger(num_extra_actions=-1)
    with pytest.raises(ValueError, match="gamma"):
        Tiger(gamma=0.0)


def test_light_dark_dynamics_and_rewards():
    ld = LightDark()
    key = jax.random.key(0)
    for pos, action, expected in [(0, 0, -10), (5, 1, 4), (-58, 0, -60), (59, 4, 60), (3, 3, 4)]:
        out = ld.step(key, None, LightDarkState(jnp.asarray(pos), jnp.asarray(False)), jnp.asarray(action))
        assert int(out.state.position) == expected and float(out.reward) == -1.0
        assert not bool(out.state.done)
    for pos, reward in [(0, 100.0), (1, -100.0)]:
        out = ld.step(key, None, LightDarkState(jnp.asarray(pos), jnp.asarray(False)), jnp.asarray(2))
        assert float(out.reward) == reward and bool(ld.is_terminal(None, out.state))


def test_light_dark_observation_noise_monte_carlo_and_weight():
    ld = LightDark()
    n = 20000
    keys = jax.random.split(jax.random.key(3), n)
    state = LightDarkState(jnp.asarray(3), jnp.asarray(False))
    out = jax.jit(jax.vmap(ld.step, in_axes=(0, None, None, None)))(keys, None, state, jnp.asarray(3))
    obs = np.asarray(out.obs, np.float64)
    assert abs(obs.mean() - 4.0) < 0.1 and abs(obs.std() - 6.0001) < 0.1
    next_state = LightDarkState(jnp.asarray(4), jnp.asarray(False))
    for o in (4.0, 7.5, -3.0):
        w = float(ld.obs_weight(None, state, jnp.asarray(3), next_state, jnp.asarray(o, jnp.float32)))
        assert w == pytest.approx(sps.norm.pdf(o, 4.0, 6.0001), rel=1e-5)


def test_light_dark_belief_update_matches_numpy_kalman():
    ld = LightDark()
    _, belief = ld.reset(jax.random.key(0))
    np.testing.assert_allclose(belief.cov[0, 0], (61**2 - 1) / 12, rtol=1e-6)
    mean, var = 0.0, (61**2 - 1) / 12
    for action, obs in [(4, 12.0), (1, 8.5), (3, 9.0)]:
        shift = [-10, -1, 0, 1, 10][action]
        mean += shift
        noise = (mean - 10.0) ** 2 + var + 1e-8
        gain = var / (var + noise)
        mean, var = mean + gain * (obs - mean), (1 - gain) * var
        belief = ld.update_belief(belief, jnp.asarray(action), jnp.asarray(obs, jnp.float32))
        np.testing.assert_allclose(belief.mean[0], mean, rtol=1e-4)
        np.testing.assert_allclose(belief.cov[0, 0], var, rtol=1e-4)
    declared = ld.update_belief(belief, jnp.asarray(2), jnp.asarray(0.0, jnp.float32))
    np.testing.assert_allclose(declared.mean, belief.mean)


def test_light_dark_sample_state_is_rounded_gaussian():
    ld = LightDark()
    _, belief = ld.reset(jax.random.key(0))
    belief = type(belief)(mean=jnp.asarray([2.0]), cov=jnp.asarray([[9.0]]))
    keys = jax.random.split(jax.random.key(4), 20000)
    states = jax.jit(jax.vmap(ld.sample_state, in_axes=(0, None)))(keys, belief)
    pos = np.asarray(states.position)
    assert np.all(pos == np.round(pos))
    assert abs(pos.mean() - 2.0) < 0.1
    assert abs(pos.var() - (9.0 + 1 / 12)) < 0.4


def test_light_dark_score_terms():
    ld = LightDark()
    belief = type(ld.reset(jax.random.key(0))[1])(mean=jnp.asarray([0.2]), cov=jnp.asarray([[4.0]]))
    terms = ld.score_terms(None, belief)
    p_goal = sps.norm.cdf(0.5, 0.2, 2.0) - sps.norm.cdf(-0.5, 0.2, 2.0)
    np.testing.assert_allclose(terms.reward, [-1, -1, 100 * (2 * p_goal - 1), -1, -1], rtol=1e-4)
    noise = (0.2 + np.array([-10, -1, 0, 1, 10]) - 10) ** 2 + 4.0
    gain = np.log(1 + 4.0 / noise)  # the paper form: log-det reduction (2x the entropy one)
    gain[2] = 0.0
    np.testing.assert_allclose(terms.info, gain, rtol=1e-3, atol=1e-6)
    assert int(np.argmax(terms.info)) == 4  # moving towards the light tells the most
