"""Execution monitoring (paper, Motion Execution, Anomaly Detection and Recovery): a behaviour tree runs a task skill by skill while every camera
frame is checked against the preconditions/effects of all task actions; anomalies trigger re-planning
or recovery. Torch- and pybullet-free at import; the simulator adapter and the model source load them lazily.

`LiveMonitor` (`monitor/live.py`) is the same anomaly rule for frames from a robot or a recording.
"""

from .live import Anomaly, FrameEvent, LiveMonitor

__all__ = ["Anomaly", "FrameEvent", "LiveMonitor"]
