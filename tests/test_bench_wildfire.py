"""The wildfire benchmark's smoke run ends with one JSON line of its figures."""

import json
import subprocess
import sys

import pytest


@pytest.mark.slow  # end-to-end script run; CI runs it with -m slow
def test_bench_wildfire_quick_prints_json_last():
    out = subprocess.run([sys.executable, "-m", "experiments.bench_wildfire", "--quick", "--profile"],
                         capture_output=True, text=True, check=True, timeout=600)
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    for planner in ("pa_pomcpow", "pomcpow", "pomcp"):
        assert figures[f"{planner}_B1_ms"] > 0 and figures[f"{planner}_B2_ms"] > 0
        parts = figures[f"profile_{planner}_B2_ms"]
        assert set(parts) == {"sample", "step", "rollout", "scoring", "host", "total"}
        assert parts["rollout"] > 0 and parts["step"] > 0
        assert abs(sum(v for k, v in parts.items() if k != "total") - parts["total"]) < 1e-9
    assert figures["profile_pa_pomcpow_B2_ms"]["scoring"] > 0  # the roots are scored
    assert figures["ratio_pa_pomcpow"] == pytest.approx(figures["pa_pomcpow_B2_ms"] / figures["pomcpow_B2_ms"])
    assert figures["load_avg_1min"] >= 0 and figures["queries"] == 10
    assert "| planner | B = 1 | B = 2 |" in out.stdout
