"""experiments.report against NumPy means and standard errors of synthetic records."""

import numpy as np
import pytest

from experiments import report


def _records(rng):
    records = []
    for planner, budget, shift in (("pa_pomcpow", 100, 2.0), ("pomcp", 100, 0.0),
                                   ("greedy", 1, 1.0)):
        for seed in range(7):
            records.append({
                "task": {"name": "sensor_placement", "grid": 25},
                "planner": {"name": planner}, "budget": budget, "seed": seed,
                "total_reward": float(shift + rng.normal()),
                "planning_time_s": [0.5, 0.25], "simulations": [budget, budget],
                "first_step": {"max_depth": int(rng.integers(1, 9))},
            })
    return records


def test_score_table_matches_numpy():
    records = _records(np.random.default_rng(0))
    table = report.score_table(records)
    for planner in ("pa_pomcpow", "pomcp", "greedy"):
        values = np.array([r["total_reward"] for r in records if r["planner"]["name"] == planner])
        expected = f"{values.mean():.2f} ± {values.std(ddof=1) / np.sqrt(len(values)):.2f} (n=7)"
        assert expected in table


def test_timing_and_mean_se():
    records = _records(np.random.default_rng(1))
    timing = report.timing_table(records)
    assert f"{1e3 * 0.75 / 200:.3f}" in timing  # PA row: 0.75 s over 200 simulations
    mean, se, n = report.mean_se([1.0, 2.0, 4.0])
    assert n == 3 and np.isclose(mean, 7 / 3)
    assert np.isclose(se, np.std([1.0, 2.0, 4.0], ddof=1) / np.sqrt(3))


def test_first_step_records_feed_only_the_depth_table():
    episodes = _records(np.random.default_rng(2))
    first = [{**r, "scope": "first_step", "total_reward": 1e6, "budget": 500,
              "first_step": {"max_depth": 40}}
             for r in episodes if r["planner"]["name"] != "greedy"]
    text = report.full_report(episodes + first)
    assert "1000000" not in text  # first-step records stay out of the score table
    depth = text.split("Max tree depth")[1].split("Planning time")[0]
    assert "40.00 ± 0.00 (n=7)" in depth
    assert f"{1e3 * 0.75 / 200:.3f}" in text.split("Planning time")[1]


def test_planner_overrides_are_separate_columns():
    records = _records(np.random.default_rng(3))
    tuned = [{**r, "planner": {"name": "pomcp", "c": 2.0}, "total_reward": 100.0 + i}
             for i, r in enumerate(records) if r["planner"]["name"] == "pomcp"]
    table = report.score_table(records + tuned)
    assert "pomcp (c=2.0)" in table.splitlines()[0]
    values = np.array([r["total_reward"] for r in tuned])
    assert f"{values.mean():.2f} ± {values.std(ddof=1) / np.sqrt(len(values)):.2f}" in table


def test_loss_table_negates_the_total_reward_and_names_it():
    records = _records(np.random.default_rng(4))
    default = report.full_report(records)
    assert default.startswith("## Scores (total reward, mean ± SE)")
    assert report.full_report(records, "total_reward") == default
    loss = report.full_report(records, "loss")
    assert loss.startswith("## Scores (loss = −total reward, mean ± SE)")
    for planner in ("pa_pomcpow", "pomcp", "greedy"):
        values = -np.array([r["total_reward"] for r in records if r["planner"]["name"] == planner])
        assert f"{values.mean():.2f} ± {values.std(ddof=1) / np.sqrt(len(values)):.2f} (n=7)" in loss
    assert loss.split("Planning time")[1] == default.split("Planning time")[1]
    with pytest.raises(ValueError, match="^score"):
        report.score_table(records, "regret")


def test_report_command_line_score_option(tmp_path, capsys):
    import json

    path = tmp_path / "records.jsonl"
    records = _records(np.random.default_rng(5))
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    assert report.main([str(path), "--score", "loss", "--out", str(tmp_path / "t.md")]) == 0
    printed = capsys.readouterr().out
    assert "loss = −total reward" in printed and (tmp_path / "t.md").read_text().strip() == printed.strip()
