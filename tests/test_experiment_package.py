"""The experiment layer, pajax/experiment/: its place in the data flow, the former import
paths of its runner (committed specs and records name them), and a JAX-free sweep."""

from __future__ import annotations

import ast
import json
import os
import pathlib
import shutil
import subprocess
import sys

import pytest

from pajax import sweep
from pajax.experiment import registry, report, runner
from pajax.sweep.backends import MOVED_RUNNERS, current_path, import_callable

ROOT = pathlib.Path(__file__).resolve().parents[1]

# Every runner path that committed specs and records hold under a former module name, and
# the function it names now.
FORMER = {
    "experiments.runner:run": runner.run,
    "experiments.runner:run_agreement": runner.run_agreement,
    "experiments.runner:run_depth": runner.run_depth,
    "experiments.runner:run_first_step": runner.run_first_step,
    "experiments.sensor_runner:run": runner.run,
    "experiments.sensor_runner:run_first_step": runner.run_first_step,
}


@pytest.mark.parametrize("old", sorted(FORMER))
def test_a_former_runner_path_resolves_to_the_same_function(old):
    new = current_path(old)
    assert new.startswith("pajax.experiment.runner:") and new.partition(":")[2] == old.partition(":")[2]
    assert import_callable(old) is FORMER[old] is import_callable(new)
    assert current_path(new) == new  # a current path is left as it is


def test_the_moved_modules_are_one_table_and_the_committed_specs_resolve():
    assert MOVED_RUNNERS == {"experiments.runner": "pajax.experiment.runner",
                             "experiments.sensor_runner": "pajax.experiment.runner"}
    specs = sorted((ROOT / "experiments" / "specs").rglob("*.json")) + sorted((ROOT / "results").rglob("*.json"))
    runners = {json.loads(p.read_text()).get("runner") for p in specs}
    runners.discard(None)
    assert "pajax.experiment.runner:run" in runners
    for path in runners:
        assert callable(import_callable(path)), path
    # the former names live in the table alone (and in this test), not in the code
    names = ("experiments.runner", "experiments.sensor_runner")
    sources = [p for folder in ("pajax", "experiments", "tests") for p in (ROOT / folder).rglob("*.py")]
    holders = {str(p.relative_to(ROOT)) for p in sources if any(n in p.read_text() for n in names)}
    assert holders == {"pajax/sweep/backends.py", "tests/test_experiment_package.py"}


def _tiger_spec(tmp_path, runner_path):
    """The committed Tiger sweep (records of "experiments.runner:run") over a copy of its
    records, under ``runner_path``."""
    raw = json.loads((ROOT / "experiments" / "specs" / "tiger.json").read_text())
    output = tmp_path / "tiger.jsonl"
    if not output.exists():
        shutil.copyfile(ROOT / raw["output"], output)
    return sweep.parse_spec({**raw, "runner": runner_path, "output": str(output)})


@pytest.mark.parametrize("runner_path", ["pajax.experiment.runner:run", "experiments.runner:run",
                                         "experiments.sensor_runner:run"])
def test_a_committed_sweep_resumes_under_either_name_without_running_or_writing(tmp_path, runner_path):
    committed = (ROOT / "results" / "tiger" / "tiger.jsonl").read_bytes()
    assert b'"runner":"experiments.runner:run"' in committed
    spec = _tiger_spec(tmp_path, runner_path)
    assert [(s.done, s.total) for s in sweep.sweep_status(spec)] == [(100, 100)] * 3
    summary = sweep.run_sweep(spec, progress=False)
    assert (summary.total, summary.done_before, summary.ran) == (300, 300, 0)
    assert pathlib.Path(spec.output).read_bytes() == committed  # nothing lost, nothing added


MOVED_TOY = '''
def run(task, planner, budget, seeds):
    return [{"total_reward": float(seed * budget), "steps": 1} for seed in seeds]
'''


def test_records_of_a_former_name_are_the_same_points_as_the_current_names(tmp_path, monkeypatch):
    """Half a sweep under the former name, resumed under the current one (and back): each
    (point, seed) once, none run twice, no record of "another runner"."""
    (tmp_path / "moved_toy_now.py").write_text(MOVED_TOY)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(MOVED_RUNNERS, "moved_toy_then", "moved_toy_now")
    raw = {"name": "moved", "tasks": [{"name": "t"}], "planners": [{"name": "p"}], "budgets": [2, 3],
           "seeds": {"start": 0, "count": 6}, "batch_size": 2, "output": str(tmp_path / "out.jsonl")}
    old = sweep.parse_spec({**raw, "runner": "moved_toy_then:run", "seeds": {"start": 0, "count": 3}})
    assert sweep.run_sweep(old, progress=False).ran == 6
    new = sweep.parse_spec({**raw, "runner": "moved_toy_now:run"})
    assert [s.done for s in sweep.sweep_status(new)] == [3, 3]
    summary = sweep.run_sweep(new, progress=False)
    assert (summary.done_before, summary.ran) == (6, 6)
    again = sweep.parse_spec({**raw, "runner": "moved_toy_then:run"})
    assert sweep.run_sweep(again, progress=False).ran == 0
    records = sweep.read_records(raw["output"])
    assert sorted((r["point"], r["seed"]) for r in records) == sorted(
        {(r["point"], r["seed"]) for r in records})
    assert len(records) == 12
    assert {r["runner"] for r in records} == {"moved_toy_then:run", "moved_toy_now:run"}


def test_the_report_counts_an_episode_under_both_names_once():
    record = {"sweep": "s", "runner": "experiments.runner:run", "task": {"name": "tiger"},
              "planner": {"name": "pomcp"}, "budget": 10, "seed": 0, "total_reward": 1.0}
    renamed = {**record, "runner": "pajax.experiment.runner:run"}
    assert report.drop_duplicates([record, renamed]) == [record]
    other = {**renamed, "runner": "pajax.experiment.runner:run_first_step"}
    assert len(report.drop_duplicates([record, other])) == 2


def test_the_registry_resolves_params_from_at_the_project_root():
    assert (registry.PROJECT_ROOT / "pyproject.toml").is_file()
    assert (registry.PROJECT_ROOT / "experiments" / "specs").is_dir()


def _imports(path: pathlib.Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return names


def test_data_flows_one_way_into_the_experiment_layer():
    """No module of pajax/ below the experiment layer imports it, and none imports the
    scripts of experiments/."""
    for path in (ROOT / "pajax").rglob("*.py"):
        inside = path.is_relative_to(ROOT / "pajax" / "experiment")
        for name in _imports(path):
            assert name.split(".")[0] != "experiments", (path, name)
            assert inside or not name.startswith("pajax.experiment"), (path, name)


@pytest.mark.parametrize("code", [
    "import pajax.sweep, pajax.experiment",
    "import runpy; sys.argv = ['pajax-sweep', '--help']\n"
    "try:\n    runpy.run_module('pajax.sweep', run_name='__main__')\nexcept SystemExit as e:\n    assert e.code == 0",
])
def test_the_sweep_and_its_command_line_import_no_jax(code):
    check = f"import sys\n{code}\nassert 'jax' not in sys.modules, 'jax imported'"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, "-c", check], cwd=ROOT, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_results_hold_outputs_and_their_descriptions_only():
    """No code under results/: scripts live in experiments/, results/ holds what they wrote
    (records, tables, figures, logs) and the READMEs that name the commands."""
    outputs = {".csv", ".json", ".jsonl", ".log", ".md", ".npz", ".png", ".txt"}
    files = [p for p in (ROOT / "results").rglob("*") if p.is_file()]
    assert files
    others = sorted(str(p.relative_to(ROOT)) for p in files if p.suffix not in outputs)
    assert others == []


@pytest.mark.parametrize("run", ["run_depth", "run_agreement"])
def test_a_runner_that_needs_a_search_refuses_a_policy(run):
    """A policy (Greedy) is told apart from a planner by the Policy protocol, before any work."""
    with pytest.raises(ValueError, match="greedy does not search"):
        getattr(runner, run)({"name": "sensor_placement", "grid": 10}, {"name": "greedy"}, 10, [0])


def test_the_agreement_diagnostic_refuses_a_policy():
    from pajax.experiment.diagnostics import repeated_searches
    from pajax.policies import FunctionPolicy

    with pytest.raises(ValueError, match="FunctionPolicy does not search"):
        repeated_searches(None, FunctionPolicy(lambda problem, belief: 0), [0, 1])
