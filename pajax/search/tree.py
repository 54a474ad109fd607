"""Host-side search trees: flat per-node records indexed by integer node id.

One :class:`Tree` per episode, the same for every planner; what a planner keeps per node
beyond the visit statistics (PA-POMCPOW: node beliefs, E(h) sets, refill cursors) is its
own object, ``Tree.extra`` (made by its ``PlannerParts.tree_data``). Observation (belief)
nodes ``h`` and action nodes ``ha`` have separate id spaces; the root is observation node
0. As in POMCPOW.jl, every per-node quantity is an entry of a flat container indexed by
node id. The containers are Python lists (amortised doubling), not
NumPy arrays: the search reads and writes single entries from Python, where a list is ~3x
faster than a NumPy scalar access; :meth:`Tree.arrays` exports NumPy arrays.

States, observations and rewards do not live in the tree. They live in a :class:`RowStore`
shared by the B trees of one lockstep search: every batched call appends one row per tree,
and a tree refers to rows by id (a POMCPOW node's particle collection is a list of row ids
with cumulative weights).

Virtual visits (tree-parallel search, ``tree_parallel > 1``): a simulation that descends
through ``(h, ha)`` adds one in-flight visit to ``n(ha)`` and ``N(h)``, removed when its
backup lands. The selection and widening rules read the counts through :meth:`Tree.visits`,
:meth:`Tree.child_visits` and :meth:`Tree.action_visits`, which include them; ``n``, ``v``
and ``total_n`` stay the real statistics. A virtual visit leaves ``v`` unchanged (it counts
as a visit of the child's current mean, as the "unobserved samples" of WU-UCT, Liu et al.,
ICLR 2020): it is pessimistic in the exploration bonus only, so no return scale is
assumed, and an untried child (n = 0, UCB score +inf) counts as tried once, so a
concurrent simulation takes another one.
"""

from __future__ import annotations

import bisect
import math
from typing import Any, Generic, TypeVar

import jax
import numpy as np

__all__ = ["Tree", "RowStore", "Rows", "HostRandom", "is_valid_action", "uniform_valid_action_host"]


class HostRandom:
    """A per-tree host random stream: NumPy ``Generator`` uniforms, drawn in blocks.

    Args:
        seed: entropy for ``np.random.default_rng`` (e.g. the words of a JAX key).
    """

    _BLOCK = 2048

    def __init__(self, seed):
        self._gen = np.random.default_rng(seed)
        self._buf: list[float] = []
        self._pos = 0

    def uniform(self) -> float:
        """One draw from U[0, 1)."""
        if self._pos == len(self._buf):
            self._buf = self._gen.random(self._BLOCK).tolist()
            self._pos = 0
        u = self._buf[self._pos]
        self._pos += 1
        return u

    def below(self, n: int) -> int:
        """A uniform integer in ``[0, n)``."""
        return min(int(self.uniform() * n), n - 1)


def is_valid_action(bits: np.ndarray | None, action: int) -> bool:
    """Whether ``action`` is set in a ``np.packbits`` mask (``None``: every action is valid)."""
    if bits is None:
        return True
    return bool((bits[action >> 3] >> (7 - (action & 7))) & 1)


def uniform_valid_action_host(
    rng: HostRandom, bits: np.ndarray | None, num_actions: int, n_valid: int, exclude=None
) -> int:
    """A uniform action among the valid ones not in ``exclude`` (a container); -1 if none.

    Rejection sampling while that is cheap, an explicit list otherwise; both exact.
    """
    n_excluded = 0 if exclude is None else len(exclude)
    if n_valid - n_excluded <= 0:
        return -1
    if 4 * (n_valid - n_excluded) >= n_valid:
        for _ in range(64):
            a = rng.below(num_actions)
            if is_valid_action(bits, a) and (exclude is None or a not in exclude):
                return a
    mask = np.ones(num_actions, bool) if bits is None else np.unpackbits(bits)[:num_actions].astype(bool)
    if exclude:
        mask[np.fromiter(exclude, np.int64)] = False
    choices = np.flatnonzero(mask)
    if choices.size == 0:
        return -1
    return int(choices[rng.below(choices.size)])


class RowStore:
    """Rows of pytrees appended B at a time (NumPy leaves, capacity doubles).

    Args:
        example: a pytree of arrays with a leading batch axis ``[B, ...]``; fixes the
            structure, the per-row shapes and dtypes.
    """

    def __init__(self, example: Any, capacity: int = 1024):
        leaves, self._treedef = jax.tree_util.tree_flatten(example)
        self._leaves = [np.zeros((capacity,) + np.shape(x)[1:], np.asarray(x).dtype) for x in leaves]
        self.size = 0

    def append(self, batch: Any) -> int:
        """Appends the ``B`` rows of ``batch``; returns the id of the first."""
        leaves = jax.tree_util.tree_leaves(batch)
        count = np.shape(leaves[0])[0]
        start = self.size
        if start + count > self._leaves[0].shape[0]:
            self._grow(start + count)
        for store, leaf in zip(self._leaves, leaves):
            store[start : start + count] = leaf
        self.size = start + count
        return start

    def _grow(self, needed: int) -> None:
        capacity = self._leaves[0].shape[0]
        while capacity < needed:
            capacity *= 2
        grown = []
        for store in self._leaves:
            new = np.zeros((capacity,) + store.shape[1:], store.dtype)
            new[: self.size] = store[: self.size]
            grown.append(new)
        self._leaves = grown

    def gather(self, rows: np.ndarray) -> Any:
        """The pytree of rows ``rows`` ([K] int) stacked: leaves ``[K, ...]``."""
        return jax.tree_util.tree_unflatten(self._treedef, [store[rows] for store in self._leaves])

    def row(self, row: int) -> Any:
        """One row as a pytree of NumPy arrays."""
        return jax.tree_util.tree_unflatten(self._treedef, [store[row] for store in self._leaves])


class Rows:
    """Host store of simulation rows (state, observation, reward, terminal) of B trees."""

    def __init__(self, states, obs):
        self.states = RowStore(states)
        self.obs = RowStore(obs)
        self.reward: list[float] = []
        self.terminal: list[bool] = []

    def append(self, states, obs, reward, terminal) -> int:
        row0 = self.states.append(states)
        self.obs.append(obs)
        self.reward.extend(np.asarray(reward, np.float64).tolist())
        self.terminal.extend(np.asarray(terminal, bool).tolist())
        return row0


X = TypeVar("X")


class Tree(Generic[X]):
    """The tree of one episode's search (see the module docstring).

    Observation-node fields (index ``h``): ``total_n``, ``children`` (action-node ids in
    insertion order), ``depth``, ``parent`` (action node, -1 at the root), ``obs_row`` (row
    of the node's observation, -1 at the root), ``valid_bits``/``n_valid`` (the node's action
    set: packed mask, ``None`` = all), ``particles``/``cum_weights`` (POMCPOW (s', r) rows).
    Action-node fields (index ``ha``): ``n``, ``v``, ``action``, ``node`` (parent h),
    ``generated`` (child h per generated observation, repeats kept), ``n_obs_children``.
    Lookups: ``action_child[(h, a)] -> ha``, ``obs_child[(ha, obs_key)] -> h``.
    ``extra``: the planner's own data of this tree (``None`` for POMCP and POMCPOW;
    PA-POMCPOW's :class:`pajax.search.prioritized.PANodes`), which the tree never reads.
    """

    def __init__(self, num_actions: int, root_valid_bits, root_n_valid: int, virtual_visits: bool = False,
                 extra: X = None):
        self.num_actions = num_actions
        self.virtual_visits = bool(virtual_visits)
        self.virtual_n: dict[int, int] = {}  # ha -> in-flight visits (virtual_visits only)
        self.virtual_total: dict[int, int] = {}  # h -> in-flight visits through h
        self.total_n: list[int] = []
        self.children: list[list[int]] = []
        self.depth: list[int] = []
        self.parent: list[int] = []
        self.obs_row: list[int] = []
        self.valid_bits: list[np.ndarray | None] = []
        self.n_valid: list[int] = []
        self.particles: list[list[int]] = []
        self.cum_weights: list[list[float]] = []
        self.n: list[int] = []
        self.v: list[float] = []
        self.action: list[int] = []
        self.node: list[int] = []
        self.generated: list[list[int]] = []
        self.n_obs_children: list[int] = []
        self.action_child: dict[tuple[int, int], int] = {}
        self.obs_child: dict[tuple[int, Any], int] = {}
        self.extra: X = extra
        self.add_obs_node(-1, -1, root_valid_bits, root_n_valid)

    @property
    def num_obs_nodes(self) -> int:
        return len(self.total_n)

    @property
    def num_action_nodes(self) -> int:
        return len(self.n)

    def add_obs_node(self, parent: int, obs_row: int, valid_bits, n_valid: int) -> int:
        """A new observation node under action node ``parent``; returns its id."""
        h = len(self.total_n)
        self.total_n.append(0)
        self.children.append([])
        self.depth.append(0 if parent < 0 else self.depth[self.node[parent]] + 1)
        self.parent.append(parent)
        self.obs_row.append(obs_row)
        self.valid_bits.append(valid_bits)
        self.n_valid.append(int(n_valid))
        self.particles.append([])
        self.cum_weights.append([])
        return h

    def add_action_node(self, h: int, action: int, init_v: float = 0.0) -> int:
        """A new child of ``h`` for ``action`` (n = 0, v = ``init_v``); returns its id."""
        ha = len(self.n)
        self.n.append(0)
        self.v.append(float(init_v))
        self.action.append(int(action))
        self.node.append(h)
        self.generated.append([])
        self.n_obs_children.append(0)
        self.children[h].append(ha)
        self.action_child[(h, int(action))] = ha
        return ha

    # ------------------------------------------------------------------ particles
    def push_particle(self, h: int, row: int, weight: float) -> None:
        """Adds the (s', r) of ``row`` to node ``h`` with ``weight`` (cumulative, O(1))."""
        cum = self.cum_weights[h]
        cum.append((cum[-1] if cum else 0.0) + float(weight))
        self.particles[h].append(row)

    def sample_particle(self, h: int, rng: HostRandom) -> int:
        """A row of ``h``'s collection drawn by weight (binary search on the cumulative
        weights); if every weight is 0, the last row."""
        cum = self.cum_weights[h]
        total = cum[-1]
        if not total > 0.0:
            return self.particles[h][-1]
        i = bisect.bisect_right(cum, rng.uniform() * total)
        return self.particles[h][min(i, len(cum) - 1)]

    # ------------------------------------------------------------------ visit counts
    def add_virtual_visit(self, h: int, ha: int) -> None:
        """A simulation descends through ``(h, ha)``: one in-flight visit of ``n(ha)`` and
        ``N(h)`` until :meth:`backup` of its path (no-op unless ``virtual_visits``)."""
        if self.virtual_visits:
            self.virtual_n[ha] = self.virtual_n.get(ha, 0) + 1
            self.virtual_total[h] = self.virtual_total.get(h, 0) + 1

    def _remove_virtual_visits(self, path: list[tuple[int, int, float]]) -> None:
        for h, ha, _ in path:
            for counts, key in ((self.virtual_n, ha), (self.virtual_total, h)):
                left = counts[key] - 1
                if left:
                    counts[key] = left
                else:
                    del counts[key]

    def visits(self, h: int) -> int:
        """N(h), in-flight virtual visits included."""
        return self.total_n[h] + self.virtual_total.get(h, 0)

    def action_visits(self, ha: int) -> int:
        """n(ha), in-flight virtual visits included."""
        return self.n[ha] + self.virtual_n.get(ha, 0)

    def child_visits(self, h: int):
        """``(n, N)``: the visit counts of ``h``'s children (indexable by their ids) and
        N(h), in-flight virtual visits included (``self.n`` itself when none pass ``h``)."""
        extra = self.virtual_total.get(h, 0)
        if not extra:
            return self.n, self.total_n[h]
        n, virtual = self.n, self.virtual_n
        return {ha: n[ha] + virtual.get(ha, 0) for ha in self.children[h]}, self.total_n[h] + extra

    # ------------------------------------------------------------------ backup
    def backup(self, path: list[tuple[int, int, float]], value: float, discount: float, skip_neg_inf: bool) -> None:
        """Back ``value`` up a simulated ``path`` of ``(h, ha, r)``, deepest last.

        ``R = r + gamma R`` per level; ``n[ha] += 1``, ``total_n[h] += 1`` and the running
        mean ``v[ha] += (R - v[ha]) / n[ha]`` (skipped where ``v == -inf`` if ``skip_neg_inf``).
        The path's virtual visits (:meth:`add_virtual_visit`) are removed.
        """
        if self.virtual_visits:
            self._remove_virtual_visits(path)
        n, v, total_n = self.n, self.v, self.total_n
        ret = value
        for h, ha, r in reversed(path):
            ret = r + discount * ret
            n[ha] += 1
            total_n[h] += 1
            if not (skip_neg_inf and v[ha] == -math.inf):
                v[ha] += (ret - v[ha]) / n[ha]

    # ------------------------------------------------------------------ export
    def root_values(self) -> dict[str, np.ndarray]:
        """Root children: ``action`` [K], ``n`` [K], ``q`` [K] in insertion order."""
        kids = self.children[0]
        return {
            "action": np.asarray([self.action[k] for k in kids], np.int64),
            "n": np.asarray([self.n[k] for k in kids], np.int64),
            "q": np.asarray([self.v[k] for k in kids], np.float64),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The tree as NumPy arrays (for plotting and invariant checks)."""
        return {
            "obs_total_n": np.asarray(self.total_n, np.int64),
            "obs_depth": np.asarray(self.depth, np.int64),
            "obs_parent": np.asarray(self.parent, np.int64),
            "act_n": np.asarray(self.n, np.int64),
            "act_v": np.asarray(self.v, np.float64),
            "act_action": np.asarray(self.action, np.int64),
            "act_node": np.asarray(self.node, np.int64),
        }
