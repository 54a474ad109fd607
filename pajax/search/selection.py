"""SelectActions and Next(E(h)): the pluggable parts of PA-POMCPOW's action widening.

A **selection rule** turns the score terms of one node belief into (part of) E(h), on the
device, and tells the host whether a later refill can produce more. It is a frozen
(hashable) object with:

* ``check(lambdas)``: raise ``ValueError`` naming the field if it cannot use this Lambda;
* ``size(num_lambdas) -> K``: how many actions one scoring returns (static);
* ``select(terms, lambdas [L], cursor, salt) -> (actions [K] int32, ok [K] bool,
  scores [K])``: pure JAX, one node; ``ok`` marks the usable entries (a prefix);
* ``cursor_dtypes``: the dtypes of the device form of its refill cursor (``()``: none),
  ``cursor_values(cursor)`` the host cursor (or ``None`` at a first scoring) as that
  tuple, and ``cursor_after(actions, k, scores)`` the cursor after a scoring that
  produced ``actions`` (the usable ones of K), :data:`DONE` when nothing more can come.

Built-ins: :class:`SubsetSelection` (the paper's subset method, Algorithm 2) and
:class:`PrioritySelection` (the prioritisation method, produced a chunk at a time).

A **next rule** is ``next(remaining, rng) -> index`` into the list of E(h) entries not
yet added: :func:`next_best` (the paper: the next in order) and :func:`next_uniform` (the
authors' code: ``rand(acts)``).
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from pajax import scoring
from pajax.search.config import check
from pajax.search.tree import HostRandom

__all__ = [
    "DONE",
    "PriorityCursor",
    "PrioritySelection",
    "SubsetSelection",
    "TieBreak",
    "next_best",
    "next_uniform",
    "relabel",
    "relabel_keys",
]


class _Done:
    """The cursor of a node whose E(h) is complete (no refill can add to it)."""

    def __repr__(self) -> str:
        return "DONE"


DONE = _Done()


class TieBreak(enum.Enum):
    """How SelectActions breaks exact score ties.

    ``RANDOM``: by a per-node random relabelling of the action ids (chosen because with GP
    score terms thousands of actions tie exactly, and the lowest id then picks cells in
    raster order from the grid's corner). ``INDEX``: the lowest action id (Julia's
    ``argmax``).
    """

    RANDOM = "random"
    INDEX = "index"


# ---------------------------------------------------------------------- random relabelling
_TIE_PRIMES = (7919, 7927, 7933)  # multipliers of the random relabelling (see relabel)


def _tie_prime(num_actions: int) -> int:
    """The relabelling's multiplier: the first of ``_TIE_PRIMES`` that does not divide A."""
    return next(p for p in _TIE_PRIMES if num_actions % p)


def relabel(num_actions: int, salt):
    """A random permutation of the action ids, ``a -> (a p + salt) mod A``: [A] int32.

    ``p`` is a prime that does not divide A, so the map is a bijection; ``salt`` ([] int)
    is drawn per node by the host. Cheap (no sort), and spreads tied actions of a grid
    over the whole grid.
    """
    prime = _tie_prime(num_actions)
    if num_actions * prime >= 2**31:
        raise ValueError(f"num_actions={num_actions} too large for the int32 relabelling")
    ids = jnp.arange(num_actions, dtype=jnp.int32)
    return (ids * prime + jnp.asarray(salt, jnp.int32) % num_actions) % num_actions


def relabel_keys(num_actions: int, salt):
    """The inverse of :func:`relabel`: the relabelled id of every action, [A] int32.

    Action ``a`` sits at position ``((a - salt) p^-1) mod A`` of ``relabel``'s order, so
    breaking ties by these keys is breaking them by the relabelled ids, with no gather.
    Computed elementwise when ``A^2`` fits int32, else by one scatter.
    """
    ids = jnp.arange(num_actions, dtype=jnp.int32)
    if num_actions * num_actions >= 2**31:
        return jnp.zeros(num_actions, jnp.int32).at[relabel(num_actions, salt)].set(ids)
    shift = jnp.asarray(salt, jnp.int32) % num_actions
    return ((ids - shift) % num_actions) * pow(_tie_prime(num_actions), -1, num_actions) % num_actions


def _usable(chosen, terms):
    """``(safe ids, ok)``: picks clipped into range, and which of them are real and valid."""
    safe = jnp.clip(chosen, 0, terms.valid.shape[0] - 1)
    return safe, (chosen >= 0) & terms.valid[safe]


# ---------------------------------------------------------------------- subset method
@dataclasses.dataclass(frozen=True)
class SubsetSelection:
    """The subset method (paper Algorithm 2): for each lambda_j of Lambda in order, the
    best action by ``E[r] + lambda_j I`` not yet picked; at most |Lambda| actions per node.

    Attributes:
        tie_break: :class:`TieBreak` (default ``RANDOM``).
    """

    tie_break: TieBreak = TieBreak.RANDOM
    cursor_dtypes = ()

    def __post_init__(self):
        check(isinstance(self.tie_break, TieBreak), "tie_break", f"must be a TieBreak, got {self.tie_break!r}")

    def check(self, lambdas: tuple) -> None:
        check(len(lambdas) >= 2, "lambdas",
              "needs >= 2 values for the subset method (one value: use PrioritySelection)")

    def size(self, num_lambdas: int) -> int:
        return num_lambdas

    def select(self, terms, lambdas, cursor, salt):
        del cursor
        if self.tie_break is TieBreak.INDEX:
            chosen = scoring.select_subset(terms, lambdas).astype(jnp.int32)
        else:
            num_actions = terms.reward.shape[0]
            ranks = scoring.select_subset_ranked(terms, lambdas, relabel_keys(num_actions, salt))
            order = relabel(num_actions, salt)
            chosen = jnp.where(ranks >= 0, order[jnp.maximum(ranks, 0)], ranks).astype(jnp.int32)
        safe, ok = _usable(chosen, terms)
        return safe, ok, jnp.zeros(chosen.shape, jnp.float32)

    def cursor_values(self, cursor) -> tuple:
        return ()

    def cursor_after(self, actions: list[int], k: int, scores: np.ndarray) -> Any:
        return DONE


# ---------------------------------------------------------------------- prioritisation method
class PriorityCursor(NamedTuple):
    """Where a priority refill resumes: the (score, id) of the last action produced; the
    next ones rank below it by (score desc, id asc)."""

    score: float
    index: int


@dataclasses.dataclass(frozen=True)
class PrioritySelection:
    """The prioritisation method: every valid action by descending ``E[r] + lambda I``
    (one lambda), produced ``chunk`` at a time; ties go to the lowest id (the refill
    cursor is defined in id order).

    Attributes:
        chunk: how many actions one scoring produces (>= 1).
    """

    chunk: int = 16
    cursor_dtypes = (np.float32, np.int32, np.bool_)

    def __post_init__(self):
        ok = isinstance(self.chunk, (int, np.integer)) and not isinstance(self.chunk, bool) and self.chunk >= 1
        check(ok, "chunk", f"must be an integer >= 1, got {self.chunk!r}")

    def check(self, lambdas: tuple) -> None:
        check(len(lambdas) == 1, "lambdas", "needs exactly one value for the prioritisation method")

    def size(self, num_lambdas: int) -> int:
        return int(self.chunk)

    def select(self, terms, lambdas, cursor, salt):
        del salt
        after_score, after_index, has_after = cursor
        lam = lambdas[0]
        scores = scoring.action_scores(terms, lam)
        index = jnp.arange(terms.reward.shape[0])
        produced = (scores > after_score) | ((scores == after_score) & (index <= after_index))
        exclude = has_after & produced
        chosen = scoring.select_priority(terms, lam, int(self.chunk), exclude=exclude)
        safe, ok = _usable(chosen, terms)
        return safe, ok & ~exclude[safe], scores[safe]

    def cursor_values(self, cursor) -> tuple:
        if cursor is None:
            return (0.0, 0, False)
        return (cursor.score, cursor.index, True)

    def cursor_after(self, actions: list[int], k: int, scores: np.ndarray) -> Any:
        if len(actions) < k or not actions:
            return DONE
        return PriorityCursor(float(scores[len(actions) - 1]), actions[-1])


# ---------------------------------------------------------------------- next rules
def next_best(remaining: list[int], rng: HostRandom) -> int:
    """Next(E(h)) of the paper: the first remaining action (E(h) in its order)."""
    del remaining, rng
    return 0


def next_uniform(remaining: list[int], rng: HostRandom) -> int:
    """The authors' ``rand(acts)``: a uniformly random remaining action."""
    return rng.below(len(remaining))
