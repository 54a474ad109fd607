"""Append-only JSONL output of a sweep, safe against a kill at any moment.

A sweep writes one JSON object per line. Each batch of records is written with one
``write`` on an ``O_APPEND`` descriptor, then flushed to disk with ``os.fsync``, so a
finished record is never lost. A kill can leave at most one partial line at the end
of the file; :func:`open_output` repairs it (completes it if it parses, drops it if
not) before anything new is appended. One writer at a time holds an exclusive
``fcntl.flock`` on the output file itself for the whole sweep: the lock belongs to the
file (its inode), so two sweeps reaching it by different paths (a symlink, a relative
and an absolute path) cannot both schedule, and write, the same episodes. A
``<output>.lock`` file left by an earlier version of the sweep is locked too when it
exists, so a sweep of that version writing the same file is refused as well.

An output that cannot be used (a folder, no permission, a parent that is a file, a
corrupt line inside the file, a failed write) raises :class:`OutputError`, whose
message names the path and the cause.
"""

from __future__ import annotations

import fcntl
import json
import os
from collections.abc import Iterable, Mapping
from typing import Any

from pajax.sweep.spec import SpecError

__all__ = ["OutputError", "OutputLockedError", "SweepOutput", "open_output", "read_records"]


class OutputLockedError(RuntimeError):
    """Raised when another process holds the lock on a sweep's output."""


class OutputError(SpecError):
    """The output cannot be read or written; the message names the path and the cause."""


def _os_error(path: str, doing: str, err: OSError) -> OutputError:
    """An :class:`OutputError` for ``err`` raised while ``doing`` something with ``path``."""
    if isinstance(err, IsADirectoryError) or os.path.isdir(path):
        return OutputError(f"output {path!r} is a folder, not a file")
    cause = err.strerror or type(err).__name__
    where = f" ({err.filename!r})" if err.filename and os.fspath(err.filename) != path else ""
    return OutputError(f"output {path!r}: cannot {doing}: {cause}{where}")


def _split_lines(data: bytes) -> tuple[list[bytes], bytes]:
    """Splits file contents into complete lines and the unterminated tail."""
    *lines, tail = data.split(b"\n")
    return lines, tail


def _parse_line(line: bytes, number: int, path: str) -> dict[str, Any]:
    """Parses one complete line; a bad one means the file is not a sweep output."""
    try:
        record = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise OutputError(f"output {path!r}: line {number} is not valid JSON (only a partial last "
                          f"line is repaired; fix or remove this one)") from err
    if not isinstance(record, dict):
        raise OutputError(f"output {path!r}: line {number} is not a JSON object")
    return record


def _parse_tail(tail: bytes) -> dict[str, Any] | None:
    """Returns the unterminated last line as a record, or None if it is partial."""
    try:
        record = json.loads(tail)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    return record if isinstance(record, dict) else None


def _parse(data: bytes, path: str) -> tuple[list[dict[str, Any]], bytes, bool]:
    """Parses file contents.

    Returns:
        (records, tail, tail_complete): the records of all complete lines plus the
        tail's record when the tail parses; the tail bytes; whether the tail parsed.
    """
    lines, tail = _split_lines(data)
    records = [
        _parse_line(line, number, path)
        for number, line in enumerate(lines, start=1)
        if line.strip()
    ]
    tail_record = _parse_tail(tail) if tail.strip() else None
    if tail_record is not None:
        records.append(tail_record)
    return records, tail, tail_record is not None


def read_records(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Reads a sweep output without locking or repairing it.

    A partial last line (a sweep is writing, or was killed mid-write) is ignored.

    Args:
        path: the JSONL file; a missing file has no records.

    Returns:
        The records, in file order.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        return []
    try:
        with open(path, "rb") as handle:
            data = handle.read()
    except OSError as err:
        raise _os_error(path, "read it", err) from err
    records, _, _ = _parse(data, path)
    return records


def _encode(records: Iterable[Mapping[str, Any]]) -> bytes:
    """Encodes records as complete JSONL lines (strict JSON: no NaN)."""
    lines = (json.dumps(r, separators=(",", ":"), allow_nan=False) for r in records)
    return b"".join(line.encode() + b"\n" for line in lines)


def _write_all(fd: int, data: bytes) -> None:
    """Writes all bytes (``os.write`` may write fewer) and syncs them to disk."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]
    os.fsync(fd)


def _lock(fd: int, path: str, what: str) -> None:
    """Takes the exclusive lock on the open file ``fd`` (``what`` names it in the error)."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError as err:
        raise OutputLockedError(f"output {path!r} is locked by another running sweep ({what})") from err


def _legacy_lock(path: str) -> int:
    """Locks an existing ``path + '.lock'`` (an earlier version's lock file); -1 if none."""
    try:
        fd = os.open(path + ".lock", os.O_RDWR)
    except OSError:
        return -1
    try:
        _lock(fd, path, f"an earlier version's lock file {path + '.lock'!r}")
    except BaseException:
        os.close(fd)
        raise
    return fd


def _repair_tail(fd: int, size: int, tail: bytes, tail_complete: bool) -> None:
    """Completes a parseable unterminated last line, or truncates a partial one."""
    if not tail:
        return
    if tail_complete:
        _write_all(fd, b"\n")
    else:
        os.ftruncate(fd, size - len(tail))
        os.fsync(fd)


class SweepOutput:
    """A sweep's JSONL output, opened for appending under an exclusive lock.

    Use :func:`open_output` to create one, as a context manager.

    Attributes:
        path: the JSONL file.
        records: the complete records the file held when it was opened.
        repaired: whether a partial last line was dropped or completed on opening.
    """

    def __init__(self, path: str, fd: int, lock_fd: int, records, repaired: bool):
        self.path = path
        self.records: list[dict[str, Any]] = records
        self.repaired = repaired
        self._fd = fd
        self._lock_fd = lock_fd

    def append(self, records: Iterable[Mapping[str, Any]]) -> None:
        """Appends records as complete lines and syncs them to disk.

        Args:
            records: JSON-serialisable mappings (no NaN or infinity).

        Raises:
            OutputError: the write failed (disk full, file too large, ...).
        """
        data = _encode(records)
        if data:
            try:
                _write_all(self._fd, data)
            except OSError as err:
                raise _os_error(self.path, "append to it", err) from err

    def close(self) -> None:
        """Closes the file and releases the lock."""
        if self._fd >= 0:
            os.close(self._fd)
            if self._lock_fd >= 0:
                os.close(self._lock_fd)
            self._fd = self._lock_fd = -1

    def __enter__(self) -> SweepOutput:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def _read_all(fd: int) -> bytes:
    """Reads a file from its start."""
    chunks = []
    os.lseek(fd, 0, os.SEEK_SET)
    while chunk := os.read(fd, 1 << 20):
        chunks.append(chunk)
    return b"".join(chunks)


def _fsync_directory(path: str) -> None:
    """Makes a newly created file's directory entry durable."""
    dir_fd = os.open(os.path.dirname(os.path.abspath(path)), os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def _open_locked(path: str) -> tuple[int, bool]:
    """Creates the folder, opens (creating) the file for appending, locks it."""
    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    except OSError as err:
        raise _os_error(path, "create its folder", err) from err
    created = not os.path.exists(path)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
    except OSError as err:
        raise _os_error(path, "open it for writing", err) from err
    try:
        _lock(fd, path, "it holds a lock on the file")
    except BaseException:
        os.close(fd)
        raise
    return fd, created


def open_output(path: str | os.PathLike[str]) -> SweepOutput:
    """Locks, reads and repairs a sweep output, and opens it for appending.

    Args:
        path: the JSONL file; it and its directory are created when missing.

    Returns:
        A :class:`SweepOutput` holding the lock until it is closed.

    Raises:
        OutputLockedError: another process holds the lock.
        OutputError: the output cannot be created, read or repaired, or a complete line
            of it is not a JSON object.
    """
    path = os.fspath(path)
    fd, created = _open_locked(path)
    lock_fd = -1
    try:
        lock_fd = _legacy_lock(path)
        if created:
            _fsync_directory(path)
        data = _read_all(fd)
        records, tail, tail_complete = _parse(data, path)
        _repair_tail(fd, len(data), tail, tail_complete)
    except OSError as err:
        _close(fd, lock_fd)
        raise _os_error(path, "read or repair it", err) from err
    except BaseException:
        _close(fd, lock_fd)
        raise
    return SweepOutput(path, fd, lock_fd, records, repaired=bool(tail))


def _close(*fds: int) -> None:
    for fd in fds:
        if fd >= 0:
            os.close(fd)
