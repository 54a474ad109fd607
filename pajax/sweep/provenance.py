"""What produced a sweep's records: the code (its git commit and uncommitted changes) and
the versions of Python, JAX and NumPy. Imports no JAX.

:func:`code_state` describes the git repository that holds the imported ``pajax``
package: ``commit`` (HEAD), ``dirty`` (a ``*.py`` file or a ``pyproject.toml`` differs
from HEAD or is untracked; outputs, reports and notebooks do not count) and ``diff`` (16
hex digits of the SHA-256 of those differences, ``None`` when clean), so two dirty trees
compare equal only when their code is the same. Without git (or outside a repository)
``commit``, ``dirty`` and ``diff`` are ``None``.

:func:`machine` names the CPU the records were computed on. XLA compiles for the host
CPU, so the last bits of float results (and with them PA-POMCPOW's exact score ties)
can differ between CPU types: a record reproduces bit for bit on a machine of the same
``fingerprint``. It is recorded (``code["machine"]``) but not part of :func:`code_key`:
resuming a sweep on another machine is allowed.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import platform
import subprocess
from collections.abc import Mapping
from typing import Any

__all__ = ["CODE_PATHS", "ISA_FLAGS", "code_key", "code_state", "machine", "settings_conflict", "versions"]

CODE_PATHS = ("*.py", "*pyproject.toml")  # git pathspecs of what counts as code
# the /proc/cpuinfo flags that change what XLA's CPU code generator emits (vector width, FMA)
ISA_FLAGS = ("sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512dq", "avx512bw", "avx512vl",
             "avx512_vnni", "avx512_bf16", "amx_tile")


def _git(repo: str, *args: str) -> bytes | None:
    try:
        done = subprocess.run(["git", "-C", repo, *args], capture_output=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


def versions() -> dict[str, str | None]:
    """The versions of Python and of the installed jax, jaxlib and numpy (not imported)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for package in ("jax", "jaxlib", "numpy"):
        try:
            out[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            out[package] = None
    return out


def machine(cpuinfo: str | None = None) -> dict[str, Any]:
    """``{"cpu", "isa", "fingerprint"}`` of this machine (or of the ``cpuinfo`` text):
    the CPU model, the :data:`ISA_FLAGS` it has, the jaxlib version, and 12 hex digits
    of their SHA-256. Without ``/proc/cpuinfo``: ``platform.processor()``."""
    if cpuinfo is None:
        try:
            with open("/proc/cpuinfo") as handle:
                cpuinfo = handle.read()
        except OSError:
            cpuinfo = ""
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        name, _, value = line.partition(":")
        fields.setdefault(name.strip(), value.strip())
    cpu = fields.get("model name") or platform.processor() or platform.machine()
    flags = set(fields.get("flags", "").split())
    isa = [flag for flag in ISA_FLAGS if flag in flags]
    jaxlib = versions()["jaxlib"]
    digest = hashlib.sha256(repr((cpu, isa, jaxlib)).encode()).hexdigest()[:12]
    return {"cpu": cpu, "isa": isa, "jaxlib": jaxlib, "fingerprint": digest}


def _pajax_repo() -> str:
    import pajax

    return os.path.dirname(os.path.dirname(os.path.abspath(pajax.__file__)))


def code_state(repo: str | None = None) -> dict[str, Any]:
    """``{"commit", "dirty", "diff", "versions"}`` of ``repo`` (default: the one holding
    the imported ``pajax``); see the module docstring."""
    repo = repo or _pajax_repo()
    head = _git(repo, "rev-parse", "HEAD")
    if head is None:
        return {"commit": None, "dirty": None, "diff": None, "versions": versions(), "machine": machine()}
    diff = _git(repo, "diff", "HEAD", "--binary", "--", *CODE_PATHS) or b""
    listed = _git(repo, "ls-files", "--others", "--exclude-standard", "-z", "--", *CODE_PATHS) or b""
    top = (_git(repo, "rev-parse", "--show-toplevel") or repo.encode()).decode().strip()
    digest = hashlib.sha256(diff)
    untracked = sorted(name for name in listed.decode().split("\0") if name)
    for name in untracked:
        digest.update(b"\0" + name.encode() + b"\0")
        try:
            with open(os.path.join(top, name), "rb") as handle:
                digest.update(handle.read())
        except OSError:
            digest.update(b"<unreadable>")
    dirty = bool(diff.strip()) or bool(untracked)
    return {"commit": head.decode().strip(), "dirty": dirty, "diff": digest.hexdigest()[:16] if dirty else None,
            "versions": versions(), "machine": machine()}


def code_key(code: Mapping[str, Any] | None) -> tuple:
    """What two records' ``code`` must share to count as made by the same code."""
    if not isinstance(code, Mapping):
        return (None,)
    versions_ = code.get("versions") or {}
    return (code.get("commit"), code.get("diff"), tuple(sorted(versions_.items())))


def _leaves(tree: Any, prefix: str = "") -> dict[str, str]:
    if isinstance(tree, Mapping):
        out: dict[str, str] = {}
        for key, value in tree.items():
            out.update(_leaves(value, f"{prefix}{key}."))
        return out
    return {prefix.rstrip("."): repr(tree)}


def settings_conflict(settings: list[Mapping[str, Any]]) -> str | None:
    """The first setting that two of ``settings`` (resolved settings dicts) record with
    different values, as ``"path a vs b"``; None if they agree. A setting only some of
    them record does not conflict: it is a field added after those records were made,
    and a new field's default keeps the old behaviour (the project's rule; the committed
    records reproduce with it)."""
    seen: dict[str, str] = {}
    for one in settings:
        for path, value in _leaves(one).items():
            if seen.setdefault(path, value) != value:
                return f"{path} {seen[path]} vs {value}"
    return None
