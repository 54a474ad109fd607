"""The checks of what :func:`pajax.search.plan` and the policies are given, before any work.

Keys, beliefs and the ``active`` mask are checked on the host: the beliefs against the
structure, shapes and dtype kinds of the problem's own ``reset`` belief, for NaN and inf
(one batched reduction on the device, :func:`finite_flag`), and by the problem's
``check_beliefs`` hook. A bad value raises ``ValueError`` naming the argument (and the
episodes at fault).
"""

from __future__ import annotations

import contextlib
import contextvars

import jax
import jax.numpy as jnp
import numpy as np

from pajax.checks import check
from pajax.problems.protocols import Environment, GenerativeModel
from pajax.search import device
from pajax.search.protocols import PlannerConfig, SearchProblem, conform, conforms
from pajax.types import dtype_of

__all__ = ["check_active", "check_beliefs", "check_environment", "check_keys", "check_plan_inputs", "check_problem",
           "checked_values", "finite_flag"]

_VALUES_CHECKED = contextvars.ContextVar("pajax_belief_values_checked", default=False)


@contextlib.contextmanager
def checked_values():
    """Inside this context the beliefs' values count as checked: :func:`check_beliefs`
    checks their structure, shapes and dtypes only. For callers that have just checked
    them (``run_episodes`` checks every updated belief), so that a large belief is not
    scanned twice per step."""
    token = _VALUES_CHECKED.set(True)
    try:
        yield
    finally:
        _VALUES_CHECKED.reset(token)


def finite_flag(tree) -> jax.Array:
    """[] bool: every floating-point entry of ``tree`` (one episode) is finite."""
    flags = [jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)
             if jnp.issubdtype(jnp.result_type(x), jnp.inexact)]
    return jnp.all(jnp.stack(flags)) if flags else jnp.ones((), bool)


def _finite(problem, belief):
    del problem
    return finite_flag(belief)


def _reset_belief(problem, key):
    return problem.reset(key)[1]


def check_keys(keys) -> jax.Array:
    """``keys`` as a device array: ``[B]`` typed JAX keys or ``[B, 2]`` uint32 key data, B >= 1."""
    if not isinstance(keys, jax.Array):
        keys = jnp.asarray(keys)
    typed = jnp.issubdtype(keys.dtype, jax.dtypes.prng_key)
    ok = (typed and keys.ndim == 1) or (keys.dtype == jnp.uint32 and keys.ndim == 2)
    check(ok and len(keys) > 0, "keys",
          f"must be a non-empty [B] batch of keys (jax.random.split(key, B)), got {keys.dtype}{list(keys.shape)}")
    return keys


def check_active(active, batch: int) -> None:
    """``active``: ``None`` or a ``[B]`` bool mask."""
    if active is None:
        return
    check(np.shape(active) == (batch,), "active", f"must have shape ({batch},), got {np.shape(active)}")
    dtype = dtype_of(active)
    check(dtype == np.bool_, "active", f"must be a bool mask, got dtype {dtype}")


def _kind(dtype) -> str:
    for kind, name in ((jnp.bool_, "bool"), (jnp.integer, "integer"), (jnp.inexact, "floating-point")):
        if jnp.issubdtype(dtype, kind):
            return name
    return str(dtype)


def _check_structure(problem, keys, beliefs) -> None:
    """Leaves ``[B, ...]`` with the structure, shapes and dtype kinds of ``problem.reset``'s
    belief (for a problem with the :class:`~pajax.problems.protocols.Environment` role)."""
    batch = len(keys)
    leaves, treedef = jax.tree_util.tree_flatten(beliefs)
    for leaf in leaves:
        check(np.ndim(leaf) >= 1 and np.shape(leaf)[0] == batch, "beliefs",
              f"every leaf must have leading size B = {batch}, got shape {np.shape(leaf)}")
    if not conforms(problem, Environment):  # a problem that only plans: only the batch size is checked
        return
    spec = device.vmapped_shape(problem, _reset_belief, (0,), keys[:1])
    spec_leaves, spec_def = jax.tree_util.tree_flatten(spec)
    check(treedef == spec_def, "beliefs", f"must have the structure of {type(problem).__name__}.reset's belief "
                                          f"({spec_def}), got {treedef}")
    for i, (leaf, want) in enumerate(zip(leaves, spec_leaves)):
        where = f"beliefs (leaf {i} of {len(leaves)})" if len(leaves) > 1 else "beliefs"
        check(np.shape(leaf)[1:] == want.shape[1:], where,
              f"must have shape [B, {', '.join(map(str, want.shape[1:]))}], got {list(np.shape(leaf))}")
        got = jnp.result_type(leaf)
        check(_kind(got) == _kind(want.dtype), where, f"must be {_kind(want.dtype)} ({want.dtype}), got {got}")


def check_beliefs(problem, keys, beliefs, active=None) -> None:
    """B beliefs for ``problem``: structure, shapes and dtype kinds of its ``reset`` belief,
    no NaN or inf in an active episode, and the problem's own ``check_beliefs``."""
    _check_structure(problem, keys, beliefs)
    if _VALUES_CHECKED.get():
        return
    ok = np.asarray(device.vmapped(problem, _finite, (0,))(beliefs))
    mask = np.ones(len(keys), bool) if active is None else np.asarray(active, bool)
    bad = np.flatnonzero(mask & ~ok)
    check(bad.size == 0, "beliefs", f"contain NaN or inf in episode(s) {bad.tolist()}")
    problem.check_beliefs(beliefs)


def check_problem(problem) -> None:
    """``problem`` can be searched: it has the :class:`~pajax.problems.protocols.GenerativeModel`
    and :class:`~pajax.problems.protocols.PlannerHooks` roles (:class:`PartError` naming
    each missing member; a string or a dataclass of settings in its place has neither)."""
    conform(problem, SearchProblem, "problem",
            "a Problem (the GenerativeModel and PlannerHooks roles, pajax.problems.protocols)")


def check_environment(problem) -> None:
    """``problem`` can be played: it has the :class:`~pajax.problems.protocols.Environment`
    role (reset, env_step, update_belief, ...) and the
    :class:`~pajax.problems.protocols.GenerativeModel` role (a policy's action is checked
    at the root against ``root_valid_actions(context(belief))``)."""
    conform(problem, Environment, "problem", "a Problem (the Environment role, pajax.problems.protocols)")
    conform(problem, GenerativeModel, "problem", "a Problem (the GenerativeModel role, pajax.problems.protocols)")


def check_plan_inputs(problem, config, keys, beliefs, active) -> jax.Array:
    """All of :func:`pajax.search.plan`'s inputs but ``params``; returns the keys."""
    check_problem(problem)
    conform(config, PlannerConfig, "config", "a planner config (POMCPConfig, POMCPOWConfig, PAPOMCPOWConfig, ...)")
    keys = check_keys(keys)
    check_active(active, len(keys))
    check_beliefs(problem, keys, beliefs, active)
    return keys
