"""Lockstep search: B independent trees, one padded batched call per kind of work.

The driver knows no planner: it composes the :class:`pajax.search.parts.PlannerParts`
that ``config.parts()`` returns. Each lockstep round runs W = ``config.tree_parallel``
simulations of every tree (W = 1, the default: one), one generator (``parts.simulate``)
per **slot**, slot ``s = b W + w`` being worker w of tree b: a root-sampling call, then
per step one call for the first kind of pending request (the planner's own kinds first,
e.g. PA-POMCPOW's scorings, then generative steps, then rollouts for the new leaves).
A tree asked for that kind has no earlier kind pending, so each tree is served its own
first kind or waits untouched, and its workers interleave the same way in any batch.
The model calls have fixed shapes ``[B W, ...]``: slots with nothing to ask are padded
with row 0 and their answers ignored, so nothing retraces. Batched calls come from
:mod:`pajax.search.device` (the one place where jit and vmap are applied).

Tree-parallel search (W > 1): ``tree_queries`` stays the simulations per tree, run in
``ceil(tree_queries / W)`` rounds; the last round runs the remainder (``tree_queries mod
W`` workers, if nonzero) and pads the other slots. Concurrent workers of one tree see each
other through virtual visits (:class:`pajax.search.tree.Tree`): a worker descending
through ``(h, ha)`` counts one more visit of ``n(ha)`` and ``N(h)``, with ``v``
unchanged, until its backup lands; the selection rules (POMCP's UCB, MaxUCB) and both
progressive-widening tests read these counts (so concurrent workers at a node widen it
for the visits they will add, instead of piling onto its one child; every virtual visit
becomes a real one). The search differs from the sequential one (a worker does not see the
returns of the simulations in flight), so its effect on quality must be measured.

Randomness is per episode: the device key of simulation i (0 <= i < ``tree_queries``) of
tree b for purpose t is ``fold_in(fold_in(keys[b], i), t)``, whatever W; its host
choices come from a NumPy ``Generator`` seeded from ``keys[b]``'s words (shared by the
tree's workers, drawn in slot order), so an episode's search does not depend on its
batch. States, observations and rewards stay in a host row store (one input batch and one
output batch per call); the batched ``ctx`` stays on the device (repeated W times for
the driver's calls when W > 1).
"""

from __future__ import annotations

import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from pajax.checks import check, check_bool
from pajax.search import device
from pajax.search.config import search_depth
from pajax.search.device import PerEpisode, to_host
from pajax.search.inputs import check_plan_inputs
from pajax.search.parts import PlannerParts, SearchView, StepNeeds
from pajax.search.protocols import PlannerStats
from pajax.search.requests import Answer, RolloutRequest, StepBatch, StepRequest
from pajax.search.stats import SearchStats, summarize_tree
from pajax.search.tree import HostRandom, Rows, Tree

__all__ = ["check_depth", "plan", "plan_resolved", "resolve_params"]

SAMPLE_TAG, ROLLOUT_TAG, STEP_TAG = 0, 1, 2


def _key(key, sim, tag):
    return jax.random.fold_in(jax.random.fold_in(key, sim), tag)


# ---------------------------------------------------------------------- model calls (one episode)
def _packed_valid(mask):
    return jnp.packbits(mask), jnp.sum(mask).astype(jnp.int32)


def _context(problem, belief):
    return problem.context(belief)


def _root_valid(problem, ctx):
    return _packed_valid(problem.root_valid_actions(ctx))


def _sample(problem, key, sim, ctx):
    state = problem.sample_state(_key(key, sim, SAMPLE_TAG), ctx)
    return state, problem.is_terminal(ctx, state)


def _step(problem, needs: StepNeeds, key, sim, action_level, ctx, state, child_obs):
    action, level = action_level[0], action_level[1]
    out = problem.step(_key(key, sim, STEP_TAG + level), ctx, state, action)
    if needs.valid_sets:
        bits, n_valid = _packed_valid(problem.valid_actions(ctx, out.state))
    else:
        bits, n_valid = jnp.zeros((1,), jnp.uint8), jnp.int32(problem.num_actions)
    terminal = problem.is_terminal(ctx, out.state)
    if needs.obs_weights:
        w_gen = problem.obs_weight(ctx, state, action, out.state, out.obs)
        w_child = problem.obs_weight(ctx, state, action, out.state, child_obs)
    else:
        w_gen = w_child = jnp.zeros((), jnp.float32)
    floats = jnp.stack([out.reward, w_gen, w_child]).astype(jnp.float32)
    ints = jnp.stack([terminal.astype(jnp.int32), n_valid])
    return out.state, out.obs, floats, ints, bits


def _rollout(problem, rollout_steps: int, key, sim, ctx, state, steps):
    return problem.rollout(_key(key, sim, ROLLOUT_TAG), ctx, state, steps, rollout_steps)


def _first_obs(problem, key, ctx, state):
    return problem.step(key, ctx, state, jnp.zeros((), jnp.int32)).obs


def _seed_words(keys) -> np.ndarray:
    data = jax.random.key_data(keys) if jnp.issubdtype(keys.dtype, jax.dtypes.prng_key) else keys
    return np.asarray(data, np.uint32).reshape(len(keys), -1)


def check_depth(problem, config) -> int:
    """The search depth of ``config`` on ``problem`` (whose simulation states hold
    ``max_search_depth`` steps: a config's default depth stays within it, see
    :meth:`pajax.search.POMCPOWConfig.depth`); ValueError naming ``max_depth`` if a depth
    the config sets is deeper than that."""
    limit = problem.max_search_depth
    depth = search_depth(config, float(problem.discount), limit)
    if limit is not None and depth > limit:
        raise ValueError(f"max_depth: search depth {depth} exceeds the problem's max_search_depth {limit}; "
                         f"set max_depth <= {limit}")
    return depth


class _Lockstep:
    """One planning step for B episodes, W slots per tree (see the module docstring)."""

    def __init__(self, problem, config, parts: PlannerParts, keys, beliefs, active, params):
        self.parts = parts
        self.keys = keys
        self.num_trees = len(keys)
        self.workers = int(config.tree_parallel)
        self.num_slots = self.num_trees * self.workers
        self.active = np.ones(self.num_trees, bool) if active is None else np.asarray(active, bool)
        discount = float(problem.discount)
        depth = check_depth(problem, config)
        needs = parts.step_needs
        self.sample = device.vmapped(problem, _sample, (0, 0, 0))
        self.step = device.vmapped(problem, _step, (0, 0, 0, 0, 0, 0), static=(needs,))
        self.rollout = (device.vmapped(problem, _rollout, (0, 0, 0, 0, 0), static=(depth - 1,))
                        if depth > 1 else None)
        self.ctx = device.vmapped(problem, _context, (0,))(beliefs)
        bits, n_valid = to_host(device.vmapped(problem, _root_valid, (0,))(self.ctx))
        empty = np.flatnonzero(self.active & (n_valid == 0))
        if empty.size:
            raise ValueError(f"beliefs: no valid action at the root of episode(s) {empty.tolist()}")
        num_actions = problem.num_actions
        tree_data = parts.tree_data
        self.trees = [
            Tree(num_actions, bits[b].copy() if n_valid[b] < num_actions else None, int(n_valid[b]),
                 virtual_visits=self.workers > 1, extra=None if tree_data is None else tree_data())
            for b in range(self.num_trees)
        ]
        words = _seed_words(keys)
        rngs = tuple(HostRandom([0x5EA7C4, *words[b].tolist()]) for b in range(self.num_trees))
        slot_tree = np.repeat(np.arange(self.num_trees), self.workers)
        self.slot_keys = keys if self.workers == 1 else keys[slot_tree]
        self.slot_ctx = self.ctx if self.workers == 1 else jax.tree_util.tree_map(lambda x: x[slot_tree], self.ctx)
        states, _ = self.sample(self.slot_keys, np.zeros(self.num_slots, np.int32), self.slot_ctx)
        obs_shape = device.vmapped_shape(problem, _first_obs, (0, 0, 0), self.slot_keys, self.slot_ctx, states)
        obs = np.zeros(obs_shape.shape, obs_shape.dtype)
        states = to_host(states)
        self.rows = Rows(states, obs)
        self.rows.append(states, obs, np.zeros(self.num_slots), np.ones(self.num_slots, bool))
        self.view = SearchView(
            problem=problem, config=config, params=params, ctx=self.ctx, num_trees=self.num_trees,
            num_slots=self.num_slots, num_actions=num_actions, discount=discount, depth=depth,
            obs_key=problem.obs_key, rows=self.rows, rngs=rngs, active=self.active,
        )
        self.state = parts.start(self.view, self.trees) if parts.start is not None else None
        self.kinds = (*parts.handlers, StepRequest, RolloutRequest)

    # ------------------------------------------------------------------ one round
    def run_round(self, first_sim: int, workers: int, depths: list[list[int]]) -> None:
        """One lockstep round: simulations ``first_sim + w`` (w < ``workers`` <= W) of every
        active tree, worker w in slot ``b W + w``."""
        per_tree = self.workers
        sims = (first_sim + np.arange(self.num_slots) % per_tree).astype(np.int32)
        states, terminal = to_host(self.sample(self.slot_keys, sims, self.slot_ctx))
        dummy_obs = self.rows.obs.gather(np.zeros(self.num_slots, np.int64))
        row0 = self.rows.append(states, dummy_obs, np.zeros(self.num_slots), terminal)
        simulate, view, state = self.parts.simulate, self.view, self.state
        gens = {b * per_tree + w: simulate(self.trees[b], view.rngs[b], view, state, row0 + b * per_tree + w)
                for b in np.flatnonzero(self.active).tolist() for w in range(workers)}
        pending: dict[int, Any] = {}

        def advance(slot, answer):
            try:
                pending[slot] = gens[slot].send(answer)
            except StopIteration as stop:
                pending.pop(slot, None)
                depths[slot // per_tree].append(int(stop.value))

        for slot in list(gens):
            advance(slot, None)
        while pending:
            kind, served = self._next_served(pending)
            if kind is StepRequest:
                out = self._step(sims, served, pending)
                answers = [Answer(out, slot) for slot in served]
            elif kind is RolloutRequest:
                values = self._rollout(sims, served, pending)
                answers = [float(values[slot]) for slot in served]
            else:
                answers = self.parts.handlers[kind](view, state, [(slot // per_tree, pending[slot]) for slot in served])
            for slot, answer in zip(served, answers):
                advance(slot, answer)

    def _next_served(self, pending) -> tuple[type, list[int]]:
        """The first kind (in ``self.kinds`` order) that some slot asks for, and its slots.

        A tree is served only its own first kind (a slot asking for the chosen kind has no
        earlier kind pending in any tree), and waits untouched otherwise."""
        asked = {type(r) for r in pending.values()}
        kind = next((k for k in self.kinds if k in asked), None)
        if kind is None:
            names = sorted(k.__name__ for k in asked)
            raise TypeError(f"config: the planner yielded requests nobody serves: {names}")
        return kind, [s for s, r in pending.items() if type(r) is kind]

    # ------------------------------------------------------------------ model calls
    def _step(self, sims, slots, pending) -> StepBatch:
        n = self.num_slots
        rows, child_rows = np.zeros(n, np.int64), np.zeros(n, np.int64)
        action_level = np.zeros((n, 2), np.int32)
        for s in slots:
            req = pending[s]
            rows[s], child_rows[s] = req.row, max(req.child_row, 0)
            action_level[s, 0], action_level[s, 1] = req.action, req.level
        states = self.rows.states.gather(rows)
        child_obs = self.rows.obs.gather(child_rows)
        next_state, obs, floats, ints, bits = to_host(
            self.step(self.slot_keys, sims, action_level, self.slot_ctx, states, child_obs))
        reward = floats[:, 0]
        row0 = self.rows.append(next_state, obs, reward, ints[:, 0])
        return StepBatch(row0=row0, obs=obs, reward=reward, w_gen=floats[:, 1], w_child=floats[:, 2],
                         n_valid=ints[:, 1], valid_bits=bits)

    def _rollout(self, sims, slots, pending) -> np.ndarray:
        n = self.num_slots
        rows, steps = np.zeros(n, np.int64), np.zeros(n, np.int32)
        for s in slots:
            req: RolloutRequest = pending[s]
            rows[s], steps[s] = req.row, req.steps
        states = self.rows.states.gather(rows)
        return np.asarray(self.rollout(self.slot_keys, sims, self.slot_ctx, states, steps))

    # ------------------------------------------------------------------ results
    def best_actions(self) -> np.ndarray:
        actions = np.zeros(self.num_trees, np.int32)
        for b in np.flatnonzero(self.active):
            action = self.parts.best_action(self.trees[b])
            if action < 0:
                raise ValueError(f"beliefs: every sampled root state of episode {int(b)} was terminal")
            actions[b] = action
        return actions

    def tree_stats(self, b: int) -> PlannerStats | None:
        if self.parts.tree_stats is None:
            return None
        return self.parts.tree_stats(self.state, b, self.trees[b])


def resolve_params(config, params, batch: int | None = None):
    """``params`` checked by ``config.check_params`` (``None``: ``config.default_params()``);
    a config whose ``default_params()`` is ``None`` takes no run-time parameters, so
    ``params`` must be ``None``.

    A :class:`~pajax.search.device.PerEpisode` is checked row by row (each row as one
    episode's params) and every leaf's leading axis must be ``batch`` (B); the checked
    rows come back stacked, as a ``PerEpisode``."""
    default = config.default_params()
    if default is None:
        got = "a PerEpisode" if isinstance(params, PerEpisode) else repr(params)
        check(params is None, "params",
              f"must be None: {type(config).__name__} takes no run-time parameters, got {got}")
        return None
    if isinstance(params, PerEpisode):
        return _resolve_per_episode(config, params, batch)
    if params is None:
        return default
    return config.check_params(params)


def _resolve_per_episode(config, params: PerEpisode, batch: int | None) -> PerEpisode:
    """:func:`resolve_params` of per-episode ``params`` ([B] leading axis on every leaf)."""
    leaves = jax.tree_util.tree_flatten_with_path(params.params)[0]
    check(bool(leaves), "params", f"PerEpisode needs array leaves with a leading [B] axis, got {params.params!r}")
    for path, leaf in leaves:
        shape = np.shape(leaf)
        check(len(shape) >= 1 and shape[0] == batch, f"params{jax.tree_util.keystr(path)}",
              f"(per episode) must have a leading axis of size B = {batch}, got shape {shape}")
    host = jax.tree_util.tree_map(np.asarray, params.params)
    rows = []
    for b in range(int(batch)):
        try:
            rows.append(config.check_params(device.tree_row(host, b)))
        except ValueError as err:
            raise ValueError(f"{err} (per-episode params, episode {b})") from None
    return PerEpisode(jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *rows))


def plan(problem, config, keys, beliefs, *, params=None, keep_tree: bool = False, active=None):
    """Plans one step for B episodes in lockstep.

    Args:
        problem: a :class:`pajax.problems.base.Problem`.
        config: a planner config (:class:`POMCPConfig`, :class:`POMCPOWConfig`,
            :class:`PAPOMCPOWConfig`, or any config whose ``parts()`` gives
            :class:`pajax.search.parts.PlannerParts`).
        keys: ``[B]`` JAX keys, one per episode (this planning step's).
        beliefs: the B beliefs stacked as one pytree (leaves ``[B, ...]``).
        params: run-time parameters (a pytree of arrays, e.g. PA-POMCPOW's
            :class:`pajax.search.prioritized.PAParams`), the same for every episode; or
            :class:`~pajax.search.device.PerEpisode` of that pytree with a leading
            ``[B]`` axis on every leaf, row b for episode b. Traced, so changing them
            never recompiles. ``None``: ``config.default_params()``.
        keep_tree: return each episode's host-side tree in its stats.
        active: optional ``[B]`` bool; inactive episodes are padded (no search, action 0).

    Returns:
        ``(actions [B] int32, stats)`` with ``stats`` a list of B :class:`SearchStats`
        (``None`` for inactive episodes).

    Raises:
        ValueError: a bad config, params or discount, malformed ``keys``, ``active`` or
            ``beliefs`` (structure, shapes, dtypes, NaN or inf, the problem's
            ``check_beliefs``: see :mod:`pajax.search.inputs`), or a root without valid
            actions.
    """
    keys = check_plan_inputs(problem, config, keys, beliefs, active)
    check_bool(keep_tree, "keep_tree")
    return _search(problem, config, keys, beliefs, resolve_params(config, params, len(keys)), keep_tree, active)


def plan_resolved(problem, config, keys, beliefs, params, *, keep_tree: bool = False, active=None):
    """:func:`plan` with ``params`` already checked by :func:`resolve_params` (what
    :func:`pajax.episodes.run_episodes` does once per run, not once per step: checking
    per-episode params row by row is not free); the other inputs are checked as by ``plan``."""
    keys = check_plan_inputs(problem, config, keys, beliefs, active)
    check_bool(keep_tree, "keep_tree")
    return _search(problem, config, keys, beliefs, params, keep_tree, active)


def _search(problem, config, keys, beliefs, params, keep_tree: bool, active):
    """The lockstep search of :func:`plan` on checked inputs."""
    start = time.perf_counter()
    search = _Lockstep(problem, config, config.parts(), keys, beliefs, active, params)
    depths: list[list[int]] = [[] for _ in range(len(keys))]
    queries = int(config.tree_queries)
    for first_sim in range(0, queries, search.workers):
        search.run_round(first_sim, min(search.workers, queries - first_sim), depths)
    actions = search.best_actions()
    elapsed = time.perf_counter() - start
    stats: list[SearchStats | None] = [None] * len(keys)
    for b in np.flatnonzero(search.active).tolist():
        stats[b] = summarize_tree(search.trees[b], actions[b], depths[b], elapsed, keep_tree,
                                  planner=search.tree_stats(b))
    return actions, stats
