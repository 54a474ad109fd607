"""The README's main job (`python -m experiments.table1 --quick`) runs and prints its table."""

import subprocess
import sys

import pytest


@pytest.mark.slow
def test_quick_table1_prints_all_four_planners(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "experiments.table1", "--quick", "--seeds", "1",
         "--out-dir", str(tmp_path), "--no-progress"],
        capture_output=True, text=True, timeout=600, check=True,
    ).stdout
    header = next(line for line in out.splitlines() if line.startswith("| Task | Calls"))
    assert header.split("|")[3:7] == [" PA-POMCPOW ", " POMCPOW ", " POMCP ", " Greedy "]
    row = next(line for line in out.splitlines() if line.startswith("| 25×25 | 100 |"))
    assert row.count("(n=1)") == 4
