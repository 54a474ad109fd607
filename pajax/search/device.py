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
* :func:`gathered`: like :func:`mapped` for up to N requests of B episodes, their number
  a run-time argument (one compiled call for any number); request ``j`` reads the
  batched ``ctx`` at row ``rows[j]`` on the device.

The ``shared`` argument of :func:`mapped` and :func:`gathered` (a planner's ``params``) is
one pytree for every episode, or a :class:`PerEpisode` of the same pytree with a leading
``[B]`` axis on every leaf: then episode ``b`` (request ``j``: row ``rows[j]``) reads row
``b``, sliced on the device like ``ctx``. Each form has its own compiled call, so the
shared one is the same computation whether or not per-episode params were ever used.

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
import jax.numpy as jnp
import numpy as np

from pajax.checks import check

__all__ = ["CACHE_SIZE", "PerEpisode", "cached", "gathered", "mapped", "split_problem", "to_host", "tree_row",
           "vmapped", "vmapped_shape", "with_fields"]

CACHE_SIZE = 64
_CACHE: collections.OrderedDict = collections.OrderedDict()


@dataclasses.dataclass(frozen=True)
class PerEpisode:
    """Run-time ``params`` per episode: ``params`` is the pytree of one episode's params
    with a leading ``[B]`` axis on every leaf (row ``b``: episode ``b``'s)."""

    params: Any


def tree_row(tree, row):
    """Row ``row`` of every leaf of ``tree`` (leaves ``[B, ...]`` -> ``[...]``); on the host
    or traced on the device."""
    return jax.tree_util.tree_map(lambda x: x[row], tree)


def _dispatch(key: tuple, build: Callable[[bool], Callable], arrays) -> Callable:
    """``call(shared, *args)``: the jitted ``build(per_episode)`` (cached under ``key`` and
    the form), ``per_episode`` if ``shared`` is a :class:`PerEpisode` (passed unwrapped)."""
    jitted: dict[bool, Callable] = {}

    def call(shared, *args):
        per_episode = isinstance(shared, PerEpisode)
        if per_episode not in jitted:
            jitted[per_episode] = cached((*key, per_episode), lambda: build(per_episode))
        return jitted[per_episode](arrays, shared.params if per_episode else shared, *args)

    return call


def _is_array(value: Any) -> bool:
    return isinstance(value, (jax.Array, np.ndarray))


def split_problem(problem) -> tuple[Any, dict[str, Any]]:
    """``(static, arrays)``: the problem with its array-valued fields set to ``None`` (a
    hashable jit-cache key) and those fields' values (``{name: array}``)."""
    if not dataclasses.is_dataclass(problem):
        return problem, {}
    values = {f.name: getattr(problem, f.name) for f in dataclasses.fields(problem)}  # any dataclass problem
    arrays = {name: value for name, value in values.items() if _is_array(value)}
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
    check(not unknown, "params.task", f"names no field(s) of {type(problem).__name__}: {sorted(unknown)}")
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
    def bound(arrays, *args):
        return fn(with_fields(skeleton, arrays), *static, *args)

    bound.__name__ = bound.__qualname__ = getattr(fn, "__name__", "bound")  # names the compiled call in profiles
    return bound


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
    ``[B]`` args, in turn, inside one call (``shared`` a :class:`PerEpisode`: its row b
    for entry b)."""
    skeleton, arrays = split_problem(problem)

    def build(per_episode: bool):
        one = _bind(skeleton, fn, static)

        def call(arrays, shared, *args):
            if per_episode:
                return jax.lax.map(lambda xs: one(arrays, *xs), (shared, *args))
            return jax.lax.map(lambda xs: one(arrays, shared, *xs), args)

        call.__name__ = call.__qualname__ = one.__name__
        return jax.jit(call)

    return _dispatch(("mapped", fn, skeleton, static), build, arrays)


def gathered(problem, fn: Callable, static: tuple = ()) -> Callable:
    """``call(shared, count, rows [N], ctx [B], *args [N])``: ``fn(problem, *static, shared,
    ctx[rows[j]], *args[j])`` for the first ``count`` of N request slots, one after another
    inside one call; entries ``count:`` of each output are zeros.

    ``count`` is a run-time argument, so one compiled call serves any number of requests
    up to N (the caller pads its requests to a fixed N, e.g. the number of trees) and the
    padding costs nothing on the device. ``shared`` (e.g. run-time ``params``) is the same
    for every request, or a :class:`PerEpisode` whose row ``rows[j]`` request ``j`` reads.
    Each request's ``ctx`` (and per-episode params) is sliced on the device, never
    gathered into a copy or sent to the host.
    """
    skeleton, arrays = split_problem(problem)

    def build(per_episode: bool):
        one = _bind(skeleton, fn, static)
        # jitted inside the call, so that the shape query and the loop body share one trace
        inner = jax.jit(one)

        def call(arrays, shared, count, rows, ctx, *args):
            def request(j):
                row = rows[j]
                own = tree_row(shared, row) if per_episode else shared
                return inner(arrays, own, tree_row(ctx, row), *tree_row(args, j))

            shapes = jax.eval_shape(request, 0)
            outputs = jax.tree_util.tree_map(lambda s: jnp.zeros((rows.shape[0], *s.shape), s.dtype), shapes)

            def body(j, outputs):
                return jax.tree_util.tree_map(lambda out, x: out.at[j].set(x), outputs, request(j))

            return jax.lax.fori_loop(0, count, body, outputs)

        call.__name__ = call.__qualname__ = one.__name__
        return jax.jit(call)

    dispatch = _dispatch(("gathered", fn, skeleton, static), build, arrays)

    def checked(shared, count, rows, *args):
        check(0 <= int(count) <= len(rows), "count", f"must be from 0 to the {len(rows)} request slots, got {count}")
        return dispatch(shared, count, rows, *args)

    return checked
