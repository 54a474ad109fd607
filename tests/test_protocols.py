"""The plug points are protocols checked once, when a part is given: a part that lacks a
member is refused with a message that names the part and each missing member."""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import pytest
from _rules import OneShotRule

from pajax.episodes import run_episodes
from pajax.problems import Problem, Tiger
from pajax.search import PAPOMCPOWConfig, PlannerParts, POMCPOWConfig, StepNeeds, plan
from pajax.search.config import NoRunTimeParams
from pajax.search.protocols import (
    PartError,
    PlannerConfig,
    PlannerStats,
    RevisingRule,
    ScoreFamily,
    SelectionRule,
    StochasticRule,
    conform,
    members,
)
from pajax.search.scores import LinearScore, PaperScore
from pajax.search.selection import DynamicSubset, GumbelSelection, PrioritySelection, SubsetSelection
from pajax.search.stats import summarize_tree
from pajax.search.tree import Tree


@dataclasses.dataclass(frozen=True)
class _Rule(OneShotRule):
    """A complete plain selection rule (every member of SelectionRule)."""

    def size(self, num_lambdas):
        return 1

    def select(self, terms, lambdas, cursor, salt):
        return jnp.zeros(1, jnp.int32), terms.valid[:1], terms.reward[:1]


@dataclasses.dataclass(frozen=True)
class _NoCursorAfter(_Rule):
    cursor_after = None  # not callable: as good as missing


@dataclasses.dataclass(frozen=True)
class _StochasticWithoutLogProb(_Rule):
    stochastic = True
    grad = False
    temperature = 1.0


@dataclasses.dataclass(frozen=True)
class _RevisingWithoutRevise(_Rule):
    revising = True

    def split(self, actions, num_lambdas):
        return actions, []


@dataclasses.dataclass(frozen=True)
class _FlagNotBool(_Rule):
    stochastic = "yes"


class _Bare:
    """Nothing at all."""


@dataclasses.dataclass(frozen=True)
class _NoCombine:
    weight_shape = None
    default_weights = None

    def check_problem(self, problem):
        pass

    def raw(self, problem, ctx, node_belief, all_valid, normalize):
        return problem.score_terms(ctx, node_belief)


def _message(error) -> str:
    return str(error.value)


@pytest.mark.parametrize("rule, missing", [
    (_NoCursorAfter(), "cursor_after"),
    (_Bare(), "cursor_dtypes, stochastic, revising, check, size, select, cursor_values, cursor_after"),
    (_StochasticWithoutLogProb(), "log_prob"),
    (_RevisingWithoutRevise(), "revise"),
])
def test_a_selection_rule_missing_a_member_is_refused_naming_it(rule, missing):
    with pytest.raises(PartError) as error:
        PAPOMCPOWConfig(lambdas=(1.0,), selection=rule)
    assert _message(error).startswith("selection must be a ")
    assert _message(error).endswith(f"got {type(rule).__name__} without {missing}")
    assert isinstance(error.value, TypeError) and isinstance(error.value, ValueError)


def test_a_selection_flag_must_be_a_bool():
    with pytest.raises(PartError, match=r"^selection must be .* whose stochastic is 'yes', not a bool"):
        PAPOMCPOWConfig(lambdas=(1.0,), selection=_FlagNotBool())


def test_a_complete_user_rule_is_accepted():
    assert PAPOMCPOWConfig(lambdas=(1.0,), selection=_Rule()).selection == _Rule()


def test_a_score_family_or_next_rule_missing_a_member_is_refused_naming_it():
    with pytest.raises(PartError, match=re.escape("score must be a score family (see pajax.search.scores), "
                                                  "got _NoCombine without combine")):
        PAPOMCPOWConfig(score=_NoCombine())
    with pytest.raises(PartError, match=r"^next must be a function next\(remaining, rng\), got int without __call__"):
        PAPOMCPOWConfig(next=3)


def test_planner_parts_missing_a_member_are_refused_naming_them():
    with pytest.raises(PartError, match=r"^parts\.simulate must be a simulation generator function, got NoneType"):
        PlannerParts(simulate=None, best_action=lambda tree: 0, step_needs=StepNeeds(False, False))
    with pytest.raises(PartError, match=r"^parts\.step_needs must be a StepNeeds, got tuple"):
        PlannerParts(simulate=lambda *a: None, best_action=lambda tree: 0, step_needs=(False, False))
    with pytest.raises(PartError, match=r"^parts\.tree_stats must be a TreeStats, got int without __call__"):
        PlannerParts(simulate=lambda *a: None, best_action=lambda tree: 0, step_needs=StepNeeds(False, False),
                     tree_stats=1)
    with pytest.raises(PartError, match=r"^parts\.handlers must be keyed by request types"):
        PlannerParts(simulate=lambda *a: None, best_action=lambda tree: 0, step_needs=StepNeeds(False, False),
                     handlers={"score": lambda view, state, asked: []})


@dataclasses.dataclass(frozen=True)
class _NoTreeParallel(NoRunTimeParams):
    tree_queries: int = 2

    def depth(self, discount, limit=None):
        return 2

    def parts(self):
        return POMCPOWConfig().parts()


def test_a_planner_config_missing_a_member_is_refused_naming_it():
    beliefs = jnp.full((1, 2), 0.5)
    keys = jax.random.split(jax.random.key(0), 1)
    for run in (lambda: plan(Tiger(), _NoTreeParallel(), keys, beliefs),
                lambda: run_episodes(Tiger(), _NoTreeParallel(), [0], 1)):
        with pytest.raises(PartError, match=r"^config must be a planner config .*got _NoTreeParallel without "
                                            r"tree_parallel$"):
            run()


def test_a_planner_stats_entry_missing_a_member_is_refused_naming_it():
    tree = Tree(2, None, 2)
    with pytest.raises(PartError, match=r"without deterministic, record, calls$"):
        summarize_tree(tree, 0, [1], 0.0, False, planner={"scored_nodes": 1})


def test_the_built_in_parts_conform():
    for rule in (SubsetSelection(), PrioritySelection(), GumbelSelection(), DynamicSubset(),
                 DynamicSubset(base=GumbelSelection())):
        conform(rule, SelectionRule, "selection")
        if rule.stochastic:
            conform(rule, StochasticRule, "selection")
        if rule.revising:
            conform(rule, RevisingRule, "selection")
    for score in (PaperScore(), LinearScore()):
        conform(score, ScoreFamily, "score")
    for config in (POMCPOWConfig(), PAPOMCPOWConfig()):
        conform(config, PlannerConfig, "config")
    from pajax.search.prioritized import PAStats
    conform(PAStats(1, 1, 0.0), PlannerStats, "planner")


def test_the_tasks_play_every_role_and_a_missing_member_is_named():
    from pajax.problems import LightDark, ScoredBandit, protocols
    from pajax.tasks import SensorPlacement, Wildfire

    roles = (protocols.Environment, protocols.GenerativeModel, protocols.PlannerHooks, protocols.ScoreHooks,
             protocols.FeatureHooks, protocols.ExperimentHooks)
    for task in (Tiger(), LightDark(), ScoredBandit(), SensorPlacement(height=5, width=5), Wildfire()):
        for role in roles:
            conform(task, role, "problem")

    @dataclasses.dataclass(frozen=True)
    class _NoModel(Problem):  # an environment alone: the base class gives no generative model
        num_actions = 2
        discount = 0.9

    beliefs = jnp.full((2, 2), 0.5)
    with pytest.raises(PartError, match=r"^problem must be a Problem \(the GenerativeModel and PlannerHooks roles, "
                                        r"pajax\.problems\.protocols\), got _NoModel without sample_state, step, "
                                        r"is_terminal, valid_actions, obs_weight$"):
        plan(_NoModel(), POMCPOWConfig(), jax.random.split(jax.random.key(0), 2), beliefs)
    with pytest.raises(PartError, match=r"^problem must be a problem with score terms \(the PaperScore family\), got "
                                        r"_NoModel without score_terms$"):
        PaperScore().check_problem(_NoModel())


def test_members_lists_attributes_and_methods_in_declaration_order():
    assert members(PlannerStats) == ((), ("deterministic", "record", "calls"))
    attributes, methods = members(StochasticRule)
    assert attributes == ("cursor_dtypes", "stochastic", "revising", "grad", "temperature")
    assert methods[-1] == "log_prob" and "select" in methods
