"""The regression panel (experiments.regress): its statistics, its points, and a small
panel run on the committed records (slow), which passes on today's code and fails when a
planner bug is planted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments import regress
from pajax.sweep import read_records


@pytest.mark.parametrize("dof", [15, 31, 63, 99])
@pytest.mark.parametrize("level", [0.05, 0.01, 0.01 / 16, 0.01 / 56])
def test_t_critical_matches_scipy(level, dof):
    from scipy import stats

    exact = stats.t.ppf(1.0 - level / 2.0, dof)
    assert abs(regress.t_critical(level, dof) - exact) < 2e-3 * exact


def test_every_tier_has_enough_seeds_for_the_critical_values_accuracy():
    assert min(n for tier in regress.TIERS.values() for n in tier["seeds"].values()) >= 16


@pytest.mark.parametrize("level, dof, field", [(0.0, 5, "level"), (1.0, 5, "level"), (0.01, 0, "dof")])
def test_t_critical_names_a_bad_argument(level, dof, field):
    with pytest.raises(ValueError, match=field):
        regress.t_critical(level, dof)


def test_paired_test_against_a_float64_reference():
    rng = np.random.default_rng(5)
    d = rng.normal(0.3, 1.0, size=40)
    got = regress.paired_test(d.tolist(), 3.0)
    se = d.std(ddof=1) / math.sqrt(len(d))
    assert got["mean"] == pytest.approx(d.mean(), rel=1e-12) and got["se"] == pytest.approx(se, rel=1e-12)
    assert got["t"] == pytest.approx(d.mean() / se, rel=1e-12)
    assert got["passes"] == (abs(d.mean() / se) <= 3.0)


def test_paired_test_without_spread():
    assert regress.paired_test([0.0] * 10, 3.0)["passes"]  # bit-identical reruns
    shifted = regress.paired_test([-1.0] * 10, 3.0)  # e.g. a reward off by one in every episode
    assert not shifted["passes"] and shifted["t"] == -math.inf
    with pytest.raises(ValueError, match="differences"):
        regress.paired_test([1.0], 3.0)


def test_paired_test_false_alarm_rate_under_the_null():
    """Differences of a reordering are symmetric around 0 (most are exactly 0): at the
    panel's critical value, t exceeds it in about alpha / K of the draws."""
    rng = np.random.default_rng(11)
    critical = regress.t_critical(0.05, 31)
    fails = 0
    for _ in range(2000):
        d = rng.normal(size=32) * (rng.random(32) < 0.5)  # half the episodes unchanged
        fails += not regress.paired_test(d.tolist(), critical)["passes"]
    assert 0.02 < fails / 2000 < 0.08


def _record(seed, reward, nodes, actions=(1, 2)):
    return {"seed": seed, "total_reward": reward, "steps": len(actions), "actions": list(actions),
            "nodes": list(nodes), "max_depth": [1] * len(nodes), "mean_depth": [1.0 + seed / 10] * len(nodes),
            "scored_nodes": [0] * len(nodes), "first_step": {"root_n": [seed + 1, 3]}}


def test_compare_pairs_by_seed_and_tests_both_figures():
    point = regress.POINTS[0]
    committed = [_record(s, float(s), [10, 12]) for s in range(8)]
    same = [dict(r) for r in reversed(committed)]  # order does not matter
    result = regress.compare(point, same, committed, 3.0)
    assert result["passes"] and result["identical"] == 8 and result["score"]["mean"] == 0.0
    bigger = [_record(s, float(s), [20, 24]) for s in range(8)]  # the trees grew, the scores did not
    result = regress.compare(point, bigger, committed, 3.0)
    assert not result["passes"] and result["score"]["passes"] and not result["nodes"]["passes"]
    assert result["depth"]["passes"] and result["depth"]["mean"] == 0.0
    assert result["nodes"]["mean"] == pytest.approx(11.0)
    with pytest.raises(ValueError, match="lacks seed"):
        regress.compare(point, [_record(99, 0.0, [1])], committed, 3.0)


def test_the_panel_covers_what_it_says():
    names = {p.name for p in regress.POINTS}
    for grid in (25, 100):
        for planner in regress.PLANNER_NAMES:
            for budget in (100, 1000):
                assert f"t1-g{grid}-{planner}-{budget}" in names
    assert "t2-pa_pomcpow-100" in names
    assert {f"tiger-{p}-{b}" for p in regress.PLANNER_NAMES for b in (100, 1000)} <= names
    quick = regress.select("quick")
    assert {(p.task["name"], p.budget) for p, _ in quick} == {
        ("sensor_placement", 100), ("wildfire", 100), ("tiger", 100), ("tiger", 1000)} and len(quick) == 13
    assert len(regress.select("full")) == len(regress.POINTS)
    assert regress.select("full", ["tiger-pomcp-100"])[0][1] == tuple(range(64))
    assert regress.select("quick", ["tiger-pomcp-1000"])[0][1] == tuple(range(16))


def test_every_point_has_its_committed_records_at_the_full_tiers_seeds():
    for point, seeds in regress.select("full"):
        records = regress._reference(point, seeds)
        assert sorted(r["seed"] for r in records) == list(seeds), point.name


@pytest.mark.parametrize("tier, only, field", [("medium", (), "tier"), ("quick", ("t1-g30-pomcp-100",), "only")])
def test_select_names_a_bad_argument(tier, only, field):
    with pytest.raises(ValueError, match=field):
        regress.select(tier, only)


def test_cli_exits_2_on_a_bad_point(capsys):
    assert regress.main(["--only", "nowhere"]) == 2
    assert "only: unknown point" in capsys.readouterr().err


SMALL_PANEL = ("t1-g25-pomcpow-100", "tiger-pomcp-100", "tiger-pa_pomcpow-100")


@pytest.mark.slow
def test_small_panel_passes_on_this_code(tmp_path):
    summary = regress.run_panel("quick", SMALL_PANEL, tmp_path, progress=False)
    assert summary["passes"], summary["failed"]
    assert all(r["n"] >= 16 for r in summary["points"])
    # the reruns were kept as sweep outputs: a second call resumes them and runs nothing
    files = sorted(tmp_path.rglob("*.jsonl"))
    assert len(files) == len(SMALL_PANEL) and all(len(read_records(f)) >= 16 for f in files)


@pytest.mark.slow
def test_small_panel_fails_on_a_planted_backup_bug(tmp_path, monkeypatch):
    """The backup without its discount (``R = r + R`` for ``R = r + gamma R``, a one-line
    bug, planted by calling the real backup with gamma = 1): the panel must fail at both
    Tiger points, where 20-step rollouts make the discount matter."""
    from pajax.search.tree import Tree

    backup = Tree.backup

    def undiscounted(self, path, value, discount, *args, **kwargs):
        return backup(self, path, value, 1.0, *args, **kwargs)

    monkeypatch.setattr(Tree, "backup", undiscounted)
    points = ("tiger-pomcp-100", "tiger-pomcpow-100")
    summary = regress.run_panel("quick", points, tmp_path, progress=False)
    assert not summary["passes"] and set(summary["failed"]) == set(points)
