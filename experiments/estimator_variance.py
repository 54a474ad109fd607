"""REINFORCE against ES on the same episode budget, where the true gradient is known.

    python -m experiments.estimator_variance [--episodes 2048] [--batch 16]

On :class:`pajax.problems.ScoredBandit` (the exact-gradient problem of tests/test_learn.py,
at theta = (-0.5, 0), k = 2, tau = 0.5) both estimators get the same number of episodes:
REINFORCE in lockstep batches of ``--batch`` at theta, ES in lockstep batches of
``--batch`` too, each ``batch / 2`` antithetic pairs of one episode a side (sigma 0.2; both
sides in the batch, with per-episode run-time params); the SE is over the batches' estimates
for both. Printed per estimator: the estimate and its SE, the exact
gradient (finite differences of the enumerated expected return), the wall time, and
``|SE|^2 x seconds`` (the variance one second of that estimator would reach); ES estimates
the gradient of the smoothed objective, also printed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pajax.episodes import run_episodes
from pajax.learn import TrainConfig, Trainer, reinforce
from pajax.learn.estimators import mean_se
from pajax.problems import ScoredBandit
from pajax.search import GumbelSelection, LinearScore, PAPOMCPOWConfig

__all__ = ["exact_gradient", "main", "smoothed_gradient"]

THETA, K, TAU, SIGMA = (-0.5, 0.0), 2, 0.5, 0.2


def _config(grad: bool) -> PAPOMCPOWConfig:
    return PAPOMCPOWConfig(tree_queries=K, max_depth=1, lambdas=(1.0,), normalize=False,
                           selection=GumbelSelection(k=K, temperature=TAU, grad=grad),
                           score=LinearScore(("f0", "f1"), weights=(THETA, (0.0, 0.0))))


def _exact_return(problem: ScoredBandit, theta) -> float:
    return problem.expected_return(np.asarray(theta, np.float64) @ np.asarray(problem.features) / TAU, K)


def exact_gradient(problem: ScoredBandit, eps: float = 1e-5) -> np.ndarray:
    """Central finite differences of the enumerated expected return at THETA."""
    theta = np.asarray(THETA, np.float64)
    return np.asarray([(_exact_return(problem, theta + eps * e) - _exact_return(problem, theta - eps * e)) / (2 * eps)
                       for e in np.eye(len(theta))])


def smoothed_gradient(problem: ScoredBandit, samples: int = 20_000) -> np.ndarray:
    """The gradient ES estimates, of ``E_eps J(THETA + SIGMA eps)``: antithetic Monte Carlo
    over the enumerated J (``default_rng(7)``)."""
    theta = np.asarray(THETA, np.float64)
    eps = np.random.default_rng(7).standard_normal((samples, len(theta)))
    diff = np.asarray([_exact_return(problem, theta + SIGMA * e) - _exact_return(problem, theta - SIGMA * e)
                       for e in eps])
    return (diff[:, None] * eps).mean(axis=0) / (2 * SIGMA)


def _reinforce(problem, episodes: int, batch: int):
    trainer = Trainer(problem, _config(True), TrainConfig(batch=batch), max_steps=1)
    begin = time.perf_counter()
    records = []
    for start in range(0, episodes, batch):
        seeds = 20_000 + start + np.arange(batch)
        records += run_episodes(problem, trainer.planner, seeds, 1, params=trainer.space.params(THETA))
    wall = time.perf_counter() - begin
    returns, grads = trainer.episode_terms(records)
    return (*mean_se(np.stack([reinforce(returns[i:i + batch], grads[i:i + batch]).grad
                               for i in range(0, episodes, batch)])), wall)


def _es(problem, episodes: int, batch: int):
    config = TrainConfig(estimator="es", pairs=batch // 2, pair_batch=1, sigma=SIGMA)
    trainer = Trainer(problem, _config(False), config, max_steps=1)
    begin = time.perf_counter()
    grads = [trainer.estimate(np.asarray(THETA, np.float32), i).grad for i in range(episodes // batch)]
    return (*mean_se(np.stack(grads)), time.perf_counter() - begin)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=2048)
    parser.add_argument("--batch", type=int, default=16)
    args = parser.parse_args(argv)
    problem = ScoredBandit()
    _reinforce(problem, 2 * args.batch, args.batch)  # compile outside the timings
    _es(problem, 2 * args.batch, args.batch)
    print(f"exact gradient {np.round(exact_gradient(problem), 4).tolist()}, smoothed (sigma {SIGMA}) "
          f"{np.round(smoothed_gradient(problem), 4).tolist()}; {args.episodes} episodes each")
    print("| estimator | estimate | SE | wall s | SE^2 x s |")
    print("|---|---|---|---|---|")
    for name, (grad, se, wall) in (("REINFORCE", _reinforce(problem, args.episodes, args.batch)),
                                   ("ES", _es(problem, args.episodes, args.batch))):
        print(f"| {name} | {np.round(grad, 4).tolist()} | {np.round(se, 4).tolist()} | {wall:.1f} "
              f"| {float(np.sum(se ** 2)) * wall:.4g} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
