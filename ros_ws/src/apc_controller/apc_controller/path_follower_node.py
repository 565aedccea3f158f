"""``path_follower``: the guidance laws on ROS 2, a path (or a pose to hold) in, ``cmd_vel`` out.

The node reads the robot's pose from ``odom`` (nav_msgs/Odometry, pose in the odom frame), runs
:mod:`apc_controller.guidance` at ``rate_hz`` on the node clock (sim time under ``use_sim_time``) and
publishes the body-velocity command on ``cmd_vel`` (geometry_msgs/Twist, or TwistStamped with
``cmd_vel_stamped``) for ``apc_node``, its cross-track error on ``path_follower/cross_track_error``
(std_msgs/Float64) and its status on ``/diagnostics``.

What it follows, the last given of:

- a nav_msgs/Path on ``path_follower/path`` (odom frame): two poses or more are the waypoints of a
  :class:`~apc_controller.guidance.paths.Polyline` (their positions; orientations are not used), a
  single pose is held by station keeping (position and the yaw of its orientation), an empty Path
  stops. A Path with a non-finite value, a bad orientation (single pose), a foreign frame or repeated
  waypoints is rejected, counted and logged (throttled); the previous path is kept;
- the path the parameters describe (``path_shape``: line, circle, figure_eight or station), placed
  relative to the robot's pose when following starts (``path_frame`` ``robot``) or in odom: at start
  (first odom) and on each call of ``~/follow``.

Safety: odom older than ``odom_timeout_s`` (node clock; while the node clock stands still, the wall
clock) -> one zero ``cmd_vel``, then nothing until odom is back (``apc_node`` then holds zero on its
own ``cmd_vel`` timeout). ``~/stop`` (std_srvs/Trigger) publishes one zero command and drops the path.
Parameters and topics: docs/ros_interface.md; the laws: docs/guidance.md.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from apc_common import names
from apc_common import robot_spec as spec
from apc_common import ros_conversions as conv
from apc_common.node_runtime import (
    EXECUTOR_PARAMETER,
    STREAM_QOS,
    Parameter,
    declare_parameters,
    publish_status,
    run_node,
)
from apc_common.observation import yaw as quat_yaw
from apc_controller.guidance import (
    Circle,
    FigureEight,
    Line,
    LosConfig,
    LosState,
    Polyline,
    StationKeepingConfig,
    StationKeepingState,
    los_command,
    station_keeping_command,
)

SHAPES = ("none", "line", "circle", "figure_eight", "station")
FRAMES = ("robot", "odom")
#: nav_msgs/Path subscription: reliable (a path must not be lost), shallow (only the newest counts).
PATH_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=10, reliability=QoSReliabilityPolicy.RELIABLE)
#: Parameters that describe the parameter path: a change takes effect at the next ``~/follow``.
PATH_PARAMETERS = (
    "path_shape",
    "path_frame",
    "path_start",
    "path_heading_rad",
    "line_length_m",
    "circle_radius_m",
    "circle_direction",
)

#: Every path_follower parameter (docs/ros_interface.md lists them with these defaults).
PARAMETERS: tuple[Parameter, ...] = (
    Parameter(
        "path_shape",
        "none",
        "path from the parameters: 'none' (wait for path_follower/path), 'line', 'circle', 'figure_eight', 'station'",
    ),
    Parameter(
        "path_frame",
        "robot",
        "'robot': path_start and path_heading_rad relative to the robot's pose when following starts "
        "(x forward, y left); 'odom': in the odom frame",
    ),
    Parameter(
        "path_start",
        [0.0, 0.0],
        "line start, circle point, figure-eight crossing or station position (x, y) [m] in path_frame",
    ),
    Parameter("path_heading_rad", 0.0, "direction of the path at path_start (station: the yaw to hold) [rad]"),
    Parameter("path_speed_mps", 0.3, "desired speed along the path [m/s]", low=0.0, high=1.0),
    Parameter("line_length_m", 100.0, "line: distance from path_start to its end [m]", low=1e-3, high=1e6),
    Parameter("circle_radius_m", 3.0, "circle and figure-eight (each lobe): radius [m]", low=1e-3, high=1e6),
    Parameter("circle_direction", 1, "circle: +1 counter-clockwise (centre to the left), -1 clockwise"),
    Parameter(
        "follow_depth",
        True,
        "hold the path's z (parameter paths: the robot's z when following starts; Path poses: their z); false: vz = 0",
    ),
    Parameter(
        "hold_at_end",
        True,
        "past the end of a line or waypoint path: hold the end point (final direction) by station keeping; "
        "false: go on along the last segment",
    ),
    Parameter(
        "waypoint_switch_distance_m",
        0.0,
        "waypoint path: switch to the next segment this far before the corner [m]",
        low=0.0,
        high=1e6,
    ),
    Parameter("lookahead_m", LosConfig.lookahead_m, "ILOS lookahead Delta [m]", low=1e-3, high=100.0),
    Parameter(
        "station_max_heading_offset_rad",
        StationKeepingConfig.max_heading_offset_rad,
        "station keeping: how far the heading may leave the target yaw to point surge at the drift "
        "(0 for a robot that sways) [rad]",
        low=0.0,
        high=math.pi,
    ),
    Parameter("rate_hz", 50.0, "guidance rate on the node clock [Hz]", read_only=True, low=1.0, high=1000.0),
    Parameter(
        "odom_timeout_s",
        0.5,
        "odom older than this (node clock) -> one zero cmd_vel, then no command until odom is back [s]",
        low=0.0,
        high=3600.0,
    ),
    Parameter(
        "cmd_vel_stamped",
        False,
        "publish cmd_vel as geometry_msgs/TwistStamped (true) or geometry_msgs/Twist (false)",
        read_only=True,
    ),
    Parameter(
        "hardware_id",
        "apc_controller",
        "hardware_id of the /diagnostics status: which robot this guidance drives",
        read_only=True,
    ),
    EXECUTOR_PARAMETER,
)


def _check_path_parameters(p: dict) -> None:
    """ValueError for a path description the node cannot build."""
    if p["path_shape"] not in SHAPES:
        raise ValueError(f"parameter path_shape must be one of {', '.join(SHAPES)}, got {p['path_shape']!r}")
    if p["path_frame"] not in FRAMES:
        raise ValueError(f"parameter path_frame must be 'robot' or 'odom', got {p['path_frame']!r}")
    start = np.asarray(p["path_start"], dtype=float).reshape(-1)
    if start.size != 2 or not np.all(np.isfinite(start)):
        raise ValueError(f"parameter path_start must be 2 finite numbers [m], got {list(p['path_start'])!r}")
    if not math.isfinite(float(p["path_heading_rad"])):
        raise ValueError("parameter path_heading_rad must be finite")
    if p["circle_direction"] not in (1, -1):
        raise ValueError(f"parameter circle_direction must be 1 or -1, got {p['circle_direction']!r}")


class Active:
    """What the node follows: a path (ILOS) or a pose (station keeping), with the law's state."""

    def __init__(self, kind: str, source: str, path=None, target=None, target_yaw: float = 0.0, segment: int = 0):
        self.kind, self.source = kind, source
        self.path = path
        self.target = None if target is None else np.asarray(target, dtype=float)
        self.target_yaw = float(target_yaw)
        self.los_state = LosState(segment=segment)
        self.sk_state = StationKeepingState()

    @property
    def station(self) -> bool:
        """True while holding a pose (``station``, or the end of a path)."""
        return self.path is None


class PathFollowerNode(Node):
    """odom and a path in, cmd_vel, the cross-track error and /diagnostics out."""

    def __init__(self):
        super().__init__("path_follower")
        declare_parameters(self, PARAMETERS)
        self._p = {prm.name: self.get_parameter(prm.name).value for prm in PARAMETERS}
        _check_path_parameters(self._p)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.hardware_id = self._p["hardware_id"]
        self.diagnostic_name = names.diagnostic_name(self.get_fully_qualified_name(), names.GUIDANCE_COMPONENT)
        self.dt_s = 1.0 / float(self._p["rate_hz"])

        # State.
        self.active: Active | None = None
        self._follow_after: int | None = None  # build the parameter path from the first odom stamped after
        self._odom: dict | None = None  # {"stamp", "arrival" (node clock ns), "wall" (s), "position", "yaw", "frame"}
        self._odom_stale = False
        self._commanding = False  # a non-zero command stream is out (a stop or a stale odom ends it once)
        self._last_command = np.zeros(4)
        self._last_cross_track = math.nan
        self._last_along_track = math.nan
        self._last_rejection = ""
        self._last_failure = ""
        self.counts = {
            "ticks": 0,
            "paths_received": 0,
            "paths_rejected": 0,
            "odom_rejected": 0,
            "odom_stale_events": 0,
            "stops": 0,
            "step_failures": 0,
        }
        self._window_counts = dict(self.counts)

        stamped = bool(self._p["cmd_vel_stamped"])
        self.pub_cmd = self.create_publisher(TwistStamped if stamped else Twist, names.CMD_VEL, STREAM_QOS)
        self.pub_cross = self.create_publisher(Float64, names.PATH_FOLLOWER_CROSS_TRACK, STREAM_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, 10)
        self.cmd_vel_topic = self.resolve_topic_name(names.CMD_VEL)
        self.path_topic = self.resolve_topic_name(names.PATH_FOLLOWER_PATH)
        self.create_subscription(PathMsg, names.PATH_FOLLOWER_PATH, self._on_path, PATH_QOS)
        self.create_subscription(Odometry, names.ODOM, self._on_odom, qos_profile_sensor_data)
        self.create_service(Trigger, names.PATH_FOLLOWER_STOP_SERVER, self._on_stop)
        self.create_service(Trigger, names.PATH_FOLLOWER_FOLLOW_SERVER, self._on_follow)
        self.create_timer(self.dt_s, self._on_timer)  # node clock: sim time under use_sim_time
        self.create_timer(1.0, self._on_wall_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        if self._p["path_shape"] != "none":
            self._follow_after = -1  # the first odom
        self.get_logger().info(
            f"path_follower started: path_shape={self._p['path_shape']}, path_frame={self._p['path_frame']}, "
            f"speed {self._p['path_speed_mps']} m/s, cmd_vel {self.cmd_vel_topic}, path topic {self.path_topic}, "
            f"use_sim_time={self.get_parameter('use_sim_time').value}"
        )

    def _on_set_parameters(self, params) -> SetParametersResult:
        candidate = dict(self._p)
        candidate.update({prm.name: prm.value for prm in params if prm.name in candidate})
        try:
            _check_path_parameters(candidate)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._p = candidate
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------------------------------
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _los_config(self) -> LosConfig:
        return LosConfig(lookahead_m=float(self._p["lookahead_m"]), dt_s=self.dt_s)

    def _station_config(self) -> StationKeepingConfig:
        return StationKeepingConfig(
            max_heading_offset_rad=float(self._p["station_max_heading_offset_rad"]), dt_s=self.dt_s
        )

    def _position(self, position3: np.ndarray) -> np.ndarray:
        """The robot's position as the laws take it: with z when following depth."""
        return position3 if self._p["follow_depth"] else position3[:2]

    # -- inputs ------------------------------------------------------------------------------------
    def _on_odom(self, msg: Odometry) -> None:
        try:
            p = msg.pose.pose.position
            position = np.array([p.x, p.y, p.z], dtype=float)
            if not np.all(np.isfinite(position)):
                raise ValueError(f"position {position.tolist()} is not finite")
            yaw = float(quat_yaw(conv.quat_msg_to_wxyz(msg.pose.pose.orientation)))
        except ValueError as error:
            self.counts["odom_rejected"] += 1
            self._last_rejection = f"{self.resolve_topic_name(names.ODOM)}: {error}"
            return
        self._odom = {
            "stamp": conv.time_to_ns(msg.header.stamp),
            "arrival": self._now_ns(),
            "wall": time.monotonic(),
            "position": position,
            "yaw": yaw,
            "frame": msg.header.frame_id,
        }

    def _reject_path(self, why: str) -> None:
        self.counts["paths_rejected"] += 1
        self._last_rejection = f"{self.path_topic}: {why}"
        keeping = f"keeping the {self.active.kind} path" if self.active is not None else "no path to keep"
        self.get_logger().warning(
            f"rejected path on {self.path_topic}: {why}; {keeping} ({self.counts['paths_rejected']} rejected so far)",
            throttle_duration_sec=1.0,
        )

    def _on_path(self, msg: PathMsg) -> None:
        self.counts["paths_received"] += 1
        try:
            active = self._active_from_path(msg)
        except ValueError as error:
            self._reject_path(str(error))
            return
        if active is None:
            self._stop("an empty path")
            return
        self._follow_after = None
        self._set_active(active)

    def _active_from_path(self, msg: PathMsg) -> Active | None:
        """The Active of a nav_msgs/Path (None for an empty one); ValueError naming what is wrong."""
        odom_frame = self._odom["frame"] if self._odom is not None else spec.ODOM_FRAME
        frames = {"", odom_frame, spec.ODOM_FRAME}
        if msg.header.frame_id not in frames:
            raise ValueError(f"frame {msg.header.frame_id!r} is not the odom frame {odom_frame!r}")
        if not msg.poses:
            return None
        points = []
        for i, pose in enumerate(msg.poses):
            if pose.header.frame_id not in frames:
                raise ValueError(f"pose {i}: frame {pose.header.frame_id!r} is not the odom frame {odom_frame!r}")
            p = pose.pose.position
            point = np.array([p.x, p.y, p.z], dtype=float)
            if not np.all(np.isfinite(point)):
                raise ValueError(f"pose {i}: position {point.tolist()} is not finite")
            points.append(point if self._p["follow_depth"] else point[:2])
        if len(points) == 1:
            try:
                yaw = float(quat_yaw(conv.quat_msg_to_wxyz(msg.poses[0].pose.orientation)))
            except ValueError as error:
                raise ValueError(f"pose 0 (station keeping): {error}") from None
            return Active("station", "topic", target=points[0], target_yaw=yaw)
        path = Polyline(np.array(points), float(self._p["waypoint_switch_distance_m"]))
        segment = 0
        if self._odom is not None:  # start on the segment nearest the robot
            segment = path.closest(self._position(self._odom["position"])).segment
        return Active("polyline", "topic", path=path, segment=segment)

    def _active_from_parameters(self, position: np.ndarray, yaw: float) -> Active:
        """The parameter path placed for a robot at ``position`` (3,) with heading ``yaw``."""
        p = self._p
        start = np.asarray(p["path_start"], dtype=float)
        heading = float(p["path_heading_rad"])
        if p["path_frame"] == "robot":
            c, s = math.cos(yaw), math.sin(yaw)
            start = position[:2] + np.array([c * start[0] - s * start[1], s * start[0] + c * start[1]])
            heading += yaw
        start3 = np.array([start[0], start[1], position[2]])
        direction = np.array([math.cos(heading), math.sin(heading), 0.0])
        shape = p["path_shape"]
        if shape == "line":
            return Active("line", "parameters", path=Line(start3, start3 + float(p["line_length_m"]) * direction))
        if shape == "circle":
            sign, radius = int(p["circle_direction"]), float(p["circle_radius_m"])
            centre = start3 + sign * radius * np.array([-direction[1], direction[0], 0.0])
            start_angle = math.atan2(start3[1] - centre[1], start3[0] - centre[0])
            return Active("circle", "parameters", path=Circle(centre, radius, sign, start_angle))
        if shape == "figure_eight":
            return Active("figure_eight", "parameters", path=FigureEight(start3, float(p["circle_radius_m"]), heading))
        if shape == "station":
            return Active("station", "parameters", target=self._position(start3), target_yaw=heading)
        raise ValueError("path_shape is 'none': no path in the parameters")

    def _set_active(self, active: Active) -> None:
        self.active = active
        what = (
            f"holding ({', '.join(f'{v:.2f}' for v in active.target)}), yaw {active.target_yaw:.2f} rad"
            if active.station
            else f"{len(active.path.waypoints_m)} waypoints"
            if active.kind == "polyline"
            else f"at {self._p['path_speed_mps']} m/s"
        )
        self.get_logger().info(f"following {active.kind} from the {active.source}: {what}")

    def _on_stop(self, request, response):
        self._stop(f"{names.PATH_FOLLOWER_STOP} called")
        response.success = True
        response.message = "stopped: zero cmd_vel sent, path dropped"
        return response

    def _on_follow(self, request, response):
        if self._p["path_shape"] == "none":
            response.success = False
            response.message = "path_shape is 'none': set it (line, circle, figure_eight, station) first"
            return response
        self._follow_after = self._odom["stamp"] if self._odom is not None else -1
        response.success = True
        response.message = f"following the {self._p['path_shape']} from the robot's next odom pose"
        return response

    def _stop(self, why: str) -> None:
        self.counts["stops"] += 1
        self.active = None
        self._follow_after = None
        self._publish_zero()
        self.get_logger().info(f"stopped ({why}): zero cmd_vel, no path")

    # -- output ------------------------------------------------------------------------------------
    def _publish_command(self, command: np.ndarray) -> None:
        vx, vy, vz, r = (float(v) for v in command)
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.linear.z, twist.angular.z = vx, vy, vz, r
        if self._p["cmd_vel_stamped"]:
            msg = TwistStamped(twist=twist)
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.header.frame_id = spec.BASE_FRAME
        else:
            msg = twist
        self.pub_cmd.publish(msg)
        self._last_command = np.asarray(command, dtype=float)

    def _publish_zero(self) -> None:
        self._publish_command(np.zeros(4))
        self._commanding = False

    def _odom_is_stale(self, why: str) -> None:
        if not self._odom_stale:
            self._odom_stale = True
            self.counts["odom_stale_events"] += 1
            stopped = "zero cmd_vel sent, no command until odom is back" if self._commanding else "no command"
            self.get_logger().warning(f"odom stale ({why}): {stopped}")
        if self._commanding:
            self._publish_zero()

    # -- the guidance tick ---------------------------------------------------------------------------
    def _on_timer(self) -> None:
        if self._odom is None:
            return
        age_s = (self._now_ns() - self._odom["arrival"]) * 1e-9
        if age_s > float(self._p["odom_timeout_s"]):
            self._odom_is_stale(f"last odom {age_s:.2f} s ago")
            return
        if self._odom_stale:
            self._odom_stale = False
            self.get_logger().info("odom back: guidance resumed")
        odom = self._odom
        if self._follow_after is not None and odom["stamp"] > self._follow_after:
            self._follow_after = None
            try:
                self._set_active(self._active_from_parameters(odom["position"], odom["yaw"]))
            except ValueError as error:
                self._last_failure = f"cannot build the parameter path: {error}"
                self.get_logger().error(self._last_failure)
        if self.active is None:
            return
        try:
            command, cross = self._step(self.active, odom["position"], odom["yaw"])
        except ValueError as error:  # a law refused its inputs: hold still rather than guess
            self.counts["step_failures"] += 1
            self._last_failure = str(error)
            self.get_logger().error(f"guidance step failed ({error}): zero cmd_vel", throttle_duration_sec=1.0)
            self._publish_command(np.zeros(4))
            return
        self.counts["ticks"] += 1
        self._publish_command(command)
        self._commanding = True
        self._last_cross_track = cross
        self.pub_cross.publish(Float64(data=float(cross)))

    def _step(self, active: Active, position3: np.ndarray, yaw: float) -> tuple[np.ndarray, float]:
        """One law call: (command, cross-track error or, station keeping, the distance to the target)."""
        position = self._position(position3)
        if not active.station:
            out = los_command(
                active.path, position, yaw, float(self._p["path_speed_mps"]), self._los_config(), active.los_state
            )
            active.los_state = out.state
            self._last_along_track = out.point.along_track_m
            if not (out.point.finished and self._p["hold_at_end"]):
                return out.command, out.point.cross_track_m
            # Past the end of a line or waypoint path: hold its end, facing along its last direction.
            end = active.path.end_m if isinstance(active.path, Line) else active.path.waypoints_m[-1]
            active.path, active.target, active.target_yaw = None, self._position(end), out.point.tangent_rad
            self.get_logger().info(f"end of the {active.kind} path reached: holding its end point")
        target = active.target if position.size == active.target.size else active.target[:2]
        out = station_keeping_command(target, active.target_yaw, position, yaw, self._station_config(), active.sk_state)
        active.sk_state = out.state
        return out.command, out.distance_m

    # -- wall clock: the odom check while the node clock stands still, /diagnostics ---------------------
    def _on_wall_timer(self) -> None:
        if self._odom is not None and self._commanding:
            wall_age = time.monotonic() - self._odom["wall"]
            if wall_age > max(float(self._p["odom_timeout_s"]), 1.0):
                self._odom_is_stale(f"no odom for {wall_age:.2f} s of wall time")
        self._publish_diagnostics()

    def _mode(self) -> str:
        if self.active is None:
            return "waiting" if self._follow_after is not None else "idle"
        if self.active.station and self.active.kind != "station":
            return f"{self.active.kind} (holding the end)"
        return self.active.kind

    def _publish_diagnostics(self) -> None:
        window = {k: self.counts[k] - self._window_counts[k] for k in self.counts}
        self._window_counts = dict(self.counts)
        odom_age = "nan"
        if self._odom is not None:
            odom_age = f"{(self._now_ns() - self._odom['arrival']) * 1e-9:.3f}"
        status = DiagnosticStatus(name=self.diagnostic_name, hardware_id=self.hardware_id)
        if self._odom is None:
            status.level, status.message = DiagnosticStatus.WARN, "no odom yet: not commanding"
        elif self._odom_stale:
            status.level, status.message = DiagnosticStatus.WARN, "odom stale: not commanding"
        elif window["step_failures"]:
            status.level, status.message = DiagnosticStatus.WARN, f"guidance step failed ({self._last_failure})"
        elif self.active is None:
            status.level = DiagnosticStatus.WARN
            status.message = "waiting for odom to place the path" if self._follow_after is not None else "no path"
        elif window["paths_rejected"]:
            status.level = DiagnosticStatus.WARN
            status.message = f"{window['paths_rejected']} paths rejected in 1 s, following the previous one"
        else:
            status.level, status.message = DiagnosticStatus.OK, f"following: {self._mode()}"
        values = {
            "mode": self._mode(),
            "source": self.active.source if self.active is not None else "",
            "path_speed_mps": str(self._p["path_speed_mps"]),
            "cross_track_error_m": f"{self._last_cross_track:.4f}",
            "along_track_m": f"{self._last_along_track:.3f}",
            "segment": str(self.active.los_state.segment) if self.active is not None else "",
            "odom_age_s": odom_age,
            "odom_stale": "true" if self._odom_stale else "false",
            "commanding": "true" if self._commanding else "false",
            "cmd_vel": " ".join(f"{v:.3f}" for v in self._last_command),
            "cmd_vel_topic": self.cmd_vel_topic,
            "path_topic": self.path_topic,
            "last_rejection": self._last_rejection,
        }
        publish_status(self, self.pub_diag, status, values, self.counts, window)


def main(args: list[str] | None = None) -> int:
    """``ros2 run apc_controller path_follower``."""
    return run_node("path_follower", PathFollowerNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
