"""experiments/figure3.py: runs on a tiny grid; the PNG exists; the JSON's actions are valid.

References: the valid actions at each panel step are recomputed by brute force from the
episode's earlier placements (Chebyshev distance > delta in NumPy), and the episode's
actions are compared with :func:`pajax.episodes.run_episodes` for the same seed (the
step-by-step loop of the figure against the library's lockstep loop).
"""

from __future__ import annotations

import json

import matplotlib.image as mpimg
import numpy as np
import pytest

from experiments import figure3
from pajax.episodes import run_episodes
from pajax.experiment.sensor_config import make_planner, make_problem

GRID, BUDGET, STEPS, MAX_STEPS = 12, 24, (0, 2, 3), 4


@pytest.fixture(scope="module")
def figure(tmp_path_factory):
    out = tmp_path_factory.mktemp("figure3") / "fig.png"
    argv = ["--grid", str(GRID), "--budget", str(BUDGET), "--steps", *map(str, STEPS),
            "--max-steps", str(MAX_STEPS), "--out", str(out)]
    figure3.main(figure3._parse(argv), argv)
    with open(out.with_suffix(".json")) as f:
        return out, json.load(f)


def _blocked_before(actions, step: int, num_cells: int, width: int, delta: int) -> np.ndarray:
    """[N] bool cells within delta (Chebyshev) of a sensor placed before ``step``."""
    rows, cols = np.divmod(np.arange(num_cells), width)
    blocked = np.zeros(num_cells, bool)
    for a in actions[:step]:
        if a < num_cells:
            r, c = divmod(a, width)
            blocked |= (np.abs(rows - r) <= delta) & (np.abs(cols - c) <= delta)
    return blocked


def test_png_is_written(figure):
    out, _ = figure
    image = mpimg.imread(out)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 4 * image.shape[0] // 2


def test_sidecar_records_command_and_config(figure):
    _, record = figure
    assert "--grid 12" in record["command"]
    assert record["config"]["grid"] == GRID and record["config"]["budget"] == BUDGET
    assert record["task"]["height"] == GRID and record["planner"]["tree_queries"] == BUDGET
    assert [p["step"] for p in record["panels"]] == list(STEPS)


def test_root_actions_are_valid_actions_of_the_episode(figure):
    _, record = figure
    n, delta = record["num_cells"], record["task"]["delta"]
    actions = record["episode"]["actions"]
    assert n == GRID * GRID and len(actions) == MAX_STEPS
    for panel in record["panels"]:
        root = np.asarray(panel["root_actions"])
        assert root.size >= 1 and len(set(root.tolist())) == root.size
        assert np.all((root >= 0) & (root < 2 * n))
        blocked = _blocked_before(actions, panel["step"], n, GRID, delta)
        assert not blocked[root % n].any(), f"step {panel['step']}: a root action is blocked"
        assert panel["action"] == actions[panel["step"]]
        assert panel["action"] in root.tolist()
        assert 1 <= sum(panel["root_n"]) <= BUDGET
        placed = [a for a in actions[: panel["step"]] if a < n]
        assert sorted(panel["placed_cells"]) == sorted(placed)


def test_episode_matches_run_episodes(figure):
    _, record = figure
    problem = make_problem(GRID)
    config = make_planner("pa_pomcpow", BUDGET)
    (episode,) = run_episodes(problem, config, [record["config"]["seed"]], MAX_STEPS)
    assert episode.actions == record["episode"]["actions"]
    np.testing.assert_allclose(episode.rewards, record["episode"]["rewards"], atol=1e-6)


def test_bad_config_raises():
    with pytest.raises(ValueError, match="steps"):
        figure3.Config(steps=())
    with pytest.raises(ValueError, match="max_steps"):
        figure3.Config(steps=(0, 5), max_steps=3)
    with pytest.raises(ValueError, match="budget"):
        figure3.Config(budget=0)
