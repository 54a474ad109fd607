"""pajax.search.jsonform: every config and part owns its JSON form, and reads it back.

``Config.from_dict(c.to_dict()) == c`` for every built-in option (each selection rule,
score family, next rule and enum value, tree-parallel search, infinities), the JSON is
strict, PA-POMCPOW's flat spec options build the rules they always did, bad settings are
named by their path, and the resolved settings of the committed records read back as
the configs their points build today.
"""

import dataclasses
import json
import math
import pathlib
import re

import pytest

from pajax.search import (
    ActionSet,
    DynamicSubset,
    FinalRule,
    GumbelSelection,
    LinearScore,
    PaperScore,
    PAPOMCPOWConfig,
    POMCPConfig,
    POMCPOWConfig,
    PrioritySelection,
    SubsetSelection,
    TieBreak,
    UntriedRule,
    jsonform,
    next_best,
    next_uniform,
)
from pajax.search.selection import rule_from_options

ROOT = pathlib.Path(__file__).resolve().parents[1]

SELECTIONS = {
    "subset_random": ((0.0, 1.0), SubsetSelection()),
    "subset_index": ((0.0, 0.5, 1.0), SubsetSelection(TieBreak.INDEX)),
    "priority": ((1.0,), PrioritySelection(chunk=5)),
    "gumbel": ((0.5,), GumbelSelection(k=3, temperature=0.25, grad=False)),
    "dynamic_subset": ((0.0, 1.0), DynamicSubset(SubsetSelection(TieBreak.INDEX), reserve=2, margin=math.inf)),
    "dynamic_gumbel": ((1.0,), DynamicSubset(GumbelSelection(k=4), min_visits=3, margin=0.0, max_revisions=1)),
}
SCORES = {
    "paper": PaperScore(),
    "linear_identity": LinearScore(),
    "linear_weighted": LinearScore(("info", "mean", "reward"), ((0.5, -1.0, 2.0), (1.0, 0.0, 0.25))),
}


def _configs():
    out = {"pomcp": POMCPConfig(), "pomcpow": POMCPOWConfig(), "pa_pomcpow": PAPOMCPOWConfig()}
    for cls in (POMCPConfig, POMCPOWConfig, PAPOMCPOWConfig):
        name = cls.__name__
        for actions in ActionSet:
            out[f"{name}-{actions.value}"] = cls(below_root_actions=actions)
        for rule in UntriedRule:
            out[f"{name}-untried_{rule.value}"] = cls(untried=rule)
        if cls is not POMCPConfig:
            out[f"{name}-final_max_tries"] = cls(final=FinalRule.MAX_TRIES)
        out[f"{name}-tree_parallel"] = cls(tree_parallel=4, tree_queries=7, max_depth=3, c=0.0)
    out["pomcpow-inf"] = POMCPOWConfig(init_v=-math.inf, max_depth=None, eps=0.5, enable_action_pw=False,
                                       check_repeat_obs=False, check_repeat_act=False)
    for key, (lambdas, rule) in SELECTIONS.items():
        out[f"pa-{key}"] = PAPOMCPOWConfig(lambdas=lambdas, selection=rule)
    for key, score in SCORES.items():
        out[f"pa-{key}"] = PAPOMCPOWConfig(score=score, normalize=False)
    for rule in (next_best, next_uniform):
        out[f"pa-{rule.__name__}"] = PAPOMCPOWConfig(next=rule, init_v=math.inf)
    return out


CONFIGS = _configs()


def _strict(value):
    """``value`` through strict JSON text, as a record is written and read."""
    return json.loads(json.dumps(value, allow_nan=False))


@pytest.mark.parametrize("key", sorted(CONFIGS))
def test_every_config_round_trips_through_strict_json(key):
    config = CONFIGS[key]
    data = _strict(config.to_dict())
    assert data["type"] == type(config).__name__
    assert set(data) == {"type"} | {f.name for f in dataclasses.fields(config)}
    back = type(config).from_dict(data)
    assert back == config and hash(back) == hash(config)
    assert back.to_dict() == data


@pytest.mark.parametrize("part", [*(rule for _, rule in SELECTIONS.values()), *SCORES.values()],
                         ids=[*SELECTIONS, *SCORES])
def test_every_part_round_trips_alone(part):
    data = _strict(part.to_dict())
    assert data["type"] == type(part).__name__
    assert type(part).from_dict(data) == part


def test_the_written_form():
    """What the records' settings hold (pajax.experiment.runner.validate): tagged parts, a
    function by module:name, an enum by its value, "inf" for an infinity."""
    config = PAPOMCPOWConfig(lambdas=(1.0,), selection=DynamicSubset(GumbelSelection(k=2), margin=math.inf),
                             next=next_uniform, below_root_actions=ActionSet.ALL, init_v=-math.inf)
    data = config.to_dict()
    assert data["selection"] == {"type": "DynamicSubset", "base": {"type": "GumbelSelection", "k": 2,
                                 "temperature": 1.0, "grad": True}, "reserve": 4, "min_visits": 10,
                                 "margin": "inf", "max_revisions": 4}
    assert (data["next"], data["below_root_actions"], data["init_v"]) == (
        "pajax.search.selection:next_uniform", "all", "-inf")
    assert data["score"] == {"type": "PaperScore"} and data["lambdas"] == [1.0] and data["max_depth"] is None
    assert jsonform.to_json(config) == data


@pytest.mark.parametrize("value, expected", [
    ("paper", PaperScore()), ({"name": "paper"}, PaperScore()), ({"type": "PaperScore"}, PaperScore()),
    ("linear", LinearScore()),
    ({"name": "linear", "features": ["reward", "info", "std"]}, LinearScore(("reward", "info", "std"))),
    ({"type": "LinearScore", "features": ["info", "reward"], "weights": [[0.0, 2.0], [1.0, 0.0]]},
     LinearScore(("info", "reward"), ((0.0, 2.0), (1.0, 0.0)))),
])
def test_score_forms(value, expected):
    assert PAPOMCPOWConfig.from_dict({"score": value}).score == expected


@pytest.mark.parametrize("value, expected", [("best", next_best), ("uniform", next_uniform),
                                             ("pajax.search.selection:next_uniform", next_uniform)])
def test_next_forms(value, expected):
    assert PAPOMCPOWConfig.from_dict({"next": value}).next is expected


# ---------------------------------------------------------------------- PA-POMCPOW's flat options
@pytest.mark.parametrize("options, lambdas, expected", [
    ({}, None, SubsetSelection()),
    ({"method": "subset"}, None, SubsetSelection()),
    ({"tie_break": "index"}, None, SubsetSelection(TieBreak.INDEX)),
    ({"method": "subset", "tie_break": "random"}, None, SubsetSelection(TieBreak.RANDOM)),
    ({"method": "priority"}, [1.0], PrioritySelection()),
    ({"method": "priority", "priority_chunk": 3}, [1.0], PrioritySelection(chunk=3)),
    ({"method": "gumbel"}, [1.0], GumbelSelection()),
    ({"method": "gumbel", "gumbel_k": 4, "temperature": 0.5, "record_grad": False}, [1.0],
     GumbelSelection(k=4, temperature=0.5, grad=False)),
    ({"dynamic": {}}, None, DynamicSubset()),
    ({"tie_break": "index", "dynamic": {"reserve": 2, "margin": "inf"}}, None,
     DynamicSubset(SubsetSelection(TieBreak.INDEX), reserve=2, margin=math.inf)),
    ({"method": "gumbel", "gumbel_k": 4, "temperature": 0.5, "dynamic": {"reserve": 2, "margin": 1.5}}, [1.0],
     DynamicSubset(base=GumbelSelection(k=4, temperature=0.5), reserve=2, margin=1.5)),
])
def test_flat_options_build_the_rules(options, lambdas, expected):
    data = {**options, **({"lambdas": lambdas} if lambdas else {})}
    config = PAPOMCPOWConfig.from_dict(data, "planner")
    assert config.selection == expected
    assert PAPOMCPOWConfig.from_dict(_strict(config.to_dict())) == config
    assert (rule_from_options(options) or SubsetSelection()) == expected  # None: the config's default


@pytest.mark.parametrize("cls, data, message", [
    (PAPOMCPOWConfig, {"foo": 1}, "planner.foo: unknown setting for PAPOMCPOWConfig"),
    (PAPOMCPOWConfig, {"nxt": "best"}, "planner.nxt: unknown setting for PAPOMCPOWConfig (did you mean 'next'?)"),
    (POMCPConfig, {"method": "gumbel"}, "planner.method: unknown setting for POMCPConfig"),
    (POMCPOWConfig, {"type": "POMCPConfig"}, "planner.type: expected 'POMCPOWConfig', got 'POMCPConfig'"),
    (POMCPOWConfig, [1], "planner: expected a dict of POMCPOWConfig's settings, got [1]"),
    (POMCPConfig, {"c": -1}, "planner.c must be a finite value >= 0"),
    (POMCPOWConfig, {"max_depth": 0}, "planner.max_depth must be an integer >= 1"),
    (POMCPOWConfig, {"below_root_actions": "some"},
     "planner.below_root_actions must be an ActionSet or one of ['valid', 'all'], got 'some'"),
    (PAPOMCPOWConfig, {"lambdas": [0.5]}, "planner.lambdas needs >= 2 values for the subset method"),
    (PAPOMCPOWConfig, {"lambdas": [0.0, "1"]}, "planner.lambdas[1] must be"),
    (PAPOMCPOWConfig, {"method": "x"}, "planner.method: expected 'subset', 'priority' or 'gumbel', got 'x'"),
    (PAPOMCPOWConfig, {"tie_break": "x"}, "planner.tie_break must be a TieBreak or one of ['random', 'index']"),
    (PAPOMCPOWConfig, {"method": "priority", "tie_break": "index"},
     "planner.tie_break: the priority method always breaks ties by the lowest id"),
    (PAPOMCPOWConfig, {"priority_chunk": 3}, "planner.priority_chunk: only for method='priority'"),
    (PAPOMCPOWConfig, {"method": "priority", "priority_chunk": 0, "lambdas": [1.0]},
     "planner.priority_chunk must be an integer >= 1"),
    (PAPOMCPOWConfig, {"temperature": 1.0}, "planner.temperature: only for method='gumbel'"),
    (PAPOMCPOWConfig, {"method": "gumbel", "tie_break": "index", "lambdas": [1.0]},
     "planner.tie_break / priority_chunk: not for method='gumbel'"),
    (PAPOMCPOWConfig, {"method": "gumbel", "gumbel_k": 0, "lambdas": [1.0]}, "planner.gumbel_k must be"),
    (PAPOMCPOWConfig, {"method": "gumbel", "record_grad": 1, "lambdas": [1.0]}, "planner.record_grad must be"),
    (PAPOMCPOWConfig, {"dynamic": [1]}, "planner.dynamic: expected a dict"),
    (PAPOMCPOWConfig, {"dynamic": {"x": 1}}, "planner.dynamic: expected a dict of ['reserve', 'min_visits'"),
    (PAPOMCPOWConfig, {"dynamic": {"margin": -1}}, "planner.dynamic.margin must be a number >= 0"),
    (PAPOMCPOWConfig, {"method": "priority", "dynamic": {}}, "planner.dynamic.base must be"),
    (PAPOMCPOWConfig, {"method": "subset", "selection": {"type": "SubsetSelection"}},
     "planner.selection: give the rule or its options ['method'], not both"),
    (PAPOMCPOWConfig, {"selection": {"type": "DynamicSubset", "margin": -1.0}},
     "planner.selection.margin must be a number >= 0"),
    (PAPOMCPOWConfig, {"selection": {"type": "DynamicSubset", "base": {"type": "PrioritySelection"}}},
     "planner.selection.base: expected 'SubsetSelection' or 'GumbelSelection'"),
    (PAPOMCPOWConfig, {"selection": "nope"}, "planner.selection: expected 'subset' or 'priority' or 'gumbel'"),
    (PAPOMCPOWConfig, {"score": "learned"}, "planner.score: expected 'paper' or 'linear'"),
    (PAPOMCPOWConfig, {"score": {"name": "linear", "features": ["mean"]}},
     "planner.score.features needs 'reward' and 'info'"),
    (PAPOMCPOWConfig, {"score": {"name": "linear", "bias": 1.0}},
     "planner.score.bias: unknown setting for LinearScore"),
    (PAPOMCPOWConfig, {"score": {"name": "linear", "weights": [[1.0]]}}, "planner.score.weights must have shape"),
    (PAPOMCPOWConfig, {"next": "nope"}, "planner.next: expected 'best' or 'uniform'"),
    (PAPOMCPOWConfig, {"next": "os:getcwd"}, "planner.next: expected 'best' or 'uniform'"),
    (POMCPOWConfig, {"untried": "yes"}, "planner.untried must be an UntriedRule or one of ['basicpomcp', 'pomcpow']"),
    (POMCPConfig, {"untried_first": 1}, "planner.untried_first must be one of [True, False], got 1"),
    (POMCPOWConfig, {"untried_value_2020": "yes"}, "planner.untried_value_2020 must be one of [True, False]"),
    (POMCPOWConfig, {"untried_value_2020": True, "untried": "pomcpow"},
     "planner.untried_value_2020: the old name of untried; give untried alone"),
    (POMCPConfig, {"untried_value_2020": True}, "planner.untried_value_2020: unknown setting for POMCPConfig"),
    (POMCPOWConfig, {"untried_first": True}, "planner.untried_first: unknown setting for POMCPOWConfig"),
])
def test_bad_settings_are_named_by_their_path(cls, data, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        cls.from_dict(data, "planner")


# ---------------------------------------------------------------------- the untried-action rule
@pytest.mark.parametrize("cls, key, value, rule", [
    (POMCPConfig, "untried_first", False, UntriedRule.BASICPOMCP),
    (POMCPConfig, "untried_first", True, UntriedRule.POMCPOW),
    (POMCPOWConfig, "untried_value_2020", False, UntriedRule.POMCPOW),
    (POMCPOWConfig, "untried_value_2020", True, UntriedRule.BASICPOMCP),
    (PAPOMCPOWConfig, "untried_value_2020", False, UntriedRule.POMCPOW),
    (PAPOMCPOWConfig, "untried_value_2020", True, UntriedRule.BASICPOMCP),
])
def test_the_old_untried_keys_are_read(cls, key, value, rule):
    """The two booleans of opposite polarity that committed specs and records hold are
    one rule now, written under its own key."""
    config = cls.from_dict({key: value})
    assert config == cls(untried=rule) == cls.from_dict({"untried": rule.value})
    assert config.to_dict()["untried"] == rule.value and key not in config.to_dict()


def test_the_defaults_keep_their_untried_rules():
    """The old defaults: untried_first=False (BasicPOMCP's rule), untried_value_2020=False
    (POMCPOW.jl's since PR #31)."""
    assert POMCPConfig().untried is UntriedRule.BASICPOMCP
    assert POMCPOWConfig().untried is PAPOMCPOWConfig().untried is UntriedRule.POMCPOW
    assert POMCPConfig.from_dict({"untried_first": False}) == POMCPConfig()
    assert POMCPOWConfig.from_dict({"untried_value_2020": False}) == POMCPOWConfig()


def test_without_a_field_the_message_names_the_setting_alone():
    with pytest.raises(ValueError, match=r"^dynamic\.margin must be"):
        PAPOMCPOWConfig.from_dict({"dynamic": {"margin": -1}})
    with pytest.raises(ValueError, match=r"^gumbel_k must be"):
        PAPOMCPOWConfig.from_dict({"method": "gumbel", "gumbel_k": 0, "lambdas": [1.0]})
    with pytest.raises(ValueError, match=r"^foo: unknown setting for POMCPConfig$"):
        POMCPConfig.from_dict({"foo": 1})


def test_typed_values_pass_to_the_constructor():
    """A Python caller (a task's overrides) may give typed values; JSON forms and typed
    values mix."""
    rule = DynamicSubset(GumbelSelection(k=2))
    config = PAPOMCPOWConfig.from_dict({"lambdas": (1.0,), "selection": rule, "next": next_uniform,
                                        "below_root_actions": ActionSet.ALL, "score": "linear"})
    assert (config.selection, config.next, config.below_root_actions, config.score) == (
        rule, next_uniform, ActionSet.ALL, LinearScore())


def test_enum_value_is_the_one_enum_parser():
    assert jsonform.enum_value(TieBreak, "index", "tie_break") is TieBreak.INDEX
    assert jsonform.enum_value(ActionSet, ActionSet.ALL, "x") is ActionSet.ALL
    assert SubsetSelection.from_dict({"tie_break": "index"}) == SubsetSelection(TieBreak.INDEX)
    assert POMCPConfig(below_root_actions="all", untried="pomcpow") == POMCPConfig(  # the configs' constructors too
        below_root_actions=ActionSet.ALL, untried=UntriedRule.POMCPOW)
    message = "tie_break must be a TieBreak or one of ['random', 'index'], got 1"
    with pytest.raises(ValueError, match=re.escape(message)):
        SubsetSelection.from_dict({"tie_break": 1})
    with pytest.raises(ValueError, match="^tie_break must be a TieBreak, got 'index'"):
        SubsetSelection("index")  # a part's constructor takes the member only


# ---------------------------------------------------------------------- the committed records
_PLANNERS = {"pa_pomcpow": PAPOMCPOWConfig, "pomcpow": POMCPOWConfig, "pomcp": POMCPConfig}


def _committed():
    """The first record of each searching planner in each committed results file whose
    records hold resolved settings: ``(file, line)``."""
    out = []
    for path in sorted((ROOT / "results").rglob("*.jsonl")):
        seen = set()
        with open(path) as lines:
            for line in lines:
                if '"settings":' not in line:
                    break
                name = next((n for n in _PLANNERS if f'"planner":{{"name":"{n}"' in line), None)
                if name is not None and name not in seen:
                    seen.add(name)
                    out.append((str(path.relative_to(ROOT)), line))
    return out


COMMITTED = _committed()


def test_the_committed_records_are_sampled():
    assert len(COMMITTED) >= 20
    assert {json.loads(line)["planner"]["name"] for _, line in COMMITTED} == set(_PLANNERS)


@pytest.mark.parametrize("path, line", COMMITTED, ids=[f"{p}:{json.loads(line)['planner']['name']}"
                                                      for p, line in COMMITTED])
def test_a_committed_records_settings_read_back_as_its_config(path, line):
    """A record's resolved planner reads back (old keys included) as the config its point
    builds today, and writes the same values under every key the record holds."""
    from pajax.experiment.registry import build

    record = json.loads(line)
    settings = record["settings"]["planner"]
    config = _PLANNERS[record["planner"]["name"]].from_dict(settings)
    assert config == build(record["task"], record["planner"], record["budget"])[2]
    written = config.to_dict()
    assert {k: written[k] for k in settings if k in written} == {k: v for k, v in settings.items() if k in written}
    for old, (new, values) in type(config).JSON_ALIASES.items():  # a renamed setting: the same value
        if old in settings:
            assert written[new] == values[settings[old]].value and new not in settings
