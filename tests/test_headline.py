"""The README's headline, as slow tests: PA-POMCPOW beats the baselines where the paper says.

* Sensor placement, 25×25, 100 simulator calls per step, seeds 10,000–10,007 (not the
  reported seeds 0–99): PA-POMCPOW's mean total reward (the paper's value − 1 reward)
  exceeds each of POMCPOW's, POMCP's and Greedy's by at least ``MARGIN`` (Table 1 shows
  gaps of 9.4–11.6 at this point over 100 seeds).
* Tiger with 1,000 useless no-op actions at the classic γ = 0.95, after three listens
  that all heard the tiger on the left: opening the right door is worth ~9.3 now, every
  other action −1 or worse. PA-POMCPOW's scored set E(h) holds "open right" and it opens
  it in every episode; POMCPOW widens its root over ~300 random actions (k_a N^α_a with
  N = 1,000), mostly no-ops: "open right" is among them with probability ~316/1,003, so
  it opens the right door in well under 3/4 of 16 episodes (P(≥ 12 of 16) < 1e-3 at p =
  0.32).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pajax.experiment import runner
from pajax.problems import Tiger
from pajax.problems.tiger import OPEN_RIGHT
from pajax.search import PAPOMCPOWConfig, POMCPOWConfig, plan

MARGIN = 3.0
SEEDS = list(range(10_000, 10_008))


@pytest.mark.slow
def test_pa_pomcpow_beats_every_baseline_on_the_sensor_task():
    task = {"name": "sensor_placement", "grid": 25}
    means = {}
    for name in ("pa_pomcpow", "pomcpow", "pomcp", "greedy"):
        budget = 1 if name == "greedy" else 100
        records = runner.run(task, {"name": name}, budget, SEEDS)
        means[name] = float(np.mean([r["total_reward"] for r in records]))
    for baseline in ("pomcpow", "pomcp", "greedy"):
        assert means["pa_pomcpow"] > means[baseline] + MARGIN, means


def _after_consistent_listens(n: int, batch: int, accuracy: float = 0.85):
    b = np.array([0.5, 0.5])
    for _ in range(n):
        b = b * np.array([accuracy, 1.0 - accuracy])
        b = b / b.sum()
    return jnp.tile(jnp.asarray(b, jnp.float32), (batch, 1))


@pytest.mark.slow
def test_pa_pomcpow_decides_where_pomcpow_is_swamped_by_useless_actions():
    problem = Tiger(num_extra_actions=1000, gamma=0.95)
    batch = 16
    keys = jax.random.split(jax.random.key(20_000), batch)
    beliefs = _after_consistent_listens(3, batch)
    # c = 100, on the scale of Tiger's rewards (they span 110), for both planners: with
    # c = 1 a first visit whose random rollout opened the wrong door (-100) is never revisited.
    pa = PAPOMCPOWConfig(tree_queries=1000, max_depth=20, c=100.0, lambdas=(0.0, 0.5, 1.0, 2.0))
    actions, stats = plan(problem, pa, keys, beliefs)
    assert np.all(actions == OPEN_RIGHT), actions
    assert all(len(s.root_actions) <= len(pa.lambdas) for s in stats)
    pomcpow = POMCPOWConfig(tree_queries=1000, max_depth=20, c=100.0)
    actions, stats = plan(problem, pomcpow, keys, beliefs)
    assert np.mean(actions == OPEN_RIGHT) < 0.75, actions
    for s in stats:  # the root is swamped: hundreds of children, nearly all no-ops
        root = np.asarray(s.root_actions)
        assert len(root) > 200 and np.mean(root > OPEN_RIGHT) > 0.9
