"""Resumable seed sweeps: a grid of (task, planner, budget) x seeds -> JSONL.

* :mod:`~pajax.sweep.spec`: the spec (JSON or TOML), its grid points, filters and the
  up-front validation of every point;
* :mod:`~pajax.sweep.run`: :func:`run_sweep` runs the missing (point, seed) episodes
  and appends their records; :func:`sweep_status` counts them;
* :mod:`~pajax.sweep.backends`: where batches run, in this process or on Ray;
* :mod:`~pajax.sweep.store`: the append-only JSONL output, safe against a kill, locked
  on the file itself;
* :mod:`~pajax.sweep.provenance`: the code (git commit, uncommitted changes, versions)
  each record names;
* :mod:`~pajax.sweep.cli`: ``python -m pajax.sweep`` / ``pajax-sweep`` (:func:`main`).

The subpackage imports no JAX: the runner a spec names does, where its batches run.
"""

from pajax.sweep.backends import (
    BACKENDS,
    MOVED_RUNNERS,
    Batch,
    LocalBackend,
    RayBackend,
    RunnerError,
    SweepPoint,
    current_path,
    execute_batch,
    import_callable,
    make_backend,
)
from pajax.sweep.cli import main
from pajax.sweep.provenance import code_state
from pajax.sweep.run import MixedRecordsError, PointStatus, SweepSummary, plan_batches, run_sweep, sweep_status
from pajax.sweep.spec import (
    MAX_BATCH_SIZE,
    MAX_BUDGET,
    MAX_EPISODES,
    MAX_SEED,
    MAX_SIMULATIONS_PER_BATCH,
    SpecError,
    SweepSpec,
    check_points,
    grid_points,
    load_spec,
    memory_cap,
    parse_spec,
    point_id,
    select_points,
    spec_root,
)
from pajax.sweep.store import OutputError, OutputLockedError, SweepOutput, open_output, read_records

__all__ = [
    "BACKENDS",
    "MAX_BATCH_SIZE",
    "MAX_BUDGET",
    "MAX_EPISODES",
    "MAX_SEED",
    "MAX_SIMULATIONS_PER_BATCH",
    "MOVED_RUNNERS",
    "Batch",
    "LocalBackend",
    "MixedRecordsError",
    "OutputError",
    "OutputLockedError",
    "PointStatus",
    "RayBackend",
    "RunnerError",
    "SpecError",
    "SweepOutput",
    "SweepPoint",
    "SweepSpec",
    "SweepSummary",
    "check_points",
    "code_state",
    "current_path",
    "execute_batch",
    "grid_points",
    "import_callable",
    "load_spec",
    "main",
    "make_backend",
    "memory_cap",
    "open_output",
    "parse_spec",
    "plan_batches",
    "point_id",
    "read_records",
    "run_sweep",
    "select_points",
    "spec_root",
    "sweep_status",
]
