"""``apc_node``: the learned adaptive propulsion controller (legs + thrusters) on ROS 2.

Message plumbing, parameters, timing and safety around :class:`apc_controller.controller_step.ControllerStep`
(the ROS-free step: observation, 50-step history, student -> policy -> predictor, actuator commands).
Topics, services and parameters: docs/ros_interface.md.

Timing (``trigger``): ``joint_states`` (default) runs one step per new /joint_states stamp; with
``sync_sensors`` it waits until /imu, /odom and /thrust_feedback of that stamp (or later) have arrived,
so in the simulator's lockstep every step sees one consistent tick. The command is stamped with that
/joint_states stamp (the lockstep simulator matches on it); a republished tick gets the same command
again. ``timer``: a ``rate_hz`` timer on the node clock steps on the latest sensors.

Names are relative (apc_common.names): ``-r __ns:=/robot1`` moves every topic and ``~/reset`` under
``/robot1``. cmd_vel is a geometry_msgs/Twist, or a TwistStamped with ``cmd_vel_stamped``.

Safety: /cmd_vel older than ``cmd_vel_timeout_s`` -> zero velocity command; non-finite /cmd_vel
ignored; commands clamped to the trained envelope (robot_spec.COMMAND_LOW/HIGH); sensors older than
``sensor_timeout_s`` or a non-finite policy output -> zero thrust, nominal joints. A missing or
invalid bundle stops the node at start with a clear message and exit code 1.
"""

from __future__ import annotations

import os
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from apc_common import markers, names
from apc_common import robot_spec as spec
from apc_common import ros_conversions as conv
from apc_common.frames import check_frame_prefix
from apc_common.node_runtime import (
    EXECUTOR_PARAMETER,
    STREAM_QOS,
    CommandReader,
    Parameter,
    declare_parameters,
    publish_status,
    run_node,
)
from apc_common.observation import Proprioception
from apc_controller.amphibious import MODE_NAMES, AmphibiousPolicy, AmphibiousStep, MediumConfig
from apc_msgs.msg import ActuatorCommand, DisturbanceEstimate, MediumEstimate, ThrustFeedback

COMMAND_LOW, COMMAND_HIGH = np.array(spec.COMMAND_LOW), np.array(spec.COMMAND_HIGH)
CONTROLLERS = ("policy", "allocation", "amphibious")
#: apc_node's start_mode -> AmphibiousPolicy.start_swimming (None: found from the first window).
START_MODES = {"auto": None, "walk": False, "swim": True}
SENSORS = ("imu", "odom", "thrust")  # besides joint_states
#: Invalid input messages per second from which /diagnostics reports WARN.
REJECTED_WARN_PER_S = 10
#: /cmd_vel queue: deep, so that a flood of invalid messages cannot push the valid ones out unseen.
CMD_VEL_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=100, reliability=QoSReliabilityPolicy.RELIABLE)


def repo_root() -> Path:
    """The repository root: $APC_REPO_ROOT, else the first parent of this source with requirements.lock."""
    env = os.environ.get("APC_REPO_ROOT")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "requirements.lock").is_file() or (parent / "policies").is_dir():
            return parent
    return here.parents[4]


def default_policy_path() -> str:
    """``<repo>/policies/apc32``: the shipped APC bundle."""
    return str(repo_root() / "policies" / "apc32")


def default_walk_policy_path() -> str:
    """``<repo>/policies/walk_slope``: the shipped land gait fine-tuned on the slope (the amphibious
    controller's)."""
    return str(repo_root() / "policies" / "walk_slope")


def default_estimator_path() -> str:
    """``<repo>/policies/apc32_allocation``: the student and predictor trained under the allocation controller."""
    return str(repo_root() / "policies" / "apc32_allocation")


#: Every apc_node parameter (docs/ros_interface.md lists them with these defaults).
PARAMETERS: tuple[Parameter, ...] = (
    Parameter(
        "policy_path",
        default_policy_path(),
        "policy bundle directory (manifest.json + weights.safetensors)",
        read_only=True,
    ),
    Parameter(
        "backend",
        "torch",
        "'torch': run policy_path's networks with torch; 'onnxruntime': run its ONNX export "
        "(controller.onnx, from scripts/export_onnx.py) with onnxruntime, without importing torch",
        read_only=True,
    ),
    Parameter(
        "controller",
        "policy",
        "'policy': policy_path's policy acts; 'allocation': the model-based velocity loop + thrust allocation "
        "acts, fed by estimator_path's student and predictor; 'amphibious': walk_policy_path's land gait and "
        "policy_path's swimming policy, switched by the medium estimate (apc_controller.amphibious)",
        read_only=True,
    ),
    Parameter(
        "walk_policy_path",
        default_walk_policy_path(),
        "controller 'amphibious': the land gait's bundle directory",
        read_only=True,
    ),
    Parameter(
        "medium_window_s",
        MediumConfig.window_s,
        "controller 'amphibious': the medium estimate's window (medians of the last this long) [s]",
        read_only=True,
        low=0.02,
        high=10.0,
    ),
    Parameter(
        "swim_above",
        MediumConfig.swim_above,
        "controller 'amphibious': walk -> swim once the submerged fraction stays at or above this for medium_hold_s",
        read_only=True,
        low=0.0,
        high=1.0,
    ),
    Parameter(
        "walk_below",
        MediumConfig.walk_below,
        "controller 'amphibious': swim -> walk once the submerged fraction stays at or below this for medium_hold_s",
        read_only=True,
        low=0.0,
        high=1.0,
    ),
    Parameter(
        "medium_hold_s",
        MediumConfig.hold_s,
        "controller 'amphibious': how long the fraction must stay past a threshold [s]",
        read_only=True,
        low=0.0,
        high=10.0,
    ),
    Parameter(
        "start_mode",
        "auto",
        "controller 'amphibious': the mode at start and after a reset: 'walk', 'swim', or 'auto' (found from "
        "the medium estimate's first window)",
        read_only=True,
    ),
    Parameter(
        "estimator_path",
        default_estimator_path(),
        "controller 'allocation': the APC bundle whose student and predictor estimate disturbance and health",
        read_only=True,
    ),
    Parameter(
        "trigger",
        "joint_states",
        "'joint_states': one step per new /joint_states stamp; 'timer': rate_hz on the node clock",
        read_only=True,
    ),
    Parameter(
        "rate_hz",
        50.0,
        "timer trigger rate [Hz] (the policy was trained at 50 Hz)",
        read_only=True,
        low=1.0,
        high=1000.0,
    ),
    Parameter(
        "cmd_vel_stamped",
        False,
        "cmd_vel is geometry_msgs/TwistStamped (true) or geometry_msgs/Twist (false); the other type is not heard",
        read_only=True,
    ),
    Parameter("sync_sensors", True, "joint_states trigger: wait for imu/odom/thrust_feedback of the same stamp"),
    Parameter(
        "cmd_vel_timeout_s", 0.5, "cmd_vel older than this (node clock) -> zero velocity command", low=0.0, high=3600.0
    ),
    Parameter("sensor_timeout_s", 0.1, "sensors older than this -> zero thrust, nominal joints", low=0.0, high=60.0),
    Parameter(
        "deadline_s",
        spec.POLICY_DT_S,
        "compute time per step above which a deadline miss is counted",
        low=0.0,
        high=1.0,
    ),
    Parameter("estimate_frame", spec.ODOM_FRAME, "frame of the published disturbance force: 'odom' or 'base_link'"),
    Parameter(
        "frame_prefix", "", "put before every frame id the node publishes ('robot1/' -> robot1/odom)", read_only=True
    ),
    Parameter(
        "hardware_id",
        "apc_controller",
        "hardware_id of the /diagnostics status: which robot this controller drives",
        read_only=True,
    ),
    Parameter(
        "torch_threads",
        1,
        "intra-op threads of torch or onnxruntime (1 is fastest for a batch of one)",
        read_only=True,
    ),
    EXECUTOR_PARAMETER,
)


class ApcNode(Node):
    """The controller node: sensors and /cmd_vel in, /apc/actuator_cmd and the estimates out."""

    def __init__(self):
        super().__init__("apc_node")
        declare_parameters(self, PARAMETERS)
        g = self.get_parameter
        # Parameters read every step, cached (kept current by _on_set_parameters).
        self._p = {
            name: g(name).value
            for name in ("sync_sensors", "cmd_vel_timeout_s", "sensor_timeout_s", "deadline_s", "estimate_frame")
        }
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.hardware_id = g("hardware_id").value
        # "<node's fully qualified name>: <component>": two stacks' statuses differ on /diagnostics.
        self.diagnostic_name = names.diagnostic_name(self.get_fully_qualified_name(), names.CONTROL_COMPONENT)
        self.trigger = g("trigger").value
        if self.trigger not in ("joint_states", "timer"):
            raise ValueError(f"parameter trigger must be 'joint_states' or 'timer', got {self.trigger!r}")
        self.controller_kind = g("controller").value
        if self.controller_kind not in CONTROLLERS:
            raise ValueError(f"parameter controller must be one of {CONTROLLERS}, got {self.controller_kind!r}")
        self.backend = g("backend").value
        if self.backend not in ("torch", "onnxruntime"):
            raise ValueError(f"parameter backend must be 'torch' or 'onnxruntime', got {self.backend!r}")
        if self.backend == "onnxruntime" and self.controller_kind == "allocation":
            raise ValueError("parameter backend 'onnxruntime' runs controllers 'policy' and 'amphibious' only")
        if g("start_mode").value not in START_MODES:
            raise ValueError(f"parameter start_mode must be one of {tuple(START_MODES)}, got {g('start_mode').value!r}")
        if g("estimate_frame").value not in (spec.ODOM_FRAME, spec.BASE_FRAME):
            raise ValueError(
                f"parameter estimate_frame must be 'odom' or 'base_link', got {g('estimate_frame').value!r}"
            )

        from apc_controller.controller_step import ControllerStep

        self.policy_path = g("estimator_path" if self.controller_kind == "allocation" else "policy_path").value
        threads = max(1, int(g("torch_threads").value))
        self.bundle = self._load(self.policy_path, threads)
        policy = self.bundle
        if self.controller_kind == "allocation":
            from apc_controller.allocation.controller import AllocationPolicy

            policy = AllocationPolicy(estimator=self.bundle)  # ValueError for a bundle without a predictor
        self.amphibious = self.controller_kind == "amphibious"
        if self.amphibious:
            self.walk_policy_path = g("walk_policy_path").value
            medium = MediumConfig(
                g("medium_window_s").value, g("swim_above").value, g("walk_below").value, g("medium_hold_s").value
            )  # ValueError for an empty hysteresis band
            walk = self._load(self.walk_policy_path, threads)
            self.controller = AmphibiousStep(
                AmphibiousPolicy(walk, policy, medium, START_MODES[g("start_mode").value]), 1
            )
        else:
            self.controller = ControllerStep(policy, 1)
        self.has_estimate = self.bundle.has_predictor

        # State.
        self.sensors: dict[str, dict] = {}  # name -> {"stamp": ns, "arrival": node-clock ns, values...}
        self.joints: dict | None = None
        self._pending_stamp: int | None = None
        self._last_stamp: int | None = None  # stamp of the last policy step
        self._last_step_arrival: int | None = None  # node-clock ns of the last step's sensors
        self._first_joints_arrival: int | None = None
        self._cached_cmd: ActuatorCommand | None = None
        self._cmd_vel = np.zeros(4)
        self._cmd_vel_time: int | None = None  # node-clock ns of the last valid cmd_vel
        self._cmd_vel_timed_out = True
        self._stale = False
        self._reset_history = False
        self._medium_mode: str | None = None  # the amphibious controller's mode and estimate, last step
        self._medium_fraction = float("nan")
        self._last_rejection = self._last_clamp = self._last_failure = ""
        # Statistics (since the last /diagnostics).
        self.compute_s: deque = deque(maxlen=5000)
        self.periods_s: deque = deque(maxlen=5000)
        self._last_step_wall: float | None = None
        self.counts = {
            "steps": 0,
            "deadline_misses": 0,
            "missed_ticks": 0,
            "stale_events": 0,
            "cmd_vel_rejected": 0,
            "cmd_vel_clamped": 0,
            "cmd_vel_timeouts": 0,
            "nonfinite_actions": 0,
            "step_failures": 0,
            "sensor_rejected": 0,
        }
        self._window_counts = dict(self.counts)

        # Topics (apc_common.names: relative, so __ns and remapping move them). joint_states is
        # subscribed last: a wait set with several ready sensors hands it out last.
        sensor = qos_profile_sensor_data
        self.pub_cmd = self.create_publisher(ActuatorCommand, names.ACTUATOR_CMD, STREAM_QOS)
        self.pub_est = self.create_publisher(DisturbanceEstimate, names.DISTURBANCE_ESTIMATE, STREAM_QOS)
        if self.amphibious:
            self.pub_medium = self.create_publisher(MediumEstimate, names.MEDIUM_ESTIMATE, STREAM_QOS)
        # The estimated force as an arrow at the base, for viewers (sim_node draws the true one).
        self.frame_prefix = check_frame_prefix(g("frame_prefix").value)
        self.pub_markers = self.create_publisher(MarkerArray, names.APC_MARKERS, STREAM_QOS)
        self._estimate_arrow = markers.ArrowMarkers(
            [(markers.NS_DISTURBANCE_ESTIMATE, self.frame_prefix + spec.BASE_FRAME)]
        )
        self.pub_diag = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, 10)
        # cmd_vel is read once per control step from a subscription of a helper node that no executor
        # spins (CommandReader): a flood on it then costs only what is read, and cannot queue up
        # events ahead of the sensors of the next tick.
        # One type per topic in DDS: with cmd_vel_stamped a plain Twist publisher does not match (and
        # the reverse), so the other type is never delivered.
        stamped = bool(g("cmd_vel_stamped").value)
        self._cmd_vel_from_cdr = conv.velocity_command_stamped_from_cdr if stamped else conv.velocity_command_from_cdr
        self.cmd_vel_reader = CommandReader(self, names.CMD_VEL, TwistStamped if stamped else Twist, CMD_VEL_QOS)
        self.create_subscription(Imu, names.IMU, self._on_imu, sensor)
        self.create_subscription(Odometry, names.ODOM, self._on_odom, sensor)
        self.create_subscription(ThrustFeedback, names.THRUST_FEEDBACK, self._on_thrust, sensor)
        self.create_subscription(JointState, names.JOINT_STATES, self._on_joint_states, sensor)
        self.create_service(Trigger, names.APC_RESET_SERVER, self._on_reset)
        period = 1.0 / g("rate_hz").value
        self.create_timer(period, self._on_timer)  # node clock: sim time under use_sim_time
        self.create_timer(1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))

        self.get_logger().info(
            f"apc_node started: controller {self.controller_kind}, backend {self.backend}, policy "
            + (f"{self.walk_policy_path} on land, " if self.amphibious else "")
            + f"{self.policy_path} (kind {self.bundle.kind}, latent "
            f"{self.bundle.latent_dim}, estimate {'on' if self.has_estimate else 'off'}), trigger={self.trigger}, "
            f"use_sim_time={g('use_sim_time').value}"
        )

    def _load(self, path: str, threads: int):
        """The bundle at ``path`` for this backend; raises BundleError for a bad bundle (or export). The
        imports are here, not at module import: the start-up error messages come first, and the
        onnxruntime backend never imports torch."""
        if self.backend == "onnxruntime":
            from apc_controller.deploy.onnx_policy import OnnxPolicy

            return OnnxPolicy(Path(path), intra_op_threads=threads)
        import torch

        from apc_controller.learning.bundle import PolicyBundle

        torch.set_num_threads(threads)
        return PolicyBundle(Path(path))

    def destroy_node(self) -> None:
        """Destroy the node and its /cmd_vel reader."""
        self.cmd_vel_reader.destroy()
        super().destroy_node()

    def _on_set_parameters(self, params) -> SetParametersResult:
        for prm in params:
            if prm.name == "estimate_frame" and prm.value not in (spec.ODOM_FRAME, spec.BASE_FRAME):
                return SetParametersResult(successful=False, reason="estimate_frame must be 'odom' or 'base_link'")
        for prm in params:
            if prm.name in self._p:
                self._p[prm.name] = prm.value
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------------------------------
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_reset(self, request, response):
        self.controller.reset()
        response.success = True
        response.message = "controller history and previous action cleared"
        return response

    def _on_cmd_vel(self, data: bytes) -> None:
        # Called for every message, so a flood must cost little: read the CDR bytes directly (raw
        # subscription), count, never log here (the 1 Hz diagnostics log the counts).
        try:
            cmd = self._cmd_vel_from_cdr(data)
            if not np.all(np.isfinite(cmd)):
                raise ValueError(f"non-finite values {cmd.tolist()}")
        except ValueError as error:
            self.counts["cmd_vel_rejected"] += 1
            self._last_rejection = f"{self.cmd_vel_reader.topic}: {error}"
            return
        clamped = np.clip(cmd, COMMAND_LOW, COMMAND_HIGH)
        if not np.array_equal(clamped, cmd):
            self.counts["cmd_vel_clamped"] += 1
            self._last_clamp = (
                f"{self.cmd_vel_reader.topic} {cmd.tolist()} clamped to the trained envelope {clamped.tolist()}"
            )
        self._cmd_vel = clamped
        self._cmd_vel_time = self._now_ns()

    def _store(self, name: str, stamp, **values) -> None:
        self.sensors[name] = {"stamp": conv.time_to_ns(stamp), "arrival": self._now_ns(), **values}

    def _reject_sensor(self, name: str, error: Exception) -> None:
        self.counts["sensor_rejected"] += 1
        self._last_rejection = f"{self.resolve_topic_name(name)}: {error}"

    def _on_imu(self, msg: Imu) -> None:
        try:
            quat, ang = conv.imu_arrays(msg)
            # the amphibious controller's medium estimate reads the accelerometer
            accel = conv.imu_specific_force(msg) if self.amphibious else None
        except ValueError as error:
            return self._reject_sensor(names.IMU, error)
        self._store("imu", msg.header.stamp, quat=quat, ang_vel=ang, accel=accel)
        self._maybe_step()

    def _on_odom(self, msg: Odometry) -> None:
        try:
            lin, quat = conv.odom_arrays(msg)
        except ValueError as error:
            return self._reject_sensor(names.ODOM, error)
        self._store("odom", msg.header.stamp, lin_vel=lin, quat=quat)
        self._maybe_step()

    def _on_thrust(self, msg: ThrustFeedback) -> None:
        try:
            thrust = conv.thrust_feedback_array(msg)
        except ValueError as error:
            return self._reject_sensor(names.THRUST_FEEDBACK, error)
        self._store("thrust", msg.header.stamp, thrust=thrust)
        self._maybe_step()

    def _on_joint_states(self, msg: JointState) -> None:
        try:
            pos, vel = conv.joint_state_arrays(msg)
            # the amphibious controller's medium estimate reads the joint torques
            effort = conv.joint_effort_array(msg) if self.amphibious else None
        except ValueError as error:
            return self._reject_sensor(names.JOINT_STATES, error)
        stamp = conv.time_to_ns(msg.header.stamp)
        self.joints = {"stamp": stamp, "arrival": self._now_ns(), "pos": pos, "vel": vel, "effort": effort}
        if self._first_joints_arrival is None:
            self._first_joints_arrival = self.joints["arrival"]
        if self.trigger != "joint_states":
            return
        if self._last_stamp is not None and stamp < self._last_stamp:
            self.get_logger().warning("sensor time went back (simulator restarted?): controller state reset")
            self._forget()
        if self._last_stamp is not None and stamp == self._last_stamp:
            if self._cached_cmd is not None:  # a republished tick (lockstep start): same answer again
                self.pub_cmd.publish(self._cached_cmd)
            return
        if self._pending_stamp is not None and self._pending_stamp != stamp:
            self.counts["missed_ticks"] += 1  # the previous tick never got all its sensors
        self._pending_stamp = stamp
        self._maybe_step()

    def _forget(self) -> None:
        self.controller.reset()
        self._last_stamp = self._pending_stamp = None
        self._cached_cmd = None

    def _maybe_step(self) -> None:
        stamp = self._pending_stamp
        if stamp is None:
            return
        if self._p["sync_sensors"]:
            for name in SENSORS:
                s = self.sensors.get(name)
                if s is None or s["stamp"] < stamp:
                    return  # not all sensors of this tick yet
        self._pending_stamp = None
        self._safe_step(stamp)

    def _safe_step(self, stamp: int) -> None:
        try:
            self.step(stamp)
        except Exception as error:  # noqa: BLE001 - never die mid-mission: hold the robot safe instead
            self.counts["step_failures"] += 1
            self._last_failure = f"{type(error).__name__}: {error}"
            self.get_logger().error(
                f"control step failed ({type(error).__name__}: {error}): safe output", throttle_duration_sec=1.0
            )
            self._publish_safe(stamp)

    def _on_timer(self) -> None:
        self.cmd_vel_reader.drain(self._on_cmd_vel)  # keeps /cmd_vel's arrival times current between steps
        now = self._now_ns()
        timeout_ns = self._p["sensor_timeout_s"] * 1e9
        if self.joints is None:
            return  # no sensors at all yet: nothing to answer (the simulator's watchdog holds it safe)
        if self.trigger == "timer":
            if now - self.joints["arrival"] > timeout_ns:
                self._enter_stale(f"no /joint_states for {(now - self.joints['arrival']) / 1e9:.2f} s")
                self._publish_safe(self.joints["stamp"])
            else:
                self._safe_step(self.joints["stamp"])
            return
        last = self._last_step_arrival if self._last_step_arrival is not None else self._first_joints_arrival
        if now - last <= timeout_ns:
            return
        # No complete sensor tick for longer than the sensor timeout: hold the robot safe.
        self._enter_stale(f"no complete sensor tick for {(now - last) / 1e9:.2f} s")
        self._publish_safe(self.joints["stamp"])

    # ------------------------------------------------------------------------------------------
    def _enter_stale(self, why: str) -> None:
        if not self._stale:
            self._stale = True
            self.counts["stale_events"] += 1
        self._reset_history = True  # the history has a gap: restart it when sensors come back
        self.get_logger().warning(f"sensors stale ({why}): zero thrust, nominal joints", throttle_duration_sec=1.0)

    def _velocity_command(self) -> np.ndarray:
        timeout_ns = self._p["cmd_vel_timeout_s"] * 1e9
        if self._cmd_vel_time is None or self._now_ns() - self._cmd_vel_time > timeout_ns:
            if not self._cmd_vel_timed_out and self._cmd_vel_time is not None:
                self.counts["cmd_vel_timeouts"] += 1
                self.get_logger().warning(f"{self.cmd_vel_reader.topic} timed out: zero velocity command")
            self._cmd_vel_timed_out = True
            return np.zeros(4)
        self._cmd_vel_timed_out = False
        return self._cmd_vel

    def step(self, stamp_ns: int) -> None:
        """One policy step for the sensor tick stamped ``stamp_ns``; publishes the command (and estimate)."""
        t0 = time.perf_counter()
        if self._last_stamp is not None and stamp_ns - self._last_stamp > 1.5 * conv.NANOSECONDS_PER_TICK:
            self.counts["missed_ticks"] += int(round((stamp_ns - self._last_stamp) / conv.NANOSECONDS_PER_TICK)) - 1
        self._last_stamp = stamp_ns
        self._last_step_arrival = self.joints["arrival"]
        timeout_ns = self._p["sensor_timeout_s"] * 1e9
        old = [
            name for name in SENSORS if name not in self.sensors or stamp_ns - self.sensors[name]["stamp"] > timeout_ns
        ]
        if old:
            self._enter_stale(f"{', '.join('/' + n for n in old)} older than the joint states")
            self._publish_safe(stamp_ns)
            return
        if self._stale:
            self._stale = False
            self.get_logger().info("sensors back: control resumed")
        if self._reset_history:
            self._reset_history = False
            self.controller.reset()
        imu, odom, thrust, joints = self.sensors["imu"], self.sensors["odom"], self.sensors["thrust"], self.joints
        sensors = Proprioception(
            odom["lin_vel"], imu["ang_vel"], imu["quat"], joints["pos"], joints["vel"], thrust["thrust"]
        )
        self.cmd_vel_reader.drain(self._on_cmd_vel)
        if self.amphibious:
            out = self.controller.step(sensors, self._velocity_command(), joints["effort"], imu["accel"])
            self._publish_medium(stamp_ns)
        else:
            out = self.controller.step(sensors, self._velocity_command())
        if not out.finite[0]:
            self.counts["nonfinite_actions"] += 1
            self.get_logger().error("policy produced non-finite actions: safe output", throttle_duration_sec=1.0)
            self._publish_safe(stamp_ns)
            return
        compute = time.perf_counter() - t0
        self._publish_command(stamp_ns, out.joint_targets_rad[0], out.thrusts_n[0])
        if self.has_estimate and out.disturbance_force_body_n is not None:
            self._publish_estimate(stamp_ns, imu["quat"], out)
        self._record(t0, compute)

    def _record(self, t0: float, compute: float) -> None:
        self.counts["steps"] += 1
        self.compute_s.append(compute)
        if compute > self._p["deadline_s"]:
            self.counts["deadline_misses"] += 1
        if self._last_step_wall is not None:
            self.periods_s.append(t0 - self._last_step_wall)
        self._last_step_wall = t0

    def _publish_command(self, stamp_ns: int, joint_targets, thrusts) -> None:
        msg = ActuatorCommand()
        msg.header.stamp = conv.ns_to_time(stamp_ns)
        msg.header.frame_id = self.frame_prefix + spec.BASE_FRAME
        msg.joint_position_targets_rad = np.asarray(joint_targets, float).tolist()
        msg.thrusts_n = np.asarray(thrusts, float).tolist()
        self._cached_cmd = msg
        self.pub_cmd.publish(msg)

    def _publish_safe(self, stamp_ns: int) -> None:
        self._publish_command(stamp_ns, *self.controller.hold_safe())

    def _publish_medium(self, stamp_ns: int) -> None:
        msg = MediumEstimate()
        msg.header.stamp = conv.ns_to_time(stamp_ns)
        msg.header.frame_id = self.frame_prefix + spec.BASE_FRAME
        msg.submerged_fraction = float(self.controller.submerged_fraction[0])
        msg.mode = MediumEstimate.MODE_SWIM if self.controller.swimming[0] else MediumEstimate.MODE_WALK
        mode = MODE_NAMES[msg.mode]
        if self._medium_mode is not None and mode != self._medium_mode:
            self.get_logger().info(f"medium: submerged fraction {msg.submerged_fraction:.2f}, mode -> {mode}")
        self._medium_mode, self._medium_fraction = mode, msg.submerged_fraction
        self.pub_medium.publish(msg)

    def _publish_estimate(self, stamp_ns: int, quat_wxyz, out) -> None:
        force_body = out.disturbance_force_body_n[0]
        msg = DisturbanceEstimate()
        msg.header.stamp = conv.ns_to_time(stamp_ns)
        frame = self._p["estimate_frame"]
        if frame == spec.BASE_FRAME:
            msg.force_n = conv.vector3(force_body)
        else:
            frame = spec.ODOM_FRAME
            msg.force_n = conv.vector3(conv.body_to_world(quat_wxyz, force_body))
        msg.header.frame_id = self.frame_prefix + frame
        msg.thruster_health = np.asarray(out.thruster_health[0], float).tolist()
        if out.latent is not None:
            msg.latent = np.asarray(out.latent[0], np.float32).tolist()
        self.pub_est.publish(msg)
        arrow = markers.force_arrow_points(force_body)[None]
        self.pub_markers.publish(self._estimate_arrow.update(msg.header.stamp, arrow))

    # ------------------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        compute = np.array(self.compute_s) * 1e3
        periods = np.array(self.periods_s) * 1e3
        self.compute_s.clear()
        self.periods_s.clear()
        window = {k: self.counts[k] - self._window_counts[k] for k in self.counts}
        self._window_counts = dict(self.counts)

        def pct(a, q):
            return f"{np.percentile(a, q):.3f}" if a.size else "nan"

        rejected = window["cmd_vel_rejected"] + window["sensor_rejected"]
        if rejected:
            self.get_logger().warning(
                f"ignored {rejected} invalid messages in the last second (last: {self._last_rejection})"
            )
        if window["cmd_vel_clamped"]:
            self.get_logger().warning(
                f"{window['cmd_vel_clamped']} /cmd_vel clamped in the last second ({self._last_clamp})"
            )
        # REP-107 / diagnostic_msgs: ERROR while the robot gets the safe output instead of control
        # (stale sensors, a non-finite policy output, a failed step), WARN for degraded control, else OK.
        status = DiagnosticStatus(name=self.diagnostic_name, hardware_id=self.hardware_id)
        if self._stale:
            status.level, status.message = DiagnosticStatus.ERROR, "sensors stale: safe output"
        elif window["nonfinite_actions"]:
            status.level = DiagnosticStatus.ERROR
            status.message = (
                f"policy produced non-finite actions {window['nonfinite_actions']} times in 1 s: safe output"
            )
        elif window["step_failures"]:
            status.level, status.message = (
                DiagnosticStatus.ERROR,
                f"control step failed: safe output ({self._last_failure})",
            )
        elif window["deadline_misses"]:
            status.level, status.message = DiagnosticStatus.WARN, f"{window['deadline_misses']} deadline misses"
        elif window["missed_ticks"]:
            status.level, status.message = DiagnosticStatus.WARN, f"{window['missed_ticks']} sensor ticks missed"
        elif rejected >= REJECTED_WARN_PER_S:
            status.level, status.message = DiagnosticStatus.WARN, f"{rejected} invalid input messages in 1 s"
        elif not window["steps"]:
            status.level, status.message = DiagnosticStatus.WARN, "no control steps (no sensors?)"
        else:
            status.level, status.message = DiagnosticStatus.OK, "ok"
        values = {
            "policy_path": self.policy_path,
            "policy_kind": str(self.bundle.kind),
            **(
                {
                    "walk_policy_path": self.walk_policy_path,
                    "mode": str(self._medium_mode),
                    "submerged_fraction": f"{self._medium_fraction:.3f}",
                }
                if self.amphibious
                else {}
            ),
            "controller": self.controller_kind,
            "backend": self.backend,
            "steps_in_window": str(window["steps"]),
            "compute_p50_ms": pct(compute, 50),
            "compute_p99_ms": pct(compute, 99),
            "compute_max_ms": f"{compute.max():.3f}" if compute.size else "nan",
            "period_p50_ms": pct(periods, 50),
            "period_jitter_p99_ms": (
                f"{np.percentile(np.abs(periods - np.median(periods)), 99):.3f}" if periods.size else "nan"
            ),
            "deadline_s": str(self._p["deadline_s"]),
            "cmd_vel_topic": self.cmd_vel_reader.topic,
            "last_rejection": self._last_rejection,
            # The velocity command the policy is following now (zero while /cmd_vel is timed out).
            "cmd_vel_timed_out": "true" if self._cmd_vel_timed_out else "false",
            "cmd_vel_in_use": " ".join(
                f"{v:.3f}" for v in (0.0 * self._cmd_vel if self._cmd_vel_timed_out else self._cmd_vel)
            ),
        }
        counted = {k: v for k, v in window.items() if k != "steps"}  # steps_in_window is above
        publish_status(self, self.pub_diag, status, values, self.counts, counted)


def main(args: list[str] | None = None) -> int:
    """``ros2 run apc_controller apc_node``."""
    from apc_controller.learning.manifest import BundleError

    return run_node("apc_node", ApcNode, startup_errors=(BundleError,), args=args)


if __name__ == "__main__":
    sys.exit(main())
