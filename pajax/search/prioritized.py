"""PA-POMCPOW's prioritised action widening (paper Algorithms 1 and 2).

POMCPOW whose action widening takes the next action from an ordered set E(h), computed by
SelectActions from the node belief the first time h is visited (``simulate`` at h; a new
leaf is valued by a rollout and scored only if it is visited again):

* node belief: ``root_node_belief(ctx)`` at the root, ``update_node_belief(ctx, b_parent,
  a, o_h)`` below (the authors carried the belief down the path; we compute it once per
  node, when it is first needed, and keep it at the node);
* ``method="subset"``: E(h) = ``scoring.select_subset(terms, Lambda)``, |Lambda| actions,
  so no node ever holds more than |Lambda| children;
* ``method="priority"``: E(h) = all valid actions by descending ``k(a, b; lambda)``,
  produced ``priority_chunk`` at a time by ``scoring.select_priority`` (a refill excludes
  what was produced before: every action ranked at or above the last one produced, by
  (score desc, index asc), the order ``select_priority`` uses);
* ``next="best"`` takes E(h) in order, ``next="uniform"`` draws uniformly from what is
  left (the authors' ``rand(acts)``);
* ``normalize``: ``scoring.normalize_terms`` before selecting (the paper found it helps).

:func:`score_node` is the unbatched device function; ``pajax/search/batched.py`` jits and
vmaps it. :class:`PrioritizedWidener` is the host-side widening used by
``pomcpow_simulate``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pajax.search.config import PAPOMCPOWConfig
from pajax.search.pomcpow import widening_allowed
from pajax.search.requests import ScoreRequest
from pajax.search.tree import HostRandom, Tree

__all__ = ["PrioritizedWidener", "score_node", "score_root", "selection_size"]


def selection_size(config: PAPOMCPOWConfig) -> int:
    """How many actions one scoring call returns (|Lambda| or ``priority_chunk``)."""
    return len(config.lambdas) if config.method == "subset" else int(config.priority_chunk)


_TIE_PRIMES = (7919, 7927, 7933)  # multipliers of the random relabelling (see _relabel)


def _tie_prime(num_actions: int) -> int:
    """The relabelling's multiplier: the first of ``_TIE_PRIMES`` that does not divide A."""
    return next(p for p in _TIE_PRIMES if num_actions % p)


def _relabel(num_actions: int, salt):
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


def _relabel_keys(num_actions: int, salt):
    """The inverse of :func:`_relabel`: the relabelled id of every action, [A] int32.

    Action ``a`` sits at position ``((a - salt) p^-1) mod A`` of ``_relabel``'s order, so
    breaking ties by these keys is breaking them by the relabelled ids, with no gather.
    Computed elementwise when ``A^2`` fits int32, else by one scatter.
    """
    ids = jnp.arange(num_actions, dtype=jnp.int32)
    if num_actions * num_actions >= 2**31:
        return jnp.zeros(num_actions, jnp.int32).at[_relabel(num_actions, salt)].set(ids)
    shift = jnp.asarray(salt, jnp.int32) % num_actions
    return ((ids - shift) % num_actions) * pow(_tie_prime(num_actions), -1, num_actions) % num_actions


def _select_subset(terms, config: PAPOMCPOWConfig, salt):
    """Algorithm 2's subset method, ties broken as ``config.tie_break`` says: [L] int32."""
    from pajax import scoring

    lambdas = jnp.asarray(config.lambdas, jnp.float32)
    if config.tie_break == "index":
        return scoring.select_subset(terms, lambdas).astype(jnp.int32)
    num_actions = terms.reward.shape[0]
    ranks = scoring.select_subset_ranked(terms, lambdas, _relabel_keys(num_actions, salt))
    order = _relabel(num_actions, salt)
    return jnp.where(ranks >= 0, order[jnp.maximum(ranks, 0)], ranks).astype(jnp.int32)


def _select(problem, config: PAPOMCPOWConfig, ctx, node_belief, after_score, after_index, has_after, salt):
    """E-candidates of one node belief: ``(actions [K] int32, ok [K] bool, scores [K])``."""
    from pajax import scoring

    terms = problem.score_terms(ctx, node_belief)
    if config.normalize:
        terms = scoring.normalize_terms(terms)
    if config.method == "subset":
        chosen = _select_subset(terms, config, salt)
        safe = jnp.clip(chosen, 0, problem.num_actions - 1)
        ok = (chosen >= 0) & terms.valid[safe]
        return safe, ok, jnp.zeros(chosen.shape, jnp.float32)
    lam = jnp.asarray(config.lambdas[0], jnp.float32)
    scores = scoring.action_scores(terms, lam)
    index = jnp.arange(problem.num_actions)
    produced = (scores > after_score) | ((scores == after_score) & (index <= after_index))
    exclude = has_after & produced
    chosen = scoring.select_priority(terms, lam, int(config.priority_chunk), exclude=exclude)
    safe = jnp.clip(chosen, 0, problem.num_actions - 1)
    ok = (chosen >= 0) & terms.valid[safe] & ~exclude[safe]
    return safe, ok, scores[safe]


def score_root(problem, config: PAPOMCPOWConfig, ctx, salt):
    """Root node belief and its E-candidates (see :func:`_select`)."""
    belief = problem.root_node_belief(ctx)
    zero = jnp.zeros((), jnp.float32)
    return (belief,) + _select(problem, config, ctx, belief, zero, jnp.zeros((), jnp.int32), jnp.zeros((), bool), salt)


def score_node(problem, config: PAPOMCPOWConfig, ctx, belief, action, obs, update, after_score, after_index, has_after, salt):
    """Node belief (updated by ``(action, obs)`` where ``update``) and its E-candidates.

    Args:
        belief: the parent's node belief (``update``) or the node's own (a refill).
        action, obs: the edge into the node.
        update: [] bool.
        after_score, after_index, has_after: the priority cursor (refills only).
        salt: [] int, the node's random tie-break relabelling (``tie_break="random"``).

    Returns:
        ``(node_belief, actions [K], ok [K], scores [K])``.
    """
    updated = problem.update_node_belief(ctx, belief, action, obs)
    belief = jax.tree_util.tree_map(lambda new, old: jnp.where(update, new, old), updated, belief)
    return (belief,) + _select(problem, config, ctx, belief, after_score, after_index, has_after, salt)


class PrioritizedWidener:
    """Host side of Algorithm 1: keeps E(h) per node, asks for scorings lazily."""

    def store(self, tree: Tree, h: int, out, i: int, config: PAPOMCPOWConfig) -> None:
        """Records a scoring answer as (part of) E(h)."""
        if tree.belief_row[h] < 0:
            tree.belief_row[h] = out.row0 + i
        actions = [a for a, ok in zip(out.actions[i].tolist(), out.ok[i].tolist()) if ok]
        if tree.pa_actions[h] is None:
            tree.pa_actions[h] = []
        tree.pa_actions[h].extend(actions)
        if config.method == "priority":
            exhausted = len(actions) < len(out.actions[i])
            last = (float(out.scores[i][len(actions) - 1]), actions[-1]) if actions else None
            tree.pa_cursor[h] = "done" if exhausted or last is None else last
        else:
            tree.pa_cursor[h] = "done"

    def widen(self, tree: Tree, rng: HostRandom, search, h: int, level: int):
        """Algorithm 1 at ``h``: score on the first visit, then take Next(E(h))."""
        config: PAPOMCPOWConfig = search.config
        if tree.pa_actions[h] is None:
            ha = tree.parent[h]
            parent = tree.node[ha]
            answer = yield ScoreRequest(tree.belief_row[parent], tree.action[ha], tree.obs_row[h], True, None)
            self.store(tree, h, answer.out, answer.i, config)
            search.count_scoring(tree)
        kids = tree.children[h]
        if not widening_allowed(len(kids), tree.total_n[h], config.k_action, config.alpha_action):
            return
        remaining = tree.pa_actions[h]
        if not remaining and tree.pa_cursor[h] != "done":
            answer = yield ScoreRequest(tree.belief_row[h], 0, -1, False, tree.pa_cursor[h])
            self.store(tree, h, answer.out, answer.i, config)
            search.count_scoring(tree)
        if not remaining:
            return
        a = remaining.pop(0 if config.next == "best" else rng.below(len(remaining)))
        if not (config.check_repeat_act and (h, a) in tree.action_child):
            tree.add_action_node(h, a, config.init_v)
