"""pajax.tasks: the paper's benchmark tasks."""

from pajax.tasks.sensor_placement import SensorPlacement, greedy_action

__all__ = ["SensorPlacement", "greedy_action"]
