"""Lockstep batched search: B independent trees, one padded jitted call per kind of work.

This module is the one place where problem methods are jitted and vmapped
(:func:`batched_calls`, cached per ``(problem, config)``). Each lockstep iteration runs one
simulation in every tree: a root-sampling call, then per tree level at most one scoring
call (PA-POMCPOW, trees visiting an unscored node) and one generative-step call, then one
rollout call for the new leaves. Every call has fixed shapes ``[B, ...]``: trees with
nothing to ask are padded with row 0 and their answers ignored, so nothing retraces. The
scoring call (all actions of a node belief, the expensive one) is instead made for the
requesting trees only, padded to the next of 1, 2, 3, 4, 6, 8, 12, ... (:func:`bucket_size`).

Randomness is per episode: the device key of tree b at (simulation i, purpose t) is
``fold_in(fold_in(keys[b], i), t)`` and its host choices come from a NumPy ``Generator``
seeded from ``keys[b]``'s words, so an episode's search does not depend on its batch.
States, observations and rewards stay in host row stores (one input batch and one output
batch per call); the batched ``ctx`` stays on the device.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from pajax.search.config import PAPOMCPOWConfig, POMCPConfig, POMCPOWConfig, search_depth
from pajax.search.pomcp import pomcp_best_action, pomcp_simulate
from pajax.search.pomcpow import RandomWidener, pomcpow_best_action, pomcpow_simulate
from pajax.search.prioritized import PrioritizedWidener, score_node, score_root
from pajax.search.requests import BatchSlice, RolloutRequest, ScoreRequest, StepRequest
from pajax.search.stats import SearchStats, summarize_tree
from pajax.search.tree import HostRandom, RowStore, Tree

__all__ = ["BatchedCalls", "Planner", "batched_calls", "env_calls", "fold_keys", "plan",
           "policy_call"]

_SAMPLE_TAG, _ROLLOUT_TAG, _STEP_TAG = 0, 1, 2


def _key(key, sim, tag):
    return jax.random.fold_in(jax.random.fold_in(key, sim), tag)


def _select_tree(flag, new, old):
    return jax.tree_util.tree_map(lambda x, y: jnp.where(flag, x, y), new, old)


@dataclasses.dataclass(frozen=True)
class BatchedCalls:
    """The jitted, vmapped callables of one ``(problem, config)``; inputs lead with ``[B]``."""

    context: Callable
    root_valid: Callable
    sample: Callable
    step: Callable
    rollout: Callable | None
    score_root: Callable | None
    score: Callable | None
    rollout_steps: int
    obs_shapes: dict = dataclasses.field(default_factory=dict)


def _build_calls(problem, config) -> BatchedCalls:
    pomcpow = isinstance(config, POMCPOWConfig)
    pa = isinstance(config, PAPOMCPOWConfig)
    depth = search_depth(config, problem.discount)
    rollout_steps = depth - 1

    def packed_valid(mask):
        return jnp.packbits(mask), jnp.sum(mask).astype(jnp.int32)

    def root_valid(ctx):
        return packed_valid(problem.root_valid_actions(ctx))

    def sample(key, sim, ctx):
        state = problem.sample_state(_key(key, sim, _SAMPLE_TAG), ctx)
        return state, problem.is_terminal(ctx, state)

    def step(key, sim, action_level, ctx, state, child_obs):
        action, level = action_level[0], action_level[1]
        out = problem.step(_key(key, sim, _STEP_TAG + level), ctx, state, action)
        if pa:  # PA-POMCPOW widens from E(h), so a node's valid set is never read
            bits, n_valid = jnp.zeros((1,), jnp.uint8), jnp.int32(problem.num_actions)
        else:
            bits, n_valid = packed_valid(problem.valid_actions(ctx, out.state))
        terminal = problem.is_terminal(ctx, out.state)
        if pomcpow:
            w_gen = problem.obs_weight(ctx, state, action, out.state, out.obs)
            w_child = problem.obs_weight(ctx, state, action, out.state, child_obs)
        else:
            w_gen = w_child = jnp.zeros((), jnp.float32)
        floats = jnp.stack([out.reward, w_gen, w_child]).astype(jnp.float32)
        ints = jnp.stack([terminal.astype(jnp.int32), n_valid])
        return out.state, out.obs, floats, ints, bits

    def rollout(key, sim, ctx, state, steps):
        return problem.rollout(_key(key, sim, _ROLLOUT_TAG), ctx, state, steps, rollout_steps)

    vmap_jit = lambda fn, axes: jax.jit(jax.vmap(fn, in_axes=axes))  # noqa: E731
    return BatchedCalls(
        context=vmap_jit(problem.context, (0,)),
        root_valid=vmap_jit(root_valid, (0,)),
        sample=vmap_jit(sample, (0, None, 0)),
        step=vmap_jit(step, (0, None, 0, 0, 0, 0)),
        rollout=vmap_jit(rollout, (0, None, 0, 0, 0)) if rollout_steps > 0 else None,
        score_root=jax.jit(lambda ctx, salts: jax.lax.map(lambda xs: score_root(problem, config, *xs), (ctx, salts))) if pa else None,
        score=jax.jit(_bucketed(functools.partial(score_node, problem, config))) if pa else None,
        rollout_steps=rollout_steps,
    )


def _bucketed(fn):
    """``fn(ctx, *args)`` of one episode called as ``(rows [K], ctx [B], *args [K])`` for
    the K requesting episodes, one after another inside one jitted call (``lax.map``).

    Sequential, not vmapped, on purpose: with ``tie_break="index"`` scoring
    (``scoring.select_subset``) has data-dependent fallback loops, and under vmap a loop
    that one member needs runs for all of them (measured: ~9 ms per belief vmapped vs
    ~0.6 ms alone at A = 20,000); with the random tie-break (the plain loop) vmap was no
    faster (1.2 vs 1.1 ms per node at A = 20,000). Each episode's context is sliced on
    the device, never gathered into a copy or sent to the host.

    Padding entries are scored like real ones. Skipping them with a ``lax.cond`` would
    save their cost but compiles the scoring differently, which changes the last float
    bits of node posteriors and hence the trees (measured); :func:`bucket_size` bounds
    the padding instead.
    """

    def call(rows, ctx, *args):
        def one(inputs):
            row, *rest = inputs
            return fn(jax.tree_util.tree_map(lambda x: x[row], ctx), *rest)

        return jax.lax.map(one, (rows, *args))

    return call


def bucket_size(count: int, batch: int) -> int:
    """The padded size of a call for ``count`` of ``batch`` episodes: the next of
    1, 2, 3, 4, 6, 8, 12, 16, ... (powers of two and 1.5x powers of two), capped at
    ``batch``. At most ``2 log2(B) + 1`` shapes are ever compiled, and padding wastes at
    most a third of a call (a padded entry costs a full scoring)."""
    if count <= 2:
        return min(max(count, 1), batch)
    power = 1 << ((count - 1).bit_length() - 1)  # power < count <= 2 * power
    size = power * 3 // 2 if count <= power * 3 // 2 else 2 * power
    return min(size, batch)


_CACHE: dict = {}


def batched_calls(problem, config) -> BatchedCalls:
    """The jitted callables for ``(problem, config)``, built once and cached."""
    try:
        key = (problem, config)
        hash(key)
    except TypeError:
        key = (id(problem), config)
    if key not in _CACHE:
        _CACHE[key] = _build_calls(problem, config)
    return _CACHE[key]


_fold_keys = jax.jit(jax.vmap(jax.random.fold_in, in_axes=(0, None)))


def fold_keys(keys, data: int):
    """``fold_in(keys[b], data)`` for every episode b. [B] -> [B]."""
    return _fold_keys(keys, np.asarray(data, np.uint32))


@functools.lru_cache(maxsize=None)
def env_calls(problem):
    """Jitted, vmapped ``reset``, ``env_step``, ``update_belief`` for running episodes."""
    return (
        jax.jit(jax.vmap(problem.reset)),
        jax.jit(jax.vmap(problem.env_step)),
        jax.jit(jax.vmap(problem.update_belief)),
    )


@functools.lru_cache(maxsize=None)
def policy_call(fn, problem):
    """``fn(problem, belief) -> action`` jitted and vmapped over B beliefs (policies)."""
    return jax.jit(jax.vmap(lambda belief: fn(problem, belief)))


class _Rows:
    """Host store of simulation rows (state, observation, reward, terminal) of B trees."""

    def __init__(self, states, obs):
        self.states = RowStore(states)
        self.obs = RowStore(obs)
        self.reward: list[float] = []
        self.terminal: list[bool] = []

    def append(self, states, obs, reward, terminal) -> int:
        row0 = self.states.append(states)
        self.obs.append(obs)
        self.reward.extend(np.asarray(reward, np.float64).tolist())
        self.terminal.extend(np.asarray(terminal, bool).tolist())
        return row0


class _StepOut:
    __slots__ = ("row0", "obs", "reward", "w_gen", "w_child", "n_valid", "valid_bits")


class _ScoreOut:
    __slots__ = ("row0", "actions", "ok", "scores")


def _to_host(tree):
    """Device arrays to NumPy, leaf by leaf (much cheaper than ``jax.device_get`` here)."""
    return jax.tree_util.tree_map(np.asarray, tree)


def _seed_words(keys) -> np.ndarray:
    data = jax.random.key_data(keys) if jnp.issubdtype(keys.dtype, jax.dtypes.prng_key) else keys
    return np.asarray(data, np.uint32).reshape(len(keys), -1)


class _LockstepSearch:
    """One planning step for B episodes (see the module docstring)."""

    def __init__(self, problem, config, keys, beliefs, active):
        self.problem, self.config = problem, config
        self.calls = batched_calls(problem, config)
        self.keys = keys
        self.num_trees = len(keys)
        self.active = np.ones(self.num_trees, bool) if active is None else np.asarray(active, bool)
        self.discount = float(problem.discount)
        self.depth = search_depth(config, self.discount)
        self.obs_key = problem.obs_key
        self.is_pomcpow = isinstance(config, POMCPOWConfig)
        self.is_pa = isinstance(config, PAPOMCPOWConfig)
        self.widener = PrioritizedWidener() if self.is_pa else RandomWidener()
        self.ctx = self.calls.context(beliefs)
        self.scored = np.zeros(self.num_trees, np.int64)
        self.scoring_calls, self.scoring_time = 0, 0.0
        self._tree_index: dict[int, int] = {}
        self._init_trees()

    # ------------------------------------------------------------------ setup
    def _init_trees(self) -> None:
        bits, n_valid = _to_host(self.calls.root_valid(self.ctx))
        empty = np.flatnonzero(self.active & (n_valid == 0))
        if empty.size:
            raise ValueError(f"beliefs: no valid action at the root of episode(s) {empty.tolist()}")
        num_actions = self.problem.num_actions
        self.trees = [
            Tree(num_actions, bits[b].copy() if n_valid[b] < num_actions else None, int(n_valid[b]))
            for b in range(self.num_trees)
        ]
        self._tree_index = {id(t): b for b, t in enumerate(self.trees)}
        words = _seed_words(self.keys)
        self.rngs = [HostRandom([0x5EA7C4, *words[b].tolist()]) for b in range(self.num_trees)]
        sims = np.zeros((), np.int32)
        states, terminal = self.calls.sample(self.keys, sims, self.ctx)
        obs_shape = self.calls.obs_shapes.get(self.num_trees)
        if obs_shape is None:  # traced once per (problem, config, B)
            obs_shape = jax.eval_shape(
                jax.vmap(lambda k, c, s: self.problem.step(k, c, s, jnp.zeros((), jnp.int32)).obs),
                self.keys, self.ctx, states,
            )
            self.calls.obs_shapes[self.num_trees] = obs_shape
        obs = jnp.zeros(obs_shape.shape, obs_shape.dtype)
        states = _to_host(states)
        self.store = _Rows(states, np.asarray(obs))
        self.store.append(states, np.asarray(obs), np.zeros(self.num_trees), np.ones(self.num_trees, bool))
        if self.is_pa:
            self._score_roots()

    def _score_roots(self) -> None:
        start = time.perf_counter()
        salts = np.asarray([self._salt(b) for b in range(self.num_trees)], np.int32)
        belief, actions, ok, scores = _to_host(self.calls.score_root(self.ctx, salts))
        self.scoring_time += time.perf_counter() - start
        self.scoring_calls += 1
        self.beliefs = RowStore(belief)
        out = _ScoreOut()
        out.row0 = self.beliefs.append(belief)
        out.actions, out.ok, out.scores = actions, ok, scores
        for b in np.flatnonzero(self.active):
            self.widener.store(self.trees[b], 0, out, int(b), self.config)
            self.scored[b] += 1
            if not self.trees[b].pa_actions[0]:
                raise ValueError(f"beliefs: the score terms have no valid action at the root of episode {int(b)}")

    def _salt(self, b: int) -> int:
        """A tie-break salt from tree ``b``'s own host stream (one draw per scoring)."""
        return self.rngs[b].below(2**31 - 1)

    def count_scoring(self, tree: Tree) -> None:
        """Called by the PA widener once per scoring answer it records."""
        self.scored[self._tree_index[id(tree)]] += 1

    # ------------------------------------------------------------------ one simulation
    def _simulations(self, root_row0: int):
        gens = {}
        for b in np.flatnonzero(self.active).tolist():
            tree, rng = self.trees[b], self.rngs[b]
            if self.is_pomcpow:
                gens[b] = pomcpow_simulate(tree, rng, self, root_row0 + b)
            else:
                gens[b] = pomcp_simulate(tree, rng, self, root_row0 + b)
        return gens

    def run_simulation(self, sim: int, depths: list[list[int]]) -> None:
        """One lockstep iteration: one simulation in every active tree."""
        sim_arr = np.asarray(sim, np.int32)
        states, terminal = _to_host(self.calls.sample(self.keys, sim_arr, self.ctx))
        dummy_obs = self.store.obs.gather(np.zeros(self.num_trees, np.int64))
        row0 = self.store.append(states, dummy_obs, np.zeros(self.num_trees), terminal)
        gens = self._simulations(row0)
        pending: dict[int, Any] = {}

        def advance(b, answer):
            try:
                pending[b] = gens[b].send(answer)
            except StopIteration as stop:
                pending.pop(b, None)
                depths[b].append(int(stop.value))

        for b in list(gens):
            advance(b, None)
        while pending:
            scores = [b for b, r in pending.items() if type(r) is ScoreRequest]
            if scores:
                out = self._score(scores, pending)
                for j, b in enumerate(scores):
                    advance(b, BatchSlice(out, j))
                continue
            steps = [b for b, r in pending.items() if type(r) is StepRequest]
            if steps:
                out = self._step(sim_arr, steps, pending)
                for b in steps:
                    advance(b, BatchSlice(out, b))
                continue
            rollouts = list(pending)
            values = self._rollout(sim_arr, rollouts, pending)
            for b in rollouts:
                advance(b, float(values[b]))

    # ------------------------------------------------------------------ batched calls
    def _step(self, sim_arr, trees, pending) -> _StepOut:
        n = self.num_trees
        rows, child_rows = np.zeros(n, np.int64), np.zeros(n, np.int64)
        action_level = np.zeros((n, 2), np.int32)
        for b in trees:
            req = pending[b]
            rows[b], child_rows[b] = req.row, max(req.child_row, 0)
            action_level[b, 0], action_level[b, 1] = req.action, req.level
        states = self.store.states.gather(rows)
        child_obs = self.store.obs.gather(child_rows)
        result = _to_host(self.calls.step(self.keys, sim_arr, action_level, self.ctx, states, child_obs))
        next_state, obs, floats, ints, bits = result
        out = _StepOut()
        out.reward, out.w_gen, out.w_child = floats[:, 0], floats[:, 1], floats[:, 2]
        out.n_valid, out.valid_bits = ints[:, 1], bits
        out.row0 = self.store.append(next_state, obs, out.reward, ints[:, 0])
        out.obs = obs
        return out

    def _rollout(self, sim_arr, trees, pending) -> np.ndarray:
        n = self.num_trees
        rows, steps = np.zeros(n, np.int64), np.zeros(n, np.int32)
        for b in trees:
            req: RolloutRequest = pending[b]
            rows[b], steps[b] = req.row, req.steps
        states = self.store.states.gather(rows)
        return np.asarray(self.calls.rollout(self.keys, sim_arr, self.ctx, states, steps))

    def _score(self, trees, pending) -> _ScoreOut:
        """One scoring call for the requesting trees only, padded by :func:`bucket_size` (scoring
        all actions is the expensive call); answer ``j`` belongs to ``trees[j]``."""
        start = time.perf_counter()
        n = bucket_size(len(trees), self.num_trees)
        rows = np.full(n, trees[0], np.int64)
        belief_rows, obs_rows = np.zeros(n, np.int64), np.zeros(n, np.int64)
        actions, update = np.zeros(n, np.int32), np.zeros(n, bool)
        after_score, after_index, has_after = np.zeros(n, np.float32), np.zeros(n, np.int32), np.zeros(n, bool)
        salts = np.zeros(n, np.int32)
        for j, b in enumerate(trees):
            salts[j] = self._salt(b)
            req: ScoreRequest = pending[b]
            rows[j], belief_rows[j], obs_rows[j] = b, req.belief_row, max(req.obs_row, 0)
            actions[j], update[j] = req.action, req.update
            if req.after is not None:
                has_after[j] = True
                after_score[j], after_index[j] = req.after
        result = _to_host(
            self.calls.score(
                rows, self.ctx, self.beliefs.gather(belief_rows), actions, self.store.obs.gather(obs_rows),
                update, after_score, after_index, has_after, salts,
            )
        )
        belief, chosen, ok, scores = result
        out = _ScoreOut()
        out.row0 = self.beliefs.append(belief)
        out.actions, out.ok, out.scores = chosen, ok, scores
        self.scoring_calls += 1
        self.scoring_time += time.perf_counter() - start
        return out

    # ------------------------------------------------------------------ results
    def best_actions(self) -> np.ndarray:
        best = pomcpow_best_action if self.is_pomcpow else pomcp_best_action
        actions = np.zeros(self.num_trees, np.int32)
        for b in np.flatnonzero(self.active):
            action = best(self.trees[b])
            if action < 0:
                raise ValueError(f"beliefs: every sampled root state of episode {int(b)} was terminal")
            actions[b] = action
        return actions


def plan(problem, config, keys, beliefs, *, keep_tree: bool = False, active=None):
    """Plans one step for B episodes in lockstep.

    Args:
        problem: a :class:`pajax.problems.base.Problem`.
        config: :class:`POMCPConfig`, :class:`POMCPOWConfig` or :class:`PAPOMCPOWConfig`.
        keys: ``[B]`` JAX keys, one per episode (this planning step's).
        beliefs: the B beliefs stacked as one pytree (leaves ``[B, ...]``).
        keep_tree: return each episode's host-side tree in its stats.
        active: optional ``[B]`` bool; inactive episodes are padded (no search, action 0).

    Returns:
        ``(actions [B] int32, stats)`` with ``stats`` a list of B :class:`SearchStats`
        (``None`` for inactive episodes).

    Raises:
        ValueError: a bad config or discount, mismatched ``keys``/``beliefs``, or a root
            without valid actions.
    """
    if not isinstance(config, (POMCPConfig, POMCPOWConfig)):
        raise ValueError(f"config must be a POMCPConfig, POMCPOWConfig or PAPOMCPOWConfig, got {type(config).__name__}")
    keys = jnp.asarray(keys) if not isinstance(keys, jax.Array) else keys
    if keys.ndim < 1 or len(keys) == 0:
        raise ValueError("keys must be a non-empty [B] batch of keys")
    batch = len(keys)
    for leaf in jax.tree_util.tree_leaves(beliefs):
        if np.ndim(leaf) == 0 or np.shape(leaf)[0] != batch:
            raise ValueError(f"beliefs: every leaf must have leading size B = {batch}, got shape {np.shape(leaf)}")
    if active is not None and np.shape(active) != (batch,):
        raise ValueError(f"active must have shape ({batch},), got {np.shape(active)}")
    start = time.perf_counter()
    search = _LockstepSearch(problem, config, keys, beliefs, active)
    depths: list[list[int]] = [[] for _ in range(batch)]
    for sim in range(int(config.tree_queries)):
        search.run_simulation(sim, depths)
    actions = search.best_actions()
    elapsed = time.perf_counter() - start
    stats: list[SearchStats | None] = [None] * batch
    for b in np.flatnonzero(search.active).tolist():
        stats[b] = summarize_tree(
            search.trees[b], actions[b], depths[b], elapsed, search.scored[b],
            search.scoring_calls, search.scoring_time, keep_tree,
        )
    return actions, stats


class Planner:
    """``plan`` bound to one ``(problem, config)``; the jitted calls are built on creation."""

    def __init__(self, problem, config):
        self.problem, self.config = problem, config
        self.calls = batched_calls(problem, config)

    def __call__(self, keys, beliefs, **kwargs):
        return plan(self.problem, self.config, keys, beliefs, **kwargs)
