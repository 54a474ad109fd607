"""The one place where per-episode functions are jitted and batched over B episodes.

A problem is a frozen dataclass. Its static settings (ints, floats, strings) key the jit
cache; array-valued settings (a terrain, a fuel map, a traced weight) are *data*: they
are split off (:func:`split_problem`) and passed to every compiled call as an argument,
so a problem that differs only in its arrays reuses the compiled code. Run-time
parameters of a planner (``params``, e.g. PA-POMCPOW's Lambda) are arguments too.

Three ways to batch a function ``fn(problem, *args)`` of one episode:

* :func:`vmapped`: ``jit(vmap(fn))`` over the leading ``[B]`` axis of the mapped args;
* :func:`mapped`: ``jit(lax.map(fn))``, one episode after another inside one call (for
  functions with data-dependent loops, where vmap would run every member's loop: with
  ``TieBreak.INDEX`` scoring's pruned selection has fallback loops that one member needs
  and, vmapped, all members run; with the random tie-break vmap was no faster);
* :func:`gathered`: like :func:`mapped` for K requests of B episodes: request ``j``
  reads the batched ``ctx`` at row ``rows[j]`` on the device.

``static`` is a tuple of hashable settings passed before the batched args
(``fn(problem, *static, *args)``), e.g. a planner config. Compiled calls are cached per
(function, static problem, static) in a bounded LRU cache (:data:`CACHE_SIZE` entries),
so a long study never grows memory without bound; ``fn`` must be a module-level
function (a fresh lambda per call would never hit the cache).
"""

from __future__ import annotations

import collections
import copy
import dataclasses
from typing import Any, Callable, Hashable

import jax
import numpy as np

__all__ = ["CACHE_SIZE", "cached", "gathered", "mapped", "split_problem", "to_host", "vmapped",
           "vmapped_shape", "with_fields"]

CACHE_SIZE = 64
_CACHE: collections.OrderedDict = collections.OrderedDict()


def _is_array(value: Any) -> bool:
    return isinstance(value, (jax.Array, np.ndarray))


def split_problem(problem) -> tuple[Any, dict[str, Any]]:
    """``(static, arrays)``: the problem with its array-valued fields set to ``None`` (a
    hashable jit-cache key) and those fields' values (``{name: array}``)."""
    if not dataclasses.is_dataclass(problem):
        return problem, {}
    arrays = {f.name: getattr(problem, f.name) for f in dataclasses.fields(problem)
              if _is_array(getattr(problem, f.name))}
    if not arrays:
        return problem, {}
    static = copy.copy(problem)
    for name in arrays:
        object.__setattr__(static, name, None)
    return static, arrays


def with_fields(problem, values: dict[str, Any]):
    """A copy of the frozen ``problem`` with fields set to ``values`` (arrays, possibly
    traced), without re-running its validation; ``problem`` itself if ``values`` is empty."""
    if not values:
        return problem
    unknown = set(values) - {f.name for f in dataclasses.fields(problem)}
    if unknown:
        raise ValueError(f"params.task: {type(problem).__name__} has no field(s) {sorted(unknown)}")
    problem = copy.copy(problem)
    for name, value in values.items():
        object.__setattr__(problem, name, value)
    return problem


def to_host(tree):
    """Device arrays to NumPy, leaf by leaf (much cheaper than ``jax.device_get`` here)."""
    return jax.tree_util.tree_map(np.asarray, tree)


def cached(key: Hashable, build: Callable[[], Any]) -> Any:
    """``build()`` once per ``key`` (bounded LRU cache of :data:`CACHE_SIZE` entries)."""
    try:
        hash(key)
    except TypeError as err:
        raise ValueError(f"problem/config: static settings must be hashable ({err})") from None
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    value = build()
    _CACHE[key] = value
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.popitem(last=False)
    return value


def _bind(skeleton, fn, static: tuple):
    return lambda arrays, *args: fn(with_fields(skeleton, arrays), *static, *args)


def vmapped(problem, fn: Callable, in_axes: tuple, static: tuple = ()) -> Callable:
    """``call(*args)`` = ``jit(vmap(fn(problem, *static, *args)))``, ``in_axes`` for ``args``."""
    skeleton, arrays = split_problem(problem)
    jitted = cached(("vmapped", fn, skeleton, tuple(in_axes), static),
                    lambda: jax.jit(jax.vmap(_bind(skeleton, fn, static), in_axes=(None, *in_axes))))
    return lambda *args: jitted(arrays, *args)


def vmapped_shape(problem, fn: Callable, in_axes: tuple, *args):
    """The output shapes and dtypes of ``vmapped(problem, fn, in_axes)(*args)``, traced
    once per (function, static problem, argument shapes) and cached; nothing runs."""
    skeleton, arrays = split_problem(problem)
    shapes = tuple((np.shape(x), str(getattr(x, "dtype", type(x)))) for x in jax.tree_util.tree_leaves(args))
    return cached(("shape", fn, skeleton, tuple(in_axes), shapes),
                  lambda: jax.eval_shape(jax.vmap(_bind(skeleton, fn, ()), in_axes=(None, *in_axes)), arrays, *args))


def mapped(problem, fn: Callable, static: tuple = ()) -> Callable:
    """``call(shared, *args)``: ``fn(problem, *static, shared, *xs)`` for each entry of the
    ``[B]`` args, in turn, inside one call."""
    skeleton, arrays = split_problem(problem)

    def build():
        one = _bind(skeleton, fn, static)
        return jax.jit(lambda arrays, shared, *args: jax.lax.map(lambda xs: one(arrays, shared, *xs), args))

    jitted = cached(("mapped", fn, skeleton, static), build)
    return lambda *args: jitted(arrays, *args)


def gathered(problem, fn: Callable, static: tuple = ()) -> Callable:
    """``call(shared, rows [K], ctx [B], *args [K])``: ``fn(problem, *static, shared,
    ctx[rows[j]], *args[j])`` for K requests, one after another inside one call.

    ``shared`` (e.g. run-time ``params``) is the same for every request. Each request's
    ``ctx`` is sliced on the device, never gathered into a copy or sent to the host.
    """
    skeleton, arrays = split_problem(problem)

    def build():
        one = _bind(skeleton, fn, static)

        def call(arrays, shared, rows, ctx, *args):
            def body(inputs):
                row, *rest = inputs
                return one(arrays, shared, jax.tree_util.tree_map(lambda x: x[row], ctx), *rest)

            return jax.lax.map(body, (rows, *args))

        return jax.jit(call)

    jitted = cached(("gathered", fn, skeleton, static), build)
    return lambda *args: jitted(arrays, *args)
