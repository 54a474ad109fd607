"""experiments.runner: first-step records against whole episodes, point validation."""

import pytest

from experiments import runner as sensor_runner

TASK = {"name": "sensor_placement", "grid": 20}


def test_first_step_records_equal_the_episodes_first_step():
    planner = "pa_pomcpow"
    whole = sensor_runner.run(TASK, {"name": planner}, 20, [0, 1])
    first = sensor_runner.run_first_step(TASK, {"name": planner}, 20, [1])
    assert whole[1]["steps"] > 1 and "scope" not in whole[1]
    assert first[0]["scope"] == "first_step" and first[0]["steps"] == 1
    assert first[0]["first_step"] == whole[1]["first_step"]  # other batch, same seed
    assert first[0]["actions"] == whole[1]["actions"][:1]


@pytest.mark.parametrize("task, planner, budget, field", [
    (TASK, {"name": "pa_pomcpow"}, 0, "budget"),
    ({"name": "tiger"}, {"name": "pomcp"}, 10, "task.name"),
    (TASK, {"name": "greedy", "c": 1.0}, 1, "planner"),
    (TASK, {"name": "pomcpow", "max_depth": 99}, 10, "max_depth"),
])
def test_validate_names_the_field(task, planner, budget, field):
    with pytest.raises(ValueError, match=field):
        sensor_runner.validate(task, planner, budget)
