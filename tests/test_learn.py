"""Learning the score from episode returns (pajax.learn): the estimators against the exact
gradient of an enumerable problem, no recompiles when theta changes, and a killed run
resuming where it stopped.

The exact reference: on :class:`pajax.problems.ScoredBandit` with PA-POMCPOW at depth 1
and k tree queries, an episode's return is the best reward in the Plackett–Luce draw
E(root) (checked per episode here), so ``J(theta) = sum_E p(E | theta) max_{a in E} r(a)``
over the ordered k-subsets, computed in float64 by enumeration; its gradient by central
finite differences.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import pathlib
import re

import numpy as np
import pytest

from pajax.episodes import run_episodes
from pajax.learn import ScoreSpace, TrainConfig, Trainer, evolution_strategies, read_curve, reinforce, train
from pajax.problems import ScoredBandit
from pajax.search import GumbelSelection, LinearScore, PaperScore, PAPOMCPOWConfig, SubsetSelection

BANDIT = ScoredBandit()
K, TAU = 2, 0.5
THETA = np.asarray([-0.5, 0.0])  # dJ/dtheta = (0.19, 0.53): both coordinates testable


def _config(theta=THETA, grad=True, **kwargs):
    score = LinearScore(("f0", "f1"), weights=(tuple(float(x) for x in theta), (0.0, 0.0)))
    return PAPOMCPOWConfig(tree_queries=K, max_depth=1, lambdas=(1.0,), normalize=False,
                           selection=GumbelSelection(k=K, temperature=TAU, grad=grad), score=score, **kwargs)


# ---------------------------------------------------------------------- the exact objective
def _exact_returns(thetas) -> np.ndarray:
    """float64 ``sum_E p(E | theta) max r(E)`` over the ordered K-subsets E: [N, F] -> [N]."""
    weights = np.exp(np.asarray(thetas, np.float64) @ np.asarray(BANDIT.features) / TAU)  # [N, A]
    rewards = np.asarray(BANDIT.rewards)
    total = np.zeros(len(weights))
    for picks in itertools.permutations(range(len(rewards)), K):
        left, prob = np.ones(len(rewards), bool), np.ones(len(weights))
        for a in picks:
            prob = prob * weights[:, a] / weights[:, left].sum(axis=1)
            left[a] = False
        total += prob * rewards[list(picks)].max()
    return total


def _exact_return(theta) -> float:
    return float(_exact_returns(np.asarray(theta, np.float64)[None, :])[0])


def _fd_gradient(theta, eps=1e-5) -> np.ndarray:
    grad = np.zeros(len(theta))
    for i in range(len(theta)):
        step = np.eye(len(theta))[i] * eps
        grad[i] = (_exact_return(theta + step) - _exact_return(theta - step)) / (2 * eps)
    return grad


def _smoothed_gradient(theta, sigma, samples=20_000) -> np.ndarray:
    """grad of E_eps J(theta + sigma eps), by antithetic Monte Carlo over the exact J."""
    eps = np.random.default_rng(7).standard_normal((samples, len(theta)))
    diff = _exact_returns(theta + sigma * eps) - _exact_returns(theta - sigma * eps)
    return (diff[:, None] * eps).mean(axis=0) / (2 * sigma)


def _episodes(config, theta, seeds, problem=BANDIT, reward_to_go=True):
    """The searched episodes and REINFORCE's inputs (returns [B, T], grads [B, T, F])."""
    trainer = Trainer(problem, config, TrainConfig(reward_to_go=reward_to_go), max_steps=problem.steps)
    records = run_episodes(problem, config, seeds, problem.steps, params=trainer.space.params(theta))
    return (records, *trainer.episode_terms(records))


def test_bandit_episode_return_is_the_best_reward_of_the_draw():
    """The premise of the enumeration: E(root) is the only draw, and the return is its
    best reward."""
    records, returns, _ = _episodes(_config(), THETA, np.arange(20_000, 20_200))
    rewards = np.asarray(BANDIT.rewards)
    for record, ret in zip(records, returns[:, 0]):
        sel = record.stats[0].planner.selection
        assert sel["nodes"].tolist() == [0] and np.all(sel["actions"][0] >= 0)
        assert ret == pytest.approx(rewards[sel["actions"][0]].max()) == record.total_reward
    assert len({tuple(r.stats[0].planner.selection["actions"][0]) for r in records}) > 5  # the draws vary
    logits = THETA @ np.asarray(BANDIT.features) / TAU  # the problem's own enumeration agrees with ours
    assert BANDIT.expected_return(logits, K) == pytest.approx(_exact_return(THETA), rel=1e-12)


def _group_estimates(returns, grads, size, estimator):
    groups = len(returns) // size
    est = np.stack([estimator(returns[g * size:(g + 1) * size], grads[g * size:(g + 1) * size])
                    for g in range(groups)])
    return est.mean(axis=0), est.std(axis=0, ddof=1) / np.sqrt(groups)


def _loo(returns, grads):
    return reinforce(returns, grads).grad


def _mean_baseline(returns, grads):
    """The batch-mean baseline without the B / (B - 1) correction (biased)."""
    return ((returns - returns.mean(axis=0))[:, :, None] * grads).sum(axis=1).mean(axis=0)


def test_reinforce_matches_the_exact_gradient():
    """REINFORCE over the searches' recorded grad log p, in independent batches of 8,
    agrees with finite differences of the exact expected return within 4 SE; a flipped
    sign and the uncorrected batch-mean baseline (batches of 2: half the gradient) do not."""
    _, returns, grads = _episodes(_config(), THETA, np.arange(20_000, 21_600))
    exact = _fd_gradient(THETA)
    totals = returns[:, 0]
    np.testing.assert_allclose(totals.mean(), _exact_return(THETA), atol=4 * totals.std() / np.sqrt(len(totals)))
    mean, se = _group_estimates(returns, grads, 8, _loo)
    assert np.all(np.abs(mean - exact) < 4 * se), (mean, se, exact)
    assert np.all(np.abs(exact) > 5 * se)  # the check has power
    assert np.any(np.abs(-mean - exact) > 4 * se)  # a wrong sign fails it
    biased, biased_se = _group_estimates(returns, grads, 2, _mean_baseline)
    assert np.any(np.abs(biased - exact) > 4 * biased_se), (biased, biased_se, exact)
    unbiased, unbiased_se = _group_estimates(returns, grads, 2, _loo)
    assert np.all(np.abs(unbiased - exact) < 4 * unbiased_se)  # leave-one-out holds at B = 2


@pytest.mark.slow  # 3,200 searched episodes
def test_reward_to_go_matches_the_exact_gradient_over_two_steps():
    """Two independent picks per episode: J = 2 J_1. Both forms (each step's draws against
    the return from that step on, or every draw against the whole return) agree with the
    exact gradient; pairing each step's draws with the next step's return does not."""
    problem = ScoredBandit(steps=2)
    exact = 2 * _fd_gradient(THETA)
    seeds = np.arange(20_000, 21_600)
    _, returns, grads = _episodes(_config(), THETA, seeds, problem)
    assert returns.shape == (len(seeds), 2) and grads.shape == (len(seeds), 2, 2)
    _, whole, all_grads = _episodes(_config(), THETA, seeds, problem, reward_to_go=False)
    np.testing.assert_allclose(whole[:, 0], returns[:, 0])
    np.testing.assert_allclose(all_grads[:, 0], grads.sum(axis=1), rtol=1e-12)
    to_go, to_go_se = _group_estimates(returns, grads, 8, _loo)
    plain, plain_se = _group_estimates(whole, all_grads, 8, _loo)
    for mean, se in ((to_go, to_go_se), (plain, plain_se)):
        assert np.all(np.abs(mean - exact) < 4 * se), (mean, se, exact)
    shifted = np.concatenate([returns[:, 1:], np.zeros((len(seeds), 1))], axis=1)  # off by one step
    wrong, wrong_se = _group_estimates(shifted, grads, 8, _loo)
    assert np.any(np.abs(wrong - exact) > 4 * wrong_se)
    print("SE reward-to-go", to_go_se, "whole return", plain_se)


def test_es_matches_the_smoothed_gradient():
    """Antithetic ES (the search's returns at theta +- sigma eps, the same seed on both
    sides) agrees with the gradient of the smoothed exact objective within 4 SE; its
    negation does not."""
    sigma = 0.2
    trainer = Trainer(BANDIT, _config(grad=False), TrainConfig(estimator="es", pairs=150, pair_batch=1, sigma=sigma),
                      max_steps=1)
    est = trainer.estimate(THETA.astype(np.float32), 0)
    assert est.episodes == 300
    exact = _smoothed_gradient(THETA, sigma)
    assert np.all(np.abs(est.grad - exact) < 4 * est.se), (est.grad, est.se, exact)
    assert np.any(np.abs(-est.grad - exact) > 4 * est.se)


# ---------------------------------------------------------------------- the estimators' arithmetic
def test_reinforce_leave_one_out_arithmetic_and_shift_invariance():
    returns = np.asarray([1.0, 3.0, 2.0])
    grads = np.asarray([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    est = reinforce(returns, grads)
    baseline = np.asarray([2.5, 1.5, 2.0])
    np.testing.assert_allclose(est.grad, ((returns - baseline)[:, None] * grads).mean(axis=0))
    np.testing.assert_allclose(reinforce(returns + 100.0, grads).grad, est.grad)  # a constant shift cancels
    assert est.mean_return == 2.0 and est.episodes == 3
    to_go = np.asarray([[3.0, 1.0], [1.0, 0.0], [2.0, 2.0]])  # [B, T] returns from each step on
    step_grads = np.arange(12.0).reshape(3, 2, 2)
    base = (to_go.sum(axis=0) - to_go) / 2
    manual = sum((to_go[:, t] - base[:, t])[:, None] * step_grads[:, t] for t in range(2)).mean(axis=0)
    np.testing.assert_allclose(reinforce(to_go, step_grads).grad, manual)
    assert reinforce(to_go, step_grads).mean_return == 2.0
    es = evolution_strategies([[2.0], [1.0]], [[1.0], [1.0]], [[1.0, -1.0], [0.5, 0.5]], 0.5)
    np.testing.assert_allclose(es.grad, [0.5, -0.5])
    assert es.episodes == 4


@pytest.mark.parametrize("build, message", [
    (lambda: reinforce([1.0], [[0.0]]), "returns must be [B] or [B, T] with B >= 2"),
    (lambda: reinforce([1.0, 2.0], [[0.0]]), "score_grads must be [2, 1, D]"),
    (lambda: evolution_strategies([[1.0]], [[1.0]], [[0.0]], 0.1), "returns_plus and returns_minus must be [P, m]"),
    (lambda: evolution_strategies([[1.0], [2.0]], [[1.0], [2.0]], [[0.0], [0.0]], 0.0), "sigma must be"),
    (lambda: TrainConfig(seed_start=50), "train.seed_start must be an integer >= 20000"),
    (lambda: TrainConfig(estimator="adam"), "train.estimator must be one of"),
    (lambda: TrainConfig(batch=1), "train.batch must be an integer >= 2"),
    (lambda: ScoreSpace(dataclasses.replace(_config(), score=PaperScore())), "planner.score must be a linear score"),
    (lambda: ScoreSpace(dataclasses.replace(_config(), lambdas=(1.0, 2.0), selection=SubsetSelection())),
     "planner.method must be 'gumbel'"),
    (lambda: Trainer(BANDIT, _config(grad=False), TrainConfig(), 1), "planner.record_grad must be true"),
    (lambda: Trainer(BANDIT, dataclasses.replace(_config(), score=LinearScore(("f0", "f9"), ((1.0, 0.0), (0.0, 0.0)))),
                     TrainConfig(), 1),
     "score.features ['f9'] not among"),
])
def test_bad_training_input_is_named(build, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        build()


# ---------------------------------------------------------------------- no recompiles
_TRACES = []


@dataclasses.dataclass(frozen=True)
class _CountedBandit(ScoredBandit):
    """Counts the traces of its scoring (a Python side effect runs only while tracing)."""

    def score_features(self, ctx, node_belief):
        _TRACES.append(1)
        return super().score_features(ctx, node_belief)


@pytest.mark.parametrize("estimator", ["reinforce", "es"])
def test_theta_changes_never_recompile(estimator):
    problem = _CountedBandit()
    config = TrainConfig(estimator=estimator, iterations=3, batch=4, pairs=2, pair_batch=2, learning_rate=0.5,
                         sigma=1.0)
    trainer = Trainer(problem, _config(grad=estimator == "reinforce"), config, max_steps=1)
    state = trainer.init_state()
    state, _ = trainer.step(state)
    traced = len(_TRACES)
    assert traced >= 1
    for _ in range(2):
        before = np.asarray(state.theta)
        state, _ = trainer.step(state)
        assert not np.array_equal(before, state.theta)  # theta did change
    assert len(_TRACES) == traced
    # The counter can fail: weights compiled into the config do retrace.
    run_episodes(problem, _config(theta=[0.7, 0.1], grad=estimator == "reinforce"), np.arange(20_000, 20_004), 1)
    assert len(_TRACES) > traced


# ---------------------------------------------------------------------- files, kill and resume
class _Killed(Exception):
    pass


def _kill_at(iteration):
    def callback(line):
        if line["iteration"] == iteration:
            raise _Killed

    return callback


def _deterministic(lines):
    keep = ("iteration", "mean_return", "se_return", "grad", "grad_se", "params", "params_after", "seeds")
    return [{k: line[k] for k in keep} for line in lines]


@pytest.mark.parametrize("estimator", ["reinforce", "es"])
def test_a_killed_run_resumes_where_it_stopped(tmp_path, estimator):
    config = TrainConfig(estimator=estimator, iterations=5, batch=4, pairs=2, pair_batch=1, checkpoint_every=2,
                         learning_rate=0.3, sigma=1.0)

    def trainer():
        return Trainer(BANDIT, _config(grad=estimator == "reinforce"), config, max_steps=1)

    whole = train(trainer(), tmp_path / "whole", {"name": "bandit"})
    with pytest.raises(_Killed):  # killed after iteration 3's line, before its checkpoint (due at 4)
        train(trainer(), tmp_path / "killed", {"name": "bandit"}, callback=_kill_at(3))
    curve = tmp_path / "killed" / "curve.jsonl"
    assert len(read_curve(curve)) == 3
    with open(curve, "a") as f:
        f.write('{"iteration": 4, "mean_ret')  # a torn line from a kill mid-write
    resumed = train(trainer(), tmp_path / "killed", {"name": "bandit"})
    assert any(any(line["grad"]) for line in read_curve(curve)[3:])  # the resumed steps move theta
    assert resumed.iteration == whole.iteration == 5
    np.testing.assert_array_equal(np.asarray(resumed.theta), np.asarray(whole.theta))
    assert _deterministic(read_curve(curve)) == _deterministic(read_curve(tmp_path / "whole" / "curve.jsonl"))
    params = json.loads((tmp_path / "killed" / "params.json").read_text())
    assert params["iteration"] == 5
    assert params["planner"]["score"]["weights"][0] == [float(x) for x in np.asarray(whole.theta)]
    # Another setting in the same folder is refused; more iterations extend the run.
    other = Trainer(BANDIT, _config(grad=estimator == "reinforce"), dataclasses.replace(config, learning_rate=0.1), 1)
    with pytest.raises(ValueError, match="out .* holds a run of other settings"):
        train(other, tmp_path / "killed", {"name": "bandit"})
    longer = Trainer(BANDIT, _config(grad=estimator == "reinforce"), dataclasses.replace(config, iterations=6), 1)
    assert train(longer, tmp_path / "killed", {"name": "bandit"}).iteration == 6
    assert [line["iteration"] for line in read_curve(curve)] == [1, 2, 3, 4, 5, 6]


# ---------------------------------------------------------------------- the CLI and the sweep runner
ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_every_training_config_builds_its_trainer():
    """Each config of pajax/experiment/learn_config.py builds (its task, planner, features and
    train settings are checked at construction), without running an episode."""
    from experiments.train_score import make_trainer
    from pajax.experiment.learn_config import CONFIGS

    for name, config in CONFIGS.items():
        trainer = make_trainer(config)
        assert trainer.space.initial().shape == (len(config["planner"]["score"]["features"]),), name


@pytest.mark.slow  # an 8x8 sensor task compiles
def test_cli_trains_extends_and_plots(tmp_path, capsys):
    from experiments.train_score import main

    out = tmp_path / "run"
    assert main(["--config", "smoke", "--out", str(out), "--no-progress", "--iterations", "2"]) == 0
    first = read_curve(out / "curve.jsonl")
    assert [line["iteration"] for line in first] == [1, 2]
    assert first[0]["seeds"] == [90_000, 90_001] and first[1]["params"] == first[0]["params_after"]
    for name in ("checkpoint.npz", "params.json", "config.json", "starts.jsonl", "curve.png"):
        assert (out / name).exists(), name
    assert main(["--config", "smoke", "--out", str(out), "--no-progress", "--iterations", "3"]) == 0
    again = read_curve(out / "curve.jsonl")
    assert [line["iteration"] for line in again] == [1, 2, 3] and again[:2] == first
    assert len((out / "starts.jsonl").read_text().splitlines()) == 2
    assert main(["--summarize", str(out)]) == 0
    assert f"| {out} | reinforce | 3 |" in capsys.readouterr().out


def test_params_from_puts_the_learned_score_in_a_sweep_point(tmp_path):
    from pajax.experiment.learn_config import CONFIGS
    from pajax.experiment.registry import build
    from pajax.experiment.runner import validate

    config = CONFIGS["smoke"]
    task = config["task"]
    _, _, planner = build(task, config["planner"], config["budget"])
    theta = np.asarray([0.5, -1.0, 0.25, 0.0, 2.0, 0.125], np.float32)
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"planner": ScoreSpace(planner).planner_json(theta)}))
    resolved = validate(task, {"name": "pa_pomcpow", "params_from": str(path)}, 6)["planner"]
    assert resolved["score"]["type"] == "LinearScore" and resolved["score"]["weights"][0] == theta.tolist()
    assert resolved["selection"]["type"] == "GumbelSelection" and resolved["selection"]["k"] == 4
    assert resolved["selection"]["grad"] is False and resolved["lambdas"] == [1.0]
    cold = validate(task, {"name": "pa_pomcpow", "params_from": str(path), "temperature": 0.01}, 6)["planner"]
    assert cold["selection"]["temperature"] == 0.01  # the spec's own settings win
    cases = [({"params_from": str(path), "score": "paper"}, "planner.params_from: gives the score"),
             ({"params_from": str(tmp_path / "none.json")}, "planner.params_from: cannot read"),
             ({"params_from": 3}, "planner.params_from: expected the path")]
    for extra, message in cases:
        with pytest.raises(ValueError, match=re.escape(message)):
            validate(task, {"name": "pa_pomcpow", **extra}, 6)
    with pytest.raises(ValueError, match=re.escape("planner.params_from: only for pa_pomcpow")):
        validate(task, {"name": "pomcpow", "params_from": str(path)}, 6)


@pytest.mark.slow  # three CLI processes
def test_cli_resumes_after_sigkill(tmp_path):
    """A real kill (SIGKILL) mid-run, then the same command: the same curve and params as
    an uninterrupted run."""
    import signal
    import subprocess
    import sys
    import time

    def command(out):
        return [sys.executable, "-m", "experiments.train_score", "--config", "smoke", "--out", str(out),
                "--no-progress", "--iterations", "8"]

    killed = tmp_path / "killed"
    proc = subprocess.Popen(command(killed), cwd=ROOT)
    deadline = time.time() + 600
    while len(read_curve(killed / "curve.jsonl")) < 3 and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    assert len(read_curve(killed / "curve.jsonl")) < 8
    subprocess.run(command(killed), cwd=ROOT, check=True)
    subprocess.run(command(tmp_path / "whole"), cwd=ROOT, check=True)
    assert _deterministic(read_curve(killed / "curve.jsonl")) == _deterministic(
        read_curve(tmp_path / "whole" / "curve.jsonl"))
    assert (json.loads((killed / "params.json").read_text())
            == json.loads((tmp_path / "whole" / "params.json").read_text()))
