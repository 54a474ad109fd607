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

**Modules.** One concept each; :class:`Wildfire` (``task.py``: settings, initial state,
the real and simulated step) mixes in the others' methods: ``state.py`` (cell codes,
:class:`WildfireState`), ``dynamics.py`` (fire spread, clearing, breaches, the zones),
``observation.py`` (the wind measurement and the observation codec), ``belief.py``
(:class:`WildfireBelief`, the Kalman update), ``rollout.py`` (the fast rollout),
``scores.py`` (PA-POMCPOW's score terms and features, the authors' form included) and
``expert.py`` (:func:`expert_action`). Every name is importable from this package.
"""

from pajax.tasks.wildfire.belief import WildfireBelief
from pajax.tasks.wildfire.dynamics import CLEAR_TIMINGS, STENCILS, stencil_mask
from pajax.tasks.wildfire.expert import expert_action
from pajax.tasks.wildfire.observation import HEADER_BYTES, NOISE_DIRECTIONS, WildfireObs
from pajax.tasks.wildfire.rollout import ROLLOUT_POLICIES, RolloutNoise
from pajax.tasks.wildfire.scores import SCORE_FORMS, WILDFIRE_FEATURES
from pajax.tasks.wildfire.state import NUM_ZONES, WildfireState, decode_cells, encode_cells, episode_loss
from pajax.tasks.wildfire.task import Wildfire

__all__ = [
    "CLEAR_TIMINGS",
    "HEADER_BYTES",
    "NOISE_DIRECTIONS",
    "NUM_ZONES",
    "ROLLOUT_POLICIES",
    "RolloutNoise",
    "SCORE_FORMS",
    "STENCILS",
    "WILDFIRE_FEATURES",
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
