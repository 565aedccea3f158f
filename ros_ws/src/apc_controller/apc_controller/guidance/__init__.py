"""Guidance, ROS-free (numpy only): paths and the laws that turn a path or a pose into body-velocity commands.

- :mod:`.paths`: :class:`~.paths.Line`, :class:`~.paths.Polyline`, :class:`~.paths.Circle`,
  :class:`~.paths.FigureEight`, each projecting a robot position onto itself (closest point, tangent,
  signed cross-track error, + = left of the path direction, along-track progress).
- :mod:`.laws`: :func:`~.laws.los_command` (integral line-of-sight path following) and
  :func:`~.laws.station_keeping_command` (PI on a pose), outputs within the trained command envelope.

The equations, signs and gains: docs/guidance.md.
"""

from apc_controller.guidance.laws import (
    LosConfig,
    LosOutput,
    LosState,
    StationKeepingConfig,
    StationKeepingOutput,
    StationKeepingState,
    clip_command,
    heading_hold_yaw_rate,
    los_command,
    station_keeping_command,
    world_to_body,
)
from apc_controller.guidance.paths import Circle, FigureEight, Line, Path, PathPoint, Polyline, wrap_angle

__all__ = [
    "Circle",
    "FigureEight",
    "Line",
    "LosConfig",
    "LosOutput",
    "LosState",
    "Path",
    "PathPoint",
    "Polyline",
    "StationKeepingConfig",
    "StationKeepingOutput",
    "StationKeepingState",
    "clip_command",
    "heading_hold_yaw_rate",
    "los_command",
    "station_keeping_command",
    "world_to_body",
    "wrap_angle",
]
