"""GP sensor placement (the paper's first task), as a :class:`pajax.problems.Problem`.

An H x W information field is one draw of a zero-mean GP. A few cells are known at the
start. Each step the agent picks a cell and either **places** a sensor there (reward =
value - 1) or only **observes** it (reward 0); either way the cell's value is revealed.
No action may target a cell within ``delta`` cells (Chebyshev distance) of a placed
sensor. The episode ends after ``horizon`` placements or ``max_observations``
observations (initial ones included).

Action ``a`` in ``[0, 2N)``: ``a < N`` places at cell ``a``, ``a >= N`` observes cell
``a - N`` (row-major cells, ``N = H * W``). Observations are the value clipped to
``[-obs_clip, obs_clip]`` and rounded to ``obs_resolution``, as an integer code
(``value = code * obs_resolution``), so POMCPOW can match them exactly (the authors did
the same). The true field is clipped and rounded the same way, so an observation equals
the true value.

Lazy states (see docs/architecture.md, "Tasks and experiments"). A simulation never
draws the 10,000-cell field: its state holds only the cells it has drawn (a
fixed-capacity path buffer); each new value is drawn from the GP conditioned on the root
belief and on the earlier draws of the same simulation
(:func:`pajax.beliefs.gp.sample_path_at`), which has the distribution of drawing the field
once and reading cells. The planning context is the root belief; a
PA-POMCPOW node belief is the same path buffer, scored by one block update of the root
posterior (:func:`pajax.beliefs.gp.condition_path`).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np

from pajax.beliefs import gp as gpb
from pajax.checks import check, check_in, check_int, check_number, check_one_of, check_positive_float, is_concrete
from pajax.grids import distance_to
from pajax.problems.base import EnvStep, Problem, Step
from pajax.scoring import ScoreFeatures, ScoreTerms, info_gain_gp
from pajax.types import Array, PRNGKey

__all__ = [
    "INVALID_CODE",
    "MAX_CELLS",
    "SensorBelief",
    "SensorEnvState",
    "SensorPath",
    "SensorPlacement",
    "greedy_action",
]

SCORE_FORMS = ("paper", "authors")
ROLLOUT_ACTIONS = ("valid", "all")
LEAVES = ("random", "greedy", "value")
SENSOR_FEATURES = ("reward", "info", "mean", "std", "place", "sensor_distance")
_MAX_TRIES = 64  # rejection tries of the rollout policy before the exact fallback
# The most cells a grid may have: 100 x the experiments' largest (100 x 100). One episode's
# GP belief holds max_observations + 2 floats per cell (208 MB at the cap with the default 50).
MAX_CELLS = 10**6
# The observation code of no observation: env_step's code of a non-finite value or of an
# action outside the action space or at a blocked cell under jit (outside every code's range,
# so update_belief marks the belief and run_episodes names the observation).
INVALID_CODE = -(2**31)


@chex.dataclass(frozen=True)
class SensorEnvState:
    """The true environment.

    Attributes:
      field: [N] the field, clipped and rounded like an observation.
      blocked: [N] bool cells within delta of a placed sensor.
      num_placed: [] int32 sensors placed.
      num_obs: [] int32 observations made (initial ones included).
    """

    field: Array
    blocked: Array
    num_placed: Array
    num_obs: Array


@chex.dataclass(frozen=True)
class SensorBelief:
    """The agent's belief: the GP posterior plus what it knows for sure.

    Attributes:
      gp: the GP posterior given every observation so far.
      blocked: [N] bool cells within delta of a placed sensor.
      num_placed: [] int32.
      num_obs: [] int32.
    """

    gp: gpb.GPBelief
    blocked: Array
    num_placed: Array
    num_obs: Array


@chex.dataclass(frozen=True)
class SensorPath:
    """What a simulation (or a tree node) added to the root: a fixed-capacity path.

    Attributes:
      cells: [K] int32 cells drawn, in order.
      codes: [K] int32 observation codes (value / obs_resolution).
      placed: [K] bool, True where the step placed a sensor.
      mask: [K] bool, True for the used slots.
      count: [] int32 used slots.
    """

    cells: Array
    codes: Array
    placed: Array
    mask: Array
    count: Array


@dataclasses.dataclass(frozen=True)
class SensorPlacement(Problem):
    """The sensor-placement POMDP (defaults: the experiments' settings, sources below).

    Attributes:
      height, width: grid size (H, W).
      kernel: GP kernel name ("exponential" = the paper's linear-exponential).
      length_scale: kernel length scale in cells.
      variance: kernel signal variance.
      noise_std: observation noise std of the belief GP.
      num_initial: cells observed before the first step (drawn with replacement).
      horizon: T, placements per episode.
      max_observations: cap on observations per episode (initial ones included).
      delta: exclusion radius (Chebyshev) around placed sensors.
      gamma: discount.
      place_cost: reward of placing = value - place_cost.
      obs_resolution: observation rounding step.
      obs_clip: observations are clipped to [-obs_clip, obs_clip].
      path_capacity: K, most steps one simulation takes from the root (the planners'
        max depth must not exceed it; a simulation that fills it is terminal).
      node_capacity: slots of a PA-POMCPOW node belief (the tree path). Scoring a node
        costs O(N * C * node_capacity); a node deeper than this is scored with the
        belief of its ancestor at that depth (an approximation; the search statistics'
        max depth shows whether any run reached it).
      score_form: "paper" (E[r] = mu - cost or 0, I = var - sigma_o) or "authors"
        (place mu - gamma sigma, observe -max(mu)(1 - gamma), I = sigma).
      rollout_actions: the random rollout's actions: "valid" (uniform over the valid
        actions of the state) or "all" (uniform over all 2N actions, placements next to
        a sensor included, as the authors' rollouts drew them).
      leaf: the leaf estimate every planner gets (:meth:`rollout`): "random" (a rollout
        of ``rollout_action``, the reference solvers' default), "greedy" (a rollout that
        acts at the valid cell of highest simulated posterior mean, conditioned on the
        path's draws: it places there when that mean exceeds ``place_cost``, else only
        observes it) or "value" (no rollout: the discounted sum of the best remaining
        posterior means minus ``place_cost``, see :meth:`leaf_value`).
    """

    # The defaults are the sensor experiments' settings. Sources: the paper; the authors'
    # code (sisl/PA-POMCPOW.jl at commit 67c56f1); or "chosen because ...".
    # Paper text: 25x25 (1,250 actions; Table 1 says 20x20).
    height: int = 25
    width: int = 25
    # Paper: a "linear-exponential" kernel, read as exp(-r/l); the authors' code computed
    # exp(-r^2/l) (kernel="authors").
    kernel: str = "exponential"
    # Chosen because the paper gives none and the authors' configs are lost: 0.1 x grid
    # side (see pajax/experiment/sensor_config.py, which scales it with the grid).
    length_scale: float = 2.5
    variance: float = 1.0  # authors' code: LEIso(l, 0.0), log sigma = 0
    noise_std: float = math.exp(-3.0)  # authors' code: GP logNoise = -3
    num_initial: int = 2  # authors' run_gp_experiment.jl: n_initial = 2 (observed, not placed)
    horizon: int = 10  # authors' code: T = 10 placements
    max_observations: int = 50  # authors' code: terminal at 50 observations (initial included)
    delta: int = 2  # authors' solve scripts use 2 or 3 (the config csv is lost); chosen: 2
    gamma: float = 0.9  # authors' GaussianPOMDP discount
    place_cost: float = 1.0  # paper: reward = value at the cell minus one (authors' code: 0)
    obs_resolution: float = 0.1  # authors' code: observations rounded to 0.1 ...
    obs_clip: float = 3.0  # ... and clamped to [-3, 3]
    path_capacity: int = 25  # = the experiments' max_depth: one simulation's longest path
    # Chosen because scoring a node costs O(N C K) in the node-belief capacity K and the
    # paper's PA-POMCPOW trees are ~8 deep; a node deeper than 12 is scored with its
    # depth-12 ancestor's belief (the records' max_depth shows whether that happened).
    node_capacity: int = 12
    score_form: str = "paper"  # paper eq. 1 GP forms; "authors": their mu - gamma sigma variant
    # Chosen: the rollout policy honours the exclusion. The authors' RandomPolicy rollouts
    # (RolloutEstimator(RandomSolver) with a NothingUpdater, so the policy sees no belief
    # and draws from actions(m)) drew from all 2N actions: rollout_actions="all".
    rollout_actions: str = "valid"
    # The reference solvers' default leaf estimate: a uniform random rollout. "greedy" and
    # "value" are ours (random rollouts cannot value information and each random
    # placement costs about 1, so the root Q of the searches is noise).
    leaf: str = "random"

    def __post_init__(self):
        for name, value in (("height", self.height), ("width", self.width), ("horizon", self.horizon),
                            ("max_observations", self.max_observations), ("path_capacity", self.path_capacity),
                            ("node_capacity", self.node_capacity)):
            check_int(value, name, 1)
        for name, value in (("num_initial", self.num_initial), ("delta", self.delta)):
            check_int(value, name, 0)
        cells = self.height * self.width
        check(cells <= MAX_CELLS, "height x width",
              f"must be at most {MAX_CELLS:,} cells (MAX_CELLS), got {self.height} x {self.width} = {cells:,} (one "
              f"episode's GP belief alone would hold about {4 * cells * (self.max_observations + 2) / 1e9:.3g} GB)")
        check(self.num_initial < self.max_observations, "num_initial",
              f"must be below max_observations={self.max_observations}, got {self.num_initial}")
        check_in(self.gamma, "gamma", 0, 1, low_open=True)
        check_number(self.place_cost, "place_cost")
        for name, value in (("obs_resolution", self.obs_resolution), ("obs_clip", self.obs_clip),
                            ("length_scale", self.length_scale), ("variance", self.variance)):
            check_positive_float(value, name)
        check_one_of(self.score_form, "score_form", SCORE_FORMS)
        check_one_of(self.rollout_actions, "rollout_actions", ROLLOUT_ACTIONS)
        check_one_of(self.leaf, "leaf", LEAVES)
        self.prior  # validates kernel, noise_std

    def check_feasible(self) -> None:
        """ValueError naming ``delta`` if some sequence of legal placements can block every
        cell while the episode goes on: then a later step has no legal action.

        Sensors on a lattice of spacing ``2 delta + 1`` are legal and block the grid with
        ``ceil(H / (2 delta + 1)) * ceil(W / (2 delta + 1))`` placements, the fewest that
        can (no exclusion square holds two lattice points); the episode ends after
        ``horizon`` placements or ``max_observations - num_initial`` steps.
        """
        side = 2 * self.delta + 1
        cover = math.ceil(self.height / side) * math.ceil(self.width / side)
        steps = self.max_observations - self.num_initial
        check(cover >= min(self.horizon, steps), "delta",
              f"{self.delta} lets {cover} placement(s) block every cell of the {self.height}x{self.width} "
              f"grid before the episode ends ({self.horizon} placements or {steps} steps), so a later "
              f"step would have no legal action; use a smaller delta or horizon")

    # ------------------------------------------------------------------ static facts
    @functools.cached_property
    def prior(self) -> gpb.GridGP:
        return gpb.grid_gp(
            self.kernel,
            height=self.height,
            width=self.width,
            length_scale=self.length_scale,
            variance=self.variance,
            noise_std=self.noise_std,
        )

    @property
    def num_cells(self) -> int:
        return self.height * self.width

    @property
    def num_actions(self) -> int:
        return 2 * self.num_cells

    @property
    def discount(self) -> float:
        return float(self.gamma)

    @property
    def max_search_depth(self) -> int:
        """A simulation state holds ``path_capacity`` steps."""
        return self.path_capacity

    # ------------------------------------------------------------------ small helpers
    def split_action(self, action: Array) -> tuple[Array, Array]:
        """``(cell [] int32, place [] bool)`` of an action index."""
        action = jnp.asarray(action, jnp.int32)
        return action % self.num_cells, action < self.num_cells

    def _code(self, value: Array) -> Array:
        """Observation code of a value: clipped, rounded to the resolution, int32."""
        limit = self._code_limit()
        return jnp.clip(jnp.round(value / self.obs_resolution), -limit, limit).astype(jnp.int32)

    def _value(self, code: Array) -> Array:
        return code.astype(jnp.float32) * jnp.float32(self.obs_resolution)

    def _within_delta(self, cells_a: Array, cells_b: Array) -> Array:
        """Broadcast Chebyshev test ``|di| <= delta and |dj| <= delta`` of two cell arrays."""
        ra, ca = jnp.divmod(cells_a, self.width)
        rb, cb = jnp.divmod(cells_b, self.width)
        return (jnp.abs(ra - rb) <= self.delta) & (jnp.abs(ca - cb) <= self.delta)

    def _near(self, cell: Array) -> Array:
        """[N] bool cells within delta (Chebyshev) of ``cell``."""
        return self._within_delta(jnp.arange(self.num_cells, dtype=jnp.int32), cell)

    def _near_path_sensors(self, path: SensorPath) -> Array:
        """[N] bool cells within delta of a sensor placed along ``path``.

        Each sensor's exclusion is a square, the outer product of a row band and a column
        band, so the union is ``[H, K] @ [K, W] > 0`` of 0/1 masks (counts of at most K:
        exact), O((H + W) K + H W K) without an integer division per cell and sensor.
        """
        rows, cols = jnp.divmod(path.cells, self.width)
        placed = path.placed & path.mask
        row_band = jnp.abs(jnp.arange(self.height, dtype=jnp.int32)[:, None] - rows[None, :]) <= self.delta
        col_band = jnp.abs(jnp.arange(self.width, dtype=jnp.int32)[None, :] - cols[:, None]) <= self.delta
        count = (row_band & placed[None, :]).astype(jnp.float32) @ col_band.astype(jnp.float32)
        return (count > 0).reshape(self.num_cells)

    def _cell_blocked_on_path(self, path: SensorPath, cell: Array) -> Array:
        """[] bool: is ``cell`` within delta of a sensor placed along ``path``?"""
        return jnp.any(self._within_delta(path.cells, cell) & path.placed & path.mask)

    def empty_path(self, capacity: int | None = None) -> SensorPath:
        """An empty path of ``capacity`` slots (default: ``path_capacity``)."""
        k = self.path_capacity if capacity is None else capacity
        return SensorPath(
            cells=jnp.zeros(k, jnp.int32),
            codes=jnp.zeros(k, jnp.int32),
            placed=jnp.zeros(k, bool),
            mask=jnp.zeros(k, bool),
            count=jnp.int32(0),
        )

    def _append(self, path: SensorPath, cell: Array, code: Array, place: Array) -> SensorPath:
        """The path with one more point; a full path is returned unchanged."""
        capacity = path.cells.shape[0]
        slot = jnp.minimum(path.count, capacity - 1)
        room = path.count < capacity
        return path.replace(
            cells=path.cells.at[slot].set(jnp.where(room, cell, path.cells[slot])),
            codes=path.codes.at[slot].set(jnp.where(room, code, path.codes[slot])),
            placed=path.placed.at[slot].set(jnp.where(room, place, path.placed[slot])),
            mask=path.mask.at[slot].set(room | path.mask[slot]),
            count=path.count + room.astype(jnp.int32),
        )

    def _path_values(self, path: SensorPath) -> Array:
        return self._value(path.codes)

    # ------------------------------------------------------------------ Environment (pajax.problems.protocols)
    def reset(self, key: PRNGKey) -> tuple[SensorEnvState, SensorBelief]:
        """A new field, ``num_initial`` known cells, and the belief conditioned on them."""
        field_key, cells_key = jax.random.split(key)
        latent = gpb.sample_field(field_key, self.prior).reshape(self.num_cells)
        field = self._value(self._code(latent))
        cells = jax.random.randint(cells_key, (self.num_initial,), 0, self.num_cells)
        gp = gpb.init_belief(self.prior, self.max_observations)
        gp = gpb.condition_many(gp, cells, field[cells])
        blocked = jnp.zeros(self.num_cells, bool)
        count = jnp.int32(self.num_initial)
        env = SensorEnvState(field=field, blocked=blocked, num_placed=jnp.int32(0), num_obs=count)
        belief = SensorBelief(gp=gp, blocked=blocked, num_placed=jnp.int32(0), num_obs=count)
        return env, belief

    def _done(self, num_placed: Array, num_obs: Array) -> Array:
        return (num_placed >= self.horizon) | (num_obs >= self.max_observations)

    def check_action_at(self, blocked: Array, action: Array, field: str = "action") -> None:
        """:meth:`check_action`, and (concrete) the action's cell must not be ``blocked``."""
        self.check_action(action, field)
        if is_concrete(action, blocked):
            cell = int(action) % self.num_cells
            check(not bool(np.asarray(blocked)[cell]), field,
                  f"{int(action)} targets cell {cell}, which is within delta={self.delta} of a placed sensor")

    def _action_ok(self, blocked: Array, action: Array) -> Array:
        """[] bool: ``action`` lies in ``[0, 2N)`` and its cell is not ``blocked``."""
        action = jnp.asarray(action, jnp.int32)
        return (action >= 0) & (action < self.num_actions) & ~blocked[action % self.num_cells]

    def env_step(self, key: PRNGKey, env_state: SensorEnvState, action: Array) -> EnvStep:
        """One real step. A concrete action outside ``[0, 2N)`` or at a blocked cell is a
        ValueError. Under jit (internal, unchecked) such an action, or a non-finite field
        value, gives reward NaN and the observation :data:`INVALID_CODE`, which
        ``update_belief`` marks and :func:`pajax.episodes.run_episodes` rejects."""
        del key  # the field is static and placement deterministic
        self.check_action_at(env_state.blocked, action)
        ok = self._action_ok(env_state.blocked, action)
        cell, place = self.split_action(action)
        value = env_state.field[cell]
        reward = jnp.where(ok, jnp.where(place, value - self.place_cost, 0.0), jnp.nan)
        blocked = env_state.blocked | (place & self._near(cell))
        num_placed = env_state.num_placed + place.astype(jnp.int32)
        num_obs = env_state.num_obs + 1
        new = env_state.replace(blocked=blocked, num_placed=num_placed, num_obs=num_obs)
        code = jnp.where(ok & jnp.isfinite(value), self._code(value), INVALID_CODE)
        return EnvStep(new, code, reward, self._done(num_placed, num_obs))

    def _code_limit(self) -> int:
        """The largest observation code, ``obs_clip / obs_resolution`` rounded."""
        return round(self.obs_clip / self.obs_resolution)

    def obs_valid(self, obs: Array) -> Array:
        """A code in ``[-limit, limit]`` (two comparisons: ``abs`` of int32's minimum is itself)."""
        limit = self._code_limit()
        return (obs >= -limit) & (obs <= limit)

    def update_belief(self, belief: SensorBelief, action: Array, obs: Array) -> SensorBelief:
        """The belief conditioned on the value ``obs * obs_resolution`` at the action's cell.
        Concrete: a ValueError for a code outside ``[-limit, limit]`` or an invalid action;
        under jit such a code or action marks the belief (:func:`pajax.beliefs.gp.mark_invalid`)
        instead of conditioning on it silently."""
        self.check_action_at(belief.blocked, action)
        limit = self._code_limit()
        check(np.shape(obs) == () and jnp.issubdtype(jnp.result_type(obs), jnp.integer), "obs",
              f"must be one integer observation code, got {obs!r}")
        if is_concrete(obs):
            check(-limit <= int(obs) <= limit, "obs", f"must be a code in [{-limit}, {limit}], got {int(obs)}")
        cell, place = self.split_action(action)
        gp = gpb.condition(belief.gp, cell, self._value(obs))
        if not is_concrete(obs, action, belief.blocked):  # inside jit: no observation has this code, or a bad action
            gp = gpb.mark_invalid(gp, self.obs_valid(obs) & self._action_ok(belief.blocked, action))
        return belief.replace(
            gp=gp,
            blocked=belief.blocked | (place & self._near(cell)),
            num_placed=belief.num_placed + place.astype(jnp.int32),
            num_obs=belief.num_obs + 1,
        )

    # ------------------------------------------------------------------ GenerativeModel
    def sample_state(self, key: PRNGKey, ctx: SensorBelief) -> SensorPath:
        """A lazy state: nothing drawn yet (the root belief is the rest of it)."""
        del key, ctx
        return self.empty_path()

    def step(self, key: PRNGKey, ctx: SensorBelief, state: SensorPath, action: Array) -> Step:
        cell, place = self.split_action(action)
        value = gpb.sample_path_at(
            key, ctx.gp, state.cells, self._path_values(state), state.mask, cell
        )
        code = self._code(value)
        reward = jnp.where(place, self._value(code) - self.place_cost, 0.0)
        return Step(self._append(state, cell, code, place), code, reward)

    def is_terminal(self, ctx: SensorBelief, state: SensorPath) -> Array:
        num_placed = ctx.num_placed + jnp.sum(state.placed & state.mask)
        full = state.count >= self.path_capacity
        return self._done(num_placed, ctx.num_obs + state.count) | full

    def _valid_cells(self, ctx: SensorBelief, path: SensorPath) -> Array:
        return ~(ctx.blocked | self._near_path_sensors(path))

    def valid_actions(self, ctx: SensorBelief, state: SensorPath) -> Array:
        cells = self._valid_cells(ctx, state)
        return jnp.concatenate([cells, cells])

    def root_valid_actions(self, ctx: SensorBelief) -> Array:
        return jnp.concatenate([~ctx.blocked, ~ctx.blocked])

    def obs_weight(self, ctx, state, action, next_state: SensorPath, obs: Array) -> Array:
        """1 if the value the particle drew equals the observation, else 0 (authors)."""
        last = jnp.maximum(next_state.count - 1, 0)
        return (next_state.codes[last] == obs).astype(jnp.float32)

    def obs_key(self, obs: np.ndarray) -> int:
        return int(np.asarray(obs).reshape(()))

    def rollout_action(self, key: PRNGKey, ctx: SensorBelief, state: SensorPath) -> Array:
        """A uniformly random valid action by rejection sampling, O(K) per try
        (``rollout_actions="all"``: a uniform draw over all 2N actions).

        Exact unless ``_MAX_TRIES`` draws in a row are rejected (probability f^64 for a
        blocked fraction f, below 1e-19 for f <= 0.5); then it walks forward from the
        last draw to the next valid action (slightly non-uniform). A ``lax.cond``
        fallback to a Gumbel draw over all [2N] actions would be exact, but under vmap
        both branches run on every call, which costs O(N) per rollout step.
        """
        if self.rollout_actions == "all":
            return jax.random.randint(key, (), 0, self.num_actions, jnp.int32)

        def invalid(carry):
            tries, _, action = carry
            cell, _ = self.split_action(action)
            bad = ctx.blocked[cell] | self._cell_blocked_on_path(state, cell)
            return bad & (tries < _MAX_TRIES + self.num_actions)

        def draw(carry):
            tries, key, action = carry
            key, sub = jax.random.split(key)
            fresh = jax.random.randint(sub, (), 0, self.num_actions, jnp.int32)
            walked = (action + 1) % self.num_actions
            return tries + 1, key, jnp.where(tries < _MAX_TRIES, fresh, walked)

        _, _, action = jax.lax.while_loop(invalid, draw, draw((0, key, jnp.int32(0))))
        return action

    # ------------------------------------------------------------------ PlannerHooks: the leaf estimate
    def greedy_rollout_action(self, ctx: SensorBelief, path: SensorPath, factor: gpb.PathFactor) -> Array:
        """The greedy rollout's action: the valid cell of highest posterior mean given the
        root and the path (``factor`` is the path's), placed at when that mean exceeds
        ``place_cost``, else observed. O(N (C + K)). Returns [] int32."""
        mean = gpb.path_mean(ctx.gp, factor, path.cells, path.mask)
        gain = jnp.where(self._valid_cells(ctx, path), mean - self.place_cost, -jnp.inf)
        cell = jnp.argmax(gain).astype(jnp.int32)
        return jnp.where(gain[cell] > 0.0, cell, cell + self.num_cells)

    def leaf_value(self, ctx: SensorBelief, state: SensorPath, steps: Array) -> Array:
        """The "value" leaf estimate of a state: ``sum_j gamma^j max(0, m_j - place_cost)``
        over ``j < h``, where m_0 is the highest posterior mean (given the root and the
        path) among the valid cells, m_1 the highest outside delta of m_0's cell, and so
        on, and h = min(steps, placements left, observations left): placing at once at the
        best cells the leaf's posterior knows, skipping those not worth the cost.
        Deterministic, O(N (C + k) + N log M) for a path of k points. Returns [] float32.

        The greedy picks run over the M = horizon (2 delta + 1)^2 best valid cells only
        (``lax.top_k``, ties to the lower cell as ``argmax``): each pick excludes at most
        (2 delta + 1)^2 of them, so the best remaining cell is always among them.
        """
        gp = ctx.gp
        factor = gpb.path_factor(gp, state.cells, self._path_values(state), state.mask)
        mean = gpb.path_mean(gp, factor, state.cells, state.mask)
        gain = jnp.where(self._valid_cells(ctx, state), mean - self.place_cost, -jnp.inf)
        gain, cells = jax.lax.top_k(gain, min(self.num_cells, self.horizon * (2 * self.delta + 1) ** 2))
        placed = ctx.num_placed + jnp.sum(state.placed & state.mask)
        left = jnp.minimum(jnp.minimum(steps, self.horizon - placed),
                           self.max_observations - ctx.num_obs - state.count)
        left = jnp.where(self.is_terminal(ctx, state), 0, left)

        def body(carry):
            j, _, gain, value, disc = carry
            best = jnp.argmax(gain)
            take = (j < left) & (gain[best] > 0.0)
            value = value + jnp.where(take, disc * gain[best], 0.0)
            gain = jnp.where(take & self._within_delta(cells, cells[best]), -jnp.inf, gain)
            return j + 1, take, gain, value, disc * jnp.float32(self.gamma)

        # Stops at the first cell not worth its cost (the later ones are worth less).
        init = (jnp.int32(0), left > 0, gain, jnp.float32(0.0), jnp.float32(1.0))
        return jax.lax.while_loop(lambda carry: carry[1], body, init)[3]

    def rollout(
        self, key: PRNGKey, ctx: SensorBelief, state: SensorPath, steps: Array, max_steps: int
    ) -> Array:
        """The leaf estimate of ``leaf``: :meth:`leaf_value` for "value", else the
        discounted return of :meth:`rollout_trace`. Returns [] float32."""
        if self.leaf == "value":
            return self.leaf_value(ctx, state, steps)
        return self.rollout_trace(key, ctx, state, steps, max_steps)[0]

    def rollout_trace(
        self, key: PRNGKey, ctx: SensorBelief, state: SensorPath, steps: Array, max_steps: int
    ) -> tuple[Array, Array, Array]:
        """A rollout of ``rollout_action`` ("random") or :meth:`greedy_rollout_action`
        ("greedy") for ``steps`` steps: (discounted return [], actions [max_steps],
        observation codes [max_steps]; -1 and 0 after it stopped). O(C K + K^2) per step
        plus the policy's cost (O(K) for random, O(N (C + K)) for greedy).

        The same process as repeating the policy and ``step`` (the base class's
        rollout), but instead of re-factorising the path's K x K innovation covariance
        at every step it carries the path's :class:`pajax.beliefs.gp.PathFactor` and
        extends it by one point per draw (:func:`pajax.beliefs.gp.path_factor_extend`).
        """
        if self.leaf == "greedy":
            def policy(act_key, path, factor):
                del act_key
                return self.greedy_rollout_action(ctx, path, factor)
        else:
            def policy(act_key, path, factor):
                del factor
                return self.rollout_action(act_key, ctx, path)
        gp = ctx.gp
        factor = gpb.path_factor(gp, state.cells, self._path_values(state), state.mask)
        noise = gpb.path_noise_var(gp)

        def body(carry, xs):
            path, factor, ret, disc, alive = carry
            key_t, live_t = xs
            act_key, draw_key = jax.random.split(key_t)
            alive = alive & live_t & ~self.is_terminal(ctx, path)
            action = policy(act_key, path, factor)
            cell, place = self.split_action(action)
            point = gpb.path_predict(gp, factor, path.cells, path.mask, cell, noise)
            code = self._code(gpb.sample_point(draw_key, gp, point))
            reward = jnp.where(place, self._value(code) - self.place_cost, 0.0)
            ret = ret + jnp.where(alive, disc * reward, 0.0)
            factor = gpb.path_factor_extend(
                factor, point, self._value(code), count=path.count, mask=path.mask, active=alive
            )
            path = jax.tree_util.tree_map(
                lambda new, old: jnp.where(alive, new, old),
                self._append(path, cell, code, place), path,
            )
            trace = (jnp.where(alive, action, -1), jnp.where(alive, code, 0))
            return (path, factor, ret, disc * self.discount, alive), trace

        live = jnp.arange(max_steps) < steps
        init = (state, factor, jnp.float32(0.0), jnp.float32(1.0), True)
        carry, (actions, codes) = jax.lax.scan(body, init, (jax.random.split(key, max_steps), live))
        return carry[2], actions, codes

    # ------------------------------------------------------------------ ScoreHooks, FeatureHooks (PA-POMCPOW)
    def root_node_belief(self, ctx: SensorBelief) -> SensorPath:
        """An empty path of ``node_capacity`` slots (scoring costs O(N C K) in it)."""
        return self.empty_path(self.node_capacity)

    def update_node_belief(self, ctx, node_belief: SensorPath, action, obs) -> SensorPath:
        cell, place = self.split_action(action)
        return self._append(node_belief, cell, jnp.asarray(obs, jnp.int32), place)

    def _node_posterior(self, ctx: SensorBelief, node_belief: SensorPath):
        """``(mean [N], var [N], cells_ok [N])`` at a node: the root posterior conditioned
        on the node's path, and the cells no placed sensor blocks."""
        mean, var = gpb.condition_path(
            ctx.gp, node_belief.cells, self._path_values(node_belief), node_belief.mask
        )
        return mean, var, self._valid_cells(ctx, node_belief)

    def score_terms(self, ctx: SensorBelief, node_belief: SensorPath) -> ScoreTerms:
        """E[r] and information gain of every action at a node: [2N] each."""
        mean, var, cells_ok = self._node_posterior(ctx, node_belief)
        return self._terms(mean, var, cells_ok)

    def _terms(self, mean: Array, var: Array, cells_ok: Array) -> ScoreTerms:
        valid = jnp.concatenate([cells_ok, cells_ok])
        if self.score_form == "paper":
            place = mean - self.place_cost
            observe = jnp.zeros_like(mean)
            info = info_gain_gp(var, self.noise_std)
        else:  # the authors' action_values
            std = jnp.sqrt(var)
            place = mean - self.gamma * std
            best = jnp.max(jnp.where(cells_ok, mean, -jnp.inf))
            observe = jnp.full_like(mean, -best * (1.0 - self.gamma))
            info = std
        reward = jnp.concatenate([place, observe])
        return ScoreTerms(reward=reward, info=jnp.concatenate([info, info]), valid=valid)

    @property
    def score_feature_names(self) -> tuple[str, ...]:
        return SENSOR_FEATURES

    def score_features(self, ctx: SensorBelief, node_belief: SensorPath) -> ScoreFeatures:
        """The features of every action at a node, [2N] each (both halves read the
        action's cell): ``reward`` and ``info`` (the score terms of ``score_form``),
        ``mean`` and ``std`` (the node's latent GP posterior at the cell), ``place``
        (1 for a placement, 0 for an observation) and ``sensor_distance`` (Euclidean
        distance in cells to the nearest cell a placed sensor blocks, the root's and the
        node path's; ``H + W`` when none is blocked)."""
        mean, var, cells_ok = self._node_posterior(ctx, node_belief)
        terms = self._terms(mean, var, cells_ok)
        blocked = (~cells_ok).reshape(self.height, self.width)
        distance, any_blocked = distance_to(blocked)
        distance = jnp.where(any_blocked, distance.reshape(self.num_cells), float(self.height + self.width))

        def both(x):  # the place half and the observe half read the same cell
            return jnp.concatenate([x, x])

        place = jnp.concatenate([jnp.ones_like(mean), jnp.zeros_like(mean)])
        values = {"reward": terms.reward, "info": terms.info, "mean": both(mean),
                  "std": both(jnp.sqrt(jnp.maximum(var, 0.0))), "place": place,
                  "sensor_distance": both(distance)}
        return ScoreFeatures(values, terms.valid)

    # ------------------------------------------------------------------ ExperimentHooks: diagnostics
    def action_class_features(self, belief: SensorBelief) -> Array:
        """``[2N, 3]`` features of every action at ``belief``: 1 for a placement, 0 for an
        observation; the latent GP posterior mean and std at the action's cell, both in units
        of the prior std ``sqrt(variance)`` (float32, as the belief holds them). What they
        leave out: where the cell lies (the grid's edge, the exclusion zones)."""
        scale = math.sqrt(self.variance)
        mean = belief.gp.mean / scale
        std = jnp.sqrt(jnp.maximum(belief.gp.var, 0.0)) / scale
        place = jnp.concatenate([jnp.ones_like(mean), jnp.zeros_like(mean)])
        return jnp.stack([place, jnp.concatenate([mean, mean]), jnp.concatenate([std, std])], axis=1)


def greedy_action(problem: SensorPlacement, belief: SensorBelief) -> Array:
    """The Greedy baseline: place a sensor at the valid cell of highest posterior mean.

    Returns -1 (no action) where no cell is valid or the best mean is not finite (a NaN
    belief), never a blocked cell; the public path (:class:`pajax.policies.FunctionPolicy`
    in :func:`pajax.episodes.run_episodes`) refuses the NaN belief, or the -1, naming the
    episode."""
    mean = jnp.where(belief.blocked, -jnp.inf, belief.gp.mean)
    best = jnp.argmax(mean).astype(jnp.int32)
    return jnp.where(jnp.isfinite(mean[best]), best, -1)
