"""Where a sweep's batches run: in this process, or as tasks on a Ray cluster.

A *batch* is one point of the sweep grid (task, planner, budget) with up to B seeds;
the runner plays its episodes in lockstep and returns one record per seed. A backend
runs batches and yields each one's records as it completes; only the driver writes
them to the output, so resuming works the same with every backend.

The runner is named by import path, ``"module:function"``, and is imported where the
batch runs (a Ray worker imports it too, so it must be importable there). A runner module
that moved keeps its old name in :data:`MOVED_RUNNERS`, the one table of former names:
:func:`import_callable` resolves through it, and a resume counts a record of the old
name as the new name's (:func:`current_path`).
"""

from __future__ import annotations

import copy
import datetime
import importlib
import inspect
import json
import socket
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, NamedTuple

import pajax
from pajax.checks import check_int, check_one_of, check_positive_float

__all__ = [
    "BACKENDS",
    "Batch",
    "LocalBackend",
    "RayBackend",
    "RunnerError",
    "MOVED_RUNNERS",
    "SweepPoint",
    "current_path",
    "execute_batch",
    "import_callable",
    "make_backend",
]

BACKENDS = ("local", "ray")

# Runner modules that moved: {former module: current module}. Committed specs and records
# (results/**.jsonl, never rewritten) name runners by the former paths, so each resolves to
# the same function and its records count as that function's.
MOVED_RUNNERS: dict[str, str] = {
    "experiments.runner": "pajax.experiment.runner",  # the experiment layer moved into pajax/
    "experiments.sensor_runner": "pajax.experiment.runner",  # the sensor task's runner before 4dce764
}


def current_path(path: str) -> str:
    """``path`` (``"module:attribute"``) with a moved module's current name
    (:data:`MOVED_RUNNERS`); any other path as it is."""
    module, sep, attribute = path.partition(":")
    return MOVED_RUNNERS.get(module, module) + sep + attribute


class RunnerError(RuntimeError):
    """Raised when a runner returns something other than one record per seed."""


class SweepPoint(NamedTuple):
    """One point of the sweep grid.

    Attributes:
        point_id: stable hash of the canonical JSON of (task, planner, budget).
        task: the task config, with a ``name`` key.
        planner: the planner config, with a ``name`` key.
        budget: simulator calls per planning step.
        settings: the point's resolved settings as its validator returned them (JSON),
            or None; written into each record as ``settings``.
    """

    point_id: str
    task: Mapping[str, Any]
    planner: Mapping[str, Any]
    budget: int
    settings: Mapping[str, Any] | None = None


class Batch(NamedTuple):
    """Episodes of one point, run together in lockstep by one runner call.

    Attributes:
        sweep: the sweep's name.
        runner: the runner's import path, ``"module:function"``.
        point: the grid point.
        seeds: the episodes' seeds, at most B of them.
        code: the code's provenance written into each record
            (:func:`pajax.sweep.provenance.code_state`), or None.
        allow_mixed: the records say ``"allow_mixed": true`` (the sweep was resumed
            onto records of other code or settings on purpose).
    """

    sweep: str
    runner: str
    point: SweepPoint
    seeds: tuple[int, ...]
    code: Mapping[str, Any] | None = None
    allow_mixed: bool = False


def import_callable(path: str) -> Callable[..., Any]:
    """Imports a callable named ``"module:attribute"`` (the attribute may be dotted; a moved
    module's former name is read as its current one, :func:`current_path`).

    Raises:
        ValueError: the path is malformed, or does not name an importable callable.
    """
    module_name, sep, attribute = current_path(path).partition(":")
    if not sep or not module_name or not attribute:
        raise ValueError(f"{path!r} is not of the form 'module:function'")
    try:
        target: Any = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"cannot import module {module_name!r}: {err}") from err
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise ValueError(f"module {module_name!r} has no attribute {attribute!r}")
        target = getattr(target, part)
    if not callable(target):
        raise ValueError(f"{path!r} is not callable")
    return target


def _to_builtin(value: Any) -> Any:
    """JSON fallback: NumPy/JAX scalars and arrays become Python numbers and lists."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _normalised(record: Mapping[str, Any], batch: Batch, seed: int) -> dict[str, Any]:
    """Round-trips a runner record through strict JSON, as it will be read back."""
    try:
        text = json.dumps(record, default=_to_builtin, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise RunnerError(
            f"runner {batch.runner!r}, point {batch.point.point_id}, seed {seed}: "
            f"record is not strict JSON ({err})"
        ) from err
    return json.loads(text)


def _sweep_fields(batch: Batch, seed: int) -> dict[str, Any]:
    """The fields the sweep adds to each runner record."""
    now = datetime.datetime.now(datetime.UTC)
    fields = {
        "sweep": batch.sweep,
        "point": batch.point.point_id,
        "runner": batch.runner,
        "task": dict(batch.point.task),
        "planner": dict(batch.point.planner),
        "budget": batch.point.budget,
        "seed": seed,
        "settings": batch.point.settings,
        "code": batch.code,
        "pajax_version": pajax.__version__,
        "timestamp": now.isoformat(timespec="seconds"),
        "host": socket.gethostname(),
    }
    if batch.allow_mixed:
        fields["allow_mixed"] = True
    return fields


def _annotated(figures: dict[str, Any], batch: Batch, seed: int) -> dict[str, Any]:
    """Merges the sweep's fields and a runner's figures; the runner may echo ours."""
    fields = _sweep_fields(batch, seed)
    clashes = sorted(
        k for k in fields.keys() & figures.keys() if fields[k] != figures[k]
    )
    if clashes:
        raise RunnerError(
            f"runner {batch.runner!r} returned fields the sweep sets: {clashes}"
        )
    return {**fields, **figures}


def _takes_progress(runner: Callable) -> bool:
    """Whether ``runner`` takes a ``progress`` keyword (or any keyword)."""
    try:
        parameters = inspect.signature(runner).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.name == "progress" or p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters)


def execute_batch(batch: Batch, progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Runs one batch and returns its complete records, one per seed, in order.

    Args:
        batch: the point and seeds to run.
        progress: passed to a runner that takes a ``progress`` keyword:
            ``progress(steps_done, steps_total)`` across the batch's episodes.

    Returns:
        Records: the sweep's fields (sweep, point, runner, task, planner, budget,
        seed, settings, code, pajax_version, timestamp, host; allow_mixed) plus the
        runner's figures.

    Raises:
        RunnerError: the runner did not return one JSON-serialisable mapping per seed.
    """
    runner = import_callable(batch.runner)
    point = batch.point
    task, planner = copy.deepcopy(point.task), copy.deepcopy(point.planner)
    extra = {"progress": progress} if progress is not None and _takes_progress(runner) else {}
    results = runner(task, planner, point.budget, list(batch.seeds), **extra)
    if not isinstance(results, Sequence) or len(results) != len(batch.seeds):
        count = (
            len(results) if isinstance(results, Sequence) else type(results).__name__
        )
        raise RunnerError(
            f"runner {batch.runner!r} returned {count} records for "
            f"{len(batch.seeds)} seeds (point {point.point_id})"
        )
    records = []
    for seed, result in zip(batch.seeds, results, strict=True):
        if not isinstance(result, Mapping):
            raise RunnerError(
                f"runner {batch.runner!r} returned a {type(result).__name__}, "
                f"not a mapping, for seed {seed}"
            )
        records.append(_annotated(_normalised(result, batch, seed), batch, seed))
    return records


class LocalBackend:
    """Runs batches one after another in this process, in the order given."""

    def run(self, batches: Sequence[Batch], on_batch: Callable | None = None) -> Iterator[tuple[Batch, list[dict]]]:
        """Yields ``(batch, records)`` for each batch, in order. ``on_batch(index, batch)``
        may return the ``progress`` callback of that batch's runner."""
        for index, batch in enumerate(batches):
            progress = on_batch(index, batch) if on_batch is not None else None
            yield batch, execute_batch(batch, progress)


def _import_ray():
    """Imports Ray lazily, with an install hint when it is missing."""
    try:
        import ray
    except ImportError as err:
        raise ImportError(
            "the 'ray' backend needs Ray: pip install -e '.[ray]' (or 'ray>=2.9')"
        ) from err
    return ray


class RayBackend:
    """Runs each batch as one Ray task; yields results as they complete.

    Args:
        address: a running cluster's address (``"host:port"`` or ``"auto"``); None
            starts a fresh local instance for the sweep and stops it afterwards.
        num_cpus: CPUs of a fresh local instance (None: all); ignored with address.
        cpus_per_task: CPUs Ray reserves for each batch.
        max_in_flight: batches submitted at once (None: twice the cluster's CPUs
            divided by ``cpus_per_task``); the rest wait, so a stopped driver wastes
            little work.
    """

    def __init__(
        self,
        address: str | None = None,
        *,
        num_cpus: int | None = None,
        cpus_per_task: float = 1.0,
        max_in_flight: int | None = None,
    ):
        check_positive_float(cpus_per_task, "cpus_per_task")  # Ray takes fractions of a CPU
        if max_in_flight is not None:
            check_int(max_in_flight, "max_in_flight", 1)
        _import_ray()  # fail here, before the sweep runs anything
        self.address = address
        self.num_cpus = num_cpus
        self.cpus_per_task = cpus_per_task
        self.max_in_flight = max_in_flight
        self._started = False

    def _check_reachable(self) -> None:
        """A ``host:port`` address must accept a TCP connection (Ray's own error for a
        port nobody listens on speaks of tokens)."""
        host, sep, port = (self.address or "").rpartition(":")
        if not sep or not port.isdigit() or "://" in self.address:
            return  # "auto", "ray://...": Ray resolves these itself
        try:
            socket.create_connection((host or "127.0.0.1", int(port)), timeout=5).close()
        except OSError as err:
            raise ValueError(f"no Ray cluster answers at {self.address} ({err.strerror or err})") from err

    def start(self) -> None:
        """Connects to the cluster (or starts a local instance) before anything is written.

        Raises:
            ValueError: nobody answers at the address, or ``ray.init`` fails.
        """
        ray = _import_ray()
        if ray.is_initialized():
            return
        self._check_reachable()
        try:
            if self.address is None:
                ray.init(num_cpus=self.num_cpus, include_dashboard=False)
            else:
                ray.init(address=self.address)
        except Exception as err:  # Ray raises ConnectionError, RuntimeError, its own types
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise ValueError(f"cannot connect to Ray at {self.address or 'a new local instance'}: {first}") from err
        self._started = True

    def close(self) -> None:
        """Stops the Ray instance this backend started (none otherwise)."""
        if self._started:
            _import_ray().shutdown()
            self._started = False

    def _window(self, ray) -> int:
        if self.max_in_flight is not None:
            return self.max_in_flight
        cpus = ray.cluster_resources().get("CPU", 1.0)
        return max(1, int(2 * cpus / self.cpus_per_task))

    def run(self, batches: Sequence[Batch]) -> Iterator[tuple[Batch, list[dict]]]:
        """Yields ``(batch, records)`` for each batch, in order of completion."""
        ray = _import_ray()
        self.start()
        remote = ray.remote(num_cpus=self.cpus_per_task, max_retries=2)(execute_batch)
        queue = iter(batches)
        pending: dict[Any, Batch] = {}
        try:
            window = self._window(ray)

            def submit_until_full() -> None:
                while (
                    len(pending) < window and (batch := next(queue, None)) is not None
                ):
                    pending[remote.remote(batch)] = batch

            submit_until_full()
            while pending:
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                batch = pending.pop(ref)
                records = ray.get(ref)
                submit_until_full()
                yield batch, records
        finally:
            for ref in pending:
                ray.cancel(ref)
            self.close()


def make_backend(name: str, address: str | None = None):
    """Returns the backend named ``"local"`` or ``"ray"``.

    Args:
        name: one of :data:`BACKENDS`.
        address: the Ray cluster's address (ray only; None starts a local instance).

    Raises:
        ValueError: unknown name, or an address given to the local backend.
    """
    check_one_of(name, "backend", BACKENDS)
    if name == "local":
        if address is not None:
            raise ValueError("address is only used by the 'ray' backend")
        return LocalBackend()
    return RayBackend(address)
