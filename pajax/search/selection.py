"""SelectActions and Next(E(h)): the pluggable parts of PA-POMCPOW's action widening.

A **selection rule** (:class:`pajax.search.protocols.SelectionRule`) turns the score
terms of one node belief into (part of) E(h), on the device, and tells the host whether a
later refill can produce more. It is a frozen (hashable) object with:

* ``check(lambdas)``: raise ``ValueError`` naming the field if it cannot use this Lambda;
* ``size(num_lambdas) -> K``: how many actions one scoring returns (static);
* ``select(terms, lambdas [L], cursor, salt) -> (actions [K] int32, ok [K] bool,
  scores [K])``: pure JAX, one node; ``ok`` marks the usable entries (a prefix);
* ``cursor_dtypes``: the dtypes of the device form of its refill cursor (``()``: none),
  ``cursor_values(cursor)`` the host cursor (or ``None`` at a first scoring) as that
  tuple, and ``cursor_after(actions, k, scores)`` the cursor after a scoring that
  produced ``actions`` (the usable ones of K), :data:`DONE` when nothing more can come;
* ``stochastic`` and ``revising`` (bools): whether it also has the members of the two
  extensions below (checked when a ``PAPOMCPOWConfig`` is made).

Built-ins: :class:`SubsetSelection` (the paper's subset method, Algorithm 2),
:class:`PrioritySelection` (the prioritisation method, produced a chunk at a time),
:class:`GumbelSelection` (E(h) drawn by Plackett–Luce, with its exact log-probability)
and :class:`DynamicSubset` (a subset or Gumbel rule whose E(h) the search revises from
the action values).

Extensions of the interface, read by PA-POMCPOW:

* **stochastic rules** (``stochastic = True``, :class:`~pajax.search.protocols.StochasticRule`):
  ``temperature`` (its default tau), ``select(..., temperature=tau)`` and
  ``log_prob(terms, lambdas, actions, ok, temperature) -> []``, exact and differentiable;
  ``grad`` (bool): the scoring also returns the gradient of that log-probability with
  respect to the run-time parameters (recorded per scored node in the search statistics);
* **revising rules** (``revising = True``, :class:`~pajax.search.protocols.RevisingRule`):
  ``split(actions, num_lambdas) -> (E(h), reserve)`` on the host after a scoring, and
  ``revise(tree, h, reserve, revised) -> Revise | None`` at every later visit of ``h``:
  it reads the tree, and the planner applies the :class:`Revise` it returns.

A **next rule** (:class:`~pajax.search.protocols.NextRule`) is ``next(remaining, rng) ->
index`` into the list of E(h) entries not yet added: :func:`next_best` (the paper: the
next in order) and :func:`next_uniform` (the authors' code: ``rand(acts)``).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from pajax import scoring
from pajax.checks import check_int
from pajax.search.config import check
from pajax.search.jsonform import JsonForm, OneOf, build, from_dict, join
from pajax.search.protocols import PartError, RevisingRule, SelectionRule, StochasticRule, conform
from pajax.search.tree import HostRandom, Tree

__all__ = [
    "DONE",
    "NEXT_RULES",
    "SELECTION_OPTIONS",
    "SELECTION_RULES",
    "DynamicSubset",
    "GumbelSelection",
    "PriorityCursor",
    "PrioritySelection",
    "Revise",
    "Revision",
    "SubsetSelection",
    "TieBreak",
    "check_rule",
    "next_best",
    "next_uniform",
    "relabel",
    "relabel_keys",
    "rule_from_options",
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
    raster order from the grid's corner). ``INDEX``: the lowest action id (``argmax`` over
    the actions in id order). Neither is the authors' order: their ``argmax`` ran over
    ``collect()`` of a Julia ``Set`` of actions (sisl/PA-POMCPOW.jl 67c56f1,
    ``src/pomdps/gaussianpomdp.jl``), so their ties fell in the Set's hash order, an
    arbitrary order closer in effect to ``RANDOM`` than to raster order.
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
    if num_actions * prime >= 2**31:  # a capacity of the relabelling, not an input check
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
class SubsetSelection(JsonForm):
    """The subset method (paper Algorithm 2): for each lambda_j of Lambda in order, the
    best action by ``E[r] + lambda_j I`` not yet picked; at most |Lambda| actions per node.

    Attributes:
        tie_break: :class:`TieBreak` (default ``RANDOM``; its JSON form, :meth:`from_dict`,
            takes the value, ``"index"``).
    """

    tie_break: TieBreak = TieBreak.RANDOM
    cursor_dtypes = ()
    stochastic = False
    revising = False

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
class PrioritySelection(JsonForm):
    """The prioritisation method: every valid action by descending ``E[r] + lambda I``
    (one lambda), produced ``chunk`` at a time; ties go to the lowest id (the refill
    cursor is defined in id order).

    Attributes:
        chunk: how many actions one scoring produces (>= 1).
    """

    chunk: int = 16
    cursor_dtypes = (np.float32, np.int32, np.bool_)
    stochastic = False
    revising = False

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


# ---------------------------------------------------------------------- Plackett-Luce draws
_GUMBEL_SEED = 0x6A3B  # base key of the per-node Gumbel noise (folded with the node's salt)


def _logits(terms, lam, temperature):
    """``(r + lam i) / tau`` at the valid actions, 0 elsewhere: [A], finite, with no
    gradient through the invalid entries."""
    reward = jnp.where(terms.valid, terms.reward, 0.0)
    info = jnp.where(terms.valid, terms.info, 0.0)
    return jnp.where(terms.valid, (reward + lam * info) / temperature, 0.0)


@dataclasses.dataclass(frozen=True)
class GumbelSelection(JsonForm):
    """E(h) drawn without replacement by Plackett–Luce over ``(E[r] + lambda I) / tau``
    (one lambda), by Gumbel-top-k (:func:`pajax.scoring.gumbel_top_k`); ``k`` actions in
    one scoring (no refills). As ``tau -> 0`` it is the prioritisation method's first
    ``k`` (ties at random). The node's noise key is ``fold_in(key(_GUMBEL_SEED), salt)``
    with the node's salt, which the tree's host stream (seeded from the episode's key)
    draws, so an episode's draws depend on its key only.

    Attributes:
        k: the size of E(h) (>= 1).
        temperature: tau > 0, the default of the run-time ``PAParams.temperature``.
        grad: also return ``grad_theta log p(E(h) | theta)`` per scored node (theta: the
            run-time parameters; see docs/learned_scores.md).
    """

    k: int = 16
    temperature: float = 1.0
    grad: bool = True
    stochastic = True
    revising = False
    cursor_dtypes = ()

    def __post_init__(self):
        check_int(self.k, "k", 1)
        ok = isinstance(self.temperature, (int, float)) and not isinstance(self.temperature, bool)
        check(ok and math.isfinite(self.temperature) and self.temperature > 0, "temperature",
              f"must be a finite number > 0, got {self.temperature!r}")
        check(isinstance(self.grad, bool), "grad", f"must be a bool, got {self.grad!r}")

    def check(self, lambdas: tuple) -> None:
        check(len(lambdas) == 1, "lambdas", "needs exactly one value for the Gumbel (Plackett-Luce) method")

    def size(self, num_lambdas: int) -> int:
        return int(self.k)

    def select(self, terms, lambdas, cursor, salt, temperature=None):
        del cursor
        tau = self.temperature if temperature is None else temperature
        key = jax.random.fold_in(jax.random.key(_GUMBEL_SEED), jnp.asarray(salt, jnp.uint32))
        chosen = scoring.gumbel_top_k(key, _logits(terms, lambdas[0], tau), terms.valid, int(self.k))
        safe, ok = _usable(chosen, terms)
        return safe, ok, scoring.action_scores(terms, lambdas[0])[safe]

    def log_prob(self, terms, lambdas, actions, ok, temperature=None):
        """``log p(actions[ok] | terms, lambda, tau)``, exact and differentiable: []."""
        tau = self.temperature if temperature is None else temperature
        return scoring.plackett_luce_log_prob(_logits(terms, lambdas[0], tau), terms.valid, actions, ok)

    def cursor_values(self, cursor) -> tuple:
        return ()

    def cursor_after(self, actions: list[int], k: int, scores: np.ndarray) -> Any:
        return DONE


# ---------------------------------------------------------------------- dynamic subset
class Revision(NamedTuple):
    """One revision of E(h): ``removed`` (an action whose Q was confidently below the
    best, with its ``n`` and ``q``) replaced by ``added``; ``best_n``, ``best_q``: the
    best child's."""

    node: int
    removed: int
    added: int
    n: int
    q: float
    best_n: int
    best_q: float


class Revise(NamedTuple):
    """What a revising rule asks of its planner at node ``event.node``: drop the action node
    ``child`` from the node's children, take the first ``used`` reserve entries (the last
    is ``event.added``, the others are already children), add ``event.added`` as a new
    child, and record ``event``."""

    child: int
    used: int
    event: Revision


@dataclasses.dataclass(frozen=True)
class DynamicSubset(JsonForm):
    """A subset or Gumbel rule whose E(h) the search revises from the action values.

    One scoring returns E(h) (``base``'s picks) and a **reserve** of the ``reserve`` next
    best actions not in E(h) (the subset method continued over Lambda's values again, in
    order; a Gumbel draw continued to ``k + reserve`` picks). At every later visit of
    ``h``, while the reserve is not empty and ``h`` had fewer than ``max_revisions``
    revisions: among the children with ``n >= min_visits``, let ``b`` be the one of
    highest Q (the first on ties); a child ``a != b`` is **dominated** when

        ``Q(b) - Q(a) > margin * (1 / sqrt(n(a)) + 1 / sqrt(n(b)))``

    (a Hoeffding-style test: with returns in a range of width ``R``, ``margin =
    R sqrt(log(2 / delta) / 2)`` makes each mean lie within ``margin / sqrt(n)`` of its
    value with probability ``1 - delta``). The dominated child of lowest Q (the first on
    ties) leaves ``h``'s children (the search never selects it again; its visits stay in
    N(h)) and the first reserve action not already a child of ``h`` is added in its
    place (n = 0). At most one revision per visit.

    Attributes:
        base: a :class:`SubsetSelection` or :class:`GumbelSelection`.
        reserve: how many replacements one node may draw on (>= 1).
        min_visits: visits a child needs before it can be dominated (or be the best).
        margin: the test's margin (>= 0; ``inf``: never revise).
        max_revisions: revisions per node (>= 1).
    """

    base: SubsetSelection | GumbelSelection = SubsetSelection()
    reserve: int = 4
    min_visits: int = 10
    margin: float = 1.0
    max_revisions: int = 4
    cursor_dtypes = ()
    revising = True

    def __post_init__(self):
        check(isinstance(self.base, (SubsetSelection, GumbelSelection)), "base",
              f"must be a SubsetSelection or a GumbelSelection (E(h) in one scoring), got {self.base!r}")
        for name, value in (("reserve", self.reserve), ("min_visits", self.min_visits),
                            ("max_revisions", self.max_revisions)):
            check_int(value, name, 1)
        ok = isinstance(self.margin, (int, float)) and not isinstance(self.margin, bool)
        check(ok and not math.isnan(self.margin) and self.margin >= 0, "margin",
              f"must be a number >= 0 (inf: never revise), got {self.margin!r}")

    @property
    def stochastic(self) -> bool:
        return isinstance(self.base, GumbelSelection)

    @property
    def grad(self) -> bool:
        return isinstance(self.base, GumbelSelection) and self.base.grad

    @property
    def temperature(self) -> float | None:
        return self.base.temperature if isinstance(self.base, GumbelSelection) else None

    def check(self, lambdas: tuple) -> None:
        self.base.check(lambdas)

    def size(self, num_lambdas: int) -> int:
        return self.base.size(num_lambdas) + int(self.reserve)

    def _extended(self, lambdas):
        """The base rule and Lambda that produce E(h) and the reserve in one scoring."""
        if isinstance(self.base, GumbelSelection):
            return dataclasses.replace(self.base, k=self.base.k + self.reserve), lambdas
        count = lambdas.shape[0]
        return self.base, lambdas[np.arange(count + self.reserve) % count]

    def select(self, terms, lambdas, cursor, salt, **kwargs):
        rule, lambdas = self._extended(lambdas)
        return rule.select(terms, lambdas, cursor, salt, **kwargs)

    def log_prob(self, terms, lambdas, actions, ok, temperature=None):
        rule, lambdas = self._extended(lambdas)
        return rule.log_prob(terms, lambdas, actions, ok, temperature)

    def cursor_values(self, cursor) -> tuple:
        return ()

    def cursor_after(self, actions: list[int], k: int, scores: np.ndarray) -> Any:
        return DONE

    def split(self, actions: list[int], num_lambdas: int) -> tuple[list[int], list[int]]:
        """``(E(h), reserve)`` of one scoring's usable actions."""
        size = self.base.size(num_lambdas)
        return actions[:size], actions[size:]

    def dominated(self, tree: Tree, h: int) -> tuple[int, int]:
        """``(a, b)``: the child of ``h`` to replace and the best child, ``(-1, b)`` if
        none is dominated (``b = -1`` without an eligible best)."""
        n, v = tree.n, tree.v
        eligible = [ha for ha in tree.children[h] if n[ha] >= self.min_visits]
        if len(eligible) < 2:
            return -1, -1
        best = eligible[0]
        for ha in eligible[1:]:
            if v[ha] > v[best]:
                best = ha
        worst = -1
        for ha in eligible:
            gap = v[best] - v[ha]
            if ha != best and gap > self.margin * (1.0 / math.sqrt(n[ha]) + 1.0 / math.sqrt(n[best])):
                if worst < 0 or v[ha] < v[worst]:
                    worst = ha
        return worst, best

    def revise(self, tree: Tree, h: int, reserve: Sequence[int], revised: int) -> Revise | None:
        """The revision of ``h``'s E(h) if the rule says so (see the class docstring), given
        ``h``'s ``reserve`` and its ``revised`` revisions so far; ``None`` if none. Reads the
        tree only: the planner applies the :class:`Revise`."""
        if not reserve or revised >= self.max_revisions:
            return None
        worst, best = self.dominated(tree, h)
        if worst < 0:
            return None
        used = 0
        while used < len(reserve) and (h, reserve[used]) in tree.action_child:
            used += 1  # already a child of h: skipped
        if used == len(reserve):
            return None
        event = Revision(h, tree.action[worst], reserve[used], tree.n[worst], tree.v[worst], tree.n[best],
                         tree.v[best])
        return Revise(child=worst, used=used + 1, event=event)


# ---------------------------------------------------------------------- the check
def check_rule(rule: Any) -> None:
    """:class:`~pajax.search.protocols.PartError` naming ``selection`` and what it lacks
    unless ``rule`` is a :class:`~pajax.search.protocols.SelectionRule`, with the members
    of a :class:`~pajax.search.protocols.StochasticRule` if ``rule.stochastic`` and of a
    :class:`~pajax.search.protocols.RevisingRule` if ``rule.revising``."""
    what = "a selection rule (see pajax.search.selection)"
    conform(rule, SelectionRule, "selection", what)
    for name, flag, protocol in (("stochastic", rule.stochastic, StochasticRule),
                                 ("revising", rule.revising, RevisingRule)):
        if not isinstance(flag, (bool, np.bool_)):
            raise PartError(f"selection must be {what}, got {type(rule).__name__} whose {name} is {flag!r}, "
                            f"not a bool")
        if flag:
            conform(rule, protocol, "selection", f"a {protocol.__name__} (its flag is set)")


# ---------------------------------------------------------------------- next rules
def next_best(remaining: list[int], rng: HostRandom) -> int:
    """Next(E(h)) of the paper: the first remaining action (E(h) in its order)."""
    del remaining, rng
    return 0


def next_uniform(remaining: list[int], rng: HostRandom) -> int:
    """The authors' ``rand(acts)``: a uniformly random remaining action."""
    return rng.below(len(remaining))


# ---------------------------------------------------------------------- the JSON forms
SELECTION_RULES = OneOf({"subset": SubsetSelection, "priority": PrioritySelection, "gumbel": GumbelSelection,
                         "dynamic": DynamicSubset})  # the built-in rules, a config's selection field
NEXT_RULES = OneOf({"best": next_best, "uniform": next_uniform})  # the built-in Next rules, by name

# PA-POMCPOW's flat JSON options of its selection rule (a spec's planner dict), see rule_from_options.
SELECTION_OPTIONS = ("method", "tie_break", "priority_chunk", "gumbel_k", "temperature", "record_grad", "dynamic")
_GUMBEL_OPTIONS = {"gumbel_k": "k", "temperature": "temperature", "record_grad": "grad"}
_DYNAMIC_FIELDS = tuple(f.name for f in dataclasses.fields(DynamicSubset) if f.name != "base")


def _subset_or_priority(method, tie_break, chunk, field: str):
    """The subset / priority rule of the flat options (``None``: the config's default)."""
    if method == "priority":
        if tie_break is not None:
            raise ValueError(f"{join(field, 'tie_break')}: the priority method always breaks ties by the lowest id")
        return PrioritySelection() if chunk is None else build(PrioritySelection, {"chunk": chunk}, field,
                                                               {"chunk": "priority_chunk"})
    if chunk is not None:
        raise ValueError(f"{join(field, 'priority_chunk')}: only for method='priority'")
    return None if tie_break is None else from_dict(SubsetSelection, {"tie_break": tie_break}, field)


def rule_from_options(options: dict[str, Any], field: str = "") -> SelectionRule | None:
    """The selection rule of PA-POMCPOW's flat JSON options (its spec form; ``None``: the
    config's default rule): ``method`` ("subset", "priority", "gumbel"), ``tie_break``
    ("random", "index": the subset method's), ``priority_chunk`` (the priority method's
    ``chunk``), ``gumbel_k``, ``temperature`` and ``record_grad`` (the Gumbel method's
    ``k``, ``temperature`` and ``grad``), ``dynamic`` (a dict of
    :class:`DynamicSubset`'s settings, any subset: the method's rule wrapped in it).
    ValueError naming the option by its path in ``field``."""
    unknown = set(options) - set(SELECTION_OPTIONS)
    if unknown:
        raise ValueError(f"{join(field, sorted(unknown)[0])}: not a selection option {list(SELECTION_OPTIONS)}")
    method, tie_break, chunk = options.get("method"), options.get("tie_break"), options.get("priority_chunk")
    gumbel = {k: options[k] for k in _GUMBEL_OPTIONS if k in options}
    dynamic = options.get("dynamic")
    if method not in (None, "subset", "priority", "gumbel"):
        raise ValueError(f"{join(field, 'method')}: expected 'subset', 'priority' or 'gumbel', got {method!r}")
    if gumbel and method != "gumbel":
        raise ValueError(f"{join(field, sorted(gumbel)[0])}: only for method='gumbel'")
    if method == "gumbel":
        if tie_break is not None or chunk is not None:
            raise ValueError(f"{join(field, 'tie_break / priority_chunk')}: not for method='gumbel'")
        rule = build(GumbelSelection, {_GUMBEL_OPTIONS[k]: v for k, v in gumbel.items()}, field,
                     {v: k for k, v in _GUMBEL_OPTIONS.items()})
    else:
        rule = _subset_or_priority(method, tie_break, chunk, field)
    if dynamic is None:
        return rule
    if not isinstance(dynamic, dict) or set(dynamic) - set(_DYNAMIC_FIELDS):
        raise ValueError(f"{join(field, 'dynamic')}: expected a dict of {list(_DYNAMIC_FIELDS)}, got {dynamic!r}")
    base = SubsetSelection() if rule is None else rule
    return from_dict(DynamicSubset, {**dynamic, "base": base}, join(field, "dynamic"))
