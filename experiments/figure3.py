"""Figure 3 of the paper: PA-POMCPOW's root actions over the GP posterior mean.

    python -m experiments.figure3 [--grid 25] [--budget 500] [--seed 0] [--steps 0 3 6]
                                  [--max-steps N] [--out results/figure3/figure3.png]

Runs one sensor-placement episode with PA-POMCPOW, planning step by step with
``plan(..., keep_tree=True)`` at the panel steps. Panels (a), (b), ...: the posterior
mean of the field at each panel step with the root's children overlaid (squares = place,
circles = observe, marker area ~ visit count N, the chosen action in red). Last panel:
the true field with every action the episode took, numbered by step. Writes the PNG and
a JSON sidecar (same name, ``.json``) with the command, the config and the root actions
of every panel.

The episode's keys follow :func:`pajax.episodes.run_episodes` (reset with
``fold_in(key, 0)``, step ``t`` plans with ``fold_in(fold_in(key, 1), t)`` and steps the
environment with ``fold_in(fold_in(key, 2), t)``), so its actions equal those of
``run_episodes(problem, config, [seed], max_steps)``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from pajax.beliefs import gp as gpb
from pajax.checks import check, check_int, check_positive_int
from pajax.experiment.registry import to_json
from pajax.experiment.sensor_config import make_planner, make_problem
from pajax.search import plan

__all__ = [
    "Config",
    "EpisodeTrace",
    "Panel",
    "draw_figure",
    "main",
    "plot_actions",
    "plot_field",
    "run_episode",
]


@dataclasses.dataclass(frozen=True)
class Config:
    """Settings of the figure (CLI flags override them).

    Attributes:
      grid: grid side (H = W).
      budget: PA-POMCPOW tree queries per step.
      seed: episode seed.
      steps: the planning steps shown as panels (each < the episode's length).
      max_steps: step limit of the episode (None: until the task ends it).
      out: path of the PNG; the JSON sidecar goes next to it.
    """

    grid: int = 25
    budget: int = 500
    seed: int = 0
    steps: tuple[int, ...] = (0, 3, 6)
    max_steps: int | None = None
    out: str = "results/figure3/figure3.png"

    def __post_init__(self):
        object.__setattr__(self, "steps", tuple(check_positive_int(s, "steps", minimum=0) for s in self.steps))
        check_positive_int(self.grid, "grid")
        check_positive_int(self.budget, "budget")
        check(self.steps and len(set(self.steps)) == len(self.steps), "steps",
              f"must be distinct non-negative steps, got {self.steps}")
        if self.max_steps is not None:
            check_int(self.max_steps, "max_steps", max(self.steps) + 1)  # past the last panel step


@dataclasses.dataclass(frozen=True)
class Panel:
    """One planning step shown in the figure.

    Attributes:
      step: the step t (0 = the first decision).
      mean: [H, W] posterior mean before the decision.
      observed: [k] cells observed so far (initial ones included).
      placed: [m] cells holding a sensor.
      root_actions, root_n, root_q: the root's children: action, N, Q.
      action: the action the search chose.
    """

    step: int
    mean: np.ndarray
    observed: np.ndarray
    placed: np.ndarray
    root_actions: np.ndarray
    root_n: np.ndarray
    root_q: np.ndarray
    action: int


@dataclasses.dataclass(frozen=True)
class EpisodeTrace:
    """One episode: the true field ([H, W]), per step the actions and rewards, panels."""

    field: np.ndarray
    actions: list[int]
    rewards: list[float]
    panels: list[Panel]


def _cells_and_kind(problem, actions) -> tuple[np.ndarray, np.ndarray]:
    """``(cell [K], place [K] bool)`` of action indices (a < N places at cell a)."""
    actions = np.asarray(actions, np.int64)
    return actions % problem.num_cells, actions < problem.num_cells


def _panel(problem, step: int, belief, stats, placed: list[int]) -> Panel:
    gp = belief.gp
    root = stats.tree.root_values()
    return Panel(
        step=step,
        mean=np.asarray(gp.mean).reshape(problem.height, problem.width),
        observed=np.asarray(gp.cells)[np.asarray(gp.mask)],
        placed=np.asarray(placed, np.int64),
        root_actions=root["action"],
        root_n=root["n"],
        root_q=root["q"],
        action=int(stats.action),
    )


def _batch(tree):
    """A pytree of one episode as a batch of one (leaves ``[1, ...]``)."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], tree)


_ENV_CALLS: dict = {}


def _env_calls(problem):
    """Jitted ``reset``, ``env_step``, ``update_belief`` of one episode (cached).

    The field sampler's factor is built on the host first: for small grids it is a dense
    eigen-factor whose construction cannot run under a trace (reported), and it is cached.
    """
    if problem not in _ENV_CALLS:
        gpb.field_embedding(problem.prior)
        _ENV_CALLS[problem] = (
            jax.jit(problem.reset), jax.jit(problem.env_step), jax.jit(problem.update_belief)
        )
    return _ENV_CALLS[problem]


def run_episode(problem, config, seed: int, panel_steps, max_steps: int | None = None):
    """Runs one episode step by step, keeping the search tree at ``panel_steps``.

    Args:
      problem: a sensor-placement problem.
      config: the planner config (PA-POMCPOW for the figure).
      seed: the episode seed.
      panel_steps: the steps whose root actions and belief to keep.
      max_steps: step limit (None: until the task ends the episode).

    Returns:
      An :class:`EpisodeTrace`.

    Raises:
      ValueError: a panel step the episode does not reach (``steps``).
    """
    key = jax.random.key(int(seed))
    reset, env_step, update_belief = _env_calls(problem)
    env, belief = reset(jax.random.fold_in(key, 0))
    limit = problem.max_observations if max_steps is None else int(max_steps)
    wanted = {int(s) for s in panel_steps}
    actions, rewards, panels, placed = [], [], [], []
    for t in range(limit):
        if np.all(np.asarray(belief.blocked)):
            break  # every cell is blocked: no valid action left
        plan_key = jax.random.fold_in(jax.random.fold_in(key, 1), t)
        chosen, stats = plan(problem, config, plan_key[None], _batch(belief),
                             keep_tree=t in wanted)
        action = int(chosen[0])
        if t in wanted:
            panels.append(_panel(problem, t, belief, stats[0], placed))
        out = env_step(jax.random.fold_in(jax.random.fold_in(key, 2), t), env, action)
        belief = update_belief(belief, action, out.obs)
        env = out.env_state
        actions.append(action)
        rewards.append(float(out.reward))
        if action < problem.num_cells:
            placed.append(action)
        if bool(out.done):
            break
    missing = sorted(wanted - {p.step for p in panels})
    if missing:
        raise ValueError(f"steps: the episode ended after {len(actions)} steps, before {missing}")
    field = np.asarray(env.field).reshape(problem.height, problem.width)
    return EpisodeTrace(field=field, actions=actions, rewards=rewards, panels=panels)


# ------------------------------------------------------------------------- plotting
_PLACE_STYLE = {"marker": "s", "label": "place (root action)"}
_OBSERVE_STYLE = {"marker": "o", "label": "observe (root action)"}


def plot_field(ax, values: np.ndarray, *, vmin: float, vmax: float, cmap: str = "viridis"):
    """Draws an [H, W] field (row i down, column j right); returns the image."""
    return ax.imshow(values, origin="upper", cmap=cmap, vmin=vmin, vmax=vmax,
                     interpolation="nearest")


def plot_actions(ax, problem, actions, counts=None, chosen: int | None = None,
                 numbered: bool = False) -> None:
    """Overlays actions on a field plot: squares = place, circles = observe.

    Args:
      ax: a matplotlib axes showing an [H, W] field.
      problem: the sensor task (for H, W, N).
      actions: [K] action indices.
      counts: [K] visit counts; marker area grows with sqrt(N) (default: equal sizes).
      chosen: the action drawn in red.
      numbered: write each action's position in ``actions`` (the step) next to it.
    """
    actions = np.asarray(actions, np.int64)
    cells, place = _cells_and_kind(problem, actions)
    rows, cols = np.divmod(cells, problem.width)
    counts = np.ones(len(actions)) if counts is None else np.asarray(counts, np.float64)
    scale = 220.0 * (problem.width / 25.0) ** -1
    sizes = 15.0 + scale * np.sqrt(counts / max(counts.max(initial=1.0), 1.0))
    red = actions == chosen if chosen is not None else np.zeros(len(actions), bool)
    for style, kind in ((_PLACE_STYLE, place), (_OBSERVE_STYLE, ~place)):
        for highlight in (False, True):
            pick = kind & (red == highlight)
            if not pick.any():
                continue
            ax.scatter(cols[pick], rows[pick], s=sizes[pick], marker=style["marker"],
                       facecolors="none", edgecolors="red" if highlight else "white",
                       linewidths=2.0 if highlight else 1.0)
    if numbered:
        for t, (r, c) in enumerate(zip(rows, cols)):
            ax.annotate(str(t), (c, r), xytext=(3, 3), textcoords="offset points",
                        color="white", fontsize=6)


def _legend_handles():
    from matplotlib.lines import Line2D

    common = {"linestyle": "none", "markerfacecolor": "none", "markersize": 9}
    return [
        Line2D([], [], marker="s", markeredgecolor="black", label="place", **common),
        Line2D([], [], marker="o", markeredgecolor="black", label="observe", **common),
        Line2D([], [], marker="s", markeredgecolor="red", markeredgewidth=2,
               label="chosen action", **common),
        Line2D([], [], marker="+", color="white", markeredgecolor="black", markersize=8,
               linestyle="none", label="observed cell"),
        Line2D([], [], marker="x", color="black", markersize=8, linestyle="none",
               label="placed sensor"),
    ]


def _mark_data(ax, problem, observed, placed) -> None:
    rows, cols = np.divmod(np.asarray(observed, np.int64), problem.width)
    ax.scatter(cols, rows, marker="+", s=30, c="white", linewidths=1.0)
    rows, cols = np.divmod(np.asarray(placed, np.int64), problem.width)
    ax.scatter(cols, rows, marker="x", s=40, c="black", linewidths=1.5)


def draw_figure(problem, trace: EpisodeTrace, path: str, title: str = ""):
    """Saves the figure: one posterior-mean panel per kept step and the true field."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(trace.panels) + 1
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n + 0.8, 4.3), squeeze=False,
                             constrained_layout=True)
    axes = axes[0]
    mean_bound = max(max(float(np.max(np.abs(p.mean))) for p in trace.panels), 0.5)
    field_bound = float(np.max(np.abs(trace.field))) or 1.0
    letters = "abcdefghijklmnopqrstuvwxyz"
    mean_image = None
    for i, (ax, panel) in enumerate(zip(axes, trace.panels)):
        mean_image = plot_field(ax, panel.mean, vmin=-mean_bound, vmax=mean_bound)
        _mark_data(ax, problem, panel.observed, panel.placed)
        plot_actions(ax, problem, panel.root_actions, panel.root_n, chosen=panel.action)
        ax.set_title(f"({letters[i]}) step {panel.step}: posterior mean\n"
                     f"{len(panel.root_actions)} root actions", fontsize=10)
    ax = axes[-1]
    field_image = plot_field(ax, trace.field, vmin=-field_bound, vmax=field_bound)
    plot_actions(ax, problem, trace.actions, numbered=True)
    ax.set_title(f"({letters[n - 1]}) true field, the episode's\n"
                 f"{len(trace.actions)} actions (return {sum(trace.rewards):.2f})", fontsize=10)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.colorbar(mean_image, ax=list(axes[:-1]), shrink=0.8, label="posterior mean")
    fig.colorbar(field_image, ax=axes[-1], shrink=0.8, label="true field")
    fig.legend(handles=_legend_handles(), loc="lower center", ncol=5, fontsize=9,
               frameon=False, bbox_to_anchor=(0.5, -0.08))
    if title:
        fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=130, bbox_inches="tight", facecolor="white")
    plt.close(fig)


# ----------------------------------------------------------------------------- main
def _sidecar(cfg: Config, problem, planner, trace: EpisodeTrace, argv) -> dict[str, Any]:
    def ints(x):
        return [int(v) for v in x]

    return {
        "command": " ".join(["python -m experiments.figure3", *argv]),
        "config": dataclasses.asdict(cfg),
        "task": to_json(problem),
        "planner": to_json(planner),
        "num_cells": problem.num_cells,
        "episode": {
            "actions": ints(trace.actions),
            "rewards": [float(r) for r in trace.rewards],
            "total_reward": float(sum(trace.rewards)),
        },
        "panels": [
            {
                "step": p.step,
                "action": p.action,
                "root_actions": ints(p.root_actions),
                "root_n": ints(p.root_n),
                "root_q": [float(q) for q in p.root_q],
                "observed_cells": ints(p.observed),
                "placed_cells": ints(p.placed),
            }
            for p in trace.panels
        ],
    }


def main(cfg: Config, argv=()) -> dict[str, Any]:
    """Runs the episode, saves the PNG and its JSON sidecar; returns the sidecar."""
    problem = make_problem(cfg.grid)
    planner = make_planner("pa_pomcpow", cfg.budget)
    trace = run_episode(problem, planner, cfg.seed, cfg.steps, cfg.max_steps)
    os.makedirs(os.path.dirname(os.path.abspath(cfg.out)), exist_ok=True)
    title = (f"PA-POMCPOW, {cfg.grid}x{cfg.grid} sensor placement, {cfg.budget} "
             f"simulations per step, seed {cfg.seed}")
    draw_figure(problem, trace, cfg.out, title)
    record = _sidecar(cfg, problem, planner, trace, list(argv))
    record["png"] = cfg.out
    record["json"] = os.path.splitext(cfg.out)[0] + ".json"
    with open(record["json"], "w") as f:
        json.dump(record, f, indent=1)
    return record


def _parse(argv) -> Config:
    defaults = Config()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", type=int, default=defaults.grid)
    parser.add_argument("--budget", type=int, default=defaults.budget)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--steps", type=int, nargs="+", default=list(defaults.steps))
    parser.add_argument("--max-steps", type=int, default=defaults.max_steps)
    parser.add_argument("--out", default=defaults.out)
    args = parser.parse_args(argv)
    return Config(grid=args.grid, budget=args.budget, seed=args.seed, steps=tuple(args.steps),
                  max_steps=args.max_steps, out=args.out)


if __name__ == "__main__":
    _record = main(_parse(sys.argv[1:]), sys.argv[1:])
    print(json.dumps({"png": _record["png"], "json": _record["json"],
                      "steps": len(_record["episode"]["actions"]),
                      "total_reward": _record["episode"]["total_reward"]}))
