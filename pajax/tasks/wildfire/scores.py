"""PA-POMCPOW's score terms and features of every action at a node belief (package
docstring, "PA-POMCPOW scores"): the paper's shaped reward and wind information gain, or
the authors' ``action_values`` (``score_form="authors"``).

:class:`WildfireScores` is mixed into :class:`~pajax.tasks.wildfire.task.Wildfire`.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

from pajax.checks import check
from pajax.grids import distance_to
from pajax.scoring import ScoreFeatures, ScoreTerms
from pajax.tasks.wildfire.belief import WildfireBelief
from pajax.tasks.wildfire.expert import expert_action
from pajax.tasks.wildfire.state import decode_cells
from pajax.types import Array

__all__ = ["SCORE_FORMS", "WILDFIRE_FEATURES", "WildfireScores"]

SCORE_FORMS = ("paper", "authors")
WILDFIRE_FEATURES = ("reward", "info", "fire_distance", "zone_distance", "noise_std")


class WildfireScores:
    """Distances to the fire and the zones, and the score terms and features built on them."""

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
        check(not self.expert_candidate, "expert_candidate",
              "lifts the Expert's action in score_terms (the paper score family); a learned score's features "
              "have no such entry")
        terms, parts = self._score_parts(node_belief)
        return ScoreFeatures({"reward": terms.reward, "info": terms.info, **parts}, terms.valid)
