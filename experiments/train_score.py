"""Train PA-POMCPOW's score from episode returns (docs/learned_scores.md, section 4).

    python -m experiments.train_score --config grid25 --out results/learned/grid25/

``--config`` names a config of :mod:`pajax.experiment.learn_config` or a JSON file of the same
form. The run writes into ``--out``: ``config.json`` (its settings), ``curve.jsonl`` (one
line per iteration: mean return and SE, the gradient estimate, its SE and norm, wall time,
theta), ``checkpoint.npz`` (theta and the optimizer state, atomic, every
``checkpoint_every`` iterations), ``params.json`` (the learned planner, for a sweep spec's
``"params_from"``), ``starts.jsonl`` (the code's commit at each start) and ``curve.png``
(matplotlib; skipped with a message without it). Rerunning the same command after a kill
resumes from the last checkpoint; ``--iterations N`` extends a finished run.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import statistics
import sys
import time

from pajax.experiment import learn_config
from pajax.experiment.registry import build
from pajax.learn import TrainConfig, Trainer, read_curve, train
from pajax.learn.loop import CURVE

__all__ = ["load_config", "main", "make_trainer", "plot_curve", "print_summaries", "summarize"]


def load_config(name: str) -> dict:
    """A config of :mod:`pajax.experiment.learn_config` by name, or a JSON file's."""
    if name in learn_config.CONFIGS:
        return learn_config.CONFIGS[name]
    path = pathlib.Path(name)
    if not path.is_file():
        raise ValueError(f"config: {name!r} is neither one of {sorted(learn_config.CONFIGS)} nor a file")
    config = json.loads(path.read_text())
    missing = {"task", "planner", "budget", "train"} - set(config)
    if missing:
        raise ValueError(f"config: {path} lacks {sorted(missing)}")
    return config


def make_trainer(config: dict, iterations: int | None = None) -> Trainer:
    """The :class:`pajax.learn.Trainer` of a config (``iterations`` overrides its own)."""
    entry, problem, planner = build(config["task"], config["planner"], config["budget"])
    train_settings = dict(config["train"])
    if iterations is not None:
        train_settings["iterations"] = iterations
    return Trainer(problem, planner, TrainConfig(**train_settings), entry.max_steps(problem))


def plot_curve(out_dir) -> pathlib.Path | None:
    """``curve.png`` of the run in ``out_dir``: mean return +- SE and the gradient's norm
    against its SE's per iteration; ``None`` (with a message) without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no curve.png (pip install -e '.[notebooks]')", file=sys.stderr)
        return None
    lines = read_curve(pathlib.Path(out_dir) / CURVE)
    if not lines:
        return None
    it = [line["iteration"] for line in lines]
    mean = [line["mean_return"] for line in lines]
    se = [line["se_return"] for line in lines]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    top.errorbar(it, mean, yerr=se, fmt="o-", capsize=3)
    top.set_ylabel("mean return ± SE")
    top.set_title(f"{lines[0]['estimator']}: {lines[-1]['elapsed_s'] / 60:.1f} min, "
                  f"{sum(line['episodes'] for line in lines)} episodes")
    bottom.plot(it, [line["grad_norm"] for line in lines], "o-", label="|g|")
    bottom.plot(it, [line["grad_se_norm"] for line in lines], "s--", label="|SE(g)|")
    bottom.set_xlabel("iteration")
    bottom.legend()
    fig.tight_layout()
    path = pathlib.Path(out_dir) / "curve.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def summarize(out_dir) -> dict:
    """The figures of one run that compare estimators: iterations, minutes, episodes; the
    mean return of the first and last thirds of the iterations (mean +- SE over their
    episodes); the median over iterations of |SE(g)|^2 x wall seconds (the variance the
    estimator would reach in one second: SE^2 falls as 1 / episodes) and of |g| / |SE(g)|."""
    lines = read_curve(pathlib.Path(out_dir) / CURVE)
    if not lines:
        raise ValueError(f"out: {out_dir} has no {CURVE}")
    third = max(len(lines) // 3, 1)

    def part(chunk):
        mean = sum(line["mean_return"] * line["episodes"] for line in chunk) / sum(line["episodes"] for line in chunk)
        se = math.sqrt(sum((line["se_return"] * line["episodes"]) ** 2 for line in chunk)) / sum(
            line["episodes"] for line in chunk)
        return mean, se

    first, last = part(lines[:third]), part(lines[-third:])
    return {
        "out": str(out_dir), "estimator": lines[0]["estimator"], "iterations": len(lines),
        "minutes": lines[-1]["elapsed_s"] / 60, "episodes": sum(line["episodes"] for line in lines),
        "first_third": first, "last_third": last, "change": (last[0] - first[0], math.hypot(first[1], last[1])),
        "var_x_seconds": statistics.median(line["grad_se_norm"] ** 2 * line["wall_s"] for line in lines),
        "snr": statistics.median(line["grad_norm"] / max(line["grad_se_norm"], 1e-300) for line in lines),
        "wall_s_per_iteration": statistics.median(line["wall_s"] for line in lines),
    }


def print_summaries(dirs) -> None:
    """A markdown table of :func:`summarize` for each run folder."""
    print("| run | estimator | iterations | minutes | episodes | first third | last third | change "
          "| median SE(g)^2 x s | median |g|/SE | s / iteration |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for out in dirs:
        s = summarize(out)
        print(f"| {s['out']} | {s['estimator']} | {s['iterations']} | {s['minutes']:.1f} | {s['episodes']} "
              f"| {s['first_third'][0]:.2f} ± {s['first_third'][1]:.2f} | {s['last_third'][0]:.2f} ± "
              f"{s['last_third'][1]:.2f} | {s['change'][0]:+.2f} ± {s['change'][1]:.2f} | {s['var_x_seconds']:.3g} "
              f"| {s['snr']:.2f} | {s['wall_s_per_iteration']:.0f} |")


def _progress_bar(total: int, done: int, enabled: bool):
    """``(bar, progress, callback)``: tqdm over iterations, the episode steps in its postfix."""
    if not enabled:
        return None, None, None
    from tqdm import tqdm

    bar = tqdm(total=total, initial=done, desc="iterations", unit="it")

    def progress(steps_done: int, steps_total: int) -> None:
        bar.set_postfix_str(f"steps {steps_done}/{steps_total}", refresh=True)

    def callback(line: dict) -> None:
        bar.set_postfix_str(f"return {line['mean_return']:.2f} ± {line['se_return']:.2f}", refresh=False)
        bar.update(1)

    return bar, progress, callback


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", help=f"one of {sorted(learn_config.CONFIGS)} or a JSON file")
    parser.add_argument("--out", help="the run's folder (resumed if it holds one)")
    parser.add_argument("--iterations", type=int, default=None, help="override the config's iterations")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--summarize", nargs="+", metavar="DIR", help="print the runs' figures (no training)")
    args = parser.parse_args(argv)
    if args.summarize:
        print_summaries(args.summarize)
        return 0
    if not args.config or not args.out:
        parser.error("--config and --out are required to train")
    config = load_config(args.config)
    trainer = make_trainer(config, args.iterations)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from pajax.sweep.provenance import code_state

    with open(out / "starts.jsonl", "a") as f:
        start = {"time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                 "argv": list(sys.argv[1:] if argv is None else argv), "code": code_state()}
        f.write(json.dumps(start) + "\n")
    done = len(read_curve(out / CURVE))
    bar, progress, callback = _progress_bar(trainer.config.iterations, done, not args.no_progress)
    meta = {"task": config["task"], "planner": config["planner"], "budget": config["budget"]}
    try:
        state = train(trainer, out, meta, progress=progress, callback=callback)
    finally:
        if bar is not None:
            bar.close()
    plot_curve(out)
    last = read_curve(out / CURVE)[-1]
    print(f"{state.iteration} iterations, {state.elapsed_s / 60:.1f} min; last mean return "
          f"{last['mean_return']:.3f} ± {last['se_return']:.3f}; theta {[round(x, 4) for x in last['params_after']]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
