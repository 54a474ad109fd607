"""Tests of the Ray backend of pajax.sweep against a real local Ray instance.

A helper process starts Ray on the loopback address only (2 CPUs, no dashboard,
a token made for this test run); sweeps connect to it with ``--backend ray
--address``. The toy runner and the
exactly-once checks are those of test_sweep.py.
"""

from __future__ import annotations

import secrets
import subprocess
import sys

import pytest

pytest.importorskip("ray")

import test_sweep  # noqa: E402
from test_sweep import (  # noqa: E402
    _run_until,
    check_exactly_once,
    expected_episodes,
    make_raw,
    read_calls,
    reference_point_id,
    subprocess_env,
    sweep_command,
    write_spec,
)

from pajax.sweep.store import read_records  # noqa: E402

pytestmark = pytest.mark.ray
toy_dir, toy = test_sweep.toy_dir, test_sweep.toy  # the toy runner's fixtures

RAY_HOLDER = """
import sys
import ray
ray.init(num_cpus=2, include_dashboard=False)
print(ray.get_runtime_context().gcs_address, flush=True)
sys.stdin.read()  # hold the instance until the test closes stdin
ray.shutdown()
"""
RAY_TEST_ENV = {
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",  # Ray then uses 127.0.0.1 on Linux
    "RAY_USAGE_STATS_ENABLED": "0",
    "RAY_AUTH_MODE": "token",
    "RAY_AUTH_TOKEN": secrets.token_hex(32),  # this test's own cluster token
}


def ray_env(toy_dir, calls_file):
    """A sweep's or the Ray holder's environment: toy on the path, loopback Ray."""
    return {**subprocess_env(toy_dir, calls_file), **RAY_TEST_ENV}


def run_ray_sweep(spec_path, env, address=None):
    """Runs ``pajax.sweep run SPEC --backend ray [--address ADDRESS]``."""
    extra = [] if address is None else ["--address", address]
    command = sweep_command(spec_path, "--backend", "ray", *extra)
    return subprocess.run(command, env=env, capture_output=True, timeout=120)


@pytest.fixture(scope="module")
def ray_calls(tmp_path_factory):
    """The calls log of the runner inside Ray workers (they inherit Ray's env)."""
    return tmp_path_factory.mktemp("ray_calls") / "calls.jsonl"


@pytest.fixture(scope="module")
def ray_address(toy_dir, ray_calls):
    """Starts a local Ray instance on 127.0.0.1 in a helper process."""
    holder = subprocess.Popen(
        [sys.executable, "-c", RAY_HOLDER],
        env=ray_env(toy_dir, ray_calls),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    address = holder.stdout.readline().strip()
    try:
        assert address.startswith("127.0.0.1:"), f"Ray is not on loopback: {address!r}"
        yield address
    finally:
        holder.stdin.close()
        try:
            holder.wait(timeout=60)
        except subprocess.TimeoutExpired:
            holder.kill()
            holder.wait()


def test_ray_sweep_writes_each_episode_once(
    tmp_path,
    toy_dir,
    toy,
    ray_address,
    ray_calls,
):
    raw = make_raw(tmp_path, batch_size=2)
    spec_path = write_spec(tmp_path, raw)
    calls_before = len(read_calls(ray_calls))
    result = run_ray_sweep(spec_path, ray_env(toy_dir, ray_calls), ray_address)
    assert result.returncode == 0, result.stderr.decode()[-3000:]
    check_exactly_once(read_records(raw["output"]), raw, toy)
    calls = read_calls(ray_calls)[calls_before:]
    assert len(calls) == 8 * 3 and all(len(c["seeds"]) <= 2 for c in calls)


def test_ray_sweep_resumes_an_interrupted_local_sweep(
    tmp_path,
    toy_dir,
    toy,
    ray_address,
    ray_calls,
):
    raw = make_raw(tmp_path, tasks=[{"name": "grid", "sleep": 0.05}, {"name": "fire"}])
    spec_path = write_spec(tmp_path, raw)
    local_calls = tmp_path / "local_calls.jsonl"
    code = _run_until(sweep_command(spec_path), ray_env(toy_dir, local_calls),
                      local_calls, min_new_calls=5, delay=0.01)  # fmt: skip
    assert code != 0, "the local sweep finished before it was killed"
    done = {(r["point"], r["seed"]) for r in read_records(raw["output"])}
    assert 0 < len(done) < 40
    calls_before = len(read_calls(ray_calls))
    result = run_ray_sweep(spec_path, ray_env(toy_dir, ray_calls), ray_address)
    assert result.returncode == 0, result.stderr.decode()[-3000:]
    check_exactly_once(read_records(raw["output"]), raw, toy)
    rerun = {
        (reference_point_id(c["task"], c["planner"], c["budget"]), seed)
        for c in read_calls(ray_calls)[calls_before:]
        for seed in c["seeds"]
    }
    assert rerun == set(expected_episodes(raw)) - done  # only what was missing


def test_failing_ray_task_exits_1_and_keeps_finished_batches(
    tmp_path,
    toy_dir,
    toy,
    ray_address,
    ray_calls,
):
    raw = make_raw(tmp_path, tasks=[{"name": "grid", "fail_seed": 5}],
                   planners=[{"name": "pomcp"}], budgets=[10])  # fmt: skip
    spec_path = write_spec(tmp_path, raw)
    result = run_ray_sweep(spec_path, ray_env(toy_dir, ray_calls), ray_address)
    assert result.returncode == 1 and b"toy runner failure" in result.stderr
    records = read_records(raw["output"])
    finished = {(r["point"], r["seed"]) for r in records}
    assert not {5, 6} & {seed for _, seed in finished}
    episodes = expected_episodes(raw)
    check_exactly_once(records, raw, toy, {k: episodes[k] for k in finished})


def test_ray_backend_without_address_starts_its_own_instance(
    tmp_path,
    toy_dir,
    toy,
):
    raw = make_raw(tmp_path, planners=[{"name": "pomcp"}], batch_size=3)
    spec_path = write_spec(tmp_path, raw)
    result = run_ray_sweep(spec_path, ray_env(toy_dir, tmp_path / "calls.jsonl"))
    assert result.returncode == 0, result.stderr.decode()[-3000:]
    check_exactly_once(read_records(raw["output"]), raw, toy)
