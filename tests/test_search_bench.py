"""The search benchmark's smoke run ends with one JSON line of its figures."""

import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.slow  # end-to-end script run; CI runs it with -m slow
def test_bench_search_quick_prints_json_last():
    out = subprocess.run(
        [sys.executable, str(ROOT / "experiments" / "bench_search.py"), "--quick", "--tree-parallel", "1", "2"],
        capture_output=True, text=True, check=True, timeout=600, cwd=ROOT,
    )
    last = out.stdout.strip().splitlines()[-1]
    figures = json.loads(last)["us_per_sim"]
    assert set(figures) == {"tiger", "light_dark", "tiger_10k"}
    for by_planner in figures.values():
        assert set(by_planner) == {"pomcp", "pomcpow", "pa_pomcpow"}
        for by_batch in by_planner.values():
            assert set(by_batch) == {"B1", "B4"}
            assert all(v > 0 for v in by_batch.values())
    assert "| problem | planner |" in out.stdout
    parallel = json.loads(last)["tree_parallel_us_per_sim"]
    assert set(parallel) == {"W2"}
    assert {p: set(v) for p, v in parallel["W2"].items()} == {p: set(v) for p, v in figures.items()}
    assert all(us > 0 for by_planner in parallel["W2"].values() for us in by_planner.values())
