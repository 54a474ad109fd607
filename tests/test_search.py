"""POMCP, POMCPOW and PA-POMCPOW: decisions, invariants, determinism, errors, tracing."""

import dataclasses
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shared import reset_batch

from pajax.episodes import run_episodes
from pajax.problems import Tiger
from pajax.problems.tiger import LISTEN, OPEN_LEFT, OPEN_RIGHT
from pajax.scoring import ScoreTerms
from pajax.search import (
    PAPOMCPOWConfig,
    POMCPConfig,
    POMCPOWConfig,
    PrioritySelection,
    SubsetSelection,
    UntriedRule,
    plan,
)

# Tiger with gamma = 0.5 and listening rollouts: with the classic gamma = 0.95 the optimal
# margin between opening after 3 consistent listens and listening once more is ~2 reward
# units (float64 value iteration), below what 1,000 UCT simulations resolve; at gamma = 0.5
# it is ~5.6 and the search resolves it (listen at the uniform belief by ~45).
DECISION_TIGER = Tiger(gamma=0.5, rollout_listen=True)
# PA-POMCPOW decides on the same Tiger with 50 useless no-ops (53 actions) and a small E(h),
# so the decision depends on the scores. Normalised terms at the uniform belief: reward 1
# for listen and the no-ops, -1 for the doors; info 1 for listen, -1 for the rest. So the
# subset method (Lambda = 0, 0.5) takes {one action of reward 1, listen} and never a door;
# after 3 "left" listens (P(left) = 0.9945: open right 1, listen and no-ops 0.809, open
# left -1 in reward) it takes {open right, listen}. The priority method (lambda = 1, narrow
# widening) orders listen, then the no-ops at the uniform belief, and listen, open right,
# no-ops after 3 listens.
DECISION_TIGER_WIDE = Tiger(gamma=0.5, rollout_listen=True, num_extra_actions=50)
# One batch of 12 episodes for the Tiger tests whose point does not depend on the batch:
# tests/test_tree_parallel.py searches the same problems with 12 slots (3 trees x 4
# workers), so both files share one set of compiled calls per problem and planner.
TIGER_BATCH = 12
# The Tiger of tests/test_tree_parallel.py (20 useless no-ops).
WIDE_TIGER = Tiger(num_extra_actions=20)
PLANNERS = {
    "pomcp": POMCPConfig(c=50.0),
    "pomcpow": POMCPOWConfig(c=50.0),
    "pa_subset": PAPOMCPOWConfig(c=50.0, lambdas=(0.0, 0.5), tree_queries=300),
    "pa_priority": PAPOMCPOWConfig(c=50.0, lambdas=(1.0,), selection=PrioritySelection(chunk=2),
                                   k_action=1.0, alpha_action=0.25, tree_queries=300),
}


def _belief_after_listens(n, batch):
    b = np.array([0.5, 0.5])
    for _ in range(n):  # each listen heard the tiger on the left
        b = b * np.array([0.85, 0.15])
        b = b / b.sum()
    return jnp.asarray(np.tile(np.asarray(b, np.float32), (batch, 1)))  # NumPy: no compile per batch


def _keys(batch, seed=0):
    return jax.random.split(jax.random.key(seed), batch)


@pytest.mark.parametrize("name", list(PLANNERS))
def test_tiger_listens_then_opens_the_correct_door(name):
    config = PLANNERS[name]
    problem = DECISION_TIGER_WIDE if name.startswith("pa_") else DECISION_TIGER
    batch = TIGER_BATCH
    actions, stats = plan(problem, config, _keys(batch), _belief_after_listens(0, batch))
    assert np.all(actions == LISTEN), actions
    assert all(s.simulations == config.tree_queries for s in stats)
    roots = [s.root_actions.tolist() for s in stats]
    if name == "pa_subset":
        assert all(len(r) == 2 and LISTEN in r and not {OPEN_LEFT, OPEN_RIGHT} & set(r) for r in roots), roots
    elif name == "pa_priority":
        assert all(r == [LISTEN] + list(range(3, 2 + len(r))) for r in roots), roots
    actions, stats = plan(problem, config, _keys(batch, 1), _belief_after_listens(3, batch))
    assert np.all(actions == OPEN_RIGHT), actions
    roots = [s.root_actions.tolist() for s in stats]
    if name == "pa_subset":
        assert all(sorted(r) == [LISTEN, OPEN_RIGHT] for r in roots), roots
    elif name == "pa_priority":
        assert all(r == [LISTEN, OPEN_RIGHT] + list(range(3, 1 + len(r))) for r in roots), roots


def _check_counts(tree):
    arr = tree.arrays()
    sums = np.zeros(tree.num_obs_nodes, np.int64)
    np.add.at(sums, arr["act_node"], arr["act_n"])
    np.testing.assert_array_equal(sums, arr["obs_total_n"])


def _listen_value(steps, gamma):
    return -sum(gamma**t for t in range(steps))


@pytest.mark.parametrize("config", [POMCPConfig(c=5.0, tree_queries=400, max_depth=6),
                                    POMCPOWConfig(c=5.0, tree_queries=400, max_depth=6)])
def test_invariants_counts_and_q_is_mean_of_backed_up_returns(config):
    """N(h) = sum of its children's n; for a listen node (reward -1, deterministic
    listening rollouts) n*Q = sum of the returns backed up = -n + gamma * sum over its
    children h' of (rollout value at h''s creation + the returns through h')."""
    tiger = DECISION_TIGER
    _, stats = plan(tiger, config, _keys(TIGER_BATCH), _belief_after_listens(1, TIGER_BATCH), keep_tree=True)
    depth = config.depth(tiger.discount)
    for s in stats:
        tree = s.tree
        _check_counts(tree)
        assert tree.total_n[0] == config.tree_queries
        through = [sum(tree.n[a] * tree.v[a] for a in tree.children[h]) for h in range(tree.num_obs_nodes)]
        checked = 0
        for ha in range(tree.num_action_nodes):
            if tree.action[ha] != LISTEN or tree.n[ha] == 0:
                continue
            kids = sorted(set(tree.generated[ha]))
            backed = sum(_listen_value(depth - tree.depth[h], tiger.discount) + through[h] for h in kids)
            expected = -tree.n[ha] + tiger.discount * backed
            assert tree.n[ha] * tree.v[ha] == pytest.approx(expected, rel=1e-9, abs=1e-6)
            checked += 1
        assert checked > 10


@dataclasses.dataclass(frozen=True)
class _KnownBestTiger(Tiger):
    """Tiger whose score puts one (useless) action ``best`` first for every lambda."""

    best: int = 7

    def score_terms(self, ctx, node_belief):
        hot = jnp.arange(self.num_actions) == self.best
        return ScoreTerms(reward=hot.astype(jnp.float32), info=hot.astype(jnp.float32),
                          valid=jnp.ones((self.num_actions,), bool))


def _widening_count(visits, k, alpha):
    """Children of a node visited ``visits`` times when every allowed widening adds one."""
    count = 0
    for n in range(visits):
        count += count <= k * n**alpha
    return count


@pytest.mark.parametrize("method,lambdas", [("subset", (0.0, 1.0, 3.0)), ("priority", (1.0,))])
def test_pa_widens_to_the_best_scored_action_first(method, lambdas):
    """Normalised terms: 1 for ``best``, -1 for the 10,002 others (exact ties). Subset:
    ``best``, then two distinct tied actions. Priority (lambda = 1, 4 per scoring): the
    order is ``best``, then the others by id, refill after refill."""
    problem = _KnownBestTiger(num_extra_actions=10000, best=5077)
    chunk = 4
    selection = SubsetSelection() if method == "subset" else PrioritySelection(chunk=chunk)
    config = PAPOMCPOWConfig(tree_queries=200, lambdas=lambdas, selection=selection, max_depth=5)
    _, stats = plan(problem, config, _keys(3), _belief_after_listens(0, 3), keep_tree=True)
    for s in stats:
        tree = s.tree
        assert tree.action[tree.children[0][0]] == 5077
        assert s.planner.scoring_calls >= 1
        _check_counts(tree)
        scored = [h for h in range(tree.num_obs_nodes) if tree.children[h]]
        for h in scored:
            actions = [tree.action[ha] for ha in tree.children[h]]
            assert actions[0] == 5077 and len(set(actions)) == len(actions)
            if method == "priority":
                assert actions == [5077] + list(range(len(actions) - 1)), (h, actions)
        if method == "subset":
            assert max(len(c) for c in tree.children) <= len(lambdas)
            assert len(tree.children[0]) == len(lambdas)
            assert s.planner.scored_nodes == len(scored)
        else:
            assert len(tree.children[0]) == _widening_count(200, config.k_action, config.alpha_action) > 50
            assert s.planner.scored_nodes == sum(-(-len(tree.children[h]) // chunk) for h in scored)


def test_pa_subset_never_exceeds_lambda_size_on_light_dark():
    from pajax.problems import LightDark

    problem = LightDark()
    config = PAPOMCPOWConfig(tree_queries=150, lambdas=(0.0, 2.0), max_depth=8)
    _, belief = reset_batch(problem, _keys(2))
    _, stats = plan(problem, config, _keys(2, 5), belief, keep_tree=True)
    for s in stats:
        assert max(len(c) for c in s.tree.children) <= 2
        _check_counts(s.tree)


@pytest.mark.parametrize("name", ["pomcp", "pomcpow", "pa_subset"])
def test_same_key_same_result(name):
    config = dataclasses.replace(PLANNERS[name], tree_queries=200)
    problem = WIDE_TIGER
    first = plan(problem, config, _keys(TIGER_BATCH, 9), _belief_after_listens(1, TIGER_BATCH))
    second = plan(problem, config, _keys(TIGER_BATCH, 9), _belief_after_listens(1, TIGER_BATCH))
    np.testing.assert_array_equal(first[0], second[0])
    assert [s.deterministic() for s in first[1]] == [s.deterministic() for s in second[1]]


@pytest.mark.parametrize("name", ["pomcp", "pomcpow", "pa_priority"])
def test_episode_same_alone_and_in_a_batch(name):
    config = dataclasses.replace(PLANNERS[name], tree_queries=100)
    problem = WIDE_TIGER
    seeds = list(range(11, 11 + TIGER_BATCH))
    batch = run_episodes(problem, config, seeds, max_steps=3)
    alone = run_episodes(problem, config, [seeds[3]], max_steps=3)[0]
    inside = batch[3]
    assert alone.actions == inside.actions and alone.rewards == inside.rewards
    assert [s.deterministic() for s in alone.stats] == [s.deterministic() for s in inside.stats]
    assert len({tuple(r.actions) for r in batch}) > 1  # the episodes really differ


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: POMCPOWConfig(k_action=-1.0), "k_action"),
        (lambda: POMCPOWConfig(alpha_observation=-0.5), "alpha_observation"),
        (lambda: POMCPOWConfig(tree_queries=0), "tree_queries"),
        (lambda: POMCPConfig(tree_queries=0), "tree_queries"),
        (lambda: POMCPConfig(max_depth=0), "max_depth"),
        (lambda: POMCPConfig(c=float("nan")), "c"),
        (lambda: POMCPOWConfig(eps=1.5), "eps"),
        (lambda: PAPOMCPOWConfig(lambdas=()), "lambdas"),
        (lambda: PAPOMCPOWConfig(lambdas=(0.0, -1.0)), "lambdas"),
        (lambda: PAPOMCPOWConfig(lambdas=(1.0, 2.0), selection=PrioritySelection()), "lambdas"),
        (lambda: PAPOMCPOWConfig(lambdas=(1.0,)), "lambdas"),
        (lambda: PAPOMCPOWConfig(selection="greedy"), "selection"),
        (lambda: PAPOMCPOWConfig(next="random"), "next"),
        (lambda: PrioritySelection(chunk=0), "chunk"),
        (lambda: SubsetSelection(tie_break="index"), "tie_break"),
    ],
)
def test_bad_settings_raise(make, field):
    with pytest.raises(ValueError, match=field):
        make()


@pytest.mark.parametrize("gamma", [0.0, 1.5])
def test_discount_outside_unit_interval_raises(gamma):
    problem = dataclasses.replace(Tiger(), gamma=0.5)
    object.__setattr__(problem, "gamma", gamma)
    with pytest.raises(ValueError, match="discount"):
        plan(problem, POMCPOWConfig(tree_queries=5), _keys(1), _belief_after_listens(0, 1))


def test_discount_one_needs_max_depth():
    problem = Tiger(gamma=1.0)
    with pytest.raises(ValueError, match="max_depth"):
        plan(problem, POMCPOWConfig(tree_queries=5), _keys(1), _belief_after_listens(0, 1))
    _, stats = plan(problem, POMCPOWConfig(tree_queries=20, max_depth=3), _keys(1), _belief_after_listens(0, 1))
    assert stats[0].max_depth <= 3


@dataclasses.dataclass(frozen=True)
class _NoActionTiger(Tiger):
    def root_valid_actions(self, ctx):
        return jnp.zeros((self.num_actions,), bool)


@pytest.mark.parametrize("config", [POMCPConfig(tree_queries=5), POMCPOWConfig(tree_queries=5)])
def test_no_valid_root_action_raises(config):
    with pytest.raises(ValueError, match="no valid action"):
        plan(_NoActionTiger(), config, _keys(2), _belief_after_listens(0, 2))


def test_mismatched_beliefs_raise():
    with pytest.raises(ValueError, match=r"^beliefs every leaf must have leading size B = 3, got shape \(2, 2\)$"):
        plan(Tiger(), POMCPConfig(tree_queries=5), _keys(3), _belief_after_listens(0, 2))


_traced_step = chex.assert_max_traces(lambda problem, *args: Tiger.step(problem, *args), n=3)


@dataclasses.dataclass(frozen=True)
class _CountingTiger(Tiger):
    def step(self, key, ctx, state, action):
        return _traced_step(self, key, ctx, state, action)


@pytest.mark.parametrize("config", [POMCPConfig(tree_queries=60), PAPOMCPOWConfig(tree_queries=60, lambdas=(0.0, 1.0))])
def test_no_retrace_across_lockstep_iterations_and_plans(config):
    """``step`` is traced once by the step call, once inside the rollout call and once for
    the observation shape (first plan only), never again however the trees grow or
    whichever trees are padded."""
    chex.clear_trace_counter()
    problem = _CountingTiger(num_extra_actions=3)
    for listens in (0, 1, 2):
        plan(problem, config, _keys(4, listens), _belief_after_listens(listens, 4),
             active=np.array([True, listens != 1, True, listens != 2]))


@pytest.mark.parametrize("num_actions", [1250, 50_000])  # elementwise keys / scatter keys
def test_random_tie_break_is_selection_over_relabelled_ids(num_actions):
    """SelectActions with ``tie_break="random"`` (ties by rank, no gather) equals the
    definition: select over the terms reordered by the relabelling, ties to the lowest
    position, mapped back through it."""
    from pajax import scoring
    from pajax.search.selection import relabel, relabel_keys

    rng = np.random.default_rng(num_actions)
    config = PAPOMCPOWConfig(tree_queries=1, lambdas=tuple(0.1 * i for i in range(20)))
    lambdas = jnp.asarray(config.lambdas, jnp.float32)
    # the references as one compiled call each (eagerly, every operation compiles its own)
    order_of = jax.jit(relabel, static_argnums=0)
    keys_of = jax.jit(relabel_keys, static_argnums=0)
    exact = jax.jit(scoring.select_subset_exact)
    for salt in rng.integers(0, 2**31 - 1, 3).tolist():
        reward = (rng.integers(0, 4, num_actions) / 3).astype(np.float32)  # thousands of exact ties
        info = (rng.integers(0, 3, num_actions) / 2).astype(np.float32)
        valid = rng.random(num_actions) < 0.9
        terms = ScoreTerms(jnp.asarray(reward), jnp.asarray(info), jnp.asarray(valid))
        order = np.asarray(order_of(num_actions, salt))
        assert sorted(order.tolist()) == list(range(num_actions))
        np.testing.assert_array_equal(np.asarray(keys_of(num_actions, salt))[order], np.arange(num_actions))
        reordered = ScoreTerms(jnp.asarray(reward[order]), jnp.asarray(info[order]), jnp.asarray(valid[order]))
        expected = order[np.asarray(exact(reordered, lambdas))]
        picked, ok, _ = SubsetSelection().select(terms, lambdas, (), salt)
        np.testing.assert_array_equal(np.where(np.asarray(ok), np.asarray(picked), -1), expected)


# ---------------------------------------------------------------------- the authors' options
def _one_root_child_tried(v_tried: float, total: int, v_untried: float = 0.0):
    """A root with a tried child (n = total, Q = ``v_tried``) and an untried one (n = 0)."""
    from pajax.search.tree import Tree

    tree = Tree(3, None, 3)
    tried = tree.add_action_node(0, 0)
    untried = tree.add_action_node(0, 1, v_untried)
    tree.n[tried], tree.v[tried], tree.total_n[0] = total, v_tried, total
    return tree, tried, untried


@pytest.mark.parametrize("v_tried, total, v_untried, rule_2020", [
    # N(h) = 1 (log N = 0): 2020 scores the untried child its v = 0 and the tried one
    # v + c sqrt(0) = v, so a tried child with v > 0 wins; today the untried one (+inf).
    (0.5, 1, 0.0, "tried"),
    (-0.5, 1, 0.0, "untried"),
    # N(h) = 3: n = 0 gives v + c sqrt(log 3 / 0) = +inf under both rules.
    (0.5, 3, 0.0, "untried"),
    # n = 0 and v = -inf: 2020 gives +inf once N(h) > 1 (today: v, -inf).
    (0.5, 3, -math.inf, "untried"),
    # ... but v (-inf) while N(h) <= 1.
    (0.5, 1, -math.inf, "tried"),
])
def test_max_ucb_2020_rule(v_tried, total, v_untried, rule_2020):
    from pajax.search.pomcpow import max_ucb
    from pajax.search.tree import HostRandom

    tree, tried, untried = _one_root_child_tried(v_tried, total, v_untried)
    expected_2020 = tried if rule_2020 == "tried" else untried
    expected_now = tried if v_untried == -math.inf else untried
    assert max_ucb(tree, 0, 1.0, HostRandom(0), untried=UntriedRule.BASICPOMCP) == expected_2020
    assert max_ucb(tree, 0, 1.0, HostRandom(0)) == expected_now


def test_the_2020_untried_rule_changes_the_search_only_when_set():
    """Tiger with a reward of +1 for listening, every root action added on the first visit:
    after two simulations today's rule has tried two root actions once each; the 2020 rule
    tries the first one again on the second visit when its return was above 0 (an untried
    child scores 0 while N(h) <= 1)."""

    @dataclasses.dataclass(frozen=True)
    class _RewardedListenTiger(Tiger):
        def reward_table(self):
            table = np.array(Tiger.reward_table(self))
            table[:, LISTEN] = 1.0
            return table

    problem = _RewardedListenTiger(rollout_listen=True)
    base = POMCPOWConfig(tree_queries=2, max_depth=3, enable_action_pw=False)
    for rule in (UntriedRule.POMCPOW, UntriedRule.BASICPOMCP):
        config = dataclasses.replace(base, untried=rule)
        _, stats = plan(problem, config, _keys(8, 3), _belief_after_listens(0, 8), keep_tree=True)
        counts = [sorted(s.root_n.tolist()) for s in stats]
        if rule is UntriedRule.POMCPOW:
            assert all(n == [0, 1, 1] for n in counts), counts
            continue
        assert all(n in ([0, 1, 1], [0, 0, 2]) for n in counts) and [0, 0, 2] in counts, counts
        for s, n in zip(stats, counts):
            if n == [0, 1, 1]:  # the first child's return was <= 0, so an untried one (0) won
                assert min(q for q, k in zip(s.root_q, s.root_n) if k) <= 0.0


@dataclasses.dataclass(frozen=True)
class _ListenOnlyBelowRootTiger(Tiger):
    """Every action at the root, only LISTEN below it (and in the score terms)."""

    def valid_actions(self, ctx, state):
        return jnp.arange(self.num_actions) == LISTEN

    def score_terms(self, ctx, node_belief):
        terms = Tiger.score_terms(self, ctx, node_belief)
        return terms._replace(valid=jnp.arange(self.num_actions) == LISTEN)


@pytest.mark.parametrize("name", ["pomcp", "pomcpow", "pa"])
def test_below_root_actions(name):
    from pajax.search import ActionSet

    problem = _ListenOnlyBelowRootTiger(num_extra_actions=2, rollout_listen=True)
    make = {
        "pomcp": lambda s: POMCPConfig(tree_queries=150, max_depth=4, below_root_actions=s),
        "pomcpow": lambda s: POMCPOWConfig(tree_queries=150, max_depth=4, enable_action_pw=False,
                                           below_root_actions=s),
        "pa": lambda s: PAPOMCPOWConfig(tree_queries=150, max_depth=4, lambdas=(0.0, 1.0, 2.0),
                                        k_observation=1.0, alpha_observation=0.0, below_root_actions=s),
    }[name]
    beliefs = _belief_after_listens(1, 2)
    below = {}
    for setting in (ActionSet.VALID, "all"):
        config = make(setting)
        _, stats = plan(problem, config, _keys(2, 8), beliefs, keep_tree=True)
        actions = set()
        for s in stats:
            tree = s.tree
            root_actions = {tree.action[ha] for ha in tree.children[0]}
            assert (root_actions == {LISTEN}) == (name == "pa")  # PA's terms allow only LISTEN, root too
            actions |= {tree.action[ha] for h in range(1, tree.num_obs_nodes) for ha in tree.children[h]}
            if name != "pa":
                assert all((tree.n_valid[h] == 1) == (setting is ActionSet.VALID) for h in range(1, tree.num_obs_nodes))
        below[config.below_root_actions] = actions
    assert below[ActionSet.VALID] == {LISTEN}
    assert len(below[ActionSet.ALL]) > 1


def test_below_root_actions_names_the_field():
    with pytest.raises(ValueError, match="below_root_actions"):
        POMCPConfig(below_root_actions="some")
    with pytest.raises(ValueError, match="^untried must be an UntriedRule"):
        POMCPOWConfig(untried="yes")


# ---------------------------------------------------------------------- the default depth
def test_a_default_depth_stays_within_the_problems_capacity():
    """max_depth=None (POMCPOW's default): the eps horizon, capped (with a warning) by the
    states' capacity; a max_depth that is set is never changed."""
    import warnings

    default = POMCPOWConfig()
    assert default.depth(0.9) == 44 == math.ceil(math.log(0.01) / math.log(0.9))
    with pytest.warns(UserWarning, match=r"max_depth=None searches to the problem's max_search_depth 25 \(the eps "
                                         r"horizon: 44\); set max_depth"):
        assert default.depth(0.9, 25) == 25
    with pytest.warns(UserWarning, match="unbounded"):
        assert default.depth(1.0, 7) == 7
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert default.depth(0.9, 50) == 44
        assert POMCPOWConfig(max_depth=30).depth(0.9, 25) == 30  # set: the driver refuses it
        assert POMCPOWConfig(max_depth=30).depth(1.0, 25) == POMCPOWConfig(max_depth=30).depth(1.0) == 30
        assert POMCPConfig().depth(0.9, 5) == 20
    with pytest.raises(ValueError, match="max_depth must be set when the discount is 1"):
        default.depth(1.0)


@pytest.mark.parametrize("make", [POMCPOWConfig, PAPOMCPOWConfig])
def test_a_default_config_plans_on_a_task_of_smaller_capacity(make):
    """The sensor task's states hold path_capacity = 4 steps, the eps horizon at gamma 0.9
    is 44: the default searches 4 deep; a max_depth above 4 is refused, saying what to set."""
    from pajax.search.driver import check_depth
    from pajax.tasks.sensor_placement import SensorPlacement

    problem = SensorPlacement(height=5, width=5, length_scale=1.5, delta=1, horizon=3, path_capacity=4,
                              node_capacity=3)
    keys = _keys(2, 1)
    _, beliefs = reset_batch(problem, keys)  # the batched reset of tests/test_bad_input.py's same task
    config = make(tree_queries=12, **({"lambdas": (0.0, 1.0)} if make is PAPOMCPOWConfig else {}))
    with pytest.warns(UserWarning, match="max_search_depth 4"):
        _, stats = plan(problem, config, keys, beliefs)
    assert all(1 <= s.max_depth <= 4 for s in stats)
    assert check_depth(problem, dataclasses.replace(config, max_depth=4)) == 4
    with pytest.raises(ValueError, match=r"^max_depth: search depth 5 exceeds the problem's max_search_depth 4; "
                                         r"set max_depth <= 4$"):
        plan(problem, dataclasses.replace(config, max_depth=5), keys, beliefs)


@pytest.mark.parametrize("config", [POMCPConfig(tree_queries=40, max_depth=6, c=2.0),
                                    POMCPOWConfig(tree_queries=40, max_depth=6, c=2.0, k_observation=2.0,
                                                  alpha_observation=0.2)])
def test_pomcp_and_pomcpow_on_a_small_sensor_task(config):
    """10 x 10 grid (200 actions), 40 simulations: counts, the final criterion, every tree
    action valid for the sensors placed along its path (NumPy Chebyshev), observations
    matched exactly, and POMCPOW's node weights the 0/1 exact-match likelihood."""
    from pajax.search.pomcp import pomcp_best_action
    from pajax.search.pomcpow import pomcpow_best_action
    from pajax.tasks.sensor_placement import SensorPlacement

    problem = SensorPlacement(height=10, width=10, length_scale=2.0, delta=2, horizon=4,
                              max_observations=20, path_capacity=8)
    keys = _keys(2, 3)
    _, beliefs = reset_batch(problem, keys)
    actions, stats = plan(problem, config, keys, beliefs, keep_tree=True)
    n_cells = problem.num_cells
    rows, cols = np.divmod(np.arange(n_cells), problem.width)
    pomcpow = isinstance(config, POMCPOWConfig)
    for b, s in enumerate(stats):
        tree = s.tree
        _check_counts(tree)
        assert tree.total_n[0] == config.tree_queries == s.simulations
        assert int(actions[b]) == (pomcpow_best_action if pomcpow else pomcp_best_action)(tree)
        assert 1 <= s.max_depth <= config.max_depth
        for ha in range(tree.num_action_nodes):
            placed, h = [], tree.node[ha]
            while h:
                parent = tree.parent[h]
                if tree.action[parent] < n_cells:
                    placed.append(tree.action[parent])
                h = tree.node[parent]
            cell = tree.action[ha] % n_cells
            near = [(abs(rows[cell] - rows[p]) <= problem.delta) and (abs(cols[cell] - cols[p]) <= problem.delta)
                    for p in placed]
            assert not any(near), (ha, tree.action[ha], placed)
        codes = {h: key for (_, key), h in tree.obs_child.items()}
        assert set(codes) == set(range(1, tree.num_obs_nodes))
        assert all(abs(c) <= round(problem.obs_clip / problem.obs_resolution) for c in codes.values())
        for ha in tree.children[0]:
            kids = set(tree.generated[ha])
            assert len(kids) == tree.n_obs_children[ha] >= 1
            assert len({codes[h] for h in kids}) == len(kids)  # observations matched exactly
        if pomcpow:
            for h in range(1, tree.num_obs_nodes):
                weights = np.diff([0.0] + tree.cum_weights[h])
                assert weights[0] == 1.0 and set(weights.tolist()) <= {0.0, 1.0}
