"""Wildfire containment (the paper's second task), as a :class:`pajax.problems.Problem`.

A fire spreads over an H x W grid (Julian & Kochenderfer's model, with the constants of the
authors' ``WildfirePOMDP``, sisl/PA-POMCPOW.jl at commit 67c56f1). Each cell holds an
integer amount of fuel and a burning flag. One **sub-step** of the fire (:meth:`Wildfire.fire_step`):

1. ignition weight ``W(i, j) = sum_{(di, dj) in S} B(i+di, j+dj) max(0, 1 - sgn(di) w_0 -
   sgn(dj) w_1) / (di^2 + dj^2)`` over a 5 x 5 stencil ``S`` (neighbours off the grid count
   as not burning), with the wind ``w = (w_0, w_1)`` (row, column components; a positive
   component pushes the fire towards larger indices);
2. burning cells lose ``burn_rate`` fuel (never below 0);
3. a cell burns next if it burned or it ignites, and only while it has fuel left: a
   fuelled non-burning cell ignites with probability ``min(1, W / burn_threshold)``,
   independently of the other cells and sub-steps (the model's ``W > U * burn_threshold``
   with a fresh ``U ~ U[0, 1)``; we draw one uniform per cell and step and carry the cell's
   survival through the sub-steps, which has the same law: :meth:`Wildfire.fire_uniforms`);
4. the wind moves by ``U(-wind_step, wind_step)`` per component (a random walk, no clamp).

``S`` is the full 24-neighbour stencil (``stencil="full"``, the model as intended) or the
16 neighbours the authors' code actually used (``stencil="authors"``: its ``ii != 0 | jj
!= 0`` parses as ``(ii != jj) && (jj != 0)``, dropping every ``(d, 0)`` and ``(d, d)``).

One **step** (one action, :meth:`Wildfire.step` / :meth:`Wildfire.env_step`) runs
``substeps`` sub-steps, then clears the action's cell and its eight neighbours of fuel
(``clear_timing="after"``, the authors' order; ``"before"`` clears first), skipping
keep-out cells; a cleared burning cell goes out at the next sub-step (``clear_burning=False``
also skips the cells burning at that moment). Four ``zone_size`` x ``zone_size``
keep-out zones sit in the corners (0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right),
each with a counter that starts at ``counter_init`` and drops by one per sub-step (clamped
at 0). After the sub-steps, every zone with a non-zero counter that holds a burning cell
is **breached**: the reward is ``-breach_cost * counter`` summed over the breached zones,
and their counters become 0. There is no other reward. The episode ends when every counter
is 0 (at most ``ceil(counter_init / substeps)`` = 20 steps).

**Reward and loss.** Rewards are <= 0. The paper's Table 2 reports the **loss** of an
episode, the negated undiscounted total reward: ``loss = -sum_t r_t = breach_cost *
sum(counter of each zone at its breach)`` (:func:`episode_loss`); between 0 and
``4 * breach_cost * counter_init`` = 4,000.

**Actions.** Action ``a`` in ``[0, H W)`` clears around cell ``a`` (row-major). Valid: cells
outside the keep-out zones that are not burning.

**Observations.** The burn map, the fuel map and the counters are observed exactly; the
wind is measured with noise ``o_w = w' + sigma(d_f) eps`` (``w'`` the wind after the
sub-steps, ``eps ~ N(0, I_2)``), rounded to ``obs_resolution`` (the authors rounded to
0.01; we do not clamp to [-1, 1] as they did, since the true wind is not bounded).
``d_f`` is the Euclidean distance from the action's cell to the nearest burning cell
before the step. ``noise_direction="paper"`` (default): ``sigma = noise_floor +
noise_gain * clip(d_f / noise_range, 0, 1)``, growing with the distance as the paper says;
``"authors"``: ``noise_floor + noise_gain * clip((noise_range - d_f) / noise_range, 0, 1)``,
larger near the fire, as the authors' code does. Both span [0.1, 1.1] by default. We treat
the rounded measurement as ``w' + N(0, v I)`` with ``v = sigma^2 + obs_resolution^2 / 12``
(:meth:`Wildfire.measurement_var`) in the belief update, the likelihood and the scores.

An observation is one ``uint8`` array (:meth:`Wildfire.encode_obs`): a 28-byte header of
seven int32 (the two wind codes ``round(o_w / obs_resolution)``, the bits of ``sigma`` as
float32, the four counters) followed by the ``H W`` cell codes of the maps (below). The
tree branches on the wind measurement only: :meth:`Wildfire.obs_key` is the pair of wind
codes, and :meth:`Wildfire.obs_weight` is the Gaussian density of the measurement under
the particle's wind (with the particle's own ``sigma``). The maps in an observation are
**not** weighted (the authors' ``obs_weight`` ignored them too): weighting them exactly
would give every particle but the generating one weight 0, collapsing POMCPOW's belief
nodes to single particles; branching on them would make every observation a new node. The
maps are still in the observation because the belief update (real or in the tree) takes
them from it, as the authors' updater did: the node belief of PA-POMCPOW holds the maps of
the observation that created the node.

**Belief.** The maps and counters are known; the wind is a Gaussian
(:class:`pajax.beliefs.gaussian.GaussianBelief`), initially the moments of ``U(-wind_init,
wind_init)^2`` (mean 0, variance ``wind_init^2 / 3``; the authors used variance 2). Per
step: the random walk adds ``substeps * wind_step^2 / 3`` to each variance, then a Kalman
update with the measurement (``H = I``, ``R = v I``).

**State encoding.** The maps are one ``uint8`` code per cell: fuel in bits 0-6 (at most
127) and the burning flag in bit 7 (:func:`encode_cells` / :func:`decode_cells`), so a
state is ~1.6 kB (the search keeps every simulated state and observation in host rows).

**PA-POMCPOW scores** (:meth:`Wildfire.score_terms`, the paper's linear-Gaussian forms):
the shaped reward ``r(a) = theta d_f(a) + beta d_k(a)`` with ``d_f`` the distance to the
nearest burning cell and ``d_k`` the distance to the nearest cell of a keep-out zone whose
counter is not 0 (both from the node belief's maps), and the information gain
``log|P| - log|E[Sigma']| = log|P + R_a| - log|R_a|`` of the wind measurement (``P`` the
predicted wind covariance, ``R_a = v(sigma(d_f(a))) I``). Actions that would clear no fuel
are masked. ``score_form="authors"`` gives the authors' terms instead: ``-d_mid`` (to the
mid cell of the nearest live zone) and ``-d_f``, both lowered by the grid's side at cells
without fuel, ranked by ``mu + c sig`` (:meth:`Wildfire._authors_score_parts`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from pajax.beliefs.gaussian import GaussianBelief, kalman_update
from pajax.checks import check_number, is_int
from pajax.grids import distance_to
from pajax.problems.base import EnvStep, Problem, Step
from pajax.scoring import ScoreFeatures, ScoreTerms
from pajax.types import Array, PRNGKey

__all__ = [
    "CLEAR_TIMINGS",
    "NOISE_DIRECTIONS",
    "RolloutNoise",
    "SCORE_FORMS",
    "STENCILS",
    "Wildfire",
    "WildfireBelief",
    "WildfireObs",
    "WildfireState",
    "decode_cells",
    "encode_cells",
    "episode_loss",
    "expert_action",
    "stencil_mask",
]

STENCILS = ("full", "authors")
NOISE_DIRECTIONS = ("paper", "authors")
CLEAR_TIMINGS = ("after", "before")
ROLLOUT_POLICIES = ("random", "expert")
SCORE_FORMS = ("paper", "authors")
WILDFIRE_FEATURES = ("reward", "info", "fire_distance", "zone_distance", "noise_std")
NUM_ZONES = 4
HEADER_BYTES = 28  # seven int32: wind codes [2], sigma bits, counters [4]
_BURN_BIT = 128
_FUEL_MASK = 127


# ----------------------------------------------------------------------------- encoding
def encode_cells(fuel: Array, burning: Array) -> Array:
    """One uint8 code per cell: ``fuel`` (0..127) in bits 0-6, ``burning`` in bit 7."""
    return (fuel.astype(jnp.uint8) & _FUEL_MASK) | (burning.astype(jnp.uint8) << 7)


def decode_cells(cells: Array) -> tuple[Array, Array]:
    """``(fuel uint8, burning bool)`` of cell codes (any shape)."""
    return cells & jnp.uint8(_FUEL_MASK), cells >= _BURN_BIT


def stencil_mask(stencil: str) -> np.ndarray:
    """[5, 5] bool: the offsets ``(di, dj) = (r - 2, c - 2)`` of the ignition stencil."""
    if stencil not in STENCILS:
        raise ValueError(f"stencil: expected one of {STENCILS}, got {stencil!r}")
    di, dj = np.meshgrid(np.arange(-2, 3), np.arange(-2, 3), indexing="ij")
    if stencil == "full":
        return (di != 0) | (dj != 0)
    return (di != dj) & (dj != 0)  # Julia's `ii != 0 | jj != 0` = `ii != (0 | jj) != 0`


def episode_loss(rewards) -> float:
    """The paper's loss of an episode: minus its undiscounted total reward (>= 0)."""
    return 0.0 - float(np.sum(np.asarray(rewards, np.float64)))  # 0.0, not -0.0, without breaches


# ----------------------------------------------------------------------------- pytrees
@chex.dataclass(frozen=True)
class WildfireState:
    """A full state (true environment and simulations alike).

    Attributes:
      cells: [H, W] uint8 cell codes (fuel and burning flag, :func:`encode_cells`).
      wind: [2] float32 (row, column) wind.
      counters: [4] int32 keep-out counters.
    """

    cells: Array
    wind: Array
    counters: Array


@chex.dataclass(frozen=True)
class WildfireBelief:
    """The agent's belief: known maps and counters, a Gaussian over the wind.

    Attributes:
      cells: [H, W] uint8 cell codes.
      counters: [4] int32.
      wind: Gaussian over the wind, mean [2], cov [2, 2].
    """

    cells: Array
    counters: Array
    wind: GaussianBelief


class WildfireObs(NamedTuple):
    """A decoded observation (:meth:`Wildfire.decode_obs`).

    Attributes:
      wind: [2] float32 measured wind (rounded to ``obs_resolution``).
      codes: [2] int32 the measurement in units of ``obs_resolution``.
      noise_std: [] float32 sigma of the measurement.
      counters: [4] int32.
      cells: [H, W] uint8 cell codes after the step.
    """

    wind: Array
    codes: Array
    noise_std: Array
    counters: Array
    cells: Array


class RolloutNoise(NamedTuple):
    """Every random draw of one rollout (:meth:`Wildfire.rollout_noise`).

    Attributes:
      action_bits: [T] uint32, step t's action index among the valid cells (mod their number).
      wind_steps: [T, S, 2] float32 wind change after each sub-step of step t.
      uniforms: [H, W] float32 in [0, 1), one per cell for the whole rollout.
    """

    action_bits: Array
    wind_steps: Array
    uniforms: Array


# ----------------------------------------------------------------------------- problem
@dataclasses.dataclass(frozen=True)
class Wildfire(Problem):
    """The wildfire-containment POMDP (see the module docstring).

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
    # losses match the authors' stencil's slower fire (see experiments/wildfire_config.py):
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
            if not is_int(value) or value < 1:
                raise ValueError(f"{name}: expected a positive integer, got {value!r}")
        for name, value in (("clear_burning", self.clear_burning), ("expert_candidate", self.expert_candidate)):
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name}: expected true or false, got {value!r}")
        if not is_int(self.clear_radius) or self.clear_radius < 0:
            raise ValueError(f"clear_radius: expected a non-negative integer, got {self.clear_radius!r}")
        floats = (("fuel_std", self.fuel_std), ("breach_cost", self.breach_cost), ("wind_init", self.wind_init),
                  ("wind_step", self.wind_step), ("noise_gain", self.noise_gain),
                  ("burn_threshold", self.burn_threshold), ("noise_floor", self.noise_floor),
                  ("noise_range", self.noise_range), ("obs_resolution", self.obs_resolution),
                  ("fuel_mean", self.fuel_mean), ("gamma", self.gamma), ("theta", self.theta), ("beta", self.beta))
        for name, value in floats:
            check_number(value, name)
        if self.fuel_max > _FUEL_MASK:
            raise ValueError(f"fuel_max: at most {_FUEL_MASK} (7-bit cell codes), got {self.fuel_max}")
        if self.zone_size > min(self.height, self.width):
            raise ValueError(
                f"zone_size: {self.zone_size} exceeds the grid {self.height} x {self.width}"
            )
        if 2 * self.zone_size > min(self.height, self.width):
            raise ValueError(
                f"zone_size: corner zones of {self.zone_size} overlap on a "
                f"{self.height} x {self.width} grid (need 2 * zone_size <= each side)"
            )
        if self.fire_size > min(self.height, self.width):
            raise ValueError(f"fire_size: {self.fire_size} exceeds the grid {self.height} x {self.width}")
        if np.any(self.initial_burning & self.keepout):
            raise ValueError(f"fire_size: the initial fire of {self.fire_size} overlaps a keep-out zone")
        for name, value in (("fuel_std", self.fuel_std), ("breach_cost", self.breach_cost),
                            ("wind_init", self.wind_init), ("wind_step", self.wind_step),
                            ("noise_gain", self.noise_gain)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: expected a finite value >= 0, got {value!r}")
        for name, value in (("burn_threshold", self.burn_threshold), ("noise_floor", self.noise_floor),
                            ("noise_range", self.noise_range), ("obs_resolution", self.obs_resolution)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")
        if not (math.isfinite(self.fuel_mean) and 0.0 <= self.fuel_mean <= self.fuel_max):
            raise ValueError(f"fuel_mean: expected a value in [0, fuel_max], got {self.fuel_mean!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma: expected a value in (0, 1], got {self.gamma!r}")
        for name, value in (("theta", self.theta), ("beta", self.beta)):
            if not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite value, got {value!r}")
        key_res = self.obs_key_resolution
        if key_res is not None and not (check_number(key_res, "obs_key_resolution") >= self.obs_resolution):
            raise ValueError(f"obs_key_resolution: expected None or a finite value >= obs_resolution "
                             f"({self.obs_resolution}), got {key_res!r}")
        for name, value, allowed in (("stencil", self.stencil, STENCILS),
                                     ("noise_direction", self.noise_direction, NOISE_DIRECTIONS),
                                     ("clear_timing", self.clear_timing, CLEAR_TIMINGS),
                                     ("rollout_policy", self.rollout_policy, ROLLOUT_POLICIES),
                                     ("score_form", self.score_form, SCORE_FORMS)):
            if value not in allowed:
                raise ValueError(f"{name}: expected one of {allowed}, got {value!r}")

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

    @property
    def obs_size(self) -> int:
        """Bytes of an observation: the header and one code per cell."""
        return HEADER_BYTES + self.num_cells

    @property
    def wind_process_var(self) -> float:
        """Variance the wind's random walk adds per component in one step."""
        return self.substeps * self.wind_step**2 / 3.0

    @functools.cached_property
    def zone_bounds(self) -> np.ndarray:
        """[4, 4] int: ``(row0, row1, col0, col1)`` (inclusive) of each keep-out zone."""
        k, h, w = self.zone_size, self.height, self.width
        return np.array([[0, k - 1, 0, k - 1], [0, k - 1, w - k, w - 1],
                         [h - k, h - 1, 0, k - 1], [h - k, h - 1, w - k, w - 1]])

    @functools.cached_property
    def zone_masks(self) -> np.ndarray:
        """[4, H, W] bool cells of each keep-out zone."""
        rows, cols = np.meshgrid(np.arange(self.height), np.arange(self.width), indexing="ij")
        r0, r1, c0, c1 = (self.zone_bounds[:, i, None, None] for i in range(4))
        return (rows >= r0) & (rows <= r1) & (cols >= c0) & (cols <= c1)

    @functools.cached_property
    def keepout(self) -> np.ndarray:
        """[H, W] bool cells inside any keep-out zone."""
        return self.zone_masks.any(axis=0)

    @functools.cached_property
    def zone_rings(self) -> np.ndarray:
        """[4, H, W] bool cells bordering each zone (Chebyshev distance 1, outside every zone)."""
        rows, cols = np.meshgrid(np.arange(self.height), np.arange(self.width), indexing="ij")
        r0, r1, c0, c1 = (self.zone_bounds[:, i, None, None] for i in range(4))
        near = (rows >= r0 - 1) & (rows <= r1 + 1) & (cols >= c0 - 1) & (cols <= c1 + 1)
        return near & ~self.keepout[None]

    @functools.cached_property
    def initial_burning(self) -> np.ndarray:
        """[H, W] bool: the ``fire_size`` square at the centre (authors: rows/cols 19:22 of 40)."""
        burning = np.zeros((self.height, self.width), bool)
        r, c, f = self.height // 2 - self.fire_size // 2, self.width // 2 - self.fire_size // 2, self.fire_size
        burning[r : r + f, c : c + f] = True
        return burning

    def _stencil_base(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """[5, 5] ``mask / (di^2 + dj^2)`` and the signs of ``di`` and ``dj``."""
        di, dj = np.meshgrid(np.arange(-2, 3), np.arange(-2, 3), indexing="ij")
        mask = stencil_mask(self.stencil)
        dist2 = np.where(mask, di**2 + dj**2, 1)
        return np.where(mask, 1.0 / dist2, 0.0).astype(np.float32), np.sign(di), np.sign(dj)

    # ------------------------------------------------------------------ fire dynamics
    def stencil_weights(self, wind: Array) -> Array:
        """[5, 5] float32 ``max(0, 1 - sgn(di) w_0 - sgn(dj) w_1) / (di^2 + dj^2)`` on S."""
        base, sign_i, sign_j = self._stencil_base()
        factor = 1.0 - sign_i.astype(np.float32) * wind[0] - sign_j.astype(np.float32) * wind[1]
        return jnp.asarray(base) * jnp.maximum(factor, 0.0)

    def ignition_weight(self, burning: Array, wind: Array) -> Array:
        """[H, W] float32 ``W`` of every cell: the stencil as 24 (or 16) shifted adds."""
        h, w = self.height, self.width
        padded = jnp.pad(burning.astype(jnp.float32), 2)
        kernel = self.stencil_weights(wind)
        mask = stencil_mask(self.stencil)
        total = jnp.zeros((h, w), jnp.float32)
        for r in range(5):  # 25 static offsets, unrolled: no loop over cells
            for c in range(5):
                if mask[r, c]:
                    total = total + kernel[r, c] * padded[r : r + h, c : c + w]
        return total

    def fire_step(self, fuel: Array, burning: Array, wind: Array, uniforms: Array,
                  survival: Array) -> tuple[Array, Array, Array]:
        """One sub-step of the fire, given the step's uniforms (the wind is not moved).

        A fuelled non-burning cell ignites in this sub-step with probability
        ``p = min(1, W / burn_threshold)`` given that it has not ignited earlier in the
        step: its survival ``S <- S (1 - p)``, and it burns from now on once ``U >= S``
        (``U`` is the cell's uniform of the whole step, see :meth:`fire_uniforms`).

        Args:
          fuel: [H, W] uint8 fuel.
          burning: [H, W] bool.
          wind: [2] the wind of this sub-step.
          uniforms: [H, W] float32 in [0, 1), one per cell for the whole step.
          survival: [H, W] float32, 1 at the step's start.

        Returns:
          ``(fuel, burning, survival)`` after the sub-step.
        """
        weight = self.ignition_weight(burning, wind)
        survival = survival * jnp.maximum(1.0 - weight * jnp.float32(1.0 / self.burn_threshold), 0.0)
        rate = jnp.uint8(self.burn_rate)
        fuel = jnp.where(burning, fuel - jnp.minimum(fuel, rate), fuel)
        burning = (burning | (uniforms >= survival)) & (fuel > 0)
        return fuel, burning, survival

    def fire_uniforms(self, key: PRNGKey) -> Array:
        """[H, W] float32 uniforms in [0, 1) of one step's ignitions, one per cell.

        One uniform per cell and step, not one per sub-step: a cell ignites at the first
        sub-step ``t`` with ``U >= S_t``, ``S_t = prod_{s <= t} (1 - p_s)`` its survival.
        Given that it has not ignited by ``t - 1`` (``U < S_{t-1}``), ``U`` is uniform on
        ``[0, S_{t-1})``, so it ignites at ``t`` with probability ``1 - S_t / S_{t-1} =
        p_t``: the law of a fresh uniform per sub-step, with a fifth of the random bits
        (drawing them was most of a step's cost).
        """
        return jax.random.uniform(key, (self.height, self.width), jnp.float32)

    def fire_dynamics(self, fuel: Array, burning: Array, wind: Array, uniforms: Array,
                      wind_steps: Array) -> tuple[Array, Array, Array]:
        """``substeps`` sub-steps (a ``fori_loop``) given the step's uniforms.

        Args:
          fuel, burning: [H, W] maps.
          wind: [2] wind before the first sub-step.
          uniforms: [H, W] per-cell uniforms of the step (:meth:`fire_uniforms`).
          wind_steps: [S, 2] wind change after each sub-step.

        Returns:
          ``(fuel, burning, wind)`` after ``S`` sub-steps.
        """
        fuel, burning, wind, _ = self._substeps(fuel, burning, wind, uniforms,
                                                jnp.ones(uniforms.shape, jnp.float32), wind_steps)
        return fuel, burning, wind

    def _substeps(self, fuel, burning, wind, uniforms, survival, wind_steps):
        """:meth:`fire_dynamics` from a given survival map: ``(fuel, burning, wind, survival)``."""

        def body(t, carry):
            fuel, burning, wind, survival = carry
            fuel, burning, survival = self.fire_step(fuel, burning, wind, uniforms, survival)
            return fuel, burning, wind + wind_steps[t], survival

        init = (fuel, burning, jnp.asarray(wind, jnp.float32), survival)
        return jax.lax.fori_loop(0, wind_steps.shape[0], body, init)

    def clear_window(self, action: Array) -> Array:
        """[H, W] bool cells within ``clear_radius`` (Chebyshev) of the action's cell."""
        r, c = jnp.divmod(jnp.asarray(action, jnp.int32), self.width)
        rows = jnp.abs(jnp.arange(self.height) - r) <= self.clear_radius
        cols = jnp.abs(jnp.arange(self.width) - c) <= self.clear_radius
        return rows[:, None] & cols[None, :]

    def clear(self, fuel: Array, burning: Array, action: Array) -> Array:
        """Fuel after clearing around ``action``: keep-out cells are untouched, and so are
        burning cells unless ``clear_burning``."""
        cleared = self.clear_window(action) & ~jnp.asarray(self.keepout)
        if not self.clear_burning:
            cleared = cleared & ~burning
        return jnp.where(cleared, jnp.uint8(0), fuel)

    def _breach(self, burning: Array, counters: Array) -> tuple[Array, Array]:
        """``(reward, counters)`` after charging every live zone that holds fire."""
        held = jnp.stack([jnp.any(burning[r0 : r1 + 1, c0 : c1 + 1]) for r0, r1, c0, c1 in self.zone_bounds.tolist()])
        hit = held & (counters > 0)
        reward = -jnp.float32(self.breach_cost) * jnp.sum(jnp.where(hit, counters, 0)).astype(jnp.float32)
        return reward, jnp.where(hit, 0, counters)

    def _advance(self, key: PRNGKey, state: WildfireState, action: Array):
        """Dynamics of one step: ``(next_state, reward)``."""
        fire_key, wind_key = jax.random.split(key)
        fuel, burning = decode_cells(state.cells)
        if self.clear_timing == "before":
            fuel = self.clear(fuel, burning, action)
        uniforms = self.fire_uniforms(fire_key)
        wind_steps = jax.random.uniform(wind_key, (self.substeps, 2), jnp.float32,
                                        -self.wind_step, self.wind_step)
        fuel, burning, wind = self.fire_dynamics(fuel, burning, state.wind, uniforms, wind_steps)
        if self.clear_timing == "after":
            fuel = self.clear(fuel, burning, action)
        counters = jnp.maximum(state.counters - self.substeps, 0)
        reward, counters = self._breach(burning, counters)
        return WildfireState(cells=encode_cells(fuel, burning), wind=wind, counters=counters), reward

    # ------------------------------------------------------------------ measurement
    def distance_to_fire(self, cells: Array, action: Array) -> Array:
        """[] float32 Euclidean distance from the action's cell to the nearest burning cell
        (``inf`` if none burns)."""
        _, burning = decode_cells(cells)
        r, c = jnp.divmod(jnp.asarray(action, jnp.int32), self.width)
        dr = (jnp.arange(self.height) - r).astype(jnp.float32) ** 2
        dc = (jnp.arange(self.width) - c).astype(jnp.float32) ** 2
        d2 = jnp.min(jnp.where(burning, dr[:, None] + dc[None, :], jnp.inf))
        return jnp.sqrt(d2)

    def noise_std(self, distance: Array) -> Array:
        """sigma of the wind measurement at fire distance ``distance`` (see the module docstring)."""
        distance = jnp.asarray(distance, jnp.float32)
        if self.noise_direction == "paper":
            ramp = distance / self.noise_range
        else:
            ramp = (self.noise_range - distance) / self.noise_range
        return jnp.float32(self.noise_floor) + jnp.float32(self.noise_gain) * jnp.clip(ramp, 0.0, 1.0)

    def measurement_var(self, noise_std: Array) -> Array:
        """Variance per component of the rounded measurement: ``sigma^2 + res^2 / 12``."""
        return jnp.square(noise_std) + jnp.float32(self.obs_resolution**2 / 12.0)

    def _measure(self, key: PRNGKey, wind: Array, noise_std: Array) -> Array:
        """[2] int32 codes of ``round((wind + sigma eps) / obs_resolution)``."""
        raw = wind + noise_std * jax.random.normal(key, (2,), jnp.float32)
        return jnp.round(raw / jnp.float32(self.obs_resolution)).astype(jnp.int32)

    def encode_obs(self, codes: Array, noise_std: Array, counters: Array, cells: Array) -> Array:
        """[obs_size] uint8: header (int32 codes [2], sigma bits, counters [4]), then cells."""
        sigma_bits = jax.lax.bitcast_convert_type(jnp.asarray(noise_std, jnp.float32), jnp.int32)
        header = jnp.concatenate([codes.astype(jnp.int32), sigma_bits[None], counters.astype(jnp.int32)])
        header = jax.lax.bitcast_convert_type(header, jnp.uint8).reshape(HEADER_BYTES)
        return jnp.concatenate([header, cells.reshape(self.num_cells).astype(jnp.uint8)])

    def decode_obs(self, obs: Array) -> WildfireObs:
        """The fields of an observation (see :meth:`encode_obs`)."""
        header = jax.lax.bitcast_convert_type(obs[:HEADER_BYTES].reshape(7, 4), jnp.int32)
        codes = header[:2]
        return WildfireObs(
            wind=codes.astype(jnp.float32) * jnp.float32(self.obs_resolution),
            codes=codes,
            noise_std=jax.lax.bitcast_convert_type(header[2], jnp.float32),
            counters=header[3:],
            cells=obs[HEADER_BYTES:].reshape(self.height, self.width),
        )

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

    # ------------------------------------------------------------------ real environment
    def initial_belief(self, cells: Array, counters: Array) -> WildfireBelief:
        """The belief at the start: known maps, wind ``N(0, wind_init^2 / 3 I)``."""
        var = jnp.float32(max(self.wind_init**2 / 3.0, 1e-6))
        wind = GaussianBelief(mean=jnp.zeros(2, jnp.float32), cov=var * jnp.eye(2, dtype=jnp.float32))
        return WildfireBelief(cells=cells, counters=counters, wind=wind)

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

    def update_belief(self, belief: WildfireBelief, action: Array, obs: Array) -> WildfireBelief:
        """Maps and counters from ``obs``; the wind: random-walk prediction, Kalman update."""
        del action  # sigma comes with the observation
        seen = self.decode_obs(obs)
        eye = jnp.eye(2, dtype=jnp.float32)
        prior = GaussianBelief(belief.wind.mean, belief.wind.cov + jnp.float32(self.wind_process_var) * eye)
        wind = kalman_update(prior, eye, self.measurement_var(seen.noise_std) * eye, seen.wind)
        return WildfireBelief(cells=seen.cells, counters=seen.counters, wind=wind)

    # ------------------------------------------------------------------ planning model
    def sample_state(self, key: PRNGKey, ctx: WildfireBelief) -> WildfireState:
        """The known maps and counters with a wind drawn from ``N(mean, cov)``."""
        cov = ctx.wind.cov
        a = jnp.sqrt(jnp.maximum(cov[0, 0], 0.0))
        b = jnp.where(a > 0, cov[1, 0] / jnp.where(a > 0, a, 1.0), 0.0)
        c = jnp.sqrt(jnp.maximum(cov[1, 1] - b * b, 0.0))
        z = jax.random.normal(key, (2,), jnp.float32)
        wind = ctx.wind.mean + jnp.stack([a * z[0], b * z[0] + c * z[1]])
        return WildfireState(cells=ctx.cells, wind=wind.astype(jnp.float32), counters=ctx.counters)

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

    def obs_weight(self, ctx, state: WildfireState, action: Array, next_state: WildfireState,
                   obs: Array) -> Array:
        """Gaussian density of the measured wind under ``next_state``'s wind, with the
        sigma of ``(state, action)``: ``N(o_w; w', v I)``, ``v`` = :meth:`measurement_var`."""
        measured = self.decode_obs(obs).wind
        var = self.measurement_var(self.noise_std(self.distance_to_fire(state.cells, action)))
        err2 = jnp.sum(jnp.square(measured - next_state.wind))
        return jnp.exp(-0.5 * err2 / var) / (2.0 * jnp.pi * var)

    def obs_key(self, obs: np.ndarray) -> tuple[int, int]:
        """The two wind codes (measurement / obs_resolution, or re-rounded to
        ``obs_key_resolution``): the tree branches on the wind only."""
        header = np.frombuffer(np.ascontiguousarray(np.asarray(obs, np.uint8)[:8]).tobytes(), np.int32)
        if self.obs_key_resolution is None:
            return int(header[0]), int(header[1])
        scale = self.obs_resolution / self.obs_key_resolution
        return tuple(int(k) for k in np.round(header.astype(np.float64) * scale))

    def _kth_valid(self, burning: Array, k: Array) -> Array:
        """The ``k``-th valid cell in row-major order (``k`` below the number of valid cells).

        Two short prefix sums (over the H row counts, then over the W cells of the chosen
        row) instead of one over all H W cells, which took a third of a rollout step at
        40 x 40 on the CPU. With no valid cell (never in practice) it returns 0, a
        keep-out cell.
        """
        valid = (~burning & ~jnp.asarray(self.keepout)).astype(jnp.int32)  # [H, W]
        per_row = jnp.sum(valid, axis=1)
        below = jnp.cumsum(per_row)  # valid cells in rows 0..i
        row = jnp.argmax(below > k)
        col = jnp.argmax(jnp.cumsum(valid[row]) > k - (below[row] - per_row[row]))
        return (row * self.width + col).astype(jnp.int32)

    def _count_valid(self, burning: Array) -> Array:
        return jnp.sum((~burning & ~jnp.asarray(self.keepout)).astype(jnp.int32))

    def rollout_action(self, key: PRNGKey, ctx, state: WildfireState) -> Array:
        """A uniformly random valid action: the k-th valid cell, k uniform.

        Exact like the base class's Gumbel draw, without [H W] random numbers.
        """
        burning = decode_cells(state.cells)[1]
        k = jax.random.randint(key, (), 0, jnp.maximum(self._count_valid(burning), 1), jnp.int32)
        return self._kth_valid(burning, k)

    # ------------------------------------------------------------------ leaf estimate
    def rollout_noise(self, key: PRNGKey, max_steps: int) -> RolloutNoise:
        """Every random draw of a rollout of at most ``max_steps`` steps, drawn at once."""
        act_key, wind_key, fire_key = jax.random.split(key, 3)
        return RolloutNoise(
            action_bits=jax.random.bits(act_key, (max_steps,), jnp.uint32),
            wind_steps=jax.random.uniform(wind_key, (max_steps, self.substeps, 2), jnp.float32,
                                          -self.wind_step, self.wind_step),
            uniforms=self.fire_uniforms(fire_key),
        )

    def rollout_given(self, noise: RolloutNoise, state: WildfireState, steps: Array) -> Array:
        """The discounted return of the rollout policy (uniformly random valid actions, or
        the Expert's under ``rollout_policy="expert"``) from ``state`` for at most
        ``steps`` steps (fewer if it turns terminal), given the rollout's draws ``noise``.

        Step ``t``'s action is the ``(action_bits[t] mod n)``-th of the ``n`` valid cells
        (row-major; the modulo's bias is below ``n / 2^32``, 4e-7 at 40 x 40), its wind
        walk ``wind_steps[t]``. Each cell keeps one uniform for the whole rollout and
        carries its survival from step to step: :meth:`fire_uniforms` explains why that is
        the law of a fresh uniform per sub-step, and the argument does not care where a
        step ends (a cell that is cleared or burns out has no fuel and never ignites).
        """
        max_steps = noise.action_bits.shape[0]
        limit = jnp.minimum(jnp.asarray(steps, jnp.int32), max_steps)
        uniforms = noise.uniforms

        def cond(carry):
            t, counters = carry[0], carry[4]
            return (t < limit) & jnp.any(counters > 0)

        def body(carry):
            t, fuel, burning, wind, counters, survival, ret, disc = carry
            action = self._rollout_cell(noise.action_bits[t], fuel, burning, wind, counters)
            if self.clear_timing == "before":
                fuel = self.clear(fuel, burning, action)
            fuel, burning, wind, survival = self._substeps(fuel, burning, wind, uniforms, survival,
                                                           noise.wind_steps[t])
            if self.clear_timing == "after":
                fuel = self.clear(fuel, burning, action)
            reward, counters = self._breach(burning, jnp.maximum(counters - self.substeps, 0))
            return (t + 1, fuel, burning, wind, counters, survival, ret + disc * reward,
                    disc * jnp.float32(self.discount))

        fuel, burning = decode_cells(state.cells)
        init = (jnp.int32(0), fuel, burning, jnp.asarray(state.wind, jnp.float32), state.counters,
                jnp.ones(uniforms.shape, jnp.float32), jnp.float32(0.0), jnp.float32(1.0))
        return jax.lax.while_loop(cond, body, init)[6]

    def _rollout_cell(self, bits: Array, fuel: Array, burning: Array, wind: Array, counters: Array) -> Array:
        """One rollout step's action: the ``(bits mod n)``-th of the ``n`` valid cells, or
        the Expert's cell on the rollout's state (``rollout_policy="expert"``)."""
        if self.rollout_policy == "expert":
            return expert_action(self, WildfireState(cells=encode_cells(fuel, burning), wind=wind,
                                                     counters=counters))
        count = jnp.maximum(self._count_valid(burning), 1).astype(jnp.uint32)
        return self._kth_valid(burning, (bits % count).astype(jnp.int32))

    def rollout(self, key: PRNGKey, ctx, state: WildfireState, steps: Array, max_steps: int) -> Array:
        """:meth:`Problem.rollout`'s return, in law: :meth:`rollout_given` of
        :meth:`rollout_noise`.

        Cheaper than the base class's scan of :meth:`step`: a ``while_loop`` that stops as
        soon as the state is terminal (every episode is after at most
        ``ceil(max(counters) / substeps)`` steps) instead of masking the rest of a fixed
        ``max_steps`` scan, every random number drawn before the loop, no measurement
        (the return does not depend on it), the maps carried decoded, and one uniform
        per cell for the whole rollout.
        """
        del ctx
        return self.rollout_given(self.rollout_noise(key, max_steps), state, steps)

    # ------------------------------------------------------------------ PA-POMCPOW
    def fire_distances(self, cells: Array) -> tuple[Array, Array]:
        """``(d_f [H, W], any_fire [])``: exact Euclidean distance of every cell to the
        nearest burning cell, by the separable two-pass transform (O(H W (H + W)))."""
        _, burning = decode_cells(cells)
        return distance_to(burning)

    def zone_distances(self, counters: Array) -> tuple[Array, Array]:
        """``(d_k [H, W], any_live [])``: distance of every cell to the nearest cell of a
        keep-out zone whose counter is not 0."""
        rows = jnp.arange(self.height, dtype=jnp.float32)[None, :, None]
        cols = jnp.arange(self.width, dtype=jnp.float32)[None, None, :]
        r0, r1, c0, c1 = (jnp.asarray(self.zone_bounds[:, i, None, None], jnp.float32) for i in range(4))
        dr = jnp.maximum(jnp.maximum(r0 - rows, rows - r1), 0.0)
        dc = jnp.maximum(jnp.maximum(c0 - cols, cols - c1), 0.0)
        dist = jnp.sqrt(dr * dr + dc * dc)  # [4, H, W]
        live = counters > 0
        return jnp.min(jnp.where(live[:, None, None], dist, jnp.inf), axis=0), jnp.any(live)

    @functools.cached_property
    def zone_mids(self) -> np.ndarray:
        """[4, 2] float32 ``(row, col)`` of each zone's "mid" cell in the authors' score.

        Their ``KeepOutAreas`` (src/pomdps/wildfirepomdp.jl l.10-14) puts it at
        ``round(k / 2)`` (Julia rounds half to even, as Python does) from the grid's near
        edges and ``grid - round(k / 2)`` (1-based) from the far ones; for k = 5 on 40 x 40
        that is (1, 1), (1, 37), (37, 1), (37, 37) (0-based, zones in this task's order),
        off the zones' centres (2, 2), ... on their near sides.
        """
        m = round(self.zone_size / 2)
        near, far_r, far_c = m - 1, self.height - m - 1, self.width - m - 1
        return np.array([[near, near], [near, far_c], [far_r, near], [far_r, far_c]], np.float32)

    def zone_mid_distances(self, counters: Array) -> tuple[Array, Array]:
        """``(d [H, W], any_live [])``: distance of every cell to the mid cell
        (:attr:`zone_mids`) of the nearest zone whose counter is not 0 (the authors'
        ``dist_to_keepouts``, l.220-235)."""
        rows = jnp.arange(self.height, dtype=jnp.float32)[None, :, None]
        cols = jnp.arange(self.width, dtype=jnp.float32)[None, None, :]
        mids = jnp.asarray(self.zone_mids)
        dist = jnp.sqrt(jnp.square(rows - mids[:, 0, None, None]) + jnp.square(cols - mids[:, 1, None, None]))
        live = counters > 0
        return jnp.min(jnp.where(live[:, None, None], dist, jnp.inf), axis=0), jnp.any(live)

    def useful_actions(self, cells: Array) -> Array:
        """[H W] bool: actions whose clearing would remove some fuel."""
        fuel, burning = decode_cells(cells)
        clearable = (fuel > 0) & ~jnp.asarray(self.keepout)
        if not self.clear_burning:
            clearable = clearable & ~burning
        clearable = clearable.astype(jnp.int32)
        r, h, w = self.clear_radius, self.height, self.width
        padded = jnp.pad(clearable, r)
        total = jnp.zeros((h, w), jnp.int32)
        for dr in range(2 * r + 1):
            for dc in range(2 * r + 1):
                total = total + padded[dr : dr + h, dc : dc + w]
        return (total > 0).reshape(self.num_cells)

    def _with_expert(self, node_belief: WildfireBelief, terms: ScoreTerms) -> ScoreTerms:
        """``terms`` with the Expert's action just above every other valid one in both
        terms (and valid): the first pick of the subset method at any lambda >= 0."""
        pick = expert_action(self, node_belief)
        valid = terms.valid.at[pick].set(True)

        def lift(x):
            top = jnp.max(jnp.where(terms.valid, x, -jnp.inf))
            return x.at[pick].set(jnp.where(jnp.isfinite(top), top, 0.0) + 1.0)

        return ScoreTerms(reward=lift(terms.reward), info=lift(terms.info), valid=valid)

    def score_terms(self, ctx, node_belief: WildfireBelief) -> ScoreTerms:
        """Shaped reward ``theta d_f + beta d_k`` and wind information gain, [H W] each.

        ``info(a) = log|P + R_a| - log|R_a|`` with ``P`` the wind covariance predicted one
        step ahead and ``R_a = v_a I``: the paper's ``Tr log Sigma_b - Tr log E[Sigma_b']``
        of the linear-Gaussian measurement (2 x 2 determinants in closed form). Valid:
        :meth:`valid_actions` of the node's maps, restricted to :meth:`useful_actions`
        when any is useful.
        """
        terms = self._score_parts(node_belief)[0]
        return self._with_expert(node_belief, terms) if self.expert_candidate else terms

    def _score_parts(self, node_belief: WildfireBelief) -> tuple[ScoreTerms, dict]:
        """:meth:`score_terms` and the distances and noise it is built from ([H W] each)."""
        d_f, any_fire = self.fire_distances(node_belief.cells)
        d_k, any_live = self.zone_distances(node_belief.counters)
        fire = jnp.where(any_fire, d_f, 0.0)
        zone = jnp.where(any_live, d_k, 0.0)
        if self.score_form == "authors":
            return self._authors_score_parts(node_belief, fire, zone, any_fire)
        reward = jnp.float32(self.theta) * fire + jnp.float32(self.beta) * zone
        noise_std = self.noise_std(jnp.where(any_fire, d_f, jnp.inf))
        noise_var = self.measurement_var(noise_std)
        cov = node_belief.wind.cov
        p00 = cov[0, 0] + jnp.float32(self.wind_process_var)
        p11 = cov[1, 1] + jnp.float32(self.wind_process_var)
        p01 = 0.5 * (cov[0, 1] + cov[1, 0])
        det = (p00 + noise_var) * (p11 + noise_var) - p01 * p01
        info = jnp.log(det) - 2.0 * jnp.log(noise_var)
        valid = self._valid_cells(node_belief.cells)
        useful = valid & self.useful_actions(node_belief.cells)
        valid = jnp.where(jnp.any(useful), useful, valid)
        terms = ScoreTerms(reward=reward.reshape(self.num_cells).astype(jnp.float32),
                           info=info.reshape(self.num_cells).astype(jnp.float32), valid=valid)
        parts = {"fire_distance": fire, "zone_distance": zone, "noise_std": noise_std}
        return terms, {name: x.reshape(self.num_cells).astype(jnp.float32) for name, x in parts.items()}

    def _authors_score_parts(self, node_belief, fire, zone, any_fire) -> tuple[ScoreTerms, dict]:
        """The authors' ``action_values`` (l.264-273) as score terms: ``reward = mu =
        -d_mid``, ``info = sig = -d_f``, each minus ``grid_dim`` where the cell has no fuel
        (``grid_dim``: the side of their square grid; here the longer side), valid = every
        valid action. Without fire or live zones their distances are ``Inf`` (every score
        ``-Inf``); here they are 0, as in the paper form."""
        fuel, _ = decode_cells(node_belief.cells)
        d_mid, any_live = self.zone_mid_distances(node_belief.counters)
        penalty = jnp.where(fuel <= 0, jnp.float32(max(self.height, self.width)), 0.0)
        mu = -jnp.where(any_live, d_mid, 0.0) - penalty
        sig = -fire - penalty
        noise_std = self.noise_std(jnp.where(any_fire, fire, jnp.inf))
        terms = ScoreTerms(reward=mu.reshape(self.num_cells).astype(jnp.float32),
                           info=sig.reshape(self.num_cells).astype(jnp.float32),
                           valid=self._valid_cells(node_belief.cells))
        parts = {"fire_distance": fire, "zone_distance": zone, "noise_std": noise_std}
        return terms, {name: x.reshape(self.num_cells).astype(jnp.float32) for name, x in parts.items()}

    @property
    def score_feature_names(self) -> tuple[str, ...]:
        return WILDFIRE_FEATURES

    def score_features(self, ctx, node_belief: WildfireBelief) -> ScoreFeatures:
        """The features of every action at a node, [H W] each: ``reward`` (the shaped
        ``theta d_f + beta d_k``) and ``info`` (the wind information gain) of
        :meth:`score_terms`, and their parts: ``fire_distance`` (``d_f``, 0 without fire),
        ``zone_distance`` (``d_k``, 0 without a live zone) and ``noise_std`` (the wind
        measurement's ``sigma(d_f)``, which drives ``info``). Not included: a downwind
        feature (it needs the location of the nearest fire, which the distance transform
        does not give)."""
        if self.expert_candidate:
            raise ValueError("expert_candidate: lifts the Expert's action in score_terms (the paper score "
                             "family); a learned score's features have no such entry")
        terms, parts = self._score_parts(node_belief)
        return ScoreFeatures({"reward": terms.reward, "info": terms.info, **parts}, terms.valid)


# ----------------------------------------------------------------------------- baseline
def expert_action(problem: Wildfire, belief: WildfireBelief | WildfireState) -> Array:
    """The paper's Expert: ring the live keep-out zone nearest the fire, then the next.

    A zone is *pending* while its counter is not 0 and its border ring
    (:attr:`Wildfire.zone_rings`) still has a clearable cell (fuel, not burning), and
    *started* once a ring cell has no fuel. The Expert works on the pending zone nearest
    the fire (smallest distance from a zone cell to a burning cell; ties: lowest zone
    index), preferring started ones, so that it finishes a ring before it moves on (the
    paper: "until all the bordering cells have been cleared. It then moves to the next
    closest zone"), and clears that zone's clearable ring cell nearest the fire (ties:
    lowest cell index); an action on a ring cell also clears its ring neighbours. Once no
    zone is pending, it clears the fuelled valid cell nearest the fire; failing that, the
    first valid cell. A function of the belief only (no memory; it reads ``cells`` and
    ``counters``, so a state serves as well, as in ``rollout_policy="expert"``); ``[]`` int32.
    """
    fuel, burning = decode_cells(belief.cells)
    d_f, any_fire = problem.fire_distances(belief.cells)
    d_f = jnp.where(any_fire, d_f, 0.0)
    keepout = jnp.asarray(problem.keepout)
    clearable = (fuel > 0) & ~burning & ~keepout
    ring_cells = jnp.asarray(problem.zone_rings)  # [4, H, W]
    rings = ring_cells & clearable[None]
    zone_fire = jnp.min(jnp.where(jnp.asarray(problem.zone_masks), d_f[None], jnp.inf), axis=(1, 2))
    pending = (belief.counters > 0) & jnp.any(rings, axis=(1, 2))
    started = pending & jnp.any(ring_cells & (fuel == 0)[None], axis=(1, 2))
    first = jnp.where(jnp.any(started), started, pending)
    zone = jnp.argmin(jnp.where(first, zone_fire, jnp.inf))
    n = problem.num_cells
    ring_pick = jnp.argmin(jnp.where(rings[zone], d_f, jnp.inf).reshape(n))
    fallback = jnp.argmin(jnp.where(clearable, d_f, jnp.inf).reshape(n))
    first_valid = jnp.argmax((~burning & ~keepout).reshape(n))
    action = jnp.where(jnp.any(pending), ring_pick, jnp.where(jnp.any(clearable), fallback, first_valid))
    return action.astype(jnp.int32)
