"""Figure 2 of the paper: the burn map and the fuel map of one wildfire state, with the wind.

    python -m experiments.figure2 [--grid 40] [--seed 0] [--steps 4] [--policy expert]
                                  [--wind ROW COL] [--out results/figure2/figure2.png]

Resets one episode of the wildfire task (``pajax.experiment.wildfire_config.make_problem``),
optionally replaces the initial wind, and advances it ``steps`` steps with the Expert (or
uniformly random valid actions), then draws the state: left the burn map (dark = burning,
light = not burning, mid grey = burnt out), right the fuel map (lighter = more fuel), the
keep-out zones outlined with their counters, and the wind as an arrow (the direction the
fire is pushed: the wind's row component points down the image, its column component
right). Writes the PNG and a JSON sidecar (same name, ``.json``) with the command, the
config, the task and the episode's actions and rewards.

The episode's keys follow :func:`pajax.episodes.run_episodes` (reset with
``fold_in(key, 0)``, step ``t`` with ``fold_in(fold_in(key, 2), t)``).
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

from pajax.checks import check, check_number, check_one_of, check_positive_int
from pajax.experiment.wildfire_config import make_problem
from pajax.tasks.wildfire import decode_cells, episode_loss, expert_action

__all__ = ["Config", "Snapshot", "draw_figure", "draw_panels", "draw_wind", "draw_zones", "main", "run_episode"]

POLICIES = ("expert", "random")


@dataclasses.dataclass(frozen=True)
class Config:
    """Settings of the figure (CLI flags override them).

    Attributes:
      grid: grid side (H = W).
      seed: episode seed.
      steps: steps to advance before drawing (0: the initial state).
      policy: "expert" or "random" actions while advancing.
      wind: initial (row, column) wind, or None for the episode's own draw.
      out: path of the PNG; the JSON sidecar goes next to it.
    """

    grid: int = 40
    seed: int = 0
    steps: int = 4
    policy: str = "expert"
    wind: tuple[float, float] | None = None
    out: str = "results/figure2/figure2.png"

    def __post_init__(self):
        check_positive_int(self.grid, "grid")
        check_positive_int(self.steps, "steps", minimum=0)
        check_one_of(self.policy, "policy", POLICIES)
        if self.wind is not None:
            object.__setattr__(self, "wind", tuple(check_number(w, "wind") for w in self.wind))
            check(len(self.wind) == 2, "wind", f"must have two components, got {self.wind!r}")


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """The drawn state and how the episode got there.

    Attributes:
      fuel: [H, W] fuel.
      burning: [H, W] bool.
      wind: [2] (row, column) wind.
      counters: [4] keep-out counters.
      actions, rewards: the episode's steps so far.
    """

    fuel: np.ndarray
    burning: np.ndarray
    wind: np.ndarray
    counters: np.ndarray
    actions: list[int]
    rewards: list[float]


def run_episode(problem, cfg: Config) -> Snapshot:
    """Resets, sets the wind if asked, advances ``cfg.steps`` steps; returns the state."""
    key = jax.random.key(int(cfg.seed))
    env, belief = jax.jit(problem.reset)(jax.random.fold_in(key, 0))
    if cfg.wind is not None:
        env = env.replace(wind=jnp.asarray(cfg.wind, jnp.float32))
    env_step, update = jax.jit(problem.env_step), jax.jit(problem.update_belief)
    expert = jax.jit(lambda b: expert_action(problem, b))
    randomly = jax.jit(lambda k, s: problem.rollout_action(k, belief, s))
    actions, rewards = [], []
    for t in range(int(cfg.steps)):
        step_key = jax.random.fold_in(jax.random.fold_in(key, 2), t)
        if cfg.policy == "expert":
            action = expert(belief)
        else:
            action = randomly(jax.random.fold_in(jax.random.fold_in(key, 1), t), env)
        out = env_step(step_key, env, action)
        belief, env = update(belief, action, out.obs), out.env_state
        actions.append(int(action))
        rewards.append(float(out.reward))
        if bool(out.done):
            break
    fuel, burning = decode_cells(env.cells)
    return Snapshot(fuel=np.asarray(fuel), burning=np.asarray(burning), wind=np.asarray(env.wind),
                    counters=np.asarray(env.counters), actions=actions, rewards=rewards)


# ------------------------------------------------------------------------- plotting
def draw_zones(ax, problem, counters) -> None:
    """The keep-out zones outlined, each with its counter."""
    from matplotlib.patches import Rectangle

    for k, (r0, r1, c0, c1) in enumerate(problem.zone_bounds.tolist()):
        ax.add_patch(Rectangle((c0 - 0.5, r0 - 0.5), c1 - c0 + 1, r1 - r0 + 1, fill=False,
                               edgecolor="tab:blue", linewidth=1.5))
        ax.text((c0 + c1) / 2, (r0 + r1) / 2, str(int(counters[k])), color="tab:blue",
                ha="center", va="center", fontsize=8, fontweight="bold")


def draw_wind(ax, wind, size: int, color: str = "tab:red", label: str = "wind", line: int = 0,
              left: float = 0.02) -> None:
    """The wind as an arrow from the grid's centre, ``size / 4`` cells per unit of wind
    (row component down the image, column component right), and its value as text at the
    bottom, ``left`` of the axes' width from the left edge (``line``: 0 the lowest)."""
    scale = size / 4.0
    centre = (size - 1) / 2.0
    dx, dy = float(wind[1]) * scale, float(wind[0]) * scale
    ax.annotate("", xy=(centre + dx, centre + dy), xytext=(centre, centre),
                arrowprops={"arrowstyle": "-|>", "color": color, "linewidth": 2.0})
    ax.text(left, 0.02 + 0.07 * line, f"{label} ({wind[0]:+.2f}, {wind[1]:+.2f})", transform=ax.transAxes,
            color=color, fontsize=8, va="bottom")


def draw_panels(burn_ax, fuel_ax, problem, snap: Snapshot):
    """Draws the burn map on ``burn_ax`` and the fuel map on ``fuel_ax`` (zones with their
    counters, the wind arrow on both); returns the fuel map's image (for a colorbar)."""
    burnt_out = (snap.fuel == 0) & ~snap.burning
    burn = np.where(snap.burning, 1.0, np.where(burnt_out, 0.5, 0.0))
    burn_ax.imshow(burn, cmap="Greys", vmin=0.0, vmax=1.0, origin="upper", interpolation="nearest")
    burn_ax.set_title(f"burn map ({int(snap.burning.sum())} cells burning)", fontsize=10)
    image = fuel_ax.imshow(snap.fuel, cmap="Greys_r", vmin=0, vmax=problem.fuel_max, origin="upper",
                           interpolation="nearest")
    fuel_ax.set_title("fuel map", fontsize=10)
    for ax in (burn_ax, fuel_ax):
        draw_zones(ax, problem, snap.counters)
        draw_wind(ax, snap.wind, problem.height, left=problem.zone_size / problem.width + 0.02)
        ax.set_xticks([])
        ax.set_yticks([])
    return image


def draw_figure(problem, snap: Snapshot, path: str, title: str = "") -> None:
    """Saves the two panels (burn map, fuel map) of ``snap`` to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (burn_ax, fuel_ax) = plt.subplots(1, 2, figsize=(9.0, 4.6), constrained_layout=True)
    image = draw_panels(burn_ax, fuel_ax, problem, snap)
    fig.colorbar(image, ax=fuel_ax, shrink=0.8, label="fuel")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=130, bbox_inches="tight", facecolor="white")
    plt.close(fig)


# ----------------------------------------------------------------------------- main
def main(cfg: Config, argv=()) -> dict[str, Any]:
    """Runs the episode, saves the PNG and its JSON sidecar; returns the sidecar."""
    problem = make_problem(height=int(cfg.grid), width=int(cfg.grid))
    snap = run_episode(problem, cfg)
    os.makedirs(os.path.dirname(os.path.abspath(cfg.out)), exist_ok=True)
    title = (f"Wildfire {cfg.grid}x{cfg.grid}, seed {cfg.seed}, after {len(snap.actions)} "
             f"{cfg.policy} step(s)")
    draw_figure(problem, snap, cfg.out, title)
    record = {
        "command": " ".join(["python -m experiments.figure2", *argv]),
        "config": dataclasses.asdict(cfg),
        "task": dataclasses.asdict(problem),
        "wind": [float(w) for w in snap.wind],
        "counters": [int(c) for c in snap.counters],
        "burning_cells": int(snap.burning.sum()),
        "episode": {"actions": snap.actions, "rewards": snap.rewards,
                    "loss": episode_loss(snap.rewards)},
        "png": cfg.out,
        "json": os.path.splitext(cfg.out)[0] + ".json",
    }
    with open(record["json"], "w") as f:
        json.dump(record, f, indent=1)
    return record


def _parse(argv) -> Config:
    defaults = Config()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", type=int, default=defaults.grid)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--steps", type=int, default=defaults.steps)
    parser.add_argument("--policy", choices=POLICIES, default=defaults.policy)
    parser.add_argument("--wind", type=float, nargs=2, default=None, metavar=("ROW", "COL"))
    parser.add_argument("--out", default=defaults.out)
    args = parser.parse_args(argv)
    return Config(grid=args.grid, seed=args.seed, steps=args.steps, policy=args.policy,
                  wind=None if args.wind is None else tuple(args.wind), out=args.out)


if __name__ == "__main__":
    _record = main(_parse(sys.argv[1:]), sys.argv[1:])
    print(json.dumps({"png": _record["png"], "json": _record["json"],
                      "steps": len(_record["episode"]["actions"]), "loss": _record["episode"]["loss"]}))
