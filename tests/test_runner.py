"""pajax.experiment.runner: first-step records against whole episodes, point validation."""

import pytest

from pajax.experiment import runner as sensor_runner

TASK = {"name": "sensor_placement", "grid": 20}


def test_first_step_records_equal_the_episodes_first_step():
    # the 12 x 12 grid and budget of tests/test_figure3.py; the first steps in another batch of
    # the same size (one compiled search): the same seeds in the other order
    planner, task = "pa_pomcpow", {**TASK, "grid": 12}
    whole = sensor_runner.run(task, {"name": planner}, 24, [0, 1])
    first = sensor_runner.run_first_step(task, {"name": planner}, 24, [1, 0])
    for f, w in ((first[0], whole[1]), (first[1], whole[0])):
        assert w["steps"] > 1 and "scope" not in w
        assert f["scope"] == "first_step" and f["steps"] == 1
        assert f["first_step"] == w["first_step"]  # other batch, same seed
        assert f["actions"] == w["actions"][:1]


@pytest.mark.parametrize("task, planner, budget, field", [
    (TASK, {"name": "pa_pomcpow"}, 0, "budget"),
    ({"name": "tigre"}, {"name": "pomcp"}, 10, "task.name"),
    (TASK, {"name": "greedy", "c": 1.0}, 1, "planner"),
    (TASK, {"name": "pomcpow", "max_depth": 99}, 10, "max_depth"),
])
def test_validate_names_the_field(task, planner, budget, field):
    with pytest.raises(ValueError, match=field):
        sensor_runner.validate(task, planner, budget)


def test_every_planner_with_its_defaults_fits_every_task_with_its_defaults():
    """A task supplies what its planners need: each config's default depth fits each task's
    simulation states (the sensor task's path_capacity caps POMCPOW's eps horizon)."""
    import warnings

    from pajax.experiment.registry import PLANNERS, TASKS, task_entry
    from pajax.search.driver import check_depth

    for task in TASKS:
        problem = task_entry(task).make_problem()
        for config in PLANNERS.values():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                depth = check_depth(problem, config())
            assert 1 <= depth <= (problem.max_search_depth or depth)


# ---------------------------------------------------------------------- the authors' presets
def test_authors_preset_is_the_scripts_settings():
    """The values as sisl/PA-POMCPOW.jl 67c56f1's scripts wrote them (see sensor_config)."""
    import math

    from pajax.experiment.registry import build
    from pajax.search import ActionSet, UntriedRule, next_uniform

    _, problem, pa = build({"name": "sensor_placement", "grid": 50, "preset": "authors"}, {"name": "pa_pomcpow"}, 7)
    assert (problem.height, problem.kernel, problem.delta, problem.num_initial, problem.horizon) == (
        50, "authors", 3, 2, 10)
    assert problem.length_scale == math.exp(4.0)  # LEIso(l = 4.0 * 50/50): ℓ = e^l
    assert (problem.place_cost, problem.score_form, problem.rollout_actions, problem.gamma) == (
        0.0, "authors", "all", 0.9)
    assert pa.lambdas == tuple(i / 100 for i in range(101)) and pa.k_observation == 10.0
    assert (pa.normalize, pa.next, pa.untried, pa.max_depth) == (False, next_uniform, UntriedRule.BASICPOMCP, 25)
    assert pa.below_root_actions is ActionSet.VALID and pa.tree_queries == 7
    _, _, pomcpow = build({"name": "sensor_placement", "grid": 50, "preset": "authors"}, {"name": "pomcpow"}, 7)
    assert pomcpow.below_root_actions is ActionSet.ALL and pomcpow.untried is UntriedRule.BASICPOMCP
    assert pomcpow.max_depth == 25
    _, _, pomcp = build({"name": "sensor_placement", "grid": 50, "preset": "authors"}, {"name": "pomcp"}, 7)
    assert pomcp.below_root_actions is ActionSet.ALL and pomcp.max_depth == 25
    assert pomcp.untried is UntriedRule.BASICPOMCP
    task = {"name": "sensor_placement", "grid": 25, "preset": "authors_trees"}
    _, problem, pa = build(task, {"name": "pa_pomcpow"}, 500)
    assert problem.length_scale == math.exp(2.0)
    assert pa.lambdas == tuple(i / 10 for i in range(21)) and pa.k_observation == 5.0 and pa.max_depth == 25
    _, _, pomcp = build(task, {"name": "pomcp"}, 500)
    assert pomcp.max_depth == 20  # POMCPSolver(tree_queries=500): BasicPOMCP's default
    _, _, tuned = build(task, {"name": "pomcpow", "k_observation": 2.0}, 500)  # a spec still overrides
    assert tuned.k_observation == 2.0 and tuned.below_root_actions is ActionSet.ALL


def test_paper_preset_is_the_default():
    from pajax.experiment.registry import build

    plain = build({"name": "sensor_placement", "grid": 25}, {"name": "pa_pomcpow"}, 10)
    paper = build({"name": "sensor_placement", "grid": 25, "preset": "paper"}, {"name": "pa_pomcpow"}, 10)
    assert plain[1] == paper[1] and plain[2] == paper[2]
    assert plain[1].length_scale == 2.5 and plain[1].place_cost == 1.0 and plain[1].rollout_actions == "valid"
    assert plain[2].untried.value == "pomcpow" and plain[2].normalize and len(plain[2].lambdas) == 20


def test_recommended_preset_is_the_paper_protocol_with_the_value_leaf():
    """Only the leaf estimate, c and the observation widening are the recommended preset's
    own (pajax/experiment/sensor_config.py); the task and every other planner setting are the
    paper's, and a spec still overrides them."""
    import dataclasses

    from pajax.experiment.registry import build

    for grid in (25, 100):
        for name in ("pa_pomcpow", "pomcpow", "pomcp"):
            _, paper_problem, paper = build({"name": "sensor_placement", "grid": grid}, {"name": name}, 10)
            _, problem, config = build({"name": "sensor_placement", "grid": grid, "preset": "recommended"},
                                       {"name": name}, 10)
            assert problem.leaf == "value" and paper_problem.leaf == "random"
            assert dataclasses.replace(problem, leaf="random") == paper_problem
            own = {"c": 1.0} if name == "pomcp" else {"c": 1.0, "k_observation": 10.0, "alpha_observation": 0.5}
            assert {k: getattr(config, k) for k in own} == own
            assert dataclasses.replace(paper, **own) == config
    _, problem, tuned = build({"name": "sensor_placement", "grid": 25, "preset": "recommended", "leaf": "greedy"},
                              {"name": "pomcpow", "c": 0.5}, 10)
    assert problem.leaf == "greedy" and tuned.c == 0.5


def test_greedy_is_the_same_under_the_recommended_preset():
    """Greedy reads no leaf estimate or planner setting, so Table 1's Greedy records stand
    for the recommended table's (no separate Greedy spec)."""
    fields = ("total_reward", "discounted_return", "steps", "actions")
    paper = sensor_runner.run({"name": "sensor_placement", "grid": 12}, {"name": "greedy"}, 1, [0, 1, 2])
    recommended = sensor_runner.run({"name": "sensor_placement", "grid": 12, "preset": "recommended"},
                                    {"name": "greedy"}, 1, [0, 1, 2])
    assert [{f: r[f] for f in fields} for r in paper] == [{f: r[f] for f in fields} for r in recommended]


@pytest.mark.parametrize("task, field", [
    ({"name": "sensor_placement", "grid": 25, "preset": "julia"}, "task.preset"),
    ({"name": "sensor_placement", "grid": 25, "preset": "authors", "length_scale_fraction": 0.2},
     "task.length_scale_fraction"),
])
def test_bad_preset_names_the_field(task, field):
    with pytest.raises(ValueError, match=field):
        sensor_runner.validate(task, {"name": "pomcp"}, 10)


def _checked_spec(spec):
    """``(parsed, points)`` of ``experiments/specs/<spec>.json``, its points checked."""
    import json
    import pathlib

    from pajax.sweep import check_points, grid_points, parse_spec

    path = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "specs" / f"{spec}.json"
    parsed = parse_spec(json.loads(path.read_text()))
    points = grid_points(parsed)
    check_points(parsed, points)
    return parsed, points


@pytest.mark.parametrize("spec", ["table1_authors", "table1_authors_greedy", "table1_authors_lambda21",
                                  "depth_authors", "agreement", "table1_recommended", "agreement_recommended",
                                  "agreement_classes_recommended"])
def test_new_specs_validate(spec):
    parsed, points = _checked_spec(spec)
    assert parsed.seeds == range(100)
    presets = {"agreement": None, "depth_authors": "authors_trees", "table1_recommended": "recommended",
               "agreement_recommended": "recommended", "agreement_classes_recommended": "recommended"}
    assert all(p.task.get("preset") == presets.get(spec, "authors") for p in points)


@pytest.mark.parametrize("spec", ["learned_eval", "dynamic_eval", "learned_eval_wildfire", "dynamic_eval_wildfire"])
def test_issue13_evaluation_specs_validate(spec):
    """The evaluation specs resolve (a learned planner's params_from file included) on the
    report seeds 0-99, and every planner is PA-POMCPOW."""
    parsed, points = _checked_spec(spec)
    assert parsed.seeds == range(100)
    assert {p.planner["name"] for p in points} == {"pa_pomcpow"}
    assert len(points) == (9 if "wildfire" not in spec else 3 * len(parsed.planners))


# The two layouts (PA-POMCPOW's tree is POMCPOW's); the second compiles another planner.
@pytest.mark.parametrize("planner", ["pomcp", pytest.param("pomcpow", marks=pytest.mark.slow)])
def test_depth_and_agreement_records_match_the_first_step(planner):
    task = {"name": "sensor_placement", "grid": 10, "preset": "authors_trees"}
    first = sensor_runner.run_first_step(task, {"name": planner}, 30, [2, 3])
    measured = sensor_runner.run_depth(task, {"name": planner}, 30, [2, 3])
    agreement = sensor_runner.run_agreement(task, {"name": planner}, 30, [2, 3])  # the batch size above
    for f, m in zip(first, measured):
        assert {k: v for k, v in m.items() if k not in ("depth", "planning_time_s")} == {
            k: v for k, v in f.items() if k != "planning_time_s"}
        assert m["depth"]["true_depth"] == f["first_step"]["max_depth"]
        assert m["depth"]["layout"] == ("basicpomcp" if planner == "pomcp" else "pomcpow")
    for a, f in zip(agreement, first):
        assert a["scope"] == "agreement" and a["chosen"][0] == f["actions"][0]
        assert a["class_resolution"] == 1e-3  # the sensor task has classes
        assert all(1 <= c <= n for c, n in zip(a["root_classes"], a["root_actions"]))
    with pytest.raises(ValueError, match="planner"):
        sensor_runner.run_depth(task, {"name": "greedy"}, 1, [0])


# ---------------------------------------------------------------------- provenance, progress
def test_validate_returns_every_resolved_setting():
    """What a record's ``settings`` holds: every field of the problem and the config,
    defaults included (the values: sensor_config's overrides and the dataclass defaults)."""
    import dataclasses
    import json

    from pajax.search import PAPOMCPOWConfig
    from pajax.tasks.sensor_placement import SensorPlacement

    settings = sensor_runner.validate({**TASK, "grid": 25, "delta": 3}, {"name": "pa_pomcpow", "k_observation": 5.0},
                                      30)
    json.dumps(settings, allow_nan=False)  # strict JSON, as records are written
    assert set(settings) == {"task", "planner", "max_steps"} and settings["max_steps"] == 48
    task, planner = settings["task"], settings["planner"]
    assert set(task) == {"type"} | {f.name for f in dataclasses.fields(SensorPlacement)}
    assert set(planner) == {"type"} | {f.name for f in dataclasses.fields(PAPOMCPOWConfig)}
    assert (task["type"], task["height"], task["delta"], task["length_scale"], task["place_cost"]) == (
        "SensorPlacement", 25, 3, 2.5, 1.0)
    assert (planner["tree_queries"], planner["k_observation"], planner["max_depth"]) == (30, 5.0, 25)
    assert planner["lambdas"] == pytest.approx([0.1 * i for i in range(20)])
    assert planner["selection"] == {"type": "SubsetSelection", "tie_break": "random"}
    assert planner["next"] == "pajax.search.selection:next_best"
    greedy = sensor_runner.validate(TASK, {"name": "greedy"}, 1)["planner"]
    assert greedy == {"type": "FunctionPolicy", "fn": "pajax.tasks.sensor_placement:greedy_action"}


def test_run_episodes_reports_the_steps_done_across_the_batch():
    from pajax.episodes import run_episodes
    from pajax.experiment.sensor_config import make_problem
    from pajax.policies import FunctionPolicy
    from pajax.problems import Tiger
    from pajax.search import POMCPConfig
    from pajax.tasks.sensor_placement import greedy_action

    calls = []
    run_episodes(Tiger(), POMCPConfig(tree_queries=3), [0, 1, 2], 4, progress=lambda *a: calls.append(a))
    assert calls == [(3, 12), (6, 12), (9, 12), (12, 12)]  # Tiger never ends
    # Greedy places every step: the episodes end at the horizon, 10 steps (the grid and batch of
    # test_greedy_is_the_same_under_the_recommended_preset: its compiled episode)
    calls = []
    records = run_episodes(make_problem(12), FunctionPolicy(greedy_action), [0, 1, 2], 48,
                           progress=lambda *a: calls.append(a))
    assert [r.steps for r in records] == [10, 10, 10]
    assert calls == [(3 * (t + 1), 144) for t in range(9)] + [(30, 30)]
