"""POMCPOW with POMCPOW.jl's semantics, one tree, driven by the batched search.

Follows ``src/solver2.jl`` (``/work/shared/reference/algorithms.md`` section 1.5); where
the code and the paper differ we follow the code:

* depth ``min(max_depth, ceil(log eps / log gamma))`` (gamma = 1: ``max_depth``); at
  ``d <= 0`` or a terminal state the value is 0 (no estimate at the cutoff);
* action widening while ``|C(h)| <= k_a N(h)^alpha_a`` through an action generator
  (default :class:`RandomWidener`: one uniform valid action; a repeat adds nothing when
  ``check_repeat_act``);
* MaxUCB: ``v`` if ``v`` is infinite, ``+inf`` if ``n == 0``, else
  ``v + c sqrt(log N(h) / n)``; exact ties broken uniformly with the tree's stream;
* observation widening while ``n_children(ha) <= k_o n(ha)^alpha_o``: a generated
  observation equal (``obs_key``) to an existing child's reuses it (``check_repeat_obs``);
  ``generated[ha]`` keeps one entry per generated observation;
* a new node is valued ``r + gamma * rollout(s', d - 1)``; otherwise the code (not the
  paper) **re-draws** a child uniformly from ``generated[ha]`` (the entry just pushed
  included), pushes the fresh ``(s', r)`` into it with weight ``Z(o_child | s, a, s')``,
  then **resamples a stored (s', r) pair** by weight and uses that pair's stored r (the
  paper recomputes R(s, a, s'));
* backup ``n += 1``, ``N += 1``, ``v += (R - v) / n`` unless ``v == -inf``;
* final action by MaxQ: the largest v, the **last** tied child (insertion order) winning.

Our choices where the references are silent: a node's action set is fixed at creation,
``valid_actions(ctx, s')`` of the state that created it (``root_valid_actions`` at the
root), as BasicPOMCP's ``LeafNodeBelief``; a node whose action set is empty is a leaf of
value 0; ``obs_key`` must only identify observations with equal ``obs_weight`` (the
default exact match does), because a matched child's weight is computed with the new
observation.
"""

from __future__ import annotations

import math

import numpy as np

from pajax.search.config import POMCPOWConfig
from pajax.search.requests import RolloutRequest, StepRequest
from pajax.search.tree import HostRandom, Tree, uniform_valid_action_host

__all__ = ["RandomWidener", "max_ucb", "pomcpow_simulate", "pomcpow_best_action", "widening_allowed"]


def widening_allowed(n_children: int, visits: int, k: float, alpha: float) -> bool:
    """POMCPOW's progressive-widening test ``n_children <= k * visits^alpha``."""
    return n_children <= k * visits**alpha


def max_ucb(tree: Tree, h: int, c: float, rng: HostRandom) -> int:
    """MaxUCB at ``h`` over its children (see the module docstring); -1 if none."""
    kids = tree.children[h]
    total = tree.total_n[h]
    ltn = math.log(total) if total > 0 else 0.0
    n, v = tree.n, tree.v
    best, ties = -math.inf, []
    for ha in kids:
        vv, nn = v[ha], n[ha]
        if math.isinf(vv):
            score = vv
        elif nn == 0:
            score = math.inf
        else:
            score = vv + c * math.sqrt(ltn / nn)
        if score > best:
            best, ties = score, [ha]
        elif score == best:
            ties.append(ha)
    if not ties:
        return kids[-1] if kids else -1
    return ties[rng.below(len(ties))] if len(ties) > 1 else ties[0]


class RandomWidener:
    """POMCPOW.jl's default ``next_action``: one uniformly random valid action."""

    def widen(self, tree: Tree, rng: HostRandom, search, h: int, level: int):
        """Adds at most one child to ``h`` (a generator that yields nothing)."""
        config: POMCPOWConfig = search.config
        kids = tree.children[h]
        if not config.enable_action_pw:
            if not kids:
                bits = tree.valid_bits[h]
                mask = np.ones(tree.num_actions, bool) if bits is None else np.unpackbits(bits)[: tree.num_actions]
                for a in np.flatnonzero(mask).tolist():
                    tree.add_action_node(h, a, config.init_v)
            return
            yield  # pragma: no cover
        if widening_allowed(len(kids), tree.total_n[h], config.k_action, config.alpha_action):
            a = uniform_valid_action_host(rng, tree.valid_bits[h], tree.num_actions, tree.n_valid[h])
            if a >= 0 and not (config.check_repeat_act and (h, a) in tree.action_child):
                tree.add_action_node(h, a, config.init_v)
        return
        yield  # pragma: no cover


def _new_obs_node(tree: Tree, ha: int, out, i: int) -> int:
    bits = out.valid_bits[i].copy() if out.n_valid[i] < tree.num_actions else None
    return tree.add_obs_node(ha, out.row0 + i, bits, out.n_valid[i])


def pomcpow_simulate(tree: Tree, rng: HostRandom, search, root_row: int):
    """One POMCPOW simulation from the root state in ``root_row`` (a generator of requests).

    Args:
        tree: this episode's tree.
        rng: this tree's host random stream.
        search: the driver's shared context (``config``, ``widener``, ``store``,
            ``obs_key``, ``discount``, ``depth``).
        root_row: the row of s ~ b.

    Returns (via ``StopIteration``): the number of tree levels simulated.
    """
    config: POMCPOWConfig = search.config
    store = search.store
    if store.terminal[root_row]:
        return 0
    h, row, d, path, value = 0, root_row, search.depth, [], 0.0
    while d > 0 and not store.terminal[row]:
        yield from search.widener.widen(tree, rng, search, h, len(path))
        ha = max_ucb(tree, h, config.c, rng)
        if ha < 0:
            break
        generated = tree.generated[ha]
        widen = widening_allowed(tree.n_obs_children[ha], tree.n[ha], config.k_observation, config.alpha_observation)
        pick = rng.below(len(generated) + 1) if widen else rng.below(len(generated))
        child = generated[pick] if pick < len(generated) else -1
        answer = yield StepRequest(row, tree.action[ha], tree.obs_row[child] if child >= 0 else -1, len(path))
        out, i = answer
        fresh = out.row0 + i
        weight = float(out.w_child[i])
        if widen:
            key = (ha, search.obs_key(out.obs[i]))
            matched = tree.obs_child.get(key) if config.check_repeat_obs else None
            if matched is None:
                new = _new_obs_node(tree, ha, out, i)
                tree.push_particle(new, fresh, float(out.w_gen[i]))
                if config.check_repeat_obs:
                    tree.obs_child[key] = new
                tree.n_obs_children[ha] += 1
                generated.append(new)
                path.append((h, ha, float(out.reward[i])))
                if d - 1 > 0 and not store.terminal[fresh]:
                    value = yield RolloutRequest(fresh, d - 1)
                break
            generated.append(matched)
            if child < 0:
                child, weight = matched, float(out.w_gen[i])
        tree.push_particle(child, fresh, weight)
        row = tree.sample_particle(child, rng)
        path.append((h, ha, store.reward[row]))
        h, d = child, d - 1
    tree.backup(path, float(value), search.discount, skip_neg_inf=True)
    return len(path)


def pomcpow_best_action(tree: Tree) -> int:
    """MaxQ at the root: the child with the largest v, the last tied one winning."""
    best_v, best_a = -math.inf, -1
    for ha in tree.children[0]:
        value = tree.v[ha]
        if math.isnan(value):
            raise ValueError("a root action value is NaN")
        if value >= best_v:
            best_v, best_a = value, tree.action[ha]
    return best_a
