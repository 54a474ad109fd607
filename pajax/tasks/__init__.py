"""pajax.tasks: the paper's benchmark tasks."""

from pajax.tasks.sensor_placement import SensorPlacement, greedy_action
from pajax.tasks.wildfire import Wildfire, expert_action  # noqa: F401 (exported: pajax.tasks.Wildfire)

__all__ = ["SensorPlacement", "greedy_action"]
