"""Helpers shared by the test files to keep the number of distinct compiled programs down.

Most of the suite's time is XLA compilation: every distinct problem, batch size or planner
config compiles the driver's calls afresh, and every eager ``jnp`` operation on a new shape
compiles a small program of its own. These helpers run the library's own batched calls (the
ones ``run_episodes`` and ``plan`` compile) so that tests on the same problem and batch
share one compiled program instead of tracing their own.
"""

from __future__ import annotations

import functools

from pajax.episodes import env_calls

_CACHES: list = []


def cached(fn):
    """``functools.cache(fn)`` for results of pajax code kept across tests; conftest's
    ``_clear_compiled`` empties these caches with the compiled functions (mutmut's stats run
    must see every test call the code it depends on)."""
    fn = functools.cache(fn)
    _CACHES.append(fn)
    return fn


def clear_caches():
    for fn in _CACHES:
        fn.cache_clear()


def reset_batch(problem, keys):
    """``jax.vmap(problem.reset)(keys)`` as one compiled call: the batched reset of
    ``run_episodes`` (pajax.episodes.env_calls), not one compile per operation."""
    return env_calls(problem)[0](keys)
