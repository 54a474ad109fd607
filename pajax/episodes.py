"""Whole episodes, B in lockstep: plan -> env_step -> update_belief until done or max_steps.

Each episode's randomness comes from its own key only: ``reset`` uses
``fold_in(key, 0)``; step ``t`` plans with ``fold_in(fold_in(key, 1), t)`` and steps the
environment with ``fold_in(fold_in(key, 2), t)``. Finished episodes are padded (no search)
until every episode is done, so an episode's record does not depend on its batch.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from pajax.checks import check
from pajax.search import device, plan
from pajax.search.stats import SearchStats

__all__ = ["EpisodeRecord", "env_calls", "episode_keys", "fold_keys", "policy_call", "run_episodes"]


def _fold_in(problem, key, data):
    del problem
    return jax.random.fold_in(key, data)


def fold_keys(keys, data: int):
    """``fold_in(keys[b], data)`` for every episode b. [B] -> [B]."""
    return device.vmapped(None, _fold_in, (0, None))(keys, np.asarray(data, np.uint32))


def _reset(problem, key):
    return problem.reset(key)


def _env_step(problem, key, env_state, action):
    return problem.env_step(key, env_state, action)


def _update_belief(problem, belief, action, obs):
    return problem.update_belief(belief, action, obs)


def env_calls(problem):
    """Batched ``reset``, ``env_step``, ``update_belief`` for running B episodes."""
    return (
        device.vmapped(problem, _reset, (0,)),
        device.vmapped(problem, _env_step, (0, 0, 0)),
        device.vmapped(problem, _update_belief, (0, 0, 0)),
    )


def _apply_policy(problem, fn, belief):
    return fn(problem, belief)


def policy_call(fn, problem):
    """``fn(problem, belief) -> action`` batched over B beliefs (policies)."""
    return device.vmapped(problem, _apply_policy, (0,), static=(fn,))


@dataclasses.dataclass
class EpisodeRecord:
    """One episode: ``total_reward``, ``discounted_return``, ``steps``, and per step the
    ``actions``, ``rewards``, planning ``plan_time_s`` and search ``stats``.

    ``plan_time_s`` is this episode's share of the lockstep planning call: its wall time
    divided by the number of episodes it served. ``stats`` entries are ``None`` for a
    policy, which does not search."""

    total_reward: float
    discounted_return: float
    steps: int
    actions: list[int]
    rewards: list[float]
    plan_time_s: list[float]
    stats: list[SearchStats]


def episode_keys(keys_or_seeds) -> jax.Array:
    """``[B]`` keys from a key array or a sequence of integer seeds."""
    if isinstance(keys_or_seeds, jax.Array) and jnp.issubdtype(keys_or_seeds.dtype, jax.dtypes.prng_key):
        return keys_or_seeds
    seeds = np.asarray(keys_or_seeds)
    if seeds.ndim == 1 and np.issubdtype(seeds.dtype, np.integer):
        return jnp.stack([jax.random.key(int(s)) for s in seeds])
    if seeds.ndim == 2 and seeds.dtype == np.uint32:
        return jax.random.wrap_key_data(jnp.asarray(seeds))
    raise ValueError(f"keys_or_seeds must be [B] keys or [B] integer seeds, got shape {seeds.shape}")


def run_episodes(problem, config, keys_or_seeds, max_steps: int, *, keep_tree: bool = False,
                 params=None) -> list[EpisodeRecord]:
    """Runs B episodes of ``problem`` with the planner ``config`` in lockstep.

    Args:
        problem: a :class:`pajax.problems.base.Problem`.
        config: a planner config (see :func:`pajax.search.plan`) or a policy (anything
            with ``act(problem, keys, beliefs) -> actions``, e.g.
            :class:`pajax.policies.FunctionPolicy`).
        keys_or_seeds: ``[B]`` keys or integer seeds, one per episode.
        max_steps: the step limit (>= 1).
        keep_tree: keep every search tree in the stats (memory!).
        params: the planner's run-time parameters (see :func:`pajax.search.plan`), the
            same for every step; changing them between calls never recompiles.

    Returns:
        B :class:`EpisodeRecord` in the order of the keys.
    """
    check(int(max_steps) >= 1, "max_steps", f"must be >= 1, got {max_steps}")
    keys = episode_keys(keys_or_seeds)
    batch = len(keys)
    reset, env_step, update_belief = env_calls(problem)
    env_state, belief = reset(fold_keys(keys, 0))
    done = np.zeros(batch, bool)
    records = [EpisodeRecord(0.0, 0.0, 0, [], [], [], []) for _ in range(batch)]
    discount = float(problem.discount)
    for t in range(int(max_steps)):
        start = time.perf_counter()
        plan_keys = fold_keys(fold_keys(keys, 1), t)
        if hasattr(config, "act"):
            actions, stats = config.act(problem, plan_keys, belief), [None] * batch
        else:
            actions, stats = plan(problem, config, plan_keys, belief, params=params, keep_tree=keep_tree,
                                  active=~done)
        share = (time.perf_counter() - start) / max(int((~done).sum()), 1)
        step = env_step(fold_keys(fold_keys(keys, 2), t), env_state, jnp.asarray(actions))
        new_belief = update_belief(belief, jnp.asarray(actions), step.obs)
        alive = jnp.asarray(~done)
        env_state = _where_rows(alive, step.env_state, env_state)
        belief = _where_rows(alive, new_belief, belief)
        rewards, finished = np.asarray(step.reward, np.float64), np.asarray(step.done, bool)
        for b in np.flatnonzero(~done).tolist():
            rec = records[b]
            rec.actions.append(int(actions[b]))
            rec.rewards.append(float(rewards[b]))
            rec.plan_time_s.append(share)
            rec.stats.append(stats[b])
            rec.total_reward += float(rewards[b])
            rec.discounted_return += discount**rec.steps * float(rewards[b])
            rec.steps += 1
        done = done | finished
        if done.all():
            break
    return records


def _where_rows(mask, new, old):
    """Per-episode select between two batched pytrees (``mask`` [B] bool)."""

    def pick(x, y):
        m = jnp.reshape(mask, mask.shape + (1,) * (jnp.ndim(x) - 1))
        return jnp.where(m, x, y)

    return jax.tree_util.tree_map(pick, new, old)
