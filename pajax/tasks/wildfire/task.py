"""The wildfire-containment POMDP (:class:`Wildfire`): its settings and their checks, the
initial state, and the real and simulated step; the concepts it is built of are the
mixins of the modules beside this one (see the package docstring).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from pajax.checks import (
    check,
    check_bool,
    check_in,
    check_int,
    check_number,
    check_one_of,
    check_positive_float,
    check_positive_int,
)
from pajax.problems.base import EnvStep, Problem, Step
from pajax.tasks.wildfire.belief import WildfireBelief, WindBelief
from pajax.tasks.wildfire.dynamics import CLEAR_TIMINGS, STENCILS, FireDynamics
from pajax.tasks.wildfire.observation import NOISE_DIRECTIONS, WindMeasurement
from pajax.tasks.wildfire.rollout import ROLLOUT_POLICIES, FastRollout
from pajax.tasks.wildfire.scores import SCORE_FORMS, WildfireScores
from pajax.tasks.wildfire.state import _FUEL_MASK, NUM_ZONES, WildfireState, decode_cells, encode_cells
from pajax.types import Array, PRNGKey

__all__ = ["Wildfire"]


@dataclasses.dataclass(frozen=True)
class Wildfire(FireDynamics, WindMeasurement, WindBelief, FastRollout, WildfireScores, Problem):
    """The wildfire-containment POMDP (see the package docstring, :mod:`pajax.tasks.wildfire`).

    Defaults are the experiment's settings; each comment names its source ("authors" =
    sisl/PA-POMCPOW.jl at commit 67c56f1, ``src/pomdps/wildfirepomdp.jl`` and
    ``scripts/run_wildfire_experiment.jl``; "Julian" = Julian & Kochenderfer's fire model).

    Attributes:
      height, width: grid size.
      fuel_mean, fuel_std, fuel_max: initial fuel ``round(clip(N(mean, std), 0, max))``.
      burn_threshold: ignition when ``W > U * burn_threshold``.
      burn_rate: fuel a burning cell loses per sub-step (a positive integer).
      substeps: fire sub-steps per action.
      stencil: "full" (24 neighbours) or "authors" (their 16).
      fire_size: side of the initially burning square at the grid's centre.
      zone_size: side of each corner keep-out zone.
      counter_init: initial keep-out counters (-1 per sub-step).
      breach_cost: a breached zone costs ``breach_cost * counter``.
      clear_radius: an action clears the (2 r + 1)^2 square around its cell.
      clear_timing: "after" (clear after the sub-steps, the authors) or "before".
      wind_init: initial wind ``U(-wind_init, wind_init)^2``.
      wind_step: per sub-step wind change ``U(-wind_step, wind_step)`` per component.
      noise_direction: "paper" (sigma grows with d_f) or "authors" (sigma shrinks).
      noise_floor, noise_gain, noise_range: sigma = floor + gain * clip(x, 0, 1) with
        ``x = d_f / range`` ("paper") or ``(range - d_f) / range`` ("authors").
      obs_resolution: the wind measurement is rounded to this (and ``obs_key`` uses it).
      gamma: discount.
      theta, beta: shaped reward ``theta d_f + beta d_k`` of the PA-POMCPOW score.
    """

    height: int = 40  # paper: 40 x 40; authors' run_wildfire_experiment.jl: grid_dim = 40
    width: int = 40
    fuel_mean: float = 18.0  # authors: avg_fuel = 18
    fuel_std: float = 1.5  # authors: (max_fuel - min_fuel) / 4 = (21 - 15) / 4
    fuel_max: int = 25  # authors: clamp(fuel, 0, 25), then round
    burn_threshold: float = 15.0  # authors: burn_threshold = 15 (Julian's model: 22)
    burn_rate: int = 1  # authors and Julian: burn_rate = 1
    substeps: int = 5  # authors: jumpsteps = 5
    # Chosen because the authors' 16-neighbour set is a parse bug (their `ii != 0 | jj != 0`
    # parses as `(ii != jj) && (jj != 0)`) and the paper (after Julian's model) lets the
    # fire spread "up to two cells away", which the full 5 x 5 stencil is. Table 2's
    # losses match the authors' stencil's slower fire (see pajax/experiment/wildfire_config.py):
    # stencil="authors" reproduces it.
    stencil: str = "full"
    fire_size: int = 4  # authors: 4 x 4 block, rows and cols grid/2-1 : grid/2+2 (1-based)
    zone_size: int = 5  # authors: area_sizes = [5, 5, 5, 5]
    counter_init: int = 100  # authors: ac = [100, 100, 100, 100], -1 per sub-step
    breach_cost: float = 10.0  # paper: "a cost equal to ten times the counter value"
    clear_radius: int = 1  # paper: the selected cell and its eight neighbours (3 x 3)
    clear_timing: str = "after"  # authors: clear_fuel after the dynamics; paper silent
    # Paper: "The fuel level in the selected cell and eight surrounding cells are then set
    # to zero"; the authors' clear_fuel (src/pomdps/wildfirepomdp.jl l.146-165) zeroes every
    # cell of the square outside the keep-out zones, burning or not. A cleared burning cell
    # goes out at the next sub-step (a cell burns only while it has fuel). False: burning
    # cells keep their fuel (an earlier choice of this project that no source supports).
    clear_burning: bool = True
    wind_init: float = 1.0  # paper and authors: U(-1, 1)^2
    wind_step: float = 0.025  # authors: w += U(-0.025, 0.025) per component per sub-step
    # Chosen because the paper states it ("noise ... proportional to the distance between
    # the action location and the fire"); the authors' code did the reverse ("authors").
    noise_direction: str = "paper"
    noise_floor: float = 0.1  # authors: sigma = 0.1 + clamp((20 - d_f) / 20, 0, 2)
    noise_gain: float = 1.0  # authors: the ramp's height (clamp's upper bound 2 is never hit)
    noise_range: float = 20.0  # authors: the ramp's length in cells
    obs_resolution: float = 0.01  # authors: round(ow, digits=2)
    # The tree's observation key: the measurement rounded to this (None: obs_resolution,
    # the authors' key, under which two simulations almost never share a wind code).
    # An analysis option (results/table2/README.md); the measurement itself keeps obs_resolution.
    obs_key_resolution: float | None = None
    # The leaf estimate's policy: "random" (uniformly random valid cells, the reference
    # solvers' and the authors' rollouts) or "expert" (expert_action on the rollout's own
    # state): an analysis option (results/table2/README.md).
    rollout_policy: str = "random"
    # Whether the Expert's action (expert_action on the node belief) joins E(h): its two
    # score terms are set just above every other valid action's, so the subset method picks
    # it first (for lambda >= 0) and ranks the rest as before (exactly so for unnormalised
    # terms; min-max normalisation then sees a maximum 1 higher). An analysis option
    # (results/table2/README.md, "Making search worth its cost").
    expert_candidate: bool = False
    gamma: float = 0.99  # authors: POMDPs.discount(::WildfirePOMDP) = 0.99
    # The PA-POMCPOW score terms. "paper" (the default: the paper's text): the shaped
    # reward theta d_f + beta d_k (d_k to the nearest cell of a live zone) and the wind
    # information gain, over the actions that would clear some fuel. "authors": their
    # action_values (src/pomdps/wildfirepomdp.jl l.264-273): reward = mu = -(distance to
    # the mid cell of the nearest live zone, KeepOutAreas.mids l.10-14), info = sig =
    # -(distance to the nearest burning cell), both lowered by grid_dim at cells without
    # fuel, over every valid action; no information term (see zone_mids).
    score_form: str = "paper"
    # Chosen because nearer the fire and nearer a live zone must score higher (so both are
    # negative), with equal weights (the paper gives none). This is not the authors' score
    # (score_form="authors"), which ranks -d_mid + c (-d_f) over c in [0.5, 1.5]. With the
    # planners' min-max normalisation only the ratio theta / beta matters.
    theta: float = -1.0
    beta: float = -1.0

    def __post_init__(self):
        ints = (("height", self.height), ("width", self.width), ("fuel_max", self.fuel_max),
                ("burn_rate", self.burn_rate), ("substeps", self.substeps), ("fire_size", self.fire_size),
                ("zone_size", self.zone_size), ("counter_init", self.counter_init))
        for name, value in ints:
            check_positive_int(value, name)
        check_positive_int(self.clear_radius, "clear_radius", minimum=0)
        check_bool(self.clear_burning, "clear_burning")
        check_bool(self.expert_candidate, "expert_candidate")
        check_int(self.fuel_max, "fuel_max", 1, _FUEL_MASK)  # 7-bit cell codes
        check(self.zone_size <= min(self.height, self.width), "zone_size",
              f"{self.zone_size} exceeds the grid {self.height} x {self.width}")
        check(2 * self.zone_size <= min(self.height, self.width), "zone_size",
              f"{self.zone_size}: corner zones overlap on a {self.height} x {self.width} grid "
              f"(need 2 * zone_size <= each side)")
        check(self.fire_size <= min(self.height, self.width), "fire_size",
              f"{self.fire_size} exceeds the grid {self.height} x {self.width}")
        check(not np.any(self.initial_burning & self.keepout), "fire_size",
              f"{self.fire_size}: the initial fire overlaps a keep-out zone")
        for name, value in (("fuel_std", self.fuel_std), ("breach_cost", self.breach_cost),
                            ("wind_init", self.wind_init), ("wind_step", self.wind_step),
                            ("noise_gain", self.noise_gain)):
            check_positive_float(value, name, allow_zero=True)
        for name, value in (("burn_threshold", self.burn_threshold), ("noise_floor", self.noise_floor),
                            ("noise_range", self.noise_range), ("obs_resolution", self.obs_resolution)):
            check_positive_float(value, name)
        check_in(self.fuel_mean, "fuel_mean", 0, self.fuel_max)
        check_in(self.gamma, "gamma", 0, 1, low_open=True)
        check_number(self.theta, "theta")
        check_number(self.beta, "beta")
        key_res = self.obs_key_resolution
        check(key_res is None or check_number(key_res, "obs_key_resolution") >= self.obs_resolution,
              "obs_key_resolution", f"must be None or a finite value >= obs_resolution ({self.obs_resolution}), "
                                    f"got {key_res!r}")
        check_one_of(self.stencil, "stencil", STENCILS)
        check_one_of(self.noise_direction, "noise_direction", NOISE_DIRECTIONS)
        check_one_of(self.clear_timing, "clear_timing", CLEAR_TIMINGS)
        check_one_of(self.rollout_policy, "rollout_policy", ROLLOUT_POLICIES)
        check_one_of(self.score_form, "score_form", SCORE_FORMS)

    # ------------------------------------------------------------------ static facts
    @property
    def num_cells(self) -> int:
        return self.height * self.width

    @property
    def num_actions(self) -> int:
        return self.num_cells

    @property
    def discount(self) -> float:
        return float(self.gamma)

    @property
    def max_episode_steps(self) -> int:
        """Steps after which every counter is 0: ``ceil(counter_init / substeps)``."""
        return -(-self.counter_init // self.substeps)

    @functools.cached_property
    def initial_burning(self) -> np.ndarray:
        """[H, W] bool: the ``fire_size`` square at the centre (authors: rows/cols 19:22 of 40)."""
        burning = np.zeros((self.height, self.width), bool)
        r, c, f = self.height // 2 - self.fire_size // 2, self.width // 2 - self.fire_size // 2, self.fire_size
        burning[r : r + f, c : c + f] = True
        return burning

    @staticmethod
    def _step_keys(key: PRNGKey) -> tuple[PRNGKey, PRNGKey]:
        """``(dynamics key, measurement key)`` of one step's key."""
        dyn_key, obs_key = jax.random.split(key)
        return dyn_key, obs_key

    def _step(self, key: PRNGKey, state: WildfireState, action: Array):
        dyn_key, obs_key = self._step_keys(key)
        sigma = self.noise_std(self.distance_to_fire(state.cells, action))
        next_state, reward = self._advance(dyn_key, state, action)
        codes = self._measure(obs_key, next_state.wind, sigma)
        obs = self.encode_obs(codes, sigma, next_state.counters, next_state.cells)
        return next_state, obs, reward

    # ------------------------------------------------------------------ Environment (pajax.problems.protocols)
    def reset(self, key: PRNGKey) -> tuple[WildfireState, WildfireBelief]:
        """Truncated-Gaussian fuel, the central fire, ``U(-wind_init, wind_init)^2`` wind."""
        fuel_key, wind_key = jax.random.split(key)
        shape = (self.height, self.width)
        fuel = self.fuel_mean + self.fuel_std * jax.random.normal(fuel_key, shape, jnp.float32)
        fuel = jnp.round(jnp.clip(fuel, 0.0, float(self.fuel_max))).astype(jnp.uint8)
        burning = jnp.asarray(self.initial_burning) & (fuel > 0)
        cells = encode_cells(fuel, burning)
        wind = jax.random.uniform(wind_key, (2,), jnp.float32, -self.wind_init, self.wind_init)
        counters = jnp.full((NUM_ZONES,), self.counter_init, jnp.int32)
        return WildfireState(cells=cells, wind=wind, counters=counters), self.initial_belief(cells, counters)

    def env_step(self, key: PRNGKey, env_state: WildfireState, action: Array) -> EnvStep:
        self.check_action(action)
        next_state, obs, reward = self._step(key, env_state, action)
        return EnvStep(next_state, obs, reward, jnp.all(next_state.counters == 0))

    # ------------------------------------------------------------------ GenerativeModel
    def step(self, key: PRNGKey, ctx: WildfireBelief, state: WildfireState, action: Array) -> Step:
        next_state, obs, reward = self._step(key, state, action)
        return Step(next_state, obs, reward)

    def is_terminal(self, ctx, state: WildfireState) -> Array:
        return jnp.all(state.counters == 0)

    def _valid_cells(self, cells: Array) -> Array:
        _, burning = decode_cells(cells)
        return (~burning & ~jnp.asarray(self.keepout)).reshape(self.num_cells)

    def valid_actions(self, ctx, state: WildfireState) -> Array:
        """[H W] bool: cells outside the keep-out zones that are not burning."""
        return self._valid_cells(state.cells)

    def root_valid_actions(self, ctx: WildfireBelief) -> Array:
        return self._valid_cells(ctx.cells)
