"""The README's main job (`python -m experiments.table1 --quick`) runs and prints its table;
the notebooks' extra is what the README says."""

import os
import subprocess
import sys
import tomllib

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_quick_table1_prints_all_four_planners_and_cleans_up(tmp_path):
    temp = tmp_path / "tmp"
    temp.mkdir()
    out = subprocess.run(
        [sys.executable, "-m", "experiments.table1", "--quick", "--seeds", "1", "--no-progress"],
        capture_output=True, text=True, timeout=600, check=True, env={**os.environ, "TMPDIR": str(temp)},
    ).stdout
    header = next(line for line in out.splitlines() if line.startswith("| Task | Calls"))
    assert header.split("|")[3:7] == [" PA-POMCPOW ", " POMCPOW ", " POMCP ", " Greedy "]
    row = next(line for line in out.splitlines() if line.startswith("| 25×25 | 100 |"))
    assert row.count("(n=1)") == 4
    assert out.strip().splitlines()[-1].startswith(f"The records were written to a temporary folder, {temp}")
    assert "now removed (--out-dir DIR keeps them)" in out
    assert list(temp.iterdir()) == []  # nothing left behind


def test_the_notebooks_extra_installs_jupyter_and_the_readme_says_how_to_open_them():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        extras = tomllib.load(f)["project"]["optional-dependencies"]
    assert any(dep.split(">")[0].split("=")[0].strip() == "jupyter" for dep in extras["notebooks"])
    readme = open(os.path.join(ROOT, "README.md")).read()
    assert "pip install -e '.[notebooks]'" in readme and "jupyter lab notebooks/" in readme
