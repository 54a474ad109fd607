"""Tree-depth measures of one search tree: ours, the paper's candidates, and the authors'.

The paper reports the "tree depth" of the first planning step (PA-POMCPOW 8.13, POMCPOW
3.61, POMCP 3.05) without defining it. Three measures of a :class:`pajax.search.tree.Tree`:

* :func:`true_depth`: the deepest observation node, the root at 0 (what
  :attr:`pajax.search.stats.SearchStats.max_depth` reports).
* :func:`levels`: the longest root-to-leaf path counting action *and* observation nodes,
  a lone root counting 1 (the convention of the authors' ``max_height``).
* :func:`authors_height`: the authors' measure, ``scripts/analyze_trees.jl`` at
  sisl/PA-POMCPOW.jl 67c56f1: ``max_height(d_tree.children, offset=d_tree.children[1][1]
  - 2)`` on ``D3Tree(info[:tree])``, re-implemented on the D3 children arrays that
  :func:`d3_children` lays out from our tree.

What ``max_height`` walks. POMCPOW.jl's ``D3Tree`` numbers the ``lenb`` belief nodes
first (1-based), then action node ``ba`` as ``lenb + ba``; a belief node's children are its
action nodes, an action node's its child belief nodes. ``d_tree.children[1][1]`` is the
root's first action node, ``lenb + 1``, so ``offset = lenb - 1`` and ``max_height`` goes
from a belief node to index ``(lenb + a) - offset = a + 1`` for each of its action nodes
``a``: to *belief node* ``a + 1``, which is not ``a``'s child (a chain happens to be walked
correctly). Each action id has one owner, so inside the belief nodes this pseudo-graph is
a tree; an index past ``lenb`` (an action id ``a >= lenb``) reads an *action* node's
children, belief ids ``b <= lenb``, whose next index ``b - offset <= 1`` is the root again
(``b = lenb``: the Julia recursion never ends, a StackOverflowError) or ``<= 0`` (a
BoundsError). The authors' POMCP call is commented out in the script; BasicPOMCP
materialises an action node for every valid action of every belief node, so the root's
action ids run far past ``lenb`` and the walk fails (see :func:`d3_children`).

How failures are reported: :func:`authors_height` never loops or crashes; it returns an
:class:`AuthorsHeight` with ``height=None`` and ``error="cycle"`` (the Julia recursion
would not terminate) or ``error="bounds"`` (Julia would throw a BoundsError), at the first
such step in Julia's own visiting order; ``strict=True`` raises
:class:`AuthorsHeightError` instead. Records count the failures (:func:`depth_measures`).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from pajax.checks import check_one_of
from pajax.search.tree import Tree

__all__ = ["LAYOUTS", "AuthorsHeight", "AuthorsHeightError", "authors_height", "d3_children", "depth_measures",
           "levels", "tree_height", "true_depth"]

LAYOUTS = ("pomcpow", "basicpomcp")


def _check_layout(layout: str) -> None:
    check_one_of(layout, "layout", LAYOUTS)


def _obs_children(tree: Tree, ha: int) -> list[int]:
    """The distinct child observation nodes of ``ha`` in first-appearance order."""
    return list(dict.fromkeys(tree.generated[ha]))


def _n_untried(tree: Tree, h: int) -> int:
    """Valid actions of ``h`` without a materialised child (POMCP's implicit children)."""
    return max(tree.n_valid[h] - len(tree.children[h]), 0)


def true_depth(tree: Tree) -> int:
    """The deepest observation node, the root at 0, by a walk from the root over the
    tree's children (not its stored depths); equals ``SearchStats.max_depth``."""
    deepest, frontier, depth = 0, [0], 0
    while frontier:
        deepest = depth
        frontier = [c for h in frontier for ha in tree.children[h] for c in _obs_children(tree, ha)]
        depth += 1
    return deepest


def levels(tree: Tree, layout: str = "pomcpow") -> int:
    """The longest root-to-leaf path counting action and observation nodes (a lone root
    is 1, root -> action -> observation is 3).

    ``layout="pomcpow"`` counts the materialised nodes; ``"basicpomcp"`` also the action
    nodes BasicPOMCP materialises for every valid action of a node (our POMCP holds
    untried actions implicitly): a node with an untried valid action is at least 2.
    """
    _check_layout(layout)
    height = [1] * tree.num_obs_nodes
    for h in range(tree.num_obs_nodes - 1, -1, -1):  # a child is created after its parent
        best = 0
        for ha in tree.children[h]:
            best = max(best, 1 + max((height[c] for c in _obs_children(tree, ha)), default=0))
        if layout == "basicpomcp" and _n_untried(tree, h) > 0:
            best = max(best, 1)
        height[h] = 1 + best
    return height[0]


class _BasicPOMCPChildren(Sequence):
    """BasicPOMCP's D3Tree children of our POMCP tree, computed per index on demand
    (``lenb`` times |A| action entries would not fit in memory on large grids)."""

    def __init__(self, tree: Tree):
        self.tree = tree
        self.lenb = tree.num_obs_nodes
        self.starts = np.concatenate([[0], np.cumsum(tree.n_valid, dtype=np.int64)]).tolist()
        self._valid: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return self.lenb + self.starts[-1]

    def _valid_actions(self, h: int) -> np.ndarray:
        if h not in self._valid:
            bits = self.tree.valid_bits[h]
            num = self.tree.num_actions
            self._valid[h] = (np.arange(num) if bits is None
                              else np.flatnonzero(np.unpackbits(bits)[:num]))
        return self._valid[h]

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(index)
        tree, lenb = self.tree, self.lenb
        if index < lenb:  # belief node index + 1: its block of action ids, shifted by lenb
            first = self.starts[index] + 1
            return list(range(first + lenb, first + lenb + tree.n_valid[index]))
        a = index - lenb  # 0-based BasicPOMCP action id
        h = bisect.bisect_right(self.starts, a) - 1
        action = int(self._valid_actions(h)[a - self.starts[h]])
        ha = tree.action_child.get((h, action))
        return [] if ha is None else [c + 1 for c in _obs_children(tree, ha)]


def d3_children(tree: Tree, layout: str = "pomcpow") -> Sequence[list[int]]:
    """Our tree laid out as a D3Tree's ``children``: ``children[i - 1]`` lists node ``i``'s
    children (1-based ids, as Julia's).

    ``layout="pomcpow"`` (POMCPOW.jl ``src/visualization.jl``; PA-POMCPOW's tree is
    POMCPOW's): belief nodes ``1..lenb`` in creation order (ours), node ``b``'s children
    its action nodes in insertion order shifted by ``lenb`` (``t.tried[b] .+ lenb``), then
    action node ``ba`` at ``lenb + ba`` with the distinct child belief nodes in first-
    appearance order (``unique(last(p) for p in t.generated[ba])``). A plain list.

    ``layout="basicpomcp"`` (BasicPOMCP.jl ``src/visualization.jl``), for our POMCP trees:
    belief nodes first, then BasicPOMCP's action ids, which it assigns when a belief node
    is created, one for each of its valid actions (``tree.valid_bits[h]`` /
    ``n_valid[h]``), consecutively, belief nodes in creation order; we order a block by
    action index (BasicPOMCP's follows ``actions(pomdp, ...)``: a Julia Set's order at the
    authors' root, (place, observe) per cell below); an action node's children are its
    child belief nodes (BasicPOMCP: a Set; here creation order), none if untried. A lazy
    sequence.
    """
    _check_layout(layout)
    if layout == "basicpomcp":
        return _BasicPOMCPChildren(tree)
    lenb = tree.num_obs_nodes
    children = [[ha + 1 + lenb for ha in tree.children[h]] for h in range(lenb)]
    children += [[c + 1 for c in _obs_children(tree, ha)] for ha in range(tree.num_action_nodes)]
    return children


def tree_height(children: Sequence[list[int]]) -> int:
    """The height (nodes on the longest path from node 1) of a D3 children array that is
    a tree, by following the ids themselves (no offset); ValueError if it is not a tree."""
    height: dict[int, int] = {}
    stack = [(1, False)]
    seen = set()
    while stack:
        node, done = stack.pop()
        kids = children[node - 1]
        if done:
            height[node] = 1 + max((height[k] for k in kids), default=0)
            continue
        if node in seen:
            raise ValueError(f"children: node {node} is reached twice (not a tree)")
        seen.add(node)
        stack.append((node, True))
        stack.extend((k, False) for k in kids)
    return height[1]


class AuthorsHeight(NamedTuple):
    """The result of :func:`authors_height`.

    Attributes:
        height: ``max_height``'s value, or ``None`` where the Julia call would not return.
        error: ``None``, ``"cycle"`` (the recursion re-enters an index it is inside: it
            never terminates) or ``"bounds"`` (an index outside ``1..len(children)``, or a
            root without children: a BoundsError).
        index: the offending index (1-based) where ``error`` is set, else ``None``.
        visited: distinct indices visited.
        past_beliefs: visited indices above ``num_belief_nodes`` (action nodes read as
            belief nodes), if that was given, else ``None``.
    """

    height: int | None
    error: str | None
    index: int | None
    visited: int
    past_beliefs: int | None


class AuthorsHeightError(ValueError):
    """``max_height`` would not return (``strict=True``); ``kind`` is "cycle" or "bounds"."""

    def __init__(self, kind: str, index: int | None):
        what = "never terminates" if kind == "cycle" else "throws a BoundsError"
        super().__init__(f"children: the authors' max_height {what} (index {index})")
        self.kind, self.index = kind, index


def authors_height(children: Sequence[list[int]], *, num_belief_nodes: int | None = None,
                   strict: bool = False) -> AuthorsHeight:
    """``max_height(children, offset=children[1][1] - 2)`` of ``scripts/analyze_trees.jl``:
    ``max_height(d) = 1 + max(max_height(c - offset) for c in children[d])`` (0 for no
    children) from ``d = 1``, iteratively, in the Julia recursion's visiting order.

    Args:
        children: D3 children (``children[i - 1]`` of node ``i``), e.g.
            :func:`d3_children`.
        num_belief_nodes: ``lenb``, to count the indices read past the belief nodes.
        strict: raise :class:`AuthorsHeightError` where the Julia call would not return.

    Returns:
        :class:`AuthorsHeight` (``height=None`` with the error where it would not).
    """
    size = len(children)

    def fail(kind, index, visited):
        if strict:
            raise AuthorsHeightError(kind, index)
        past = None if num_belief_nodes is None else sum(1 for d in visited if d > num_belief_nodes)
        return AuthorsHeight(None, kind, index, len(visited), past)

    if size == 0 or not children[0]:
        return fail("bounds", 1, set())
    offset = children[0][0] - 2
    height: dict[int, int] = {}
    on_stack = {1}
    stack = [(1, iter(children[0]), 0)]  # (index, its remaining children, best child height)
    while stack:
        node, kids, best = stack[-1]
        child = next(kids, None)
        if child is None:
            stack.pop()
            on_stack.discard(node)
            height[node] = best + 1
            if stack:
                parent, pkids, pbest = stack[-1]
                stack[-1] = (parent, pkids, max(pbest, best + 1))
            continue
        d = child - offset
        if d in height:  # finished before (in-degree > 1 cannot loop: see the module docstring)
            stack[-1] = (node, kids, max(best, height[d]))
            continue
        if d in on_stack:
            return fail("cycle", d, set(height) | on_stack)
        if not 1 <= d <= size:
            return fail("bounds", d, set(height) | on_stack)
        on_stack.add(d)
        stack.append((d, iter(children[d - 1]), 0))
    past = None if num_belief_nodes is None else sum(1 for d in height if d > num_belief_nodes)
    return AuthorsHeight(height[1], None, None, len(height), past)


def depth_measures(tree: Tree, layout: str = "pomcpow") -> dict:
    """The three measures of one tree as JSON figures: ``true_depth``, ``levels``,
    ``authors_height`` (``None`` if the authors' walk fails), ``authors_error``,
    ``authors_index``, ``authors_past_beliefs`` (indices read past the belief nodes),
    ``layout``, and the tree's node counts."""
    _check_layout(layout)
    result = authors_height(d3_children(tree, layout), num_belief_nodes=tree.num_obs_nodes)
    return {
        "layout": layout,
        "true_depth": true_depth(tree),
        "levels": levels(tree, layout),
        "authors_height": result.height,
        "authors_error": result.error,
        "authors_index": result.index,
        "authors_past_beliefs": result.past_beliefs,
        "belief_nodes": tree.num_obs_nodes,
        "action_nodes": tree.num_action_nodes if layout == "pomcpow" else int(sum(tree.n_valid)),
    }
