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
