"""The sensor benchmark runs and ends with one JSON line of positive figures."""

import json
import subprocess
import sys

import pytest


@pytest.mark.slow  # end-to-end script run; CI runs it with -m slow
def test_bench_sensor_quick_prints_json_last():
    out = subprocess.run([sys.executable, "-m", "experiments.bench_sensor", "--quick"],
                         capture_output=True, text=True, check=True, timeout=600)
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    row = figures["ms_per_sim"]["12"]
    assert all(row[p] > 0 for p in ("pa_pomcpow", "pomcpow", "pomcp"))
    assert abs(row["pa_over_pomcpow"] - row["pa_pomcpow"] / row["pomcpow"]) < 1e-9


@pytest.mark.slow  # end-to-end script run; CI runs it with -m slow
def test_bench_sensor_presets_time_each_protocol_in_one_run():
    out = subprocess.run([sys.executable, "-m", "experiments.bench_sensor", "--quick", "--presets", "paper",
                          "recommended"], capture_output=True, text=True, check=True, timeout=600)
    lines = out.stdout.strip().splitlines()
    figures = json.loads(lines[-1])
    assert set(figures["by_preset"]) == {"paper", "recommended"}
    assert figures["by_batch"] == figures["by_preset"]["paper"]
    for preset, by_batch in figures["by_preset"].items():
        for batch in ("B1", "B4"):
            row = by_batch[batch]["12"]
            assert all(row[p] > 0 for p in ("pa_pomcpow", "pomcpow", "pomcp")), (preset, batch)
        assert sum(f"| 12x12 | {preset} |" in line for line in lines) == 2


def test_bench_sensor_rejects_an_unknown_preset():
    out = subprocess.run([sys.executable, "-m", "experiments.bench_sensor", "--quick", "--presets", "paperz"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "--presets: expected names from" in out.stderr and "paperz" in out.stderr


@pytest.mark.slow  # end-to-end script run; CI runs it with -m slow
def test_bench_sensor_times_b1_with_tree_parallel_workers():
    out = subprocess.run([sys.executable, "-m", "experiments.bench_sensor", "--quick", "--tree-parallel", "1", "2"],
                         capture_output=True, text=True, check=True, timeout=600)
    lines = out.stdout.strip().splitlines()
    figures = json.loads(lines[-1])
    row = figures["by_batch"]["B1"]["12"]
    assert all(row[p + end] > 0 for p in ("pa_pomcpow", "pomcpow", "pomcp") for end in ("", "_W2"))
    assert abs(row["pa_over_pomcpow_W2"] - row["pa_pomcpow_W2"] / row["pomcpow_W2"]) < 1e-9
    assert "pomcp_W2" not in figures["by_batch"]["B4"]["12"]  # W > 1 at B = 1 only
    assert sum("| 12x12 | paper | 1 W=2 |" in line for line in lines) == 1


def test_bench_sensor_rejects_a_bad_tree_parallel():
    out = subprocess.run([sys.executable, "-m", "experiments.bench_sensor", "--quick", "--tree-parallel", "0"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "--tree-parallel: expected positive integers" in out.stderr


@pytest.mark.slow  # end-to-end script run; CI runs it with -m slow
def test_bench_sensor_profile_splits_the_step_and_prices_a_scored_node():
    out = subprocess.run([sys.executable, "-m", "experiments.bench_sensor", "--quick", "--profile"],
                         capture_output=True, text=True, check=True, timeout=600)
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    queries = figures["queries"]
    for batch in (1, 4):
        parts = figures["profile_pa_pomcpow_ms"][f"12_B{batch}"]
        assert abs(sum(parts[k] for k in ("sample", "step", "rollout", "scoring", "host")) - parts["total"]) < 1e-9
        assert parts["scored_nodes"] >= batch  # every root is scored
        scoring_ms = parts["scoring"] * queries * batch  # back from ms per simulation per episode
        assert parts["ms_per_scored_node"] == pytest.approx(scoring_ms / parts["scored_nodes"])
