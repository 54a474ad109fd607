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

from pajax.checks import MAX_SEED, check, check_bool, check_int
from pajax.search import device
from pajax.search.driver import plan_resolved, resolve_params
from pajax.search.inputs import check_environment, checked_values, finite_flag
from pajax.search.protocols import PlannerConfig, Policy, conform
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


def _env_step_flagged(problem, key, env_state, action):
    """``env_step`` and its observation's flags ``[finite, problem.obs_valid]`` ([2] bool),
    in one jitted call (each flag one reduction)."""
    out = problem.env_step(key, env_state, action)
    flags = jnp.stack([finite_flag(out.obs), jnp.all(problem.obs_valid(out.obs))])
    return out, flags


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
    """``[B]`` keys (B >= 1) from a key array or a sequence of integer seeds in
    ``[0, MAX_SEED]`` (``jax.random.key`` keeps 32 bits: a larger seed would repeat a
    smaller one's episode)."""
    if isinstance(keys_or_seeds, jax.Array) and jnp.issubdtype(keys_or_seeds.dtype, jax.dtypes.prng_key):
        check(keys_or_seeds.ndim == 1 and len(keys_or_seeds) > 0, "keys_or_seeds",
              f"must be a non-empty [B] key array, got shape {keys_or_seeds.shape}")
        return keys_or_seeds
    seeds = np.asarray(keys_or_seeds)
    if seeds.ndim == 2 and seeds.dtype == np.uint32 and len(seeds):
        return jax.random.wrap_key_data(jnp.asarray(seeds))
    check(seeds.ndim == 1 and len(seeds) > 0 and np.issubdtype(seeds.dtype, np.integer), "keys_or_seeds",
          f"must be [B] keys or [B] integer seeds (B >= 1), got {seeds.dtype}{list(seeds.shape)}")
    bad = np.flatnonzero((seeds < 0) | (seeds > MAX_SEED))
    check(bad.size == 0, f"keys_or_seeds[{bad[0] if bad.size else 0}]",
          f"must be a seed in [0, {MAX_SEED}], got {seeds[bad[0]] if bad.size else None}")
    return jnp.stack([jax.random.key(int(s)) for s in seeds])


def _finite_flags(problem, *trees):
    del problem
    return jnp.stack([finite_flag(tree) for tree in trees])


def _action_valid(problem, belief, action):
    return problem.root_valid_actions(problem.context(belief))[action]


class _Checks:
    """The host checks of a running batch; errors name the episode (and seed) and step."""

    def __init__(self, problem, keys_or_seeds):
        self.problem = problem
        seeds = None if isinstance(keys_or_seeds, jax.Array) else np.asarray(keys_or_seeds)
        self.seeds = seeds if seeds is not None and seeds.ndim == 1 else None

    def _episodes(self, bad) -> str:
        if self.seeds is None:
            return f"episode(s) {bad.tolist()}"
        return f"episode(s) {bad.tolist()} (seed(s) {self.seeds[bad].tolist()})"

    def finite(self, alive, when: str, what: tuple[str, ...], *trees) -> None:
        """Each of ``trees`` ([B] batched) is finite in every ``alive`` episode."""
        flags = np.asarray(device.vmapped(self.problem, _finite_flags, (0,) * len(trees))(*trees))
        for i, name in enumerate(what):
            bad = np.flatnonzero(alive & ~flags[:, i])
            check(bad.size == 0, name, f"contains NaN or inf in {self._episodes(bad)} {when}")

    def observations(self, alive, t: int, flags, obs) -> None:
        """The ``[B, 2]`` flags of :func:`_env_step_flagged` hold in every ``alive`` episode."""
        flags = np.asarray(flags)
        bad = np.flatnonzero(alive & ~flags[:, 0])
        check(bad.size == 0, "obs", f"contains NaN or inf in {self._episodes(bad)} at step {t}")
        bad = np.flatnonzero(alive & ~flags[:, 1])
        if bad.size:
            name = type(self.problem).__name__
            first = jax.tree_util.tree_map(lambda x: np.asarray(x)[bad[0]], obs)
            raise ValueError(f"obs is not an observation {name} can give ({name}.obs_valid; the first: "
                             f"{np.asarray(first).tolist() if np.size(first) <= 4 else '...'}) in "
                             f"{self._episodes(bad)} at step {t}")

    def rewards(self, alive, t: int, rewards) -> None:
        bad = np.flatnonzero(alive & ~np.isfinite(rewards))
        check(bad.size == 0, "reward", f"is NaN or inf in {self._episodes(bad)} at step {t}")

    def policy_actions(self, alive, t: int, belief, actions) -> None:
        """A policy's actions lie in ``[0, A)`` and are valid at the root (``root_valid_actions``)."""
        actions = np.asarray(actions)
        num = self.problem.num_actions
        check(actions.shape == alive.shape and np.issubdtype(actions.dtype, np.integer), "config",
              f"(a policy) returned {actions.dtype}{list(actions.shape)}, not [{len(alive)}] integer actions")
        bad = np.flatnonzero(alive & ((actions < 0) | (actions >= num)))
        check(bad.size == 0, "config", f"(a policy) chose action(s) {actions[bad].tolist()} outside "
                                       f"[0, {num}) in {self._episodes(bad)} at step {t}")
        valid = np.asarray(device.vmapped(self.problem, _action_valid, (0, 0))(belief, jnp.asarray(actions, jnp.int32)))
        bad = np.flatnonzero(alive & ~valid)
        check(bad.size == 0, "config", f"(a policy) chose action(s) {actions[bad].tolist()}, not valid at the "
                                       f"root, in {self._episodes(bad)} at step {t}")


def run_episodes(problem, config, keys_or_seeds, max_steps: int, *, keep_tree: bool = False,
                 params=None, progress=None) -> list[EpisodeRecord]:
    """Runs B episodes of ``problem`` with the planner ``config`` in lockstep.

    Args:
        problem: a :class:`pajax.problems.base.Problem`.
        config: a planner config (see :func:`pajax.search.plan`) or a policy (anything
            with ``act(problem, keys, beliefs) -> actions``, e.g.
            :class:`pajax.policies.FunctionPolicy`).
        keys_or_seeds: ``[B]`` keys or integer seeds in ``[0, 2**32 - 1]``, one per episode.
        max_steps: the step limit (an integer >= 1).
        keep_tree: keep every search tree in the stats (memory!).
        params: the planner's run-time parameters (see :func:`pajax.search.plan`), the
            same for every step: one pytree for all episodes, or
            :class:`~pajax.search.PerEpisode` with a leading ``[B]`` axis (row b for
            episode b); changing them between calls never recompiles.
        progress: optional ``progress(steps_done, steps_total)``, called after every
            lockstep step with the (episode, step) pairs done so far across the batch and
            the most there can be (``max_steps`` for a running episode, its length for a
            finished one).

    Returns:
        B :class:`EpisodeRecord` in the order of the keys.

    Raises:
        ValueError: bad arguments (naming the argument); and, during the run, a NaN or
            inf belief, observation or reward, an observation the problem cannot give
            (``problem.obs_valid``, flagged inside the jitted step and raised before the
            belief is conditioned on it), a policy's invalid action, or a root without a
            valid action, naming the episode (its seed) and the step.
    """
    check_int(max_steps, "max_steps", 1)
    keys = episode_keys(keys_or_seeds)
    is_policy = isinstance(config, Policy)
    if not is_policy:
        conform(config, PlannerConfig, "config",
                "a planner config (POMCPConfig, POMCPOWConfig, PAPOMCPOWConfig, ...) or a policy")
    check(progress is None or callable(progress), "progress", f"must be a function or None, got {progress!r}")
    check(not (is_policy and params is not None), "params", f"must be None for a policy, got {params!r}")
    batch = len(keys)
    if not is_policy:
        params = resolve_params(config, params, batch)  # bad params raise before the first step
    check_bool(keep_tree, "keep_tree")
    check_environment(problem)
    checks = _Checks(problem, keys_or_seeds)
    reset, _, update_belief = env_calls(problem)
    env_step = device.vmapped(problem, _env_step_flagged, (0, 0, 0))
    env_state, belief = reset(fold_keys(keys, 0))
    checks.finite(np.ones(batch, bool), "after reset", ("belief",), belief)
    done = np.zeros(batch, bool)
    records = [EpisodeRecord(0.0, 0.0, 0, [], [], [], []) for _ in range(batch)]
    discount = float(problem.discount)
    for t in range(max_steps):
        start = time.perf_counter()
        plan_keys = fold_keys(fold_keys(keys, 1), t)
        if is_policy:
            with checked_values():
                actions, stats = config.act(problem, plan_keys, belief), [None] * batch
        else:
            try:
                with checked_values():  # checked after reset and after every update
                    actions, stats = plan_resolved(problem, config, plan_keys, belief, params, keep_tree=keep_tree,
                                                   active=~done)
            except ValueError as err:
                raise ValueError(f"{err} (run_episodes, step {t})") from err
        share = (time.perf_counter() - start) / max(int((~done).sum()), 1)
        if is_policy:
            checks.policy_actions(~done, t, belief, actions)
        step, flags = env_step(fold_keys(fold_keys(keys, 2), t), env_state, jnp.asarray(actions))
        checks.observations(~done, t, flags, step.obs)  # before the belief is conditioned on them
        new_belief = update_belief(belief, jnp.asarray(actions), step.obs)
        rewards, finished = np.asarray(step.reward, np.float64), np.asarray(step.done, bool)
        checks.finite(~done, f"at step {t}", ("belief",), new_belief)
        checks.rewards(~done, t, rewards)
        alive = jnp.asarray(~done)
        env_state = _where_rows(alive, step.env_state, env_state)
        belief = _where_rows(alive, new_belief, belief)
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
        if progress is not None:
            steps = [r.steps for r in records]
            progress(sum(steps), sum(n if d else max_steps for n, d in zip(steps, done)))
        if done.all():
            break
    return records


def _where_rows(mask, new, old):
    """Per-episode select between two batched pytrees (``mask`` [B] bool)."""

    def pick(x, y):
        m = jnp.reshape(mask, mask.shape + (1,) * (jnp.ndim(x) - 1))
        return jnp.where(m, x, y)

    return jax.tree_util.tree_map(pick, new, old)
