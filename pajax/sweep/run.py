"""Running a sweep: the missing (point, seed) episodes, in batches, appended to its output.

Each record is the runner's figures plus: sweep, point (a stable hash of the canonical
JSON of task, planner and budget), runner, task, planner, budget, seed, settings (the
point's resolved settings, from its validator), code (git commit, dirty, diff and the
versions, :mod:`pajax.sweep.provenance`), pajax_version, timestamp and host. The unit of
work is (point, seed): killed at any moment and restarted, a sweep reads its output,
repairs a partial last line, and runs only the missing episodes (see
:mod:`pajax.sweep.store`). Batches are ordered seed-chunk first, so a stopped sweep has
about as many seeds at every point.

A record counts as done only for its own runner: the spec's ``runner``, or an import path
the runner was known by before (its ``aliases`` attribute, a tuple of ``"module:function"``,
or its module's former name, :data:`pajax.sweep.backends.MOVED_RUNNERS`).
Resuming adds records to a point only if the records already there were made by the
same runner, code (commit, uncommitted changes, versions) and settings; records without
``code`` or ``settings`` (written before records held them: *legacy* records) count as
different. Otherwise the sweep stops before running anything (:class:`MixedRecordsError`),
unless ``allow_mixed``, which each new record then carries (``"allow_mixed": true``).
"""

from __future__ import annotations

import collections
import inspect
import math
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from tqdm import tqdm

from pajax.checks import is_int
from pajax.sweep.backends import Batch, SweepPoint, current_path, make_backend
from pajax.sweep.provenance import code_key, code_state, settings_conflict
from pajax.sweep.spec import (
    SpecError,
    SweepSpec,
    _describe,
    _import,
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


def _runners(spec: SweepSpec) -> tuple[str, ...]:
    """The import paths whose records are the spec's runner's: its own, then its ``aliases``,
    each under its module's current name (:func:`~pajax.sweep.backends.current_path`)."""
    aliases = getattr(_import(spec.runner, "runner"), "aliases", ())
    return tuple(dict.fromkeys(current_path(path) for path in (spec.runner, *aliases)))


def _own(record: Mapping[str, Any], runners: Sequence[str]) -> bool:
    """Whether ``record`` is the runner's (a record without ``runner`` is counted as its own;
    one naming a moved module's former path, as the current path)."""
    runner = record.get("runner")
    return "runner" not in record or (isinstance(runner, str) and current_path(runner) in runners)


def _done_keys(records: Sequence[Mapping[str, Any]], spec: SweepSpec) -> set:
    """(point id, seed) of the records already written by the spec's runner
    (:func:`_runners`: another runner's records are not its episodes); refuses another
    sweep's."""
    runners = _runners(spec)
    keys = set()
    for number, record in enumerate(records, start=1):
        if not isinstance(record.get("point"), str) or not is_int(record.get("seed")):
            raise SpecError(
                f"output {spec.output!r}: record {number} has no "
                f"point/seed; it is not a sweep output"
            )
        if record.get("sweep") != spec.name:
            raise SpecError(
                f"output {spec.output!r} holds records of sweep "
                f"{record.get('sweep')!r}, not {spec.name!r}; use another output"
            )
        if _own(record, runners):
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


def _mixing(point: SweepPoint, records: Sequence[Mapping[str, Any]], code: Mapping[str, Any],
            runners: Sequence[str]) -> str | None:
    """Why adding to ``point``'s ``records`` would mix runners, code or settings (None: it
    would not; ``runners``: the spec's runner and its aliases, :func:`_runners`)."""
    other_runner = [r for r in records if not _own(r, runners)]
    records = [r for r in records if _own(r, runners)]
    legacy = sum("code" not in r or "settings" not in r for r in records)
    other_code = [r for r in records if "code" in r and code_key(r["code"]) != code_key(code)]
    other_settings = [r for r in records if "settings" in r
                      and settings_conflict([r["settings"], point.settings]) is not None]
    if not (other_runner or legacy or other_code or other_settings):
        return None
    parts = []
    if other_runner:
        names = sorted({str(r["runner"]) for r in other_runner})
        parts.append(f"{len(other_runner)} record(s) of another runner ({', '.join(names)}; this spec's: "
                     f"{runners[0]})")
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
    """Stops (or, ``allow_mixed``, warns unless ``quiet``) before adding to points of another
    runner, other code or settings."""
    by_point: dict[str, list] = {}
    for record in records:
        by_point.setdefault(record["point"], []).append(record)
    points = {b.point.point_id: b.point for b in batches}
    runners = _runners(spec)
    reasons = [r for p in points.values() if (r := _mixing(p, by_point.get(p.point_id, []), code, runners))]
    if not reasons:
        return
    more = f" (and {len(reasons) - 1} more)" if len(reasons) > 1 else ""
    message = (f"output {spec.output!r}: resuming would add records to {len(reasons)} point(s) whose records "
               f"another runner, other code or settings made; {reasons[0]}{more}")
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


def _clock(seconds: float) -> str:
    """``H:MM:SS`` (``?`` for an unknown time)."""
    if not math.isfinite(seconds):
        return "?"
    minutes, secs = divmod(int(round(seconds)), 60)
    return f"{minutes // 60}:{minutes % 60:02d}:{secs:02d}"


class _Lines:
    """The sweep's progress where stderr is no terminal (a log file, ``nohup``): a line
    at the start and one plain line per finished batch (episodes done/total, rate, ETA),
    instead of redrawn bars."""

    def __init__(self, name: str, total: int, initial: int, batches: int):
        self.name, self.total, self.done, self.batches = name, total, initial, batches
        self.ran = self.finished = 0
        self.start = time.monotonic()
        self._print(f"{initial}/{total} episodes done, {total - initial} to run in {batches} batch(es)")

    def _print(self, text: str) -> None:
        print(f"{self.name}: {text}", file=sys.stderr, flush=True)

    def update(self, count: int) -> None:
        self.done += count
        self.ran += count
        self.finished += 1
        elapsed = time.monotonic() - self.start
        rate = self.ran / elapsed if elapsed > 0 else math.inf
        eta = (self.total - self.done) / rate if 0 < rate < math.inf else math.nan
        self._print(f"{self.done}/{self.total} episodes, batch {self.finished}/{self.batches}, "
                    f"{rate:.3g} ep/s, elapsed {_clock(elapsed)}, ETA {_clock(eta)}")

    def __enter__(self):
        return self

    def __exit__(self, *exc_info) -> None:
        pass


def _sweep_bar(enabled: bool, name: str, total: int, initial: int, batches: int):
    """tqdm's bar of the sweep's episodes on a terminal, else :class:`_Lines` (or nothing)."""
    if enabled and not _is_terminal(sys.stderr):
        return _Lines(name, total, initial, batches)
    return tqdm(total=total, initial=initial, desc=name, unit="ep", disable=not enabled, file=sys.stderr,
                dynamic_ncols=True)


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class _BatchBar:
    """The progress bar within a batch: steps done across its episodes, rate and ETA (on
    a terminal only)."""

    def __init__(self, enabled: bool, count: int):
        enabled = enabled and _is_terminal(sys.stderr)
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
        progress: show progress on stderr: on a terminal, bars (episodes of the sweep;
            steps within the running batch, local backend); elsewhere (a log file) one
            plain line per finished batch (episodes done/total, rate, ETA).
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
            with _sweep_bar(progress, spec.name, total, done_before, len(batches)) as bar:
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
    """Done/total episodes per selected point, read from the output (not locked).

    The spec is checked as :func:`run_sweep` checks it (every point's validation and
    sizes), so ``status`` refuses what ``run`` refuses. Counts by the records, never by
    listing the seeds.
    """
    grid = grid_points(spec)
    selected = select_points(grid, only, max_points)
    check_points(spec, grid)
    seeds = spec.seeds if isinstance(spec.seeds, range) else frozenset(spec.seeds)
    done = collections.Counter(point for point, seed in _done_keys(read_records(spec.output), spec) if seed in seeds)
    return [PointStatus(p, done[p.point_id], len(spec.seeds)) for p in selected]
