"""Running a sweep: the missing (point, seed) episodes, in batches, appended to its output.

Each record is the runner's figures plus: sweep, point (a stable hash of the canonical
JSON of task, planner and budget), runner, task, planner, budget, seed, pajax_version,
timestamp and host. The unit of work is (point, seed): killed at any moment and
restarted, a sweep reads its output, repairs a partial last line, and runs only the
missing episodes (see :mod:`pajax.sweep.store`). Batches are ordered seed-chunk first,
so a stopped sweep has about as many seeds at every point.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from tqdm import tqdm

from pajax.sweep.backends import Batch, SweepPoint, make_backend
from pajax.sweep.spec import (
    SpecError,
    SweepSpec,
    _is_int,
    check_points,
    grid_points,
    select_points,
)
from pajax.sweep.store import open_output, read_records

__all__ = ["PointStatus", "SweepSummary", "plan_batches", "run_sweep", "sweep_status"]


class PointStatus(NamedTuple):
    """How many of a point's episodes the output holds."""

    point: SweepPoint
    done: int
    total: int


class SweepSummary(NamedTuple):
    """What :func:`run_sweep` did.

    Attributes:
        total: episodes in the selected grid.
        done_before: of those, already in the output when the sweep started.
        ran: episodes run and written by this call.
        output: the JSONL file.
    """

    total: int
    done_before: int
    ran: int
    output: str


def _done_keys(records: Sequence[Mapping[str, Any]], spec: SweepSpec) -> set:
    """(point id, seed) of the records already written; refuses another sweep's."""
    keys = set()
    for number, record in enumerate(records, start=1):
        if not isinstance(record.get("point"), str) or not _is_int(record.get("seed")):
            raise SpecError(
                f"output {spec.output!r}: record {number} has no "
                f"point/seed; it is not a sweep output"
            )
        if record.get("sweep") != spec.name:
            raise SpecError(
                f"output {spec.output!r} holds records of sweep "
                f"{record.get('sweep')!r}, not {spec.name!r}; use another output"
            )
        keys.add((record["point"], record["seed"]))
    return keys


def plan_batches(
    spec: SweepSpec, points: Sequence[SweepPoint], done: set
) -> list[Batch]:
    """The missing episodes, in batches of at most B seeds of one point.

    Batches are ordered by seed chunk, then point: every point gets its first B
    missing seeds before any point gets more.

    Args:
        spec: the sweep (seeds in order, batch size B).
        points: the selected grid points.
        done: (point id, seed) pairs already in the output.
    """
    chunked = []
    for point in points:
        missing = [s for s in spec.seeds if (point.point_id, s) not in done]
        chunks = [
            missing[i : i + spec.batch_size]
            for i in range(0, len(missing), spec.batch_size)
        ]
        chunked.append([Batch(spec.name, spec.runner, point, tuple(c)) for c in chunks])
    depth = max((len(c) for c in chunked), default=0)
    return [c[i] for i in range(depth) for c in chunked if i < len(c)]


def run_sweep(
    spec: SweepSpec,
    *,
    backend: str | Any = "local",
    address: str | None = None,
    only: Sequence[str] = (),
    max_points: int | None = None,
    progress: bool = True,
) -> SweepSummary:
    """Runs the missing episodes of a sweep and appends their records to its output.

    Everything is checked (spec, filters, runner, every point's validation, the
    existing output) before the first episode runs.

    Args:
        spec: the sweep.
        backend: ``"local"`` (default), ``"ray"``, or an object with
            ``run(batches) -> iterator of (batch, records)``.
        address: the Ray cluster's address (ray backend; None: a local instance).
        only: point filters, see :func:`select_points`.
        max_points: run at most this many points.
        progress: show a progress bar on stderr.

    Returns:
        A :class:`SweepSummary`.

    Raises:
        SpecError: anything found malformed before running.
        OutputLockedError: another sweep is writing to the output.
    """
    grid = grid_points(spec)
    points = select_points(grid, only, max_points)
    check_points(spec, grid)
    if isinstance(backend, str):
        try:
            backend = make_backend(backend, address)
        except (ValueError, ImportError) as err:
            raise SpecError(f"backend: {err}") from err
    total = len(points) * len(spec.seeds)
    try:
        output = open_output(spec.output)
    except ValueError as err:
        raise SpecError(str(err)) from err
    with output:
        done = _done_keys(output.records, spec)
        batches = plan_batches(spec, points, done)
        done_before = total - sum(len(b.seeds) for b in batches)
        with tqdm(
            total=total,
            initial=done_before,
            desc=spec.name,
            unit="ep",
            disable=not progress,
            file=sys.stderr,
            dynamic_ncols=True,
        ) as bar:
            for _, records in backend.run(batches):
                output.append(records)
                bar.update(len(records))
    return SweepSummary(total, done_before, total - done_before, spec.output)


def sweep_status(
    spec: SweepSpec, only: Sequence[str] = (), max_points: int | None = None
) -> list[PointStatus]:
    """Done/total episodes per selected point, read from the output (not locked)."""
    points = select_points(grid_points(spec), only, max_points)
    done = _done_keys(read_records(spec.output), spec)
    return [
        PointStatus(
            p, sum((p.point_id, s) in done for s in spec.seeds), len(spec.seeds)
        )
        for p in points
    ]
