"""The training loop: optax ascent on theta from batched episode returns.

One iteration runs its episodes in lockstep with :func:`pajax.episodes.run_episodes` (the
compiled calls take theta as traced ``params``: changing it never recompiles), estimates
dJ/dtheta (:mod:`pajax.learn.estimators`) and takes one optax step on ``-g``.

* ``"reinforce"``: ``batch`` episodes at theta; each step's ``sum grad log p`` of the
  E(h) draws its search made (``SearchStats.planner.selection``, summed by
  :func:`pajax.search.prioritized.selection_totals`) against the return from that step on
  (``reward_to_go``; else every draw of the episode against its whole return).
* ``"es"``: ``pairs`` antithetic directions, ``pair_batch`` episodes on each side (the
  same seeds on both sides), all ``2 pairs pair_batch`` episodes in one lockstep batch
  with per-episode params (:class:`pajax.search.PerEpisode`: each episode its side's
  theta); an episode does not depend on its batch, so this gives the same returns as one
  batch per side (as before), at the cost of one batch.

**Seeds.** Iteration ``i`` (0-based) uses the seeds ``seed_start + i n`` to ``seed_start +
(i + 1) n - 1`` with ``n`` = :meth:`TrainConfig.seeds_per_iteration`; ``seed_start`` must
be >= :data:`TRAIN_SEED_START` (20,000), so training never sees the report seeds (0-99) or
the tuning seeds (10,000-19,999). ES directions come from
``numpy.random.default_rng([noise_seed, i])``. So an iteration depends only on its index,
theta and the optimizer state: a resumed run repeats the uninterrupted one exactly.

:func:`train` adds the files: a learning curve (JSONL, one line per iteration), atomic
checkpoints of theta and the optimizer state every ``checkpoint_every`` iterations, and the
learned planner (``params.json``); a killed run resumes from its last checkpoint.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import pathlib
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from pajax.checks import check, check_bool, check_int, check_positive_float
from pajax.episodes import run_episodes
from pajax.learn.estimators import Estimate, evolution_strategies, reinforce
from pajax.learn.space import ScoreSpace
from pajax.search.prioritized import selection_totals

__all__ = ["TRAIN_SEED_START", "TrainConfig", "TrainState", "Trainer", "read_curve", "train"]

TRAIN_SEED_START = 20_000  # seeds below are the report (0-99) and tuning (10,000-19,999) seeds
ESTIMATORS = ("reinforce", "es")
RETURNS = ("total_reward", "discounted_return")


def _episode_score(record, score: str) -> float:
    """The return ``score`` (one of :data:`RETURNS`) of an episode record."""
    return record.total_reward if score == "total_reward" else record.discounted_return


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The training loop's settings (the chosen values and their reasons:
    ``pajax/experiment/learn_config.py``).

    Attributes:
        estimator: ``"reinforce"`` or ``"es"``.
        iterations: optimizer steps.
        batch: REINFORCE episodes per iteration (>= 2: the leave-one-out baseline).
        pairs: ES antithetic directions per iteration (>= 2).
        pair_batch: ES episodes per side of a pair.
        sigma: ES perturbation scale.
        learning_rate: Adam's step size.
        seed_start: the first training seed (>= 20,000).
        noise_seed: the seed of the ES directions.
        checkpoint_every: iterations between checkpoints (the last one is always saved).
        score: the return maximised: ``"total_reward"`` (Table 1's) or ``"discounted_return"``.
        reward_to_go: REINFORCE weighs each step's draws by the return from that step on
            (unbiased, less variance) instead of the whole return.
    """

    estimator: str = "reinforce"
    iterations: int = 20
    batch: int = 16
    pairs: int = 4
    pair_batch: int = 2
    sigma: float = 0.1
    learning_rate: float = 0.05
    seed_start: int = TRAIN_SEED_START
    noise_seed: int = 0
    checkpoint_every: int = 2
    score: str = "total_reward"
    reward_to_go: bool = True

    def __post_init__(self):
        check(self.estimator in ESTIMATORS, "train.estimator", f"must be one of {ESTIMATORS}, got {self.estimator!r}")
        check(self.score in RETURNS, "train.score", f"must be one of {RETURNS}, got {self.score!r}")
        check_int(self.iterations, "train.iterations", 1)
        check_int(self.batch, "train.batch", 2)
        check_int(self.pairs, "train.pairs", 2)
        check_int(self.pair_batch, "train.pair_batch", 1)
        check_int(self.checkpoint_every, "train.checkpoint_every", 1)
        check_int(self.noise_seed, "train.noise_seed", 0)
        check_int(self.seed_start, "train.seed_start", TRAIN_SEED_START)
        check_positive_float(self.sigma, "train.sigma")
        check_positive_float(self.learning_rate, "train.learning_rate")
        check_bool(self.reward_to_go, "train.reward_to_go")

    def seeds_per_iteration(self) -> int:
        return self.batch if self.estimator == "reinforce" else self.pairs * self.pair_batch

    def seeds(self, iteration: int) -> np.ndarray:
        """The training seeds of iteration ``iteration`` (0-based): [n] int64."""
        n = self.seeds_per_iteration()
        return self.seed_start + iteration * n + np.arange(n, dtype=np.int64)

    def noise(self, iteration: int, size: int) -> np.ndarray:
        """The ES directions of iteration ``iteration``: [pairs, size] float64."""
        return np.random.default_rng([self.noise_seed, iteration]).standard_normal((self.pairs, size))


class TrainState(NamedTuple):
    """theta [F] float32, the optax state, iterations done, their wall seconds."""

    theta: Any
    opt_state: Any
    iteration: int
    elapsed_s: float


class Trainer:
    """One training run's problem, planner and loop (no files: see :func:`train`).

    Args:
        problem: the task.
        planner: a PA-POMCPOW config with a LinearScore and a GumbelSelection (see
            :class:`~pajax.learn.space.ScoreSpace`); for ES its gradients are not recorded.
        config: a :class:`TrainConfig`.
        max_steps: the episode length limit.
        run: the episode runner (default :func:`pajax.episodes.run_episodes`).
    """

    def __init__(self, problem, planner, config: TrainConfig, max_steps: int, run: Callable = run_episodes):
        check(isinstance(config, TrainConfig), "config", f"must be a TrainConfig, got {type(config).__name__}")
        self.space = ScoreSpace(planner)
        planner.score.check_problem(problem)  # a feature the task lacks fails here, before a run starts
        rule = planner.selection
        if config.estimator == "reinforce":
            check(rule.grad, "planner.record_grad", "must be true for REINFORCE (it reads grad log p)")
        elif rule.grad:
            planner = dataclasses.replace(planner, selection=dataclasses.replace(rule, grad=False))
        self.problem, self.planner, self.config = problem, planner, config
        self.max_steps = check_int(max_steps, "max_steps", 1)
        self.run = run
        self.optimizer = optax.adam(config.learning_rate)

    def init_state(self, theta=None) -> TrainState:
        """Iteration 0 at ``theta`` (default: the config's reward head)."""
        theta = jnp.asarray(self.space.initial() if theta is None else theta, jnp.float32)
        return TrainState(theta, self.optimizer.init(theta), 0, 0.0)

    def _returns(self, params, seeds, progress) -> tuple[np.ndarray, list]:
        records = self.run(self.problem, self.planner, seeds, self.max_steps, params=params, progress=progress)
        return np.asarray([_episode_score(r, self.config.score) for r in records], np.float64), records

    def episode_terms(self, records) -> tuple[np.ndarray, np.ndarray]:
        """REINFORCE's inputs of B episodes: ``(returns [B, T], score_grads [B, T, F])``.

        With ``reward_to_go``: per step t the return from t on (0 past an episode's end)
        and the ``sum grad log p`` of step t's draws; else T = 1, the whole return and
        every draw of the episode."""
        space, config = self.space, self.config
        if not config.reward_to_go:
            returns = np.asarray([[_episode_score(r, config.score)] for r in records], np.float64)
            grads = np.stack([space.score_grad(selection_totals(r.stats)[1]) for r in records])
            return returns, grads[:, None, :]
        steps = max(len(r.rewards) for r in records)
        returns, grads = np.zeros((len(records), steps)), np.zeros((len(records), steps, space.size))
        discount = float(self.problem.discount) if config.score == "discounted_return" else 1.0
        for i, record in enumerate(records):
            rewards = np.asarray(record.rewards, np.float64) * discount ** np.arange(len(record.rewards))
            returns[i, :len(rewards)] = np.cumsum(rewards[::-1])[::-1]
            for t, stats in enumerate(record.stats):
                grads[i, t] = space.score_grad(selection_totals([stats])[1])
        return returns, grads

    def estimate(self, theta, iteration: int, progress=None) -> Estimate:
        """The gradient estimate of iteration ``iteration`` at ``theta``."""
        config, seeds = self.config, self.config.seeds(iteration)
        if config.estimator == "reinforce":
            return reinforce(*self.episode_terms(self._returns(self.space.params(theta), seeds, progress)[1]))
        noise = config.noise(iteration, self.space.size)
        thetas, seeds = es_batch(np.asarray(theta, np.float64), config.sigma * noise, seeds)
        returns = self._returns(self.space.params_per_episode(thetas), seeds, progress)[0]
        sides = returns.reshape(config.pairs, 2, -1)  # [P, plus/minus, pair_batch]
        return evolution_strategies(sides[:, 0], sides[:, 1], noise, config.sigma)

    def step(self, state: TrainState, progress=None) -> tuple[TrainState, dict]:
        """One iteration: ``(next state, its learning-curve line)``."""
        begin = time.perf_counter()
        est = self.estimate(state.theta, state.iteration, progress)
        updates, opt_state = self.optimizer.update(jnp.asarray(-est.grad, jnp.float32), state.opt_state, state.theta)
        theta = optax.apply_updates(state.theta, updates)
        wall = time.perf_counter() - begin
        seeds = self.config.seeds(state.iteration)
        line = {
            "iteration": state.iteration + 1, "estimator": self.config.estimator,
            "mean_return": est.mean_return, "se_return": est.se_return, "episodes": est.episodes,
            "grad": est.grad.tolist(), "grad_se": est.se.tolist(),
            "grad_norm": float(np.linalg.norm(est.grad)), "grad_se_norm": float(np.linalg.norm(est.se)),
            "wall_s": wall, "elapsed_s": state.elapsed_s + wall, "seeds": [int(seeds[0]), int(seeds[-1])],
            "params": np.asarray(state.theta, np.float64).tolist(),
            "params_after": np.asarray(theta, np.float64).tolist(),
        }
        return TrainState(theta, opt_state, state.iteration + 1, state.elapsed_s + wall), line


def es_batch(theta, steps, seeds) -> tuple[np.ndarray, np.ndarray]:
    """ES's one lockstep batch: ``(thetas [2 P m, F] float32, seeds [2 P m])``, pair j's
    ``theta + steps[j]`` on its m seeds, then ``theta - steps[j]`` on the same seeds.

    Args:
        theta: [F] float64; steps: [P, F] the perturbations ``sigma eps_j``; seeds: [P m],
            pair j's the j-th chunk of m.
    """
    chunks = np.split(np.asarray(seeds), len(steps))
    m = len(chunks[0])
    sides = np.stack([theta + steps, theta - steps], axis=1).astype(np.float32)  # [P, 2, F]
    thetas = np.repeat(sides, m, axis=1).reshape(-1, len(theta))  # [P, 2, m, F] flattened
    return thetas, np.concatenate([np.concatenate([chunk, chunk]) for chunk in chunks])


# ---------------------------------------------------------------------- files
CURVE, CHECKPOINT, PARAMS, META = "curve.jsonl", "checkpoint.npz", "params.json", "config.json"


def _atomic_write(path: pathlib.Path, data: bytes) -> None:
    """``data`` to ``path`` so that a reader (or a resumed run) sees the old or the new
    file whole, never a part: a temporary file in the same folder, fsynced, renamed."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _json_bytes(value) -> bytes:
    return (json.dumps(value, indent=1, sort_keys=True) + "\n").encode()


def save_checkpoint(path: pathlib.Path, state: TrainState) -> None:
    """theta, the optimizer state's leaves, the iteration and elapsed seconds (npz, atomic)."""
    leaves = jax.tree_util.tree_leaves(state.opt_state)
    arrays = {f"opt_{i}": np.asarray(x) for i, x in enumerate(leaves)}
    buffer = io.BytesIO()
    np.savez(buffer, theta=np.asarray(state.theta), iteration=np.int64(state.iteration),
             elapsed_s=np.float64(state.elapsed_s), **arrays)
    _atomic_write(path, buffer.getvalue())


def load_checkpoint(path: pathlib.Path, trainer: Trainer) -> TrainState:
    """The state saved by :func:`save_checkpoint` (the optimizer's structure from
    ``trainer``); ValueError naming ``checkpoint`` if it does not fit."""
    template = trainer.init_state()
    with np.load(path) as data:
        treedef = jax.tree_util.tree_structure(template.opt_state)
        count = treedef.num_leaves
        check(data["theta"].shape == np.shape(template.theta) and f"opt_{count - 1}" in data
              and f"opt_{count}" not in data, "checkpoint", f"{path} does not fit this trainer")
        leaves = [jnp.asarray(data[f"opt_{i}"]) for i in range(count)]
        return TrainState(jnp.asarray(data["theta"]), jax.tree_util.tree_unflatten(treedef, leaves),
                          int(data["iteration"]), float(data["elapsed_s"]))


def read_curve(path) -> list[dict]:
    """The learning curve's lines (a torn last line, from a kill mid-write, is skipped)."""
    path = pathlib.Path(path)
    if not path.exists():
        return []
    lines = []
    for text in path.read_text().splitlines():
        try:
            lines.append(json.loads(text))
        except json.JSONDecodeError:
            continue
    return lines


def _append_line(path: pathlib.Path, line: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(line) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _check_meta(path: pathlib.Path, meta: dict) -> None:
    """Writes ``meta`` (the run's settings); on a resume they must match the old ones, the
    number of iterations aside (a resume may extend a run)."""
    normal = json.loads(json.dumps(meta))
    if path.exists():
        old = json.loads(path.read_text())

        def settings(value):  # a resume may extend the run: iterations aside, the same settings
            return {**value, "train": {k: v for k, v in value.get("train", {}).items() if k != "iterations"}}

        check(settings(old) == settings(normal), "out",
              f"{path.parent} holds a run of other settings ({path.name} differs); use another folder or delete it")
    _atomic_write(path, _json_bytes(normal))


def train(trainer: Trainer, out_dir, meta: dict | None = None, progress=None, callback=None) -> TrainState:
    """Runs (or resumes) ``trainer`` with its files in ``out_dir``.

    Files: ``config.json`` (``meta``, the run's settings: a resume with other settings is
    refused), ``curve.jsonl`` (one line per iteration: see :meth:`Trainer.step`),
    ``checkpoint.npz`` (every ``checkpoint_every`` iterations and at the end, atomic) and
    ``params.json`` (the planner overrides with the latest theta compiled in, written with
    each checkpoint). A resume starts from the checkpoint and drops the curve's lines past
    it (those iterations run again, identically).

    Args:
        progress: ``progress(steps_done, steps_total)`` of each episode batch.
        callback: ``callback(line)`` after each iteration's line is written (and its
            checkpoint, if one is due).
    """
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_meta(out / META, {"train": dataclasses.asdict(trainer.config), **(meta or {})})
    ckpt = out / CHECKPOINT
    state = load_checkpoint(ckpt, trainer) if ckpt.exists() else trainer.init_state()
    kept = [line for line in read_curve(out / CURVE) if line.get("iteration", math.inf) <= state.iteration]
    _atomic_write(out / CURVE, "".join(json.dumps(line) + "\n" for line in kept).encode())
    every, last = trainer.config.checkpoint_every, trainer.config.iterations
    while state.iteration < last:
        state, line = trainer.step(state, progress)
        _append_line(out / CURVE, line)
        if state.iteration % every == 0 or state.iteration == last:
            save_checkpoint(ckpt, state)
            params = {"iteration": state.iteration, "theta": np.asarray(state.theta, np.float64).tolist(),
                      "planner": trainer.space.planner_json(state.theta)}
            _atomic_write(out / PARAMS, _json_bytes(params))
        if callback is not None:
            callback(line)
    return state
