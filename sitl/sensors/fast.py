"""Kept only for sitl/main.py's import of the name, until main.py takes SensorSuite from sitl.sensors."""

from sitl.sensors.suite import SensorSuite as FastSensorSuite

__all__ = ["FastSensorSuite"]
