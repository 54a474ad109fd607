"""Light-dark: continuous observations make POMCP's tree flat and POMCPOW's deeper."""

import dataclasses

import jax
import numpy as np
import pytest
from _shared import reset_batch

from pajax.episodes import run_episodes
from pajax.problems import LightDark
from pajax.search import POMCPConfig, POMCPOWConfig, plan

# The ICAPS-18 light-dark settings of POMCPOW (c = 90, depth 20, k_o = 5, alpha_o = 1/15).
POMCP = POMCPConfig(c=90.0, tree_queries=300, max_depth=20)
POMCPOW = POMCPOWConfig(c=90.0, tree_queries=300, max_depth=20, k_observation=5.0, alpha_observation=1 / 15)


def _initial(batch):
    problem = LightDark()
    keys = jax.random.split(jax.random.key(0), batch)
    return problem, reset_batch(problem, keys)[1], jax.random.split(jax.random.key(1), batch)


def test_pomcp_flat_pomcpow_deeper_batched():
    problem, beliefs, keys = _initial(50)
    _, pomcp = plan(problem, POMCP, keys, beliefs)
    _, pomcpow = plan(problem, POMCPOW, keys, beliefs)
    # every continuous observation is new: one new leaf per simulation, (almost) never
    # revisited (float32 observations can coincide only where the noise is ~1e-4, at x = 10)
    assert all(s.obs_nodes >= 0.95 * s.simulations for s in pomcp)
    assert np.mean([s.mean_depth for s in pomcp]) <= 1.05
    pomcpow_depth = np.mean([s.max_depth for s in pomcpow])
    assert pomcpow_depth >= 2.0
    assert np.mean([s.mean_depth for s in pomcpow]) > 1.2
    assert all(s.obs_nodes < s.simulations for s in pomcpow)  # observation widening reuses


@pytest.mark.slow
def test_pomcpow_returns_exceed_pomcp_over_50_episodes():
    """B = 50 episodes, 1,000 simulations per step, at most 20 steps (~90 s here).

    Measured: POMCPOW -30.9 +- 5.8 vs POMCP -42.5 +- 4.3 (discounted, mean +- s.e.); at
    200-600 simulations per step the two are within noise of each other (about -36)."""
    seeds = list(range(50))
    pomcp_cfg = dataclasses.replace(POMCP, tree_queries=1000)
    pomcpow_cfg = dataclasses.replace(POMCPOW, tree_queries=1000)
    pomcp = run_episodes(LightDark(), pomcp_cfg, seeds, max_steps=20)
    pomcpow = run_episodes(LightDark(), pomcpow_cfg, seeds, max_steps=20)
    assert np.mean([r.discounted_return for r in pomcpow]) > np.mean([r.discounted_return for r in pomcp])
    assert np.mean([s.max_depth for r in pomcpow for s in r.stats]) > np.mean(
        [s.max_depth for r in pomcp for s in r.stats]
    )
