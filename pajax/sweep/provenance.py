"""What produced a sweep's records: the code (its git commit and uncommitted changes) and
the versions of Python, JAX and NumPy. Imports no JAX.

:func:`code_state` describes the git repository that holds the imported ``pajax``
package: ``commit`` (HEAD), ``dirty`` (a ``*.py`` file or a ``pyproject.toml`` differs
from HEAD or is untracked; outputs, reports and notebooks do not count) and ``diff`` (16
hex digits of the SHA-256 of those differences, ``None`` when clean), so two dirty trees
compare equal only when their code is the same. Without git (or outside a repository)
``commit``, ``dirty`` and ``diff`` are ``None``.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import platform
import subprocess
from collections.abc import Mapping
from typing import Any

__all__ = ["CODE_PATHS", "code_key", "code_state", "versions"]

CODE_PATHS = ("*.py", "*pyproject.toml")  # git pathspecs of what counts as code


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


def _pajax_repo() -> str:
    import pajax

    return os.path.dirname(os.path.dirname(os.path.abspath(pajax.__file__)))


def code_state(repo: str | None = None) -> dict[str, Any]:
    """``{"commit", "dirty", "diff", "versions"}`` of ``repo`` (default: the one holding
    the imported ``pajax``); see the module docstring."""
    repo = repo or _pajax_repo()
    head = _git(repo, "rev-parse", "HEAD")
    if head is None:
        return {"commit": None, "dirty": None, "diff": None, "versions": versions()}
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
            "versions": versions()}


def code_key(code: Mapping[str, Any] | None) -> tuple:
    """What two records' ``code`` must share to count as made by the same code."""
    if not isinstance(code, Mapping):
        return (None,)
    versions_ = code.get("versions") or {}
    return (code.get("commit"), code.get("diff"), tuple(sorted(versions_.items())))
