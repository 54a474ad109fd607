"""pajax.experiment.depth on hand-built trees of known depth, and the authors' max_height
against a literal transcription of the Julia recursion (scripts/analyze_trees.jl)."""

import jax
import numpy as np
import pytest

from pajax.experiment import depth
from pajax.problems import Tiger
from pajax.search import POMCPConfig, POMCPOWConfig, plan
from pajax.search.tree import Tree


def _obs(tree: Tree, ha: int, valid_bits=None, n_valid=None) -> int:
    """A new observation node under ``ha`` (as the planners make one)."""
    h = tree.add_obs_node(ha, -1, valid_bits, tree.num_actions if n_valid is None else n_valid)
    tree.generated[ha].append(h)
    tree.n_obs_children[ha] += 1
    return h


# ---------------------------------------------------------------------- the Julia recursion, transcribed
class _NeverReturns(Exception):
    """The recursion is deeper than there are nodes: it repeats an index forever."""


def _julia_max_height(tree, d=1, offset=0, _calls=0):
    """``max_height`` of analyze_trees.jl, line by line (``tree[d]`` 1-based)."""
    if _calls > len(tree):
        raise _NeverReturns
    if not 1 <= d <= len(tree):
        raise IndexError(d)  # Julia: BoundsError
    children = tree[d - 1]
    max_depth = 0
    for child in children:
        d = child - offset
        depth_ = _julia_max_height(tree, d=d, offset=offset, _calls=_calls + 1)
        if depth_ > max_depth:
            max_depth = depth_
    max_depth = max_depth + 1
    return max_depth


def _julia_height(children):
    """``(height, error)`` of the script's call ``max_height(c, offset=c[1][1] - 2)``."""
    try:
        offset = children[0][0] - 2
    except IndexError:
        return None, "bounds"
    try:
        return _julia_max_height(list(children), offset=offset), None
    except _NeverReturns:
        return None, "cycle"
    except IndexError:
        return None, "bounds"


# ---------------------------------------------------------------------- hand-built trees
def test_chain():
    tree = Tree(5, None, 5)
    ha0 = tree.add_action_node(0, 1)
    h1 = _obs(tree, ha0)
    ha1 = tree.add_action_node(h1, 2)
    _obs(tree, ha1)
    assert depth.true_depth(tree) == 2
    assert depth.levels(tree) == 5  # root, a, o, a, o
    children = depth.d3_children(tree)
    # lenb = 3: beliefs 1..3, actions 4..5.
    assert children == [[4], [5], [], [2], [3]]
    assert depth.tree_height(children) == 5
    # offset = 4 - 2 = 2: belief 1 -> 4 - 2 = 2 -> 5 - 2 = 3: a chain is walked right.
    assert depth.authors_height(children) == (3, None, None, 3, None)


def _bushy(with_leaf_action: bool) -> Tree:
    tree = Tree(4, None, 4)
    ha0 = tree.add_action_node(0, 0)
    h1 = _obs(tree, ha0)
    h2 = _obs(tree, ha0)
    tree.generated[ha0].append(h1)  # a repeated observation
    ha1 = tree.add_action_node(0, 1)
    _obs(tree, ha1)
    tree.add_action_node(0, 2)  # tried, no observation yet
    ha3 = tree.add_action_node(h2, 0)
    h4 = _obs(tree, ha3)
    if with_leaf_action:
        tree.add_action_node(h4, 3)
    return tree


def test_bushy_tree():
    tree = _bushy(False)
    assert depth.true_depth(tree) == 2
    assert depth.levels(tree) == 5
    children = depth.d3_children(tree)
    # Beliefs 1..5 (h0..h4), actions 6..9 (ha0..ha3); ha0's children unique, in order.
    assert children == [[6, 7, 8], [], [9], [], [], [2, 3], [4], [], [5]]
    assert depth.tree_height(children) == 5
    # offset 4: 1 -> {2, 3, 4}; 3 -> 9 - 4 = 5 (no children): height 3.
    assert depth.authors_height(children).height == 3


def test_index_past_the_belief_nodes_is_a_bounds_error():
    tree = _bushy(True)  # h4 gets action node 5 (1-based): index 5 + 1 = 6 > lenb = 5
    assert depth.levels(tree) == 6 and depth.true_depth(tree) == 2
    children = depth.d3_children(tree)
    result = depth.authors_height(children, num_belief_nodes=5)
    # 1 -> 3 -> 5 -> 10 - 4 = 6: action node 1's children [2, 3] -> 2 - 4 = -2.
    assert result.height is None and result.error == "bounds" and result.index == -2
    assert result.past_beliefs == 1
    assert _julia_height(children) == (None, "bounds")
    with pytest.raises(depth.AuthorsHeightError, match="BoundsError") as err:
        depth.authors_height(children, strict=True)
    assert err.value.kind == "bounds"


def test_pseudo_graph_differs_from_the_tree():
    tree = Tree(3, None, 3)
    ha0 = tree.add_action_node(0, 0)
    _obs(tree, ha0)
    _obs(tree, ha0)
    h3 = _obs(tree, ha0)
    ha1 = tree.add_action_node(h3, 1)
    _obs(tree, ha1)
    assert depth.true_depth(tree) == 2 and depth.levels(tree) == 5
    children = depth.d3_children(tree)
    assert children == [[6], [], [], [7], [], [2, 3, 4], [5]]
    # offset 4: root -> action 1 read as belief 2, a leaf: 2, though the tree's deepest
    # path root -> h3 -> h4 holds 3 belief nodes.
    assert depth.authors_height(children).height == 2
    assert _julia_height(children) == (2, None)


def test_walk_back_to_the_root_never_returns():
    tree = Tree(3, None, 3)
    ha0 = tree.add_action_node(0, 0)
    tree.add_action_node(0, 1)
    tree.add_action_node(0, 2)
    _obs(tree, ha0)
    children = depth.d3_children(tree)
    assert children == [[3, 4, 5], [], [2], [], []]
    # offset 1: 1 -> 2 (leaf), 3 = action 1 -> belief 2 - 1 = 1, the root again.
    result = depth.authors_height(children)
    assert result.error == "cycle" and result.index == 1 and result.height is None
    assert _julia_height(children) == (None, "cycle")
    with pytest.raises(depth.AuthorsHeightError, match="never terminates"):
        depth.authors_height(children, strict=True)


def test_root_without_children_is_a_bounds_error():
    tree = Tree(2, None, 2)
    assert depth.true_depth(tree) == 0 and depth.levels(tree) == 1
    assert depth.authors_height(depth.d3_children(tree)).error == "bounds"
    assert depth.tree_height(depth.d3_children(tree)) == 1


def test_pomcp_tree_with_implicit_untried_actions():
    root_valid = np.packbits(np.array([1, 0, 1, 1], bool))  # actions 0, 2, 3
    tree = Tree(4, root_valid, 3)
    ha0 = tree.add_action_node(0, 2)  # the only tried root action
    _obs(tree, ha0, None, 4)  # its child, all four actions valid (untried)
    assert depth.true_depth(tree) == 1
    assert depth.levels(tree, "pomcpow") == 3  # root, a, o
    assert depth.levels(tree, "basicpomcp") == 4  # ... and an (untried) action node below o
    children = depth.d3_children(tree, "basicpomcp")
    # lenb = 2; root's actions 0, 2, 3 are ids 1..3, h1's 0..3 are ids 4..7; (root, 2) = id 2.
    assert list(children) == [[3, 4, 5], [6, 7, 8, 9], [], [2], [], [], [], [], []]
    assert len(children) == 9
    assert depth.tree_height(list(children)) == 4
    # offset 1: 1 -> 2 (h1: its actions are leaves), 3 (id 1: leaf), 4 = id 2 -> 2 - 1 = 1.
    result = depth.authors_height(children)
    assert result.error == "cycle" and result.index == 1
    assert _julia_height(list(children)) == (None, "cycle")
    pomcpow = depth.d3_children(tree, "pomcpow")
    assert pomcpow == [[3], [], [2]]
    assert depth.authors_height(pomcpow).height == 2


def test_bad_layout_names_the_field():
    with pytest.raises(ValueError, match="layout"):
        depth.d3_children(Tree(2, None, 2), "d3")


# ---------------------------------------------------------------------- random trees
def _random_tree(rng, num_actions=6, steps=40) -> Tree:
    """A tree grown by random widening steps (any shape a planner could make, and more)."""
    tree = Tree(num_actions, None, num_actions)
    for _ in range(steps):
        if rng.random() < 0.45 or tree.num_action_nodes == 0:
            h = int(rng.integers(tree.num_obs_nodes))
            bits = tree.valid_bits[h]
            valid = range(num_actions) if bits is None else np.flatnonzero(np.unpackbits(bits)[:num_actions])
            free = [int(a) for a in valid if (h, int(a)) not in tree.action_child]
            if free:
                tree.add_action_node(h, int(rng.choice(free)))
        else:
            ha = int(rng.integers(tree.num_action_nodes))
            if tree.generated[ha] and rng.random() < 0.3:
                tree.generated[ha].append(int(rng.choice(tree.generated[ha])))  # a repeat
            else:
                n_valid = int(rng.integers(1, num_actions + 1))
                mask = np.zeros(num_actions, bool)
                mask[rng.choice(num_actions, n_valid, replace=False)] = True
                bits = None if n_valid == num_actions else np.packbits(mask)
                _obs(tree, ha, bits, n_valid)
    return tree


@pytest.mark.parametrize("layout", depth.LAYOUTS)
def test_authors_height_equals_the_julia_recursion_on_random_trees(layout):
    rng = np.random.default_rng(7)
    outcomes = set()
    for _ in range(300):
        tree = _random_tree(rng, steps=int(rng.integers(1, 40)))
        children = list(depth.d3_children(tree, layout))
        result = depth.authors_height(children)
        assert (result.height, result.error) == _julia_height(children)
        outcomes.add(result.error)
        assert depth.true_depth(tree) == max(tree.depth)
        assert depth.levels(tree, layout) == depth.tree_height(children)
    assert outcomes == {None, "cycle", "bounds"}  # every case occurred


@pytest.mark.parametrize("config, layout", [
    (POMCPOWConfig(tree_queries=80, max_depth=6, k_observation=2.0), "pomcpow"),
    (POMCPConfig(tree_queries=80, max_depth=6), "basicpomcp"),
])
def test_measures_of_real_searches(config, layout):
    problem = Tiger(num_extra_actions=3)
    keys = jax.random.split(jax.random.key(4), 3)
    beliefs = np.full((3, 2), 0.5, np.float32)
    _, stats = plan(problem, config, keys, beliefs, keep_tree=True)
    for s in stats:
        tree = s.tree
        assert depth.true_depth(tree) == s.max_depth
        children = list(depth.d3_children(tree, layout))
        assert depth.levels(tree, layout) == depth.tree_height(children)
        result = depth.authors_height(children)
        assert (result.height, result.error) == _julia_height(children)
        measures = depth.depth_measures(tree, layout)
        assert measures["true_depth"] == s.max_depth and measures["authors_error"] == result.error
