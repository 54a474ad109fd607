"""Running a sweep: the missing (point, seed) episodes, in batches, appended to its output.

Each record is the runner's figures plus: sweep, point (a stable hash of the canonical
JSON of task, planner and budget), runner, task, planner, budget, seed, settings (the
point's resolved settings, from its validator), code (git commit, dirty, diff and the
versions, :mod:`pajax.sweep.provenance`), pajax_version, timestamp and host. The unit of
work is (point, seed): killed at any moment and restarted, a sweep reads its output,
repairs a partial last line, and runs only the missing episodes (see
:mod:`pajax.sweep.store`). Batches are ordered seed-chunk first, so a stopped sweep has
about as many seeds at every point.

Resuming adds records to a point only if the records already there were made by the
same code (commit, uncommitted changes, versions) and settings; records without
``code`` or ``settings`` (written before records held them: *legacy* records) count as
different. Otherwise the sweep stops before running anything (:class:`MixedRecordsError`),
unless ``allow_mixed``, which each new record then carries (``"allow_mixed": true``).
"""

from __future__ import annotations

import inspect
import sys
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from tqdm import tqdm

from pajax.sweep.backends import Batch, SweepPoint, make_backend
from pajax.sweep.provenance import code_key, code_state, settings_conflict
from pajax.sweep.spec import (
    SpecError,
    SweepSpec,
    _describe,
    _is_int,
    check_points,
    grid_points,
    select_points,
)
from pajax.sweep.store import open_output, read_records

__all__ = ["MixedRecordsError", "PointStatus", "SweepSummary", "plan_batches", "run_sweep", "sweep_status"]


class MixedRecordsError(SpecError):
    """Resuming would add records to points whose records other code or settings made."""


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
    spec: SweepSpec, points: Sequence[SweepPoint], done: set, *, code: Mapping[str, Any] | None = None,
    allow_mixed: bool = False,
) -> list[Batch]:
    """The missing episodes, in batches of at most B seeds of one point.

    Batches are ordered by seed chunk, then point: every point gets its first B
    missing seeds before any point gets more.

    Args:
        spec: the sweep (seeds in order, batch size B).
        points: the selected grid points.
        done: (point id, seed) pairs already in the output.
        code: the code's provenance (:func:`pajax.sweep.provenance.code_state`) for
            the records.
        allow_mixed: the records say ``"allow_mixed": true``.
    """
    chunked = []
    for point in points:
        missing = [s for s in spec.seeds if (point.point_id, s) not in done]
        chunks = [
            missing[i : i + spec.batch_size]
            for i in range(0, len(missing), spec.batch_size)
        ]
        chunked.append([Batch(spec.name, spec.runner, point, tuple(c), code, allow_mixed) for c in chunks])
    depth = max((len(c) for c in chunked), default=0)
    return [c[i] for i in range(depth) for c in chunked if i < len(c)]


def _differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    """The paths at which two JSON values differ (``task.delta``), at most three."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new)):
            out += _differences(old.get(key, "<absent>"), new.get(key, "<absent>"), f"{prefix}{key}.")
        return out[:3]
    return [] if old == new else [f"{prefix.rstrip('.')}: {old!r} -> {new!r}"]


def _mixing(point: SweepPoint, records: Sequence[Mapping[str, Any]], code: Mapping[str, Any]) -> str | None:
    """Why adding to ``point``'s ``records`` would mix code or settings (None: it would not)."""
    legacy = sum("code" not in r or "settings" not in r for r in records)
    other_code = [r for r in records if "code" in r and code_key(r["code"]) != code_key(code)]
    other_settings = [r for r in records if "settings" in r
                      and settings_conflict([r["settings"], point.settings]) is not None]
    if not (legacy or other_code or other_settings):
        return None
    parts = []
    if legacy:
        parts.append(f"{legacy} legacy record(s) without provenance (code, settings)")
    if other_code:
        commits = sorted({str((r["code"] or {}).get("commit"))[:12] for r in other_code})
        parts.append(f"{len(other_code)} made by other code (commit(s) {', '.join(commits)}, uncommitted "
                     f"changes or versions; now {str(code.get('commit'))[:12]}, dirty={code.get('dirty')})")
    if other_settings:
        changed = _differences(other_settings[0]["settings"], point.settings)
        parts.append(f"{len(other_settings)} with other resolved settings ({'; '.join(changed)})")
    return f"{_describe(point)}: " + ", ".join(parts)


def _check_mixing(spec: SweepSpec, batches: Sequence[Batch], records, code, allow_mixed: bool,
                  quiet: bool = False) -> None:
    """Stops (or, ``allow_mixed``, warns unless ``quiet``) before adding to points of other
    code or settings."""
    by_point: dict[str, list] = {}
    for record in records:
        by_point.setdefault(record["point"], []).append(record)
    points = {b.point.point_id: b.point for b in batches}
    reasons = [r for p in points.values() if (r := _mixing(p, by_point.get(p.point_id, []), code))]
    if not reasons:
        return
    message = (f"output {spec.output!r}: resuming would add records to {len(reasons)} point(s) whose records "
               f"other code or settings made; {reasons[0]}" + (f" (and {len(reasons) - 1} more)" if len(reasons) > 1
                                                               else ""))
    if not allow_mixed:
        raise MixedRecordsError(message + "; run again with --allow-mixed (allow_mixed=True) to add to them anyway "
                                          "(each new record then says allow_mixed: true), or use another output")
    if not quiet:
        print(f"pajax-sweep: warning: {message}; allowed (--allow-mixed): the new records say allow_mixed: true",
              file=sys.stderr)


def _backend(backend: str | Any, address: str | None):
    if not isinstance(backend, str):
        return backend
    try:
        return make_backend(backend, address)
    except (ValueError, ImportError) as err:
        raise SpecError(f"backend: {err}") from err


def _start(backend) -> None:
    """Connects the backend (Ray: to its cluster) before any output is created."""
    start = getattr(backend, "start", None)
    if start is None:
        return
    try:
        start()
    except (ValueError, ConnectionError) as err:
        raise SpecError(f"backend: {err}") from err


class _BatchBar:
    """The progress bar within a batch: steps done across its episodes, rate and ETA."""

    def __init__(self, enabled: bool, count: int):
        self.count = count
        self.bar = tqdm(total=0, position=1, leave=False, unit="step", disable=not enabled, file=sys.stderr,
                        dynamic_ncols=True)

    def start(self, index: int, batch: Batch):
        """Resets the bar for the ``index``-th batch; returns its ``progress(done, total)``."""
        self.bar.reset(total=0)
        self.bar.set_description(f"batch {index + 1}/{self.count} ({batch.point.point_id}, B={len(batch.seeds)})")

        def progress(done: int, total: int) -> None:
            self.bar.total = total
            self.bar.update(done - self.bar.n)

        return progress

    def close(self) -> None:
        self.bar.close()


def _run_batches(backend, batches: Sequence[Batch], bar: _BatchBar):
    """``backend.run(batches)``, with the batch bar where the backend takes ``on_batch``."""
    run = backend.run
    try:
        takes_hook = "on_batch" in inspect.signature(run).parameters
    except (TypeError, ValueError):
        takes_hook = False
    return run(batches, on_batch=bar.start) if takes_hook else run(batches)


def run_sweep(
    spec: SweepSpec,
    *,
    backend: str | Any = "local",
    address: str | None = None,
    only: Sequence[str] = (),
    max_points: int | None = None,
    progress: bool = True,
    allow_mixed: bool = False,
) -> SweepSummary:
    """Runs the missing episodes of a sweep and appends their records to its output.

    Everything is checked (spec, filters, runner, every point's validation, the
    existing output and its provenance, the backend's connection) before the output is
    created or the first episode runs.

    Args:
        spec: the sweep.
        backend: ``"local"`` (default), ``"ray"``, or an object with
            ``run(batches) -> iterator of (batch, records)`` (and optionally ``start()``,
            ``close()``, and an ``on_batch`` keyword of ``run`` for the batch bar).
        address: the Ray cluster's address (ray backend; None: a local instance).
        only: point filters, see :func:`select_points`.
        max_points: run at most this many points.
        progress: show progress bars on stderr (episodes of the sweep; steps within the
            running batch, local backend).
        allow_mixed: add records to points whose records other code or settings made
            (see the module docstring); the new records carry ``"allow_mixed": true``.

    Returns:
        A :class:`SweepSummary`.

    Raises:
        SpecError: anything found malformed before running (:class:`MixedRecordsError`:
            provenance; :class:`pajax.sweep.store.OutputError`: the output).
        OutputLockedError: another sweep is writing to the output.
    """
    grid = grid_points(spec)
    selected = {p.point_id for p in select_points(grid, only, max_points)}
    points = [p for p in check_points(spec, grid) if p.point_id in selected]
    backend = _backend(backend, address)
    total = len(points) * len(spec.seeds)
    code = code_state()
    # A first look without the lock: nothing is created, nor the backend started, for a
    # finished sweep or an output that cannot be used.
    looked = read_records(spec.output)
    ahead = plan_batches(spec, points, _done_keys(looked, spec))
    _check_mixing(spec, ahead, looked, code, allow_mixed, quiet=True)
    if ahead:
        _start(backend)
    try:
        with open_output(spec.output) as output:
            done = _done_keys(output.records, spec)
            batches = plan_batches(spec, points, done, code=code, allow_mixed=allow_mixed)
            _check_mixing(spec, batches, output.records, code, allow_mixed)
            done_before = total - sum(len(b.seeds) for b in batches)
            with tqdm(total=total, initial=done_before, desc=spec.name, unit="ep", disable=not progress,
                      file=sys.stderr, dynamic_ncols=True) as bar:
                inner = _BatchBar(progress, len(batches))
                try:
                    for _, records in _run_batches(backend, batches, inner):
                        output.append(records)
                        bar.update(len(records))
                finally:
                    inner.close()
    finally:
        close = getattr(backend, "close", None)
        if close is not None:
            close()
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
