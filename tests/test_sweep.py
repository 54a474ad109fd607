"""Tests of pajax.sweep: exactly-once records, resuming after kills, validation, CLI.

The runner is a toy module written to a temporary directory: its records are a
deterministic function of (task, planner, budget, seed), computed here again as the
reference, and it logs every call to the file named by $SWEEP_TOY_CALLS.
"""

from __future__ import annotations

import datetime
import errno
import hashlib
import json
import os
import re
import resource
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

import pajax
from pajax import sweep
from pajax.sweep import provenance
from pajax.sweep.backends import RunnerError
from pajax.sweep.store import OutputLockedError, open_output, read_records

TOY_MODULE = "sweep_toy"
TOY_SOURCE = '''
import hashlib, json, os, time
import numpy as np

def figures(task, planner, budget, seed):
    """Deterministic episode figures of one (task, planner, budget, seed)."""
    text = json.dumps([task, planner, budget, seed], sort_keys=True)
    digest = hashlib.sha256(text.encode()).digest()
    u = int.from_bytes(digest[:8], "little") / 2**64
    steps = 1 + digest[8] % 5
    return {
        "total_reward": u * budget,
        "discounted_return": 0.9 * u,
        "steps": steps,
        "planning_time_s": [u / (i + 1) for i in range(steps)],
        "simulations": budget * steps,
        "nodes": int(digest[9]) + budget,
        "max_depth": int(digest[10] % 7),
        "pad": "x" * task.get("pad", 0),
    }

def run(task, planner, budget, seeds):
    calls = os.environ.get("SWEEP_TOY_CALLS")
    if calls:
        line = json.dumps({"task": task, "planner": planner, "budget": budget,
                           "seeds": seeds})
        with open(calls, "a") as handle:
            handle.write(line + "\\n")
    time.sleep(task.get("sleep", 0.0))
    if task.get("fail_seed") in seeds:
        raise RuntimeError("toy runner failure")
    records = [figures(task, planner, budget, seed) for seed in seeds]
    if task.get("numpy"):
        records = [{k: np.asarray(v) if k != "pad" else v for k, v in r.items()}
                   for r in records]
    return records[:-1] if task.get("short") else records

def validate(task, planner, budget):
    if "bad" in planner:
        raise ValueError(f"planner option bad={planner['bad']!r} is not allowed")

def reject_budget_10(task, planner, budget):
    if budget == 10:
        raise ValueError("rejected by reject_budget_10")

def run_with_validator(task, planner, budget, seeds):
    return run(task, planner, budget, seeds)

run_with_validator.validate = reject_budget_10

def resolved(task, planner, budget):
    """Resolved settings: the point plus a default that $SWEEP_TOY_DEFAULT can change."""
    return {"task": {"default": float(os.environ.get("SWEEP_TOY_DEFAULT", "1.0")), **task},
            "planner": planner, "budget": budget}

def run_resolved(task, planner, budget, seeds):
    return run(task, planner, budget, seeds)

run_resolved.validate = resolved

def run_with_progress(task, planner, budget, seeds, progress=None):
    steps = 4 * len(seeds)
    for done in range(1, steps + 1):
        time.sleep(0.01)
        progress(done, steps)
    return run(task, planner, budget, seeds)

def sized(task, planner, budget):
    """The sizes of one episode, as the task dict says."""
    return {"bytes_per_episode": task.get("bytes", 0), "simulations_per_episode": budget * task.get("steps", 0),
            "field": "task.bytes"}

def run_sized(task, planner, budget, seeds):
    return run(task, planner, budget, seeds)

run_sized.estimate = sized

def run_renamed(task, planner, budget, seeds):
    """``run`` under a new name: its records are this runner's."""
    return run(task, planner, budget, seeds)

run_renamed.aliases = ("sweep_toy:run",)
'''
SWEEP_FIELDS = (
    "sweep", "point", "runner", "task", "planner", "budget", "seed", "settings", "code",
    "pajax_version", "timestamp", "host", "allow_mixed",
)  # fmt: skip


@pytest.fixture(scope="session")
def toy_dir(tmp_path_factory):
    """A directory holding the toy runner module, on sys.path for this session."""
    directory = tmp_path_factory.mktemp("toy")
    (directory / f"{TOY_MODULE}.py").write_text(TOY_SOURCE)
    sys.path.insert(0, str(directory))
    yield directory
    sys.path.remove(str(directory))


@pytest.fixture
def toy(toy_dir):
    """The toy runner module (the reference for every record's figures)."""
    import importlib

    return importlib.import_module(TOY_MODULE)


@pytest.fixture
def calls_file(tmp_path, monkeypatch):
    path = tmp_path / "calls.jsonl"
    monkeypatch.setenv("SWEEP_TOY_CALLS", str(path))
    return path


def make_raw(tmp_path, **changes):
    """A valid raw spec: 2 tasks x 2 planners x 2 budgets x 5 seeds, B = 2."""
    raw = {
        "name": "toy_sweep",
        "runner": f"{TOY_MODULE}:run",
        "tasks": [{"name": "grid", "size": 3}, {"name": "fire", "wind": 0.5}],
        "planners": [{"name": "pomcp"}, {"name": "pa_pomcpow", "lambdas": [0.0, 1.0]}],
        "budgets": [10, 100],
        "seeds": {"start": 3, "count": 5},
        "batch_size": 2,
        "output": str(tmp_path / "out" / "sweep.jsonl"),
    }
    raw.update(changes)
    return raw


def write_spec(tmp_path, raw, name="spec.json"):
    path = tmp_path / name
    path.write_text(json.dumps(raw))
    return path


def expected_seeds(raw):
    seeds = raw["seeds"]
    if isinstance(seeds, dict):
        return list(range(seeds["start"], seeds["start"] + seeds["count"]))
    return list(seeds)


def reference_point_id(task, planner, budget):
    """Independent reference: SHA-256 of the key-sorted, compact JSON."""
    text = json.dumps(
        {"budget": budget, "planner": planner, "task": task},
        sort_keys=True,
        separators=(",", ":"),
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def expected_episodes(raw):
    """{(point id, seed): (task, planner, budget)} over the whole grid."""
    return {
        (reference_point_id(t, p, b), s): (t, p, b)
        for t in raw["tasks"]
        for p in raw["planners"]
        for b in raw["budgets"]
        for s in expected_seeds(raw)
    }


def check_exactly_once(records, raw, toy, episodes=None):
    """Every expected episode appears once, with the toy runner's figures."""
    episodes = expected_episodes(raw) if episodes is None else episodes
    keys = [(r["point"], r["seed"]) for r in records]
    assert len(keys) == len(set(keys)), "a record was written twice"
    assert set(keys) == set(episodes), "records are missing or unexpected"
    for record in records:
        task, planner, budget = episodes[(record["point"], record["seed"])]
        figures = {k: v for k, v in record.items() if k not in SWEEP_FIELDS}
        assert figures == toy.figures(task, planner, budget, record["seed"])
        assert (record["task"], record["planner"], record["budget"]) == (
            task, planner, budget)  # fmt: skip
        assert record["sweep"] == raw["name"] and record["runner"] == raw["runner"]


def read_calls(path):
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines()]


def sweep_command(spec_path, *args):
    return [sys.executable, "-m", "pajax.sweep", "run", str(spec_path),
            "--no-progress", *args]  # fmt: skip


def subprocess_env(toy_dir, calls_file):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(toy_dir), *filter(None, [env.get("PYTHONPATH")])]
    )
    env["SWEEP_TOY_CALLS"] = str(calls_file)
    return env


# ---------------------------------------------------------------------------------
# Full sweeps, batching and filters.


def test_full_sweep_writes_each_episode_once(tmp_path, toy, calls_file):
    raw = make_raw(tmp_path)
    before = datetime.datetime.now(datetime.UTC).replace(microsecond=0)
    summary = sweep.run_sweep(sweep.parse_spec(raw), progress=False)
    records = read_records(raw["output"])
    check_exactly_once(records, raw, toy)
    assert summary == (40, 0, 40, raw["output"])
    for record in records:
        assert record["pajax_version"] == pajax.__version__
        assert record["host"] == socket.gethostname()
        stamp = datetime.datetime.fromisoformat(record["timestamp"])
        assert before <= stamp <= datetime.datetime.now(datetime.UTC)


def test_rerun_of_a_finished_sweep_runs_nothing(tmp_path, toy, calls_file):
    spec = sweep.parse_spec(make_raw(tmp_path))
    sweep.run_sweep(spec, progress=False)
    contents, calls = open(spec.output, "rb").read(), len(read_calls(calls_file))
    summary = sweep.run_sweep(spec, progress=False)
    assert (summary.ran, summary.done_before) == (0, 40)
    assert open(spec.output, "rb").read() == contents
    assert len(read_calls(calls_file)) == calls


@pytest.mark.parametrize("batch_size", [1, 3, 5, 8])
def test_runner_gets_at_most_batch_size_seeds_of_one_point(
    tmp_path, toy, calls_file, batch_size
):
    raw = make_raw(tmp_path, batch_size=batch_size)
    sweep.run_sweep(sweep.parse_spec(raw), progress=False)
    calls = read_calls(calls_file)
    seeds = expected_seeds(raw)
    assert all(1 <= len(c["seeds"]) <= batch_size for c in calls)
    n_points = len(raw["tasks"]) * len(raw["planners"]) * len(raw["budgets"])
    assert len(calls) == n_points * -(-len(seeds) // batch_size)
    called = [(reference_point_id(c["task"], c["planner"], c["budget"]), s)
              for c in calls for s in c["seeds"]]  # fmt: skip
    assert sorted(called) == sorted(expected_episodes(raw))
    check_exactly_once(read_records(raw["output"]), raw, toy)


def test_batches_go_seed_chunk_first(tmp_path, toy):
    spec = sweep.parse_spec(make_raw(tmp_path, batch_size=2))
    points = sweep.grid_points(spec)
    done = {(points[0].point_id, 3), (points[1].point_id, 4), (points[1].point_id, 5)}
    batches = sweep.plan_batches(spec, points, done)
    covered = [(b.point.point_id, s) for b in batches for s in b.seeds]
    everything = {(p.point_id, s) for p in points for s in spec.seeds}
    assert len(covered) == len(set(covered)) and set(covered) == everything - done
    # A point's k-th batch never comes before another point's (k-1)-th batch.
    rank: dict[str, int] = {}
    chunk_of = []
    for batch in batches:
        rank[batch.point.point_id] = rank.get(batch.point.point_id, -1) + 1
        chunk_of.append(rank[batch.point.point_id])
    assert chunk_of == sorted(chunk_of)
    for point in points:  # each point's batches: its missing seeds, in spec order
        seeds = [s for b in batches if b.point == point for s in b.seeds]
        assert seeds == [s for s in spec.seeds if (point.point_id, s) not in done]
        assert all(len(b.seeds) <= 2 for b in batches)


def test_only_and_max_points_select_points(tmp_path, toy, calls_file):
    raw = make_raw(tmp_path)
    spec = sweep.parse_spec(raw)
    sweep.run_sweep(spec, only=["planner=pomcp", "budget=100", "budget=10"],
                    progress=False)  # fmt: skip
    wanted = {
        k: v for k, v in expected_episodes(raw).items() if v[1]["name"] == "pomcp"
    }
    check_exactly_once(read_records(spec.output), raw, toy, wanted)
    # The first fire point is (fire, pomcp, 10), done by the pomcp run: nothing new.
    assert sweep.run_sweep(spec, only=["task.wind=0.5"], max_points=1,
                           progress=False).ran == 0  # fmt: skip
    sweep.run_sweep(spec, only=["planner.lambdas=[0.0, 1.0]", "task=fire"],
                    max_points=1, progress=False)  # fmt: skip
    new = (raw["tasks"][1], raw["planners"][1], raw["budgets"][0])
    wanted.update({(reference_point_id(*new), s): new for s in expected_seeds(raw)})
    check_exactly_once(read_records(spec.output), raw, toy, wanted)


@pytest.mark.parametrize("bad", ["nope=1", "task", "budget.x=1", "task.=3"])
def test_malformed_filter_is_rejected(tmp_path, toy, bad):
    spec = sweep.parse_spec(make_raw(tmp_path))
    with pytest.raises(sweep.SpecError, match="--only"):
        sweep.run_sweep(spec, only=[bad], progress=False)
    assert not os.path.exists(spec.output)


def test_point_id_is_stable_and_ignores_key_order():
    task, planner = {"name": "grid", "size": 3, "noise": 0.1}, {"name": "pomcp"}
    reordered = dict(reversed(list(task.items())))
    assert sweep.point_id(task, planner, 10) == reference_point_id(task, planner, 10)
    assert sweep.point_id(reordered, planner, 10) == sweep.point_id(task, planner, 10)
    assert sweep.point_id(task, planner, 11) != sweep.point_id(task, planner, 10)


def test_toml_and_json_specs_agree(tmp_path):
    toml_path = tmp_path / "spec.toml"
    toml_path.write_text(
        'name = "toy_sweep"\nrunner = "sweep_toy:run"\n'
        'tasks = [{name = "grid", size = 3}]\nplanners = [{name = "pomcp"}]\n'
        'budgets = [10]\nseeds = [4, 2, 9]\nbatch_size = 2\noutput = "o.jsonl"\n'
    )
    raw = {
        "name": "toy_sweep",
        "runner": "sweep_toy:run",
        "tasks": [{"name": "grid", "size": 3}],
        "planners": [{"name": "pomcp"}],
        "budgets": [10],
        "seeds": [4, 2, 9],
        "batch_size": 2,
        "output": "o.jsonl",
    }
    assert sweep.load_spec(toml_path) == sweep.load_spec(write_spec(tmp_path, raw))
    assert sweep.load_spec(toml_path, {"batch_size": 5}).batch_size == 5


def test_numpy_figures_are_written_as_plain_json(tmp_path, toy, calls_file):
    raw = make_raw(tmp_path, tasks=[{"name": "grid", "numpy": True}])
    sweep.run_sweep(sweep.parse_spec(raw), progress=False)
    check_exactly_once(read_records(raw["output"]), raw, toy)


# ---------------------------------------------------------------------------------
# Resuming: partial lines, kills at random moments, writes cut short.


def test_partial_trailing_line_is_dropped_and_rerun(tmp_path, toy, calls_file):
    raw = make_raw(tmp_path)
    spec = sweep.parse_spec(raw)
    sweep.run_sweep(spec, progress=False)
    data = open(spec.output, "rb").read()
    cut = data.rindex(b"\n", 0, len(data) - 1) + 1 + 25  # 25 bytes into the last
    lost = json.loads(data[data.rindex(b"\n", 0, len(data) - 1) + 1 :])
    open(spec.output, "wb").write(data[:cut])
    assert len(read_records(spec.output)) == 39  # readers ignore the partial line
    calls_before = len(read_calls(calls_file))
    summary = sweep.run_sweep(spec, progress=False)
    assert (summary.done_before, summary.ran) == (39, 1)
    assert [c["seeds"] for c in read_calls(calls_file)[calls_before:]] == [
        [lost["seed"]]]  # fmt: skip
    check_exactly_once(read_records(spec.output), raw, toy)


def test_unterminated_complete_last_line_is_kept(tmp_path, toy, calls_file):
    spec = sweep.parse_spec(make_raw(tmp_path))
    sweep.run_sweep(spec, progress=False)
    data = open(spec.output, "rb").read()
    open(spec.output, "wb").write(data[:-1])  # killed between '}' and '\n'
    calls_before = len(read_calls(calls_file))
    assert sweep.run_sweep(spec, progress=False).ran == 0
    assert open(spec.output, "rb").read() == data
    assert len(read_calls(calls_file)) == calls_before


def test_corrupt_line_inside_the_file_is_an_error(tmp_path, toy, calls_file):
    spec = sweep.parse_spec(make_raw(tmp_path))
    sweep.run_sweep(spec, max_points=1, progress=False)
    lines = open(spec.output, "rb").read().split(b"\n")
    lines[2] = lines[2][:10]
    open(spec.output, "wb").write(b"\n".join(lines))
    with pytest.raises(sweep.SpecError, match="line 3"):
        sweep.run_sweep(spec, progress=False)


def _run_until(command, env, calls_file, min_new_calls, delay):
    """Starts a sweep, waits for its runner's first calls, then SIGKILLs it."""
    start_calls = len(read_calls(calls_file))
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE)  # fmt: skip
    deadline = time.monotonic() + 30
    while len(read_calls(calls_file)) < start_calls + min_new_calls:
        if process.poll() is not None or time.monotonic() > deadline:
            break
        time.sleep(0.002)
    time.sleep(delay)
    process.send_signal(signal.SIGKILL)
    process.wait()
    return process.returncode


def test_sigkill_at_random_moments_loses_and_duplicates_nothing(
    tmp_path, toy_dir, toy, calls_file
):
    # Many tiny batches with big records, so kills often land in or near a write.
    raw = make_raw(
        tmp_path,
        batch_size=1,
        seeds={"start": 0, "count": 6},
        tasks=[{"name": "grid", "pad": 300_000}, {"name": "fire"}],
    )
    spec_path = write_spec(tmp_path, raw)
    env = subprocess_env(toy_dir, calls_file)
    rng = np.random.default_rng(0)
    partial_lines = kills = 0
    for _ in range(8):
        code = _run_until(sweep_command(spec_path), env, calls_file,
                          min_new_calls=int(rng.integers(1, 4)),
                          delay=float(rng.uniform(0.0, 0.02)))  # fmt: skip
        if code == 0:
            break
        kills += code == -signal.SIGKILL
        data = open(raw["output"], "rb").read()
        partial_lines += bool(data) and not data.endswith(b"\n")
    done = subprocess.run(sweep_command(spec_path), env=env, capture_output=True)
    assert done.returncode == 0, done.stderr.decode()
    check_exactly_once(read_records(raw["output"]), raw, toy)
    assert kills >= 4, "the sweep finished before it could be killed"
    print(f"{kills} kills, {partial_lines} left a partial line")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_write_cut_short_at_a_random_byte_is_repaired(
    tmp_path, toy_dir, toy, calls_file, seed
):
    # RLIMIT_FSIZE makes the kernel stop a write at an exact byte, mid-record.
    raw = make_raw(tmp_path, tasks=[{"name": "grid", "pad": 20_000}])
    spec_path = write_spec(tmp_path, raw)
    env = subprocess_env(toy_dir, calls_file)
    limit = int(np.random.default_rng(seed).integers(50_000, 300_000))

    def limit_file_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    cut = subprocess.run(sweep_command(spec_path), env=env, capture_output=True,
                         preexec_fn=limit_file_size)  # fmt: skip
    assert cut.returncode == 2 and b"File too large" in cut.stderr  # an environment failure
    assert cut.stderr.decode().strip().splitlines()[-1].startswith("pajax-sweep: error: output ")
    data = open(raw["output"], "rb").read()
    assert len(data) == limit and not data.endswith(b"\n")
    done = subprocess.run(sweep_command(spec_path), env=env, capture_output=True)
    assert done.returncode == 0, done.stderr.decode()
    check_exactly_once(read_records(raw["output"]), raw, toy)
    assert open(raw["output"], "rb").read().startswith(
        data[: data.rindex(b"\n") + 1])  # fmt: skip


def test_second_writer_is_refused(tmp_path, toy, calls_file):
    spec = sweep.parse_spec(make_raw(tmp_path))
    with open_output(spec.output):
        with pytest.raises(OutputLockedError, match="locked"):
            sweep.run_sweep(spec, progress=False)
        assert sweep.main(["run", str(write_spec(tmp_path, make_raw(tmp_path))),
                           "--no-progress"]) == 3  # fmt: skip
    assert read_calls(calls_file) == [] and read_records(spec.output) == []
    assert sweep.run_sweep(spec, progress=False).ran == 40  # the lock is released


def test_output_of_another_sweep_is_refused(tmp_path, toy, calls_file):
    raw = make_raw(tmp_path)
    sweep.run_sweep(sweep.parse_spec(raw), max_points=1, progress=False)
    calls = len(read_calls(calls_file))
    other = sweep.parse_spec({**raw, "name": "other_sweep"})
    with pytest.raises(sweep.SpecError, match="toy_sweep"):
        sweep.run_sweep(other, progress=False)
    assert len(read_calls(calls_file)) == calls


# ---------------------------------------------------------------------------------
# Validation before anything runs, and the command line.

MALFORMED = [  # a valid spec but for one change; the message names it (re.escape'd)
    ({"colour": "red"}, "unknown spec keys ['colour']"),
    ({"tasks": []}, "tasks must be a non-empty list, got []"),
    ({"planners": []}, "planners must be a non-empty list, got []"),
    ({"budgets": []}, "budgets must be a non-empty list, got []"),
    ({"seeds": []}, "seeds must be a non-empty list, got []"),
    ({"seeds": [0, 1.5]}, "seeds[1] must be an integer in [0, 4294967295], got 1.5"),
    ({"seeds": [0, "2"]}, "seeds[1] must be an integer in [0, 4294967295], got '2'"),
    ({"seeds": [True]}, "seeds[0] must be an integer in [0, 4294967295], got True"),
    ({"seeds": [0, -1]}, "seeds[1] must be an integer in [0, 4294967295], got -1"),
    ({"seeds": [2**32]}, "seeds[0] must be an integer in [0, 4294967295], got 4294967296"),
    ({"seeds": [1, 2, 1]}, "seeds[2] duplicates seeds[0]"),
    ({"seeds": {"start": 0}}, "seeds as a table needs exactly the keys 'start' and 'count', got ['start']"),
    ({"seeds": {"start": 0, "count": 0}}, "seeds.count must be an integer in [1, 4294967296], got 0"),
    ({"seeds": {"start": -2, "count": 3}}, "seeds.start must be an integer in [0, 4294967295], got -2"),
    ({"budgets": [10, 0]}, "budgets[1] must be an integer in [1, 1000000], got 0"),
    ({"budgets": [-5]}, "budgets[0] must be an integer in [1, 1000000], got -5"),
    ({"budgets": [2.5]}, "budgets[0] must be an integer in [1, 1000000], got 2.5"),
    ({"budgets": [10, 10]}, "budgets[1] duplicates budgets[0]"),
    ({"batch_size": 0}, "batch_size must be an integer in [1, 4096], got 0"),
    ({"batch_size": "4"}, "batch_size must be an integer in [1, 4096], got '4'"),
    # Sizes: accepted, and run until killed (budget, B) or a MemoryError traceback (2**32 seeds).
    ({"budgets": [10**9]}, "budgets[0] must be an integer in [1, 1000000], got 1000000000 (simulator calls per "
                           "planning step; MAX_BUDGET)"),
    ({"batch_size": 10**6}, "batch_size must be an integer in [1, 4096], got 1000000 (episodes of one runner call; "
                            "MAX_BATCH_SIZE)"),
    ({"seeds": {"start": 0, "count": 2**32}}, "seeds.count: 4,294,967,296 seeds x 8 point(s) = 34,359,738,368 "
                                              "episodes, over the cap of 1,000,000 per sweep (MAX_EPISODES)"),
    ({"tasks": [{"size": 3}]}, "tasks[0].name must be a non-empty string, got None"),
    ({"tasks": [{"name": ""}]}, "tasks[0].name must be a non-empty string, got ''"),
    ({"tasks": ["grid"]}, "tasks[0] must be a table/object, got 'grid'"),
    ({"planners": [{"name": "pomcp"}, {"c": 1}]}, "planners[1].name must be a non-empty string, got None"),
    ({"tasks": [{"name": "grid"}, {"name": "grid"}]}, "tasks[1] duplicates tasks[0]"),
    ({"runner": "no_such_module_xyz:run"}, "runner: cannot import module 'no_such_module_xyz'"),
    ({"runner": f"{TOY_MODULE}:missing"}, "runner: module 'sweep_toy' has no attribute 'missing'"),
    ({"runner": "sweep_toy.run"}, "runner must be 'module:function', got 'sweep_toy.run'"),
    ({"validate": "sweep_toy"}, "validate must be 'module:function', got 'sweep_toy'"),
    ({"output": ""}, "output must be a non-empty string, got ''"),
    ({"output": "out/"}, "output must name a file, got 'out/' (a folder)"),  # was written as a file 'out'
    ({"name": 3}, "name must be a non-empty string, got 3"),
    ({"planners": [{"name": "pomcp"}, {"name": "pomcpow", "bad": 1}]},
     "(task 'grid', planner 'pomcpow', budget 10): planner option bad=1 is not allowed"),
]


@pytest.mark.parametrize(("change", "message"), MALFORMED)
def test_malformed_spec_fails_before_the_runner_is_called(
    tmp_path, toy, calls_file, capsys, change, message
):
    raw = make_raw(tmp_path, **change)
    assert sweep.main(["run", str(write_spec(tmp_path, raw)), "--no-progress"]) == 2
    assert "error: " in capsys.readouterr().err
    with pytest.raises(sweep.SpecError, match=re.escape(message)):
        sweep.run_sweep(sweep.load_spec(write_spec(tmp_path, raw)), progress=False)
    assert not calls_file.exists()
    assert not os.path.exists(raw["output"])


@pytest.mark.parametrize(("change", "message"), MALFORMED)
def test_status_refuses_what_run_refuses(tmp_path, toy, calls_file, capsys, change, message):
    """status exited 0 on a point the validator refuses, and 1 (a MemoryError) on 2**32 seeds."""
    raw = make_raw(tmp_path, **change)
    assert sweep.main(["status", str(write_spec(tmp_path, raw))]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
    assert not calls_file.exists() and not os.path.exists(raw["output"])


def test_a_seed_range_is_never_listed(tmp_path, toy, calls_file):
    """A {start, count} table was materialised with tuple(range(...))."""
    spec = sweep.parse_spec(make_raw(tmp_path, seeds={"start": 2**32 - 10**5, "count": 10**5},
                                     tasks=[{"name": "grid"}], planners=[{"name": "pomcp"}], budgets=[10]))
    assert spec.seeds == range(2**32 - 10**5, 2**32)
    assert [s.done for s in sweep.sweep_status(spec)] == [0]


@pytest.mark.parametrize(
    "change",
    [{"validate": f"{TOY_MODULE}:reject_budget_10"},
     {"runner": f"{TOY_MODULE}:run_with_validator"}],
)  # fmt: skip
def test_validator_from_spec_or_runner_attribute_is_used(
    tmp_path, toy, calls_file, change
):
    spec = sweep.parse_spec(make_raw(tmp_path, **change))
    with pytest.raises(sweep.SpecError, match="budget 10.*reject_budget_10"):
        sweep.run_sweep(spec, only=["budget=100"], progress=False)
    assert not calls_file.exists()


@pytest.mark.parametrize("seeds, message", [("[0, NaN]", "spec contains NaN; values must be finite"),
                                            ("[0, Infinity]", "spec contains Infinity"),
                                            ("[0, 1", "does not parse")])
def test_unparseable_or_non_finite_json_spec_is_rejected(tmp_path, seeds, message):
    """A valid spec but for one thing: a non-finite seed, or a missing bracket."""
    valid = write_spec(tmp_path, make_raw(tmp_path), name="valid.json")
    assert sweep.load_spec(valid).seeds == range(3, 8)
    text = valid.read_text()
    assert text.count('"seeds": {"start": 3, "count": 5}') == 1
    path = tmp_path / "spec.json"
    path.write_text(text.replace('{"start": 3, "count": 5}', seeds))
    with pytest.raises(sweep.SpecError, match=re.escape(message)):
        sweep.load_spec(path)


@pytest.mark.parametrize("make, message", [
    (lambda raw: ["not", "a", "table"], "a sweep spec must be a table/object, got list"),
    (lambda raw: {k: v for k, v in raw.items() if k not in ("budgets", "output")},
     "missing spec keys ['budgets', 'output']"),
    (lambda raw: {**raw, "tasks": [{"name": "grid", 3: "x"}]}, "tasks[0] has a non-string key 3"),
    (lambda raw: {**raw, "planners": [{"name": "pomcp", "c": (1, 2)}]}, "planners[0].c must be JSON (got a tuple)"),
])
def test_parse_spec_rejects_a_bad_structure(tmp_path, make, message):
    with pytest.raises(sweep.SpecError, match=re.escape(message)):
        sweep.parse_spec(make(make_raw(tmp_path)))


def test_spec_file_must_be_json_or_toml(tmp_path):
    path = tmp_path / "spec.yaml"
    path.write_text("name: x\n")
    with pytest.raises(sweep.SpecError, match=re.escape(f"spec file {str(path)!r} must end in .json or .toml")):
        sweep.load_spec(path)


def test_non_finite_task_parameter_is_rejected(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(
        'name = "s"\nrunner = "m:f"\ntasks = [{name = "grid", noise = nan}]\n'
        'planners = [{name = "pomcp"}]\nbudgets = [1]\nseeds = [0]\noutput = "o"\n'
    )
    with pytest.raises(sweep.SpecError, match=r"tasks\[0\].noise"):
        sweep.load_spec(path)


def test_cli_argument_errors_exit_2(tmp_path, toy, calls_file):
    spec_path = write_spec(tmp_path, make_raw(tmp_path))
    assert sweep.main(["run", str(tmp_path / "missing.json")]) == 2
    assert sweep.main(["run", str(spec_path), "--address", "127.0.0.1:1"]) == 2
    assert sweep.main(["run", str(spec_path), "--batch-size", "0"]) == 2
    assert sweep.main(["run", str(spec_path), "--max-points", "0"]) == 2
    assert sweep.main(["run", str(spec_path), "--only", "budget=7"]) == 2
    with pytest.raises(SystemExit) as exit_info:
        sweep.main(["run", str(spec_path), "--backend", "dask"])
    assert exit_info.value.code == 2
    assert not calls_file.exists()


def test_cli_overrides_and_status(tmp_path, toy, calls_file, capsys):
    raw = make_raw(tmp_path)
    spec_path = write_spec(tmp_path, raw)
    output = tmp_path / "elsewhere.jsonl"
    args = ["--output", str(output), "--batch-size", "3"]
    assert sweep.main(["run", str(spec_path), *args, "--max-points", "3",
                       "--no-progress"]) == 0  # fmt: skip
    assert not os.path.exists(raw["output"])
    assert max(len(c["seeds"]) for c in read_calls(calls_file)) == 3
    capsys.readouterr()
    assert sweep.main(["status", str(spec_path), "--output", str(output)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines.pop(0) == f"output {output}"
    counts = {}
    for record in read_records(output):
        counts[record["point"]] = counts.get(record["point"], 0) + 1
    points = sweep.grid_points(sweep.load_spec(spec_path))
    assert len(lines) == len(points) + 2
    for point, line in zip(points, lines[1:-1], strict=True):
        assert line.split()[0] == point.point_id
        assert line.split()[-1] == f"{counts.get(point.point_id, 0)}/5"
    assert lines[-1] == f"total {len(read_records(output))}/40"


def test_failing_runner_exits_1_and_keeps_finished_batches(
    tmp_path, toy_dir, toy, calls_file
):
    raw = make_raw(tmp_path, tasks=[{"name": "grid", "fail_seed": 6}],
                   planners=[{"name": "pomcp"}], budgets=[10])  # fmt: skip
    spec_path = write_spec(tmp_path, raw)
    env = subprocess_env(toy_dir, calls_file)
    failed = subprocess.run(sweep_command(spec_path), env=env, capture_output=True)
    assert failed.returncode == 1 and b"toy runner failure" in failed.stderr
    assert failed.stderr.decode().strip().splitlines()[-1] == (
        "pajax-sweep: error: the runner failed: RuntimeError: toy runner failure; finished batches are kept, "
        "run again to resume")
    records = read_records(raw["output"])
    assert sorted(r["seed"] for r in records) == [3, 4]  # batch (5, 6) failed
    finished = {k: v for k, v in expected_episodes(raw).items() if k[1] in (3, 4)}
    check_exactly_once(records, raw, toy, finished)


def test_runner_returning_too_few_records_is_an_error(tmp_path, toy, calls_file):
    raw = make_raw(tmp_path, tasks=[{"name": "grid", "short": True}])
    with pytest.raises(RunnerError, match="1 records for 2 seeds"):
        sweep.run_sweep(sweep.parse_spec(raw), progress=False)
    assert read_records(raw["output"]) == []


def test_progress_bar_reports_done_and_total(tmp_path, toy, calls_file, capsys):
    spec = sweep.parse_spec(make_raw(tmp_path))
    sweep.run_sweep(spec, max_points=2, progress=False)
    sweep.run_sweep(spec, progress=True)
    err = capsys.readouterr().err
    assert "40/40" in err and "10/40" in err and "ep/s" in err


def test_progress_without_a_terminal_is_one_plain_line_per_batch(tmp_path, toy, calls_file, capsys, monkeypatch):
    """With stderr redirected (nohup ... > run.log) the bars wrote their redraws and cursor
    escapes into the log."""
    spec = sweep.parse_spec(make_raw(tmp_path, runner=f"{TOY_MODULE}:run_with_progress"))
    sweep.run_sweep(spec, max_points=2, progress=True)  # capsys: stderr is no terminal
    err = capsys.readouterr().err
    assert "\r" not in err and "\x1b" not in err
    lines = err.splitlines()
    assert lines[0] == "toy_sweep: 0/10 episodes done, 10 to run in 6 batch(es)"  # 2 points x 5 seeds, B = 2
    assert len(lines) == 7 and lines[-1].startswith("toy_sweep: 10/10 episodes, batch 6/6, ")
    for line in lines[1:]:
        assert re.fullmatch(r"toy_sweep: \d+/10 episodes, batch [1-6]/6, [0-9.e+]+ ep/s, elapsed \d+:\d\d:\d\d, "
                            r"ETA (\d+:\d\d:\d\d|\?)", line), line
    monkeypatch.setattr("pajax.sweep.run._is_terminal", lambda stream: True)  # a terminal: the bars
    sweep.run_sweep(sweep.parse_spec(make_raw(tmp_path, runner=f"{TOY_MODULE}:run_with_progress")), progress=True)
    assert "\r" in capsys.readouterr().err


def test_records_of_another_runner_are_neither_done_nor_resumed(tmp_path, toy, calls_file, capsys):
    """A spec of another runner (same name, same points) counted run's records as its own
    episodes and added its records beside them."""
    raw = make_raw(tmp_path)
    sweep.run_sweep(sweep.parse_spec(raw), max_points=1, progress=False)  # 5 records of sweep_toy:run
    other = {**raw, "runner": f"{TOY_MODULE}:run_with_progress"}
    assert [s.done for s in sweep.sweep_status(sweep.parse_spec(other))] == [0] * 8
    message = (r"5 record\(s\) of another runner \(sweep_toy:run; this spec's: sweep_toy:run_with_progress\)")
    with pytest.raises(sweep.MixedRecordsError, match=message):
        sweep.run_sweep(sweep.parse_spec(other), progress=False)
    assert sweep.main(["run", str(write_spec(tmp_path, other)), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(message, err)
    assert len(read_calls(calls_file)) == 3  # the first run's 3 batches only
    renamed = sweep.parse_spec({**raw, "runner": f"{TOY_MODULE}:run_renamed"})  # aliases: sweep_toy:run
    assert sweep.sweep_status(renamed)[0].done == 5
    summary = sweep.run_sweep(renamed, progress=False)
    assert (summary.done_before, summary.ran) == (5, 35)


@pytest.mark.parametrize("task, message", [
    ({"bytes": 6 * 10**8}, r"batch_size: one batch of 2 episode\(s\) needs about 1\.2 GB \(600 MB per episode, "
                            r"estimated from task\.bytes\), over the cap of 1 GB \(50% of \$PAJAX_SWEEP_MEMORY, "
                            r"2 GB\); batch_size 1 would fit$"),
    ({"bytes": 2 * 10**9}, r"\): task\.bytes: one batch of 2 episode\(s\) needs about 4 GB \(2 GB per episode"),
    ({"steps": 10**7}, r"budget: one batch of 2 episode\(s\) makes about 2e\+09 simulator calls \(budget 100 x steps "
                       r"x B\), over the cap of 1e\+09 per batch \(MAX_SIMULATIONS_PER_BATCH\)"),
])
def test_a_batch_beyond_the_memory_or_work_cap_is_refused_naming_the_field(
        tmp_path, toy, calls_file, capsys, monkeypatch, task, message):
    """A grid of 5000 ran to 3.8 GB with no message; the runner's estimate now sizes a batch first."""
    monkeypatch.setenv("PAJAX_SWEEP_MEMORY", "2e9")
    raw = make_raw(tmp_path, runner=f"{TOY_MODULE}:run_sized", tasks=[{"name": "grid", **task}], budgets=[100])
    for command in ("run", "status"):
        assert sweep.main([command, str(write_spec(tmp_path, raw))]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and re.search(message, err.strip()), err
    assert not calls_file.exists() and not os.path.exists(raw["output"])
    fits = make_raw(tmp_path, runner=f"{TOY_MODULE}:run_sized", tasks=[{"name": "grid", "bytes": 4 * 10**8}])
    assert sweep.run_sweep(sweep.parse_spec(fits), progress=False).ran == 20


def test_the_memory_cap_reads_the_machine_or_the_environment(monkeypatch):
    monkeypatch.delenv("PAJAX_SWEEP_MEMORY", raising=False)
    cap, source = sweep.memory_cap()
    assert cap > 0 and "of this machine's memory" in source
    monkeypatch.setenv("PAJAX_SWEEP_MEMORY", "lots")
    with pytest.raises(sweep.SpecError, match=r"^\$PAJAX_SWEEP_MEMORY must be a positive number of bytes, got 'lots'$"):
        sweep.memory_cap()


def test_missing_ray_gives_an_install_hint_before_anything_runs(
    tmp_path, toy, calls_file, monkeypatch
):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails
    spec = sweep.parse_spec(make_raw(tmp_path))
    with pytest.raises(sweep.SpecError, match=r"pip install -e '\.\[ray\]'"):
        sweep.run_sweep(spec, backend="ray", progress=False)
    assert not calls_file.exists() and not os.path.exists(spec.output)


def test_import_pajax_sweep_imports_no_jax():
    """The sweep driver is JAX-free (``pajax/__init__`` resolves its names lazily)."""
    code = "import pajax.sweep, sys; assert 'jax' not in sys.modules"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True)
    assert done.returncode == 0, done.stderr.decode()


# ---------------------------------------------------------------------------------
# The lock, paths, exit codes, provenance, progress.


def test_lock_is_on_the_file_through_any_path(tmp_path, toy, calls_file):
    """Two sweeps through a symlinked output both wrote when the lock was keyed on the path."""
    spec = sweep.parse_spec(make_raw(tmp_path))
    os.makedirs(os.path.dirname(spec.output))
    open(spec.output, "w").close()
    link = tmp_path / "link.jsonl"
    link.symlink_to(spec.output)
    via_dots = os.path.join(os.path.dirname(spec.output), "..", "out", "sweep.jsonl")
    with open_output(spec.output):
        for other in (str(link), via_dots):
            with pytest.raises(OutputLockedError, match="locked"):
                open_output(other)
            with pytest.raises(OutputLockedError):
                sweep.run_sweep(sweep.parse_spec(make_raw(tmp_path, output=other)), progress=False)
    assert read_calls(calls_file) == [] and read_records(spec.output) == []
    assert not os.path.exists(spec.output + ".lock")  # no lock file beside the output


def test_a_lock_file_of_an_earlier_version_is_honoured(tmp_path, toy, calls_file):
    import fcntl

    spec = sweep.parse_spec(make_raw(tmp_path))
    os.makedirs(os.path.dirname(spec.output))
    with open(spec.output + ".lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # what a sweep of the earlier code holds
        with pytest.raises(OutputLockedError, match="earlier version"):
            sweep.run_sweep(spec, progress=False)
    assert sweep.run_sweep(spec, progress=False).ran == 40


def test_relative_outputs_resolve_against_the_spec_root_for_run_and_status(tmp_path, toy, calls_file, monkeypatch,
                                                                            capsys):
    """`status` from another folder reported 0 done, and `run` would have started again there."""
    project = tmp_path / "project"
    (project / "specs").mkdir(parents=True)
    (project / "pyproject.toml").write_text("")
    raw = make_raw(tmp_path, output="results/sweep.jsonl")
    spec_path = write_spec(project / "specs", raw)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert sweep.main(["run", str(spec_path), "--no-progress", "--max-points", "2"]) == 0
    expected = project / "results" / "sweep.jsonl"
    assert len(read_records(expected)) == 10 and not (elsewhere / "results").exists()
    monkeypatch.chdir(project / "specs")
    capsys.readouterr()
    assert sweep.main(["status", os.path.relpath(spec_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"output {expected}" and out[-1] == "total 10/40"
    # Without a project above it, a spec's outputs are relative to its own folder.
    loose = tmp_path / "loose"
    loose.mkdir()
    assert sweep.load_spec(write_spec(loose, raw)).output == str(loose / "results" / "sweep.jsonl")


def test_a_tilde_in_an_output_is_the_home_folder(tmp_path, monkeypatch):
    """A spec's "~/x.jsonl" was a folder named '~' under the spec root."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    spec_path = write_spec(tmp_path, make_raw(tmp_path, output="~/sweeps/s.jsonl"))
    assert sweep.load_spec(spec_path).output == str(tmp_path / "home" / "sweeps" / "s.jsonl")
    with pytest.raises(sweep.SpecError, match=re.escape("output must name a file, got 'o/' (a folder)")):
        sweep.load_spec(spec_path, {"output": "o/"})


def _one_line_error(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pajax-sweep: error: "), err
    return err[0]


def _deny_writes_under(monkeypatch, folder):
    """Makes ``os.open`` refuse to write under ``folder`` as a read-only folder refuses a
    user who is not root (root writes into read-only folders)."""
    real_open = os.open

    def read_only_open(path, flags, *args, **kwargs):
        writes = flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT)
        if writes and os.path.abspath(path).startswith(str(folder) + os.sep):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), path)
        return real_open(path, flags, *args, **kwargs)

    monkeypatch.setattr(os, "open", read_only_open)


@pytest.mark.parametrize("case", ["folder", "parent_file", "cannot_create", "read_only"])
def test_unusable_outputs_exit_2_with_one_line(tmp_path, toy, calls_file, capsys, monkeypatch, case):
    folder = tmp_path / "out"
    folder.mkdir()
    output, named = {
        "folder": (folder, "is a folder, not a file"),
        "parent_file": (tmp_path / "spec.json" / "o.jsonl", "cannot create its folder"),
        "cannot_create": ("/proc/pajax-no-such-folder/o.jsonl", "cannot create its folder"),
        "read_only": (folder / "o.jsonl", "cannot open it for writing: Permission denied"),
    }[case]
    if case == "read_only":
        folder.chmod(0o555)
        if os.geteuid() == 0:
            _deny_writes_under(monkeypatch, folder)
    spec_path = write_spec(tmp_path, make_raw(tmp_path, output=str(output)))
    for command in ("run", "status"):
        code = sweep.main([command, str(spec_path), "--no-progress"] if command == "run" else [command, str(spec_path)])
        if command == "status" and case != "folder":
            assert code == 0  # nothing to read there: 0 done
            capsys.readouterr()
            continue
        assert code == 2
        line = _one_line_error(capsys)
        assert str(output) in line and (named in line or command == "status"), line
    assert read_calls(calls_file) == []


def test_a_spec_that_is_not_an_object_exits_2(tmp_path, capsys):
    listed = tmp_path / "list.json"
    listed.write_text(json.dumps([make_raw(tmp_path)]))
    for command in ("run", "status"):
        assert sweep.main([command, str(listed)]) == 2
        assert "a sweep spec must be a table/object, got list" in _one_line_error(capsys)


def test_a_corrupt_middle_line_exits_2_for_status_and_run(tmp_path, toy, calls_file, capsys):
    spec_path = write_spec(tmp_path, make_raw(tmp_path))
    assert sweep.main(["run", str(spec_path), "--no-progress", "--max-points", "1"]) == 0
    output = sweep.load_spec(spec_path).output
    lines = open(output, "rb").read().split(b"\n")
    lines[1] = lines[1][:30]
    open(output, "wb").write(b"\n".join(lines))
    capsys.readouterr()
    for command in (["status", str(spec_path)], ["run", str(spec_path), "--no-progress"]):
        assert sweep.main(command) == 2
        assert "line 2 is not valid JSON" in _one_line_error(capsys)


def test_an_unreachable_ray_address_exits_2_before_anything_is_created(tmp_path, toy, calls_file, capsys):
    pytest.importorskip("ray")
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    spec_path = write_spec(tmp_path, make_raw(tmp_path))
    code = sweep.main(["run", str(spec_path), "--backend", "ray", "--address", f"127.0.0.1:{port}", "--no-progress"])
    assert code == 2
    assert f"backend: no Ray cluster answers at 127.0.0.1:{port}" in _one_line_error(capsys)
    assert not (tmp_path / "out").exists()


def _start_and_signal(command, env, calls_file, sig, delay):
    """Starts a sweep, waits for its runner's first call, sleeps ``delay``, sends ``sig``."""
    start_calls = len(read_calls(calls_file))
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 30
    while len(read_calls(calls_file)) <= start_calls and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.002)
    time.sleep(delay)
    process.send_signal(sig)
    _, err = process.communicate()
    return process.returncode, err.decode()


@pytest.mark.parametrize("sig, code, line", [
    (signal.SIGTERM, 143, "pajax-sweep: terminated (SIGTERM); run again to resume"),
    (signal.SIGINT, 130, "pajax-sweep: interrupted; run again to resume"),
])
def test_sigterm_and_sigint_exit_as_documented_and_the_sweep_resumes(tmp_path, toy_dir, toy, calls_file, sig, code,
                                                                      line):
    """SIGTERM used to kill the process (no message; returncode -15, 143 in a shell)."""
    raw = make_raw(tmp_path, tasks=[{"name": "grid", "sleep": 0.3}], planners=[{"name": "pomcp"}], budgets=[10])
    spec_path = write_spec(tmp_path, raw)
    env = subprocess_env(toy_dir, calls_file)
    # SIGINT ignored on entry, as in a job started with & from a script (this suite run in
    # the background, where it once exited 0): the sweep still stops with 130
    command = ["/bin/sh", "-c", 'trap "" INT; exec "$@"', "sh", *sweep_command(spec_path)]
    returned, err = _start_and_signal(command, env, calls_file, sig, 0.05)
    assert returned == code
    assert err.strip().splitlines()[-1] == line
    done = subprocess.run(sweep_command(spec_path), env=env, capture_output=True)
    assert done.returncode == 0, done.stderr.decode()
    check_exactly_once(read_records(raw["output"]), raw, toy)


def test_help_documents_the_spec_runner_resuming_and_exit_codes(capsys):
    with pytest.raises(SystemExit) as exit_info:
        sweep.main(["run", "--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps at the terminal's width
    for needle in ("runner(task, planner, budget, seeds)", "validate(task, planner, budget)", "seeds ",
                   "batch_size", "pyproject.toml", "resuming:", "--allow-mixed", "legacy", "exit codes:",
                   "0 done", "1 a runner failed", "3 locked", "130 interrupted (SIGINT)", "143 terminated (SIGTERM)",
                   "settings", "code (git commit"):
        assert needle in text, needle


def _git_head():
    root = os.path.dirname(os.path.dirname(os.path.abspath(pajax.__file__)))
    done = subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True)
    return done.stdout.strip() if done.returncode == 0 else None


def test_records_hold_the_resolved_settings_and_the_commit(tmp_path, toy, calls_file):
    raw = make_raw(tmp_path, runner=f"{TOY_MODULE}:run_resolved")
    sweep.run_sweep(sweep.parse_spec(raw), progress=False)
    records = read_records(raw["output"])
    check_exactly_once(records, raw, toy)
    head = _git_head()
    for record in records:
        assert record["settings"] == toy.resolved(record["task"], record["planner"], record["budget"])
        assert record["code"]["commit"] == head
        assert record["code"]["versions"]["python"] == ".".join(map(str, sys.version_info[:3]))
        assert record["code"]["machine"] == provenance.machine()
        assert record["code"]["dirty"] in ((True, False) if head else (None,))
        assert (record["code"]["diff"] is None) == (not record["code"]["dirty"])
        assert "allow_mixed" not in record


def test_resuming_onto_records_that_lack_a_setting_added_since_is_not_mixing(tmp_path, toy, calls_file, capsys):
    """A field added after records were made (its default keeps the old behaviour) is absent
    from their settings; resuming with the same code and values must not stop for it."""
    raw = make_raw(tmp_path, runner=f"{TOY_MODULE}:run_resolved")
    first = write_spec(tmp_path, {**raw, "seeds": {"start": 3, "count": 3}}, name="first.json")
    assert sweep.main(["run", str(first), "--no-progress", "--max-points", "2"]) == 0
    _rewrite(raw["output"], lambda r: {**r, "settings": {**r["settings"], "task": {
        k: v for k, v in r["settings"]["task"].items() if k != "default"}}})
    capsys.readouterr()
    assert sweep.main(["run", str(write_spec(tmp_path, raw)), "--no-progress"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert not any(r.get("allow_mixed") for r in read_records(raw["output"]))


def _rewrite(path, change):
    """Rewrites every record of a JSONL file with ``change(record)`` (a test's stand-in for
    records of other code)."""
    records = [change(dict(r)) for r in read_records(path)]
    with open(path, "w") as handle:
        handle.writelines(json.dumps(r) + "\n" for r in records)


@pytest.mark.parametrize("other", ["settings", "commit", "legacy"])
def test_resuming_onto_records_of_other_code_or_settings_stops_unless_allowed(tmp_path, toy, calls_file, monkeypatch,
                                                                             capsys, other):
    raw = make_raw(tmp_path, runner=f"{TOY_MODULE}:run_resolved")
    first = write_spec(tmp_path, {**raw, "seeds": {"start": 3, "count": 3}}, name="first.json")
    assert sweep.main(["run", str(first), "--no-progress", "--max-points", "2"]) == 0  # 2 points, 3 of 5 seeds
    spec_path = write_spec(tmp_path, raw)
    if other == "settings":
        monkeypatch.setenv("SWEEP_TOY_DEFAULT", "2.0")  # a default changed
        named = "other resolved settings (task.default: 1.0 -> 2.0)"
    elif other == "commit":
        _rewrite(raw["output"], lambda r: {**r, "code": {**r["code"], "commit": "0123456789ab" + "0" * 28}})
        named = "made by other code (commit(s) 0123456789ab"
    else:
        _rewrite(raw["output"], lambda r: {k: v for k, v in r.items() if k not in ("code", "settings")})
        named = "3 legacy record(s) without provenance"
    before, calls = open(raw["output"], "rb").read(), len(read_calls(calls_file))
    capsys.readouterr()
    assert sweep.main(["run", str(spec_path), "--no-progress"]) == 2
    line = _one_line_error(capsys)
    assert named in line and "--allow-mixed" in line and "2 point(s)" in line, line
    assert open(raw["output"], "rb").read() == before and len(read_calls(calls_file)) == calls
    # Points without records are not mixed: they run without the flag.
    assert sweep.main(["run", str(spec_path), "--no-progress", "--only", "task=fire"]) == 0
    assert sweep.main(["run", str(spec_path), "--no-progress", "--allow-mixed"]) == 0
    assert "warning" in capsys.readouterr().err
    records = read_records(raw["output"])
    old = {(r["point"], r["seed"]) for r in map(json.loads, before.decode().splitlines())}
    assert [r.get("allow_mixed", False) for r in records] == [
        (r["point"], r["seed"]) not in old and r["task"]["name"] == "grid" for r in records]
    assert len(records) == 40


def test_a_finished_sweep_of_other_code_runs_nothing_and_stays_quiet(tmp_path, toy, calls_file, capsys):
    raw = make_raw(tmp_path, runner=f"{TOY_MODULE}:run_resolved")
    spec_path = write_spec(tmp_path, raw)
    assert sweep.main(["run", str(spec_path), "--no-progress"]) == 0
    _rewrite(raw["output"], lambda r: {k: v for k, v in r.items() if k != "code"})
    capsys.readouterr()
    assert sweep.main(["run", str(spec_path), "--no-progress"]) == 0
    assert capsys.readouterr().err == ""


def test_progress_within_a_batch_shows_steps_rate_and_eta(tmp_path, toy, calls_file, capsys, monkeypatch):
    """The sweep's bar moved once per batch only (on a terminal: elsewhere one line per batch)."""
    monkeypatch.setattr("pajax.sweep.run._is_terminal", lambda stream: True)
    raw = make_raw(tmp_path, runner=f"{TOY_MODULE}:run_with_progress", batch_size=5)
    sweep.run_sweep(sweep.parse_spec(raw), max_points=2, progress=True)
    err = capsys.readouterr().err
    assert "batch 1/2" in err and "batch 2/2" in err
    assert re.search(r"\d+/20 \[[0-9:]+<[0-9:]+, +[0-9.]+step/s\]", err), err[-2000:]
    check_exactly_once(read_records(raw["output"]), raw, toy,
                       {k: v for k, v in expected_episodes(raw).items() if k[0] in
                        {p.point_id for p in sweep.grid_points(sweep.parse_spec(raw))[:2]}})


@pytest.mark.slow
def test_sigkill_and_sigterm_at_random_moments_leave_exactly_the_finished_episodes(tmp_path, toy_dir, toy,
                                                                                  calls_file):
    """Ten kills, SIGKILL or SIGTERM at random, of a sweep of tiny batches with big records:
    after each, the output's records are exactly the (point, seed) pairs of the finished
    batches, each once; a final run completes the sweep."""
    raw = make_raw(tmp_path, batch_size=1, seeds={"start": 0, "count": 8},
                   tasks=[{"name": "grid", "pad": 200_000}, {"name": "fire", "sleep": 0.01}])
    spec_path = write_spec(tmp_path, raw)
    env = subprocess_env(toy_dir, calls_file)
    rng = np.random.default_rng(9)
    codes = []
    for _ in range(10):
        sig = signal.SIGKILL if rng.uniform() < 0.5 else signal.SIGTERM
        code, _ = _start_and_signal(sweep_command(spec_path), env, calls_file, sig, float(rng.uniform(0.0, 0.05)))
        codes.append(code)
        records = read_records(raw["output"])  # a partial last line is not a record
        keys = [(r["point"], r["seed"]) for r in records]
        assert len(keys) == len(set(keys)), "a record was written twice"
        check_exactly_once(records, raw, toy, {k: v for k, v in expected_episodes(raw).items() if k in set(keys)})
        finished = {(reference_point_id(c["task"], c["planner"], c["budget"]), c["seeds"][0])
                    for c in read_calls(calls_file)}
        assert set(keys) <= finished  # only episodes the runner finished or was running
        assert code in (-signal.SIGKILL, 143, 0), code
    done = subprocess.run(sweep_command(spec_path), env=env, capture_output=True)
    assert done.returncode == 0, done.stderr.decode()
    check_exactly_once(read_records(raw["output"]), raw, toy)
    assert codes.count(-signal.SIGKILL) >= 2 and codes.count(143) >= 2, codes


def test_machine_fingerprint_follows_cpu_model_and_isa():
    from pajax.sweep.provenance import machine

    base = "model name\t: Some CPU\nflags\t\t: sse4_2 avx avx2 fma\n"
    assert machine(base)["isa"] == ["sse4_2", "avx", "avx2", "fma"]
    assert machine(base) == machine(base)
    assert machine(base)["fingerprint"] != machine(base.replace("fma", "fma avx512f"))["fingerprint"]
    assert machine(base)["fingerprint"] != machine(base.replace("Some", "Other"))["fingerprint"]
    assert machine(base.replace("fma", "fma pni ssse3"))["fingerprint"] == machine(base)["fingerprint"]
