"""``sim_node``: the MuJoCo amphibious-quadruped simulator on ROS 2.

Parameters, topics, QoS, timing and safety around :class:`apc_sim.simulator.Simulator` (a batch of one
of the training env, never resetting by itself). Topics, services and parameters: docs/ros_interface.md.

Per 50 Hz tick k (sim time k * 0.02 s) it publishes, in this order and all stamped k * 0.02 s:
``/clock``, ``sim/ground_truth``, ``imu``, ``odom``, ``thrust_feedback`` and ``joint_states``
(last, so a controller that ticks on it has the rest of the tick), then ``/tf`` and ``sim/markers``
for viewers (apc_sim.visualization; ``robot_description`` and ``/tf_static`` once, latched). The names
are relative (apc_common.names): ``--ros-args -r __ns:=/robot1`` moves them and the services under
``/robot1``; ``frame_prefix`` keeps two robots' frames apart on the global ``/tf``.

Modes (parameter ``mode``):
  lockstep  publish tick k, wait for the ActuatorCommand stamped k (a later stamp, or a zero stamp,
            also counts; an older stamp is held but does not advance), then step. No command within
            ``lockstep_timeout_s`` of wall time: step anyway (the watchdog decides what is applied),
            so a dead controller never deadlocks the simulator. Until the first valid command
            (``lockstep_wait_for_first_command``) tick 0 is only republished.
  realtime  step on a wall-clock schedule of 50 Hz * ``real_time_factor`` with the latest valid command.

Safety: commands need exactly 12 joint targets and 4 thrusts, all finite (otherwise rejected, the
last valid command is held); the simulator clamps them to the limits. Watchdog: no valid command
for ``watchdog_timeout_s`` of sim time -> zero thrust, joints held at the nominal pose.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import fields

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from apc_common import names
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
    running,
)
from apc_msgs.msg import ActuatorCommand, SimGroundTruth, ThrustFeedback
from apc_msgs.srv import InjectFault, SetDisturbance
from apc_sim import world_processes as world
from apc_sim.env_config import MAX_LATENCY_STEPS, PlantVariation
from apc_sim.simulator import (
    Simulator,
    check_current,
    check_disturbance_max,
    check_fault_probability,
    default_scenario,
    load_scenario,
    make_sim_env_config,
)
from apc_sim.visualization import VisualizationPublisher

#: /clock as rosgraph expects it (reliable, depth 1 would drop nothing on localhost either).
CLOCK_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)

MODES = ("lockstep", "realtime")
WORLDS = ("open_water", "shore")
#: The command subscription: reliable with a deep queue, so that a flood of rogue messages on the topic
#: (rejected cheaply, one by one) cannot push the controller's command for the tick out before it is taken.
COMMAND_SUBSCRIPTION_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)
#: How often the stepping loops look for new commands while they wait [s].
COMMAND_POLL_S = 0.0005
#: Event counters, reported on /diagnostics (totals and per 1 s window).
COUNTS = ("ticks", "commands_received", "commands_rejected", "stale_commands", "watchdog_trips", "instabilities")
#: Rejected commands per second from which /diagnostics reports WARN.
REJECTED_WARN_PER_S = 10


def _service(handler):
    """A service callback that answers success=false with the error instead of dying on one."""

    def wrapped(self, request, response):
        try:
            return handler(self, request, response)
        except Exception as error:  # noqa: BLE001 - a bad request must not take the simulator down
            response.success = False
            response.message = f"{type(error).__name__}: {error}"
            self.get_logger().error(f"service {handler.__name__} failed: {response.message}")
            return response

    wrapped.__name__ = handler.__name__
    return wrapped


#: Every sim_node parameter (docs/ros_interface.md lists them with these defaults).
PARAMETERS: tuple[Parameter, ...] = (
    Parameter(
        "physics_dt", spec.PHYSICS_DT_S, "physics step [s] (robot_spec; 4 substeps per 50 Hz tick)", read_only=True
    ),
    Parameter("tick_dt", spec.POLICY_DT_S, "control tick [s] (robot_spec)", read_only=True),
    Parameter("mode", "lockstep", "'lockstep' (wait for each tick's command) or 'realtime'", read_only=True),
    Parameter("real_time_factor", 1.0, "realtime mode: sim seconds per wall second", low=0.01, high=100.0),
    Parameter("lockstep_timeout_s", 0.2, "lockstep: wall time to wait for a tick's command", low=0.001, high=60.0),
    Parameter(
        "lockstep_wait_for_first_command",
        True,
        "lockstep: hold tick 0 (republished) until the first valid command arrives",
    ),
    Parameter(
        "lockstep_wait_for_subscribers",
        0,
        "lockstep: also hold tick 0 until odom has this many matched "
        "subscriptions (so a recorder or test probe that discovers the simulator late misses no tick)",
        read_only=True,
    ),
    Parameter(
        "watchdog_timeout_s", 0.2, "sim time without a valid command before thrust is zeroed", low=0.0, high=60.0
    ),
    Parameter(
        "disturbance_max_n",
        0.0,
        "random disturbance process: each world axis uniform in [-F, F] N, new every 4 s (0 = none)",
        low=0.0,
        high=world.DISTURBANCE_LIMIT_N,
    ),
    Parameter("fault_probability", 0.0, "random thruster faults: probability per thruster per 4 s", low=0.0, high=1.0),
    Parameter("water_current", [0.0, 0.0, 0.0], "uniform water current, odom frame [m/s] (3 floats)"),
    Parameter("noise_enabled", True, "sensor noise of Table I on the published sensors"),
    Parameter("seed", 0, "seed of the world processes, initial state and noise (reset re-seeds)", read_only=True),
    Parameter("scenario_file", "", "YAML/JSON scenario (Scenario.from_dict keys); '' = none", read_only=True),
    Parameter(
        "water_enabled",
        True,
        "water (fluid forces, buoyancy); false = land with a floor, the trunk spawned standing height above it",
        read_only=True,
    ),
    Parameter(
        "world",
        "open_water",
        "'open_water' (the pool, or land with water_enabled false) or 'shore' (dry land for x <= 1 m, a "
        "17 deg slope into water 2 m deep: apc_sim.shore)",
        read_only=True,
    ),
    Parameter(
        "shore_spawn_x_m",
        0.0,
        "shore world: the trunk's x at start and reset [m] (dry land up to 1 m, the waterline near 1.3 m, "
        "the deep floor from about 7.9 m), placed standing height above the ground there, facing the water (+x)",
        low=-40.0,
        high=40.0,
        read_only=True,
    ),
    Parameter("publish_ground_truth", True, "publish sim/ground_truth"),
    Parameter("publish_tf", True, "publish /tf every tick (odom -> base_link and every leg joint)"),
    Parameter("publish_markers", True, "publish sim/markers every tick (thrust and true disturbance arrows)"),
    Parameter(
        "frame_prefix",
        "",
        "put before every frame id the node publishes ('robot1/' -> robot1/base_link), so that two robots' "
        "frames differ on /tf",
        read_only=True,
    ),
    Parameter(
        "hardware_id",
        "apc_sim",
        "hardware_id of the /diagnostics status: which (simulated) robot this simulator is",
        read_only=True,
    ),
    # The plant (apc_sim.env_config.PlantVariation): the defaults are the nominal robot.
    Parameter(
        "actuation_latency_steps",
        0,
        f"actuation latency: ticks between a command and the actuators (0..{MAX_LATENCY_STEPS})",
        read_only=True,
    ),
    Parameter(
        "actuation_latency_substeps",
        0,
        "actuation latency: physics substeps (5 ms) on top, 0..3, run on the command before",
        read_only=True,
    ),
    Parameter("buoyancy_offset_n", 0.0, "added to the buoyant force (weight x 1.0), + = up [N]", read_only=True),
    Parameter(
        "cob_offset_m", [0.0, 0.0, 0.0], "centre of buoyancy moved, base_link frame [m] (3 floats)", read_only=True
    ),
    Parameter(
        "mass_scale", 1.0, "every body's mass and inertia (buoyancy keeps its ratio to the weight)", read_only=True
    ),
    Parameter(
        "thrust_gain",
        [1.0, 1.0, 1.0, 1.0],
        "produced / nominal force per thruster FL, FR, RL, RR (/thrust_feedback stays nominal)",
        read_only=True,
    ),
    Parameter("drag_scale", 1.0, "fluid density and viscosity: every fluid force and torque", read_only=True),
    EXECUTOR_PARAMETER,
)
#: The sim_node parameters that make up the plant variation (the same names as PlantVariation's fields).
PLANT_PARAMETERS = (
    "actuation_latency_steps",
    "actuation_latency_substeps",
    "buoyancy_offset_n",
    "cob_offset_m",
    "mass_scale",
    "thrust_gain",
    "drag_scale",
)


def _describe_plant(variation: PlantVariation) -> str:
    nominal = PlantVariation()
    changed = [
        f"{f.name}={getattr(variation, f.name)}"
        for f in fields(variation)
        if getattr(variation, f.name) != getattr(nominal, f.name)
    ]
    return ", ".join(changed) if changed else "nominal"


def plant_variation_from_parameters(values: dict) -> PlantVariation:
    """The PlantVariation of sim_node's plant parameters; ValueError naming the parameter if one is invalid."""
    variation = PlantVariation(**{k: tuple(v) if isinstance(v, (list, tuple)) else v for k, v in values.items()})
    try:
        variation.validate(prefix="")
    except ValueError as error:
        raise ValueError(f"parameter {error}") from None
    return variation


class SimNode(Node):
    """The simulator node: actuator commands in, sensors, ground truth and /clock out."""

    def __init__(self):
        super().__init__("sim_node")
        declare_parameters(self, PARAMETERS)
        g = self.get_parameter
        # Parameters read every tick, cached (kept current by _on_set_parameters).
        self._p = {
            name: g(name).value
            for name in (
                "real_time_factor",
                "lockstep_timeout_s",
                "watchdog_timeout_s",
                "lockstep_wait_for_first_command",
                "publish_ground_truth",
                "publish_tf",
                "publish_markers",
            )
        }

        self.hardware_id = g("hardware_id").value
        # "<node's fully qualified name>: <component>": two stacks' statuses differ on /diagnostics.
        self.diagnostic_name = names.diagnostic_name(self.get_fully_qualified_name(), names.SIM_COMPONENT)
        self.mode = g("mode").value
        if self.mode not in MODES:
            raise ValueError(f"parameter mode must be one of {MODES}, got {self.mode!r}")
        self.seed = int(g("seed").value)
        variation = plant_variation_from_parameters({name: g(name).value for name in PLANT_PARAMETERS})
        self.world = g("world").value
        if self.world not in WORLDS:
            raise ValueError(f"parameter world must be one of {WORLDS}, got {self.world!r}")
        cfg = make_sim_env_config(
            g("disturbance_max_n").value,
            g("fault_probability").value,
            check_current(g("water_current").value),
            g("noise_enabled").value,
            g("water_enabled").value,
            None if variation.is_nominal() else variation,
            shore_spawn_x_m=g("shore_spawn_x_m").value if self.world == "shore" else None,
        )
        scenario_file = g("scenario_file").value
        # No scenario: random processes per the parameters (both off by default), no random commands.
        scenario = load_scenario(scenario_file) if scenario_file else default_scenario()
        self.sim = Simulator(cfg, self.seed, scenario)

        # Command state.
        self.tick = 0
        self._held_joint = spec.NOMINAL_JOINT_POS_RAD.copy()
        self._held_thrust = np.zeros(spec.NUM_THRUSTERS)
        self._last_cmd_tick: int | None = None  # tick at which the last valid command arrived
        self._cmd_for_tick = False
        self._watchdog_tripped = False
        self.counts = {name: 0 for name in COUNTS}
        self._window_counts = dict(self.counts)
        self._last_rejection = ""

        # Topics.
        # Topics and services (apc_common.names: relative, so __ns and remapping move them; /clock and
        # /diagnostics absolute by ROS convention).
        self.pub_clock = self.create_publisher(ClockMsg, names.CLOCK, CLOCK_QOS)
        self.pub_truth = self.create_publisher(SimGroundTruth, names.GROUND_TRUTH, STREAM_QOS)
        self.pub_imu = self.create_publisher(Imu, names.IMU, STREAM_QOS)
        self.pub_odom = self.create_publisher(Odometry, names.ODOM, STREAM_QOS)
        self.pub_thrust = self.create_publisher(ThrustFeedback, names.THRUST_FEEDBACK, STREAM_QOS)
        self.pub_joints = self.create_publisher(JointState, names.JOINT_STATES, STREAM_QOS)
        # Commands are read by the stepping loop itself (CommandReader, no executor events): a flood on
        # the topic costs only what is read and cannot delay the controller's command behind a queue.
        self.command_reader = CommandReader(self, names.ACTUATOR_CMD, ActuatorCommand, COMMAND_SUBSCRIPTION_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, 10)
        self.create_timer(1.0, self._report, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_service(Trigger, names.SIM_RESET, self._on_reset)
        self.create_service(InjectFault, names.SIM_INJECT_FAULT, self._on_inject_fault)
        self.create_service(SetDisturbance, names.SIM_SET_DISTURBANCE, self._on_set_disturbance)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.frame_prefix = check_frame_prefix(g("frame_prefix").value)
        self.visualization = VisualizationPublisher(self, self.sim, self.frame_prefix)
        self._init_messages()

        self.get_logger().info(
            f"sim_node started: mode={self.mode}, physics_dt={spec.PHYSICS_DT_S} s, tick={spec.POLICY_DT_S} s, "
            f"world={self.world}, water={'on' if cfg.water.enabled else 'off'}, "
            f"noise={'on' if cfg.noise.enabled else 'off'}, "
            f"disturbance_max_n={cfg.disturbance_max_n}, fault_probability={cfg.fault_probability}, "
            f"seed={self.seed}, scenario={scenario_file or 'none'}, "
            f"plant={_describe_plant(variation)}"
        )

    # ------------------------------------------------------------------------------------------
    # Parameters
    def _on_set_parameters(self, params) -> SetParametersResult:
        # Check every value first, then apply: a rejected set changes nothing.
        sim, updates = self.sim, []
        for prm in params:
            name, value = prm.name, prm.value
            try:
                if name == "disturbance_max_n":
                    updates.append(lambda v=check_disturbance_max(value): sim.set_random_processes(disturbance_max_n=v))
                elif name == "fault_probability":
                    updates.append(
                        lambda v=check_fault_probability(value): sim.set_random_processes(fault_probability=v)
                    )
                elif name == "water_current":
                    updates.append(lambda c=check_current(value): sim.set_current(c))
                elif name == "noise_enabled":
                    updates.append(lambda v=value: sim.set_noise_enabled(v))
                elif name in ("real_time_factor", "lockstep_timeout_s"):
                    if not (math.isfinite(value) and value > 0):
                        raise ValueError("must be > 0")
                elif name == "watchdog_timeout_s":
                    if not (math.isfinite(value) and value >= 0):
                        raise ValueError("must be >= 0")
            except (TypeError, ValueError) as error:
                return SetParametersResult(successful=False, reason=f"{name}: {error}")
        for update in updates:
            update()
        for prm in params:
            if prm.name in self._p:
                self._p[prm.name] = prm.value
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------------------------------
    # Messages
    def _init_messages(self) -> None:
        noise = self.sim.noise
        self._msg_clock = ClockMsg()
        self._msg_joints = JointState()
        prefix = self.frame_prefix
        self._msg_joints.header.frame_id = prefix + spec.BASE_FRAME
        self._msg_joints.name = list(spec.JOINT_NAMES)
        self._msg_imu = Imu()
        self._msg_imu.header.frame_id = prefix + spec.IMU_FRAME
        self._msg_odom = Odometry()
        self._msg_odom.header.frame_id = prefix + spec.ODOM_FRAME
        self._msg_odom.child_frame_id = prefix + spec.BASE_FRAME
        self._msg_thrust = ThrustFeedback()
        self._msg_thrust.header.frame_id = prefix + spec.BASE_FRAME
        self._msg_truth = SimGroundTruth()
        self._msg_truth.header.frame_id = prefix + spec.ODOM_FRAME
        self._noise_covariances(noise)

    def _noise_covariances(self, noise) -> None:
        on = noise.enabled
        ang = conv.uniform_variance(noise.ang_vel_radps if on else 0.0)
        lin = conv.uniform_variance(noise.lin_vel_mps if on else 0.0)
        tiny = conv.uniform_variance(0.0)  # noise-free quantities (simulated exactly)
        self._msg_imu.orientation_covariance = conv.diagonal_covariance([tiny] * 3)
        self._msg_imu.angular_velocity_covariance = conv.diagonal_covariance([ang] * 3)
        self._msg_imu.linear_acceleration_covariance = conv.diagonal_covariance([tiny] * 3)
        self._msg_odom.pose.covariance = conv.diagonal_covariance([tiny] * 6)
        self._msg_odom.twist.covariance = conv.diagonal_covariance([lin] * 3 + [ang] * 3)
        self._noise_on = on

    def publish_state(self) -> None:
        """Publish the state of the current tick (everything stamped tick * 0.02 s)."""
        r = self.sim.sensors()
        stamp = conv.tick_to_time(self.tick)
        if self.sim.noise.enabled != self._noise_on:
            self._noise_covariances(self.sim.noise)
        self._msg_clock.clock = stamp
        self.pub_clock.publish(self._msg_clock)

        truth = None  # computed once a tick, for sim/ground_truth and the markers
        if self._p["publish_ground_truth"]:
            truth, t = self.sim.ground_truth(), self._msg_truth
            t.header.stamp = stamp
            t.disturbance_force_n = conv.vector3(truth.disturbance_force_world_n)
            t.disturbance_force_body_n = conv.vector3(truth.disturbance_force_body_n)
            t.thruster_health = truth.thruster_health.tolist()
            t.base_position_m.x, t.base_position_m.y, t.base_position_m.z = (float(v) for v in truth.base_position_m)
            t.base_orientation = conv.quat_wxyz_to_msg(truth.base_quat_wxyz)
            t.submerged_fraction = truth.submerged_fraction
            self.pub_truth.publish(t)

        imu = self._msg_imu
        imu.header.stamp = stamp
        imu.orientation = conv.quat_wxyz_to_msg(r.quat_wxyz)
        imu.angular_velocity = conv.vector3(r.base_ang_vel_radps)
        imu.linear_acceleration = conv.vector3(r.linear_accel_mps2)
        self.pub_imu.publish(imu)

        odom = self._msg_odom
        odom.header.stamp = stamp
        pos = r.position_m
        odom.pose.pose.position.x, odom.pose.pose.position.y, odom.pose.pose.position.z = (float(v) for v in pos)
        odom.pose.pose.orientation = imu.orientation
        odom.twist.twist.linear = conv.vector3(r.base_lin_vel_mps)
        odom.twist.twist.angular = imu.angular_velocity
        self.pub_odom.publish(odom)

        thrust = self._msg_thrust
        thrust.header.stamp = stamp
        thrust.thrusts_n = r.thrust_feedback_n.tolist()
        self.pub_thrust.publish(thrust)

        joints = self._msg_joints
        joints.header.stamp = stamp
        joints.position = r.joint_pos_rad.tolist()
        joints.velocity = r.joint_vel_radps.tolist()
        joints.effort = r.joint_torque_nm.tolist()
        self.pub_joints.publish(joints)  # last: a controller ticking on it has the whole tick
        # For viewers only: after joint_states, so the controller computes while these are built.
        if self._p["publish_tf"]:
            self.visualization.publish_tf(stamp)
        if self._p["publish_markers"]:
            self.visualization.publish_markers(stamp, truth)

    # ------------------------------------------------------------------------------------------
    # Commands, watchdog, stepping
    def _on_command(self, data: bytes) -> None:
        # Called for every message, so a flood of bad ones must cost little: read the CDR bytes
        # directly (raw subscription), count, never log here (the 1 Hz report logs the counts).
        try:
            stamp_ns, joints, thrusts = conv.actuator_command_from_cdr(data)
            joints, thrusts = spec.check_actuator_commands(joints, thrusts)
            stamp_tick = self._command_tick(stamp_ns)
        except ValueError as error:
            self.counts["commands_rejected"] += 1
            self._last_rejection = str(error)
            return
        self._held_joint, self._held_thrust = joints, thrusts  # the simulator clamps them to the limits
        self.counts["commands_received"] += 1
        self._last_cmd_tick = stamp_tick
        if self._watchdog_tripped:
            self._watchdog_tripped = False
            self.get_logger().info("actuator commands resumed: watchdog released")
        if stamp_tick == self.tick:  # the reply to the tick being served (a late reply is held, no more)
            self._cmd_for_tick = True

    def _command_tick(self, stamp_ns: int) -> int:
        """The tick a command answers: its stamp's (0 = unstamped: the current tick). ValueError for a
        stamp that is negative, ahead of the simulator, or older than the watchdog allows."""
        if stamp_ns == 0:
            return self.tick
        if stamp_ns < 0:
            raise ValueError(f"negative stamp {stamp_ns * 1e-9:.3f} s")
        stamp_tick = round(stamp_ns / conv.NANOSECONDS_PER_TICK)
        if stamp_tick > self.tick:
            raise ValueError(
                f"stamp {stamp_ns * 1e-9:.3f} s is ahead of the simulator ({self.tick * spec.POLICY_DT_S:.3f} s)"
            )
        if self._watchdog_expired(self.tick - stamp_tick):
            self.counts["stale_commands"] += 1
            raise ValueError(f"stale stamp {stamp_ns * 1e-9:.3f} s (sim time {self.tick * spec.POLICY_DT_S:.3f} s)")
        return stamp_tick

    def _watchdog_expired(self, age_ticks: int) -> bool:
        """Whether a command ``age_ticks`` old is past the watchdog (a command for this tick never is)."""
        return age_ticks > 0 and age_ticks * spec.POLICY_DT_S >= self._p["watchdog_timeout_s"] - 1e-9

    def _command_to_apply(self) -> tuple[np.ndarray, np.ndarray]:
        if self._last_cmd_tick is None:
            return spec.NOMINAL_JOINT_POS_RAD, np.zeros(spec.NUM_THRUSTERS)
        age_ticks = self.tick - self._last_cmd_tick
        if self._watchdog_expired(age_ticks):
            if not self._watchdog_tripped:
                self._watchdog_tripped = True
                self.counts["watchdog_trips"] += 1
                self.get_logger().warning(
                    f"watchdog: no valid {self.command_reader.topic} for {age_ticks * spec.POLICY_DT_S:.2f} s "
                    "of sim time: "
                    "zero thrust, joints held at the nominal pose"
                )
            return spec.NOMINAL_JOINT_POS_RAD, np.zeros(spec.NUM_THRUSTERS)
        return self._held_joint, self._held_thrust

    def advance(self) -> None:
        """Step the physics one tick with the command the watchdog allows, then publish the new state."""
        joints, thrusts = self._command_to_apply()
        if not self.sim.apply_command(joints, thrusts):
            self.counts["instabilities"] += 1
            self.get_logger().error(
                "MuJoCo reported an unstable simulation (forces beyond what the model can integrate): the robot "
                f"is back at its seeded initial state [{self.counts['instabilities']} so far]"
            )
        self.counts["ticks"] += 1
        self.tick += 1
        self._cmd_for_tick = False
        self.publish_state()

    # ------------------------------------------------------------------------------------------
    # Reporting: counts, not per-message logs, so that a flood of bad input costs almost nothing
    def _report(self) -> None:
        window = {k: self.counts[k] - self._window_counts[k] for k in self.counts}
        self._window_counts = dict(self.counts)
        if window["commands_rejected"]:
            self.get_logger().warning(
                f"rejected {window['commands_rejected']} {self.command_reader.topic} messages in the last second "
                f"(last: {self._last_rejection}); holding the last valid command"
            )
        # REP-107 / diagnostic_msgs: ERROR while the robot is not under control (the watchdog holds
        # it, or the physics blew up), WARN for what degrades without stopping it, else OK.
        status = DiagnosticStatus(name=self.diagnostic_name, hardware_id=self.hardware_id)
        if self._watchdog_tripped:
            status.level = DiagnosticStatus.ERROR
            status.message = "watchdog: no valid actuator command, zero thrust and nominal joints"
        elif window["instabilities"]:
            status.level, status.message = DiagnosticStatus.ERROR, "unstable simulation reset"
        elif window["commands_rejected"] >= REJECTED_WARN_PER_S:
            status.level = DiagnosticStatus.WARN
            status.message = f"{window['commands_rejected']} actuator commands rejected in 1 s"
        elif self._last_cmd_tick is None:
            status.level = DiagnosticStatus.WARN
            status.message = "no valid actuator command yet: zero thrust and nominal joints"
        else:
            status.level, status.message = DiagnosticStatus.OK, "ok"
        values = {
            "mode": self.mode,
            "sim_time_s": f"{self.tick * spec.POLICY_DT_S:.2f}",
            "watchdog_tripped": "true" if self._watchdog_tripped else "false",
            "watchdog_timeout_s": str(self._p["watchdog_timeout_s"]),
            "command_topic": self.command_reader.topic,
            "last_rejection": self._last_rejection,
        }
        publish_status(self, self.pub_diag, status, values, self.counts, window)

    # ------------------------------------------------------------------------------------------
    # Services
    @_service
    def _on_reset(self, request, response):
        self.sim.reset()  # every reset starts the same, seeded episode
        self._held_joint = spec.NOMINAL_JOINT_POS_RAD.copy()
        self._held_thrust = np.zeros(spec.NUM_THRUSTERS)
        # Sim time keeps increasing (use_sim_time nodes dislike time jumping back): the reset state is
        # a new tick, published now; in lockstep the controller's reply to it advances the sim.
        self.tick += 1
        self._cmd_for_tick = False
        self.publish_state()
        response.success = True
        response.message = f"episode reset (seed {self.seed}) at sim time {self.tick * spec.POLICY_DT_S:.2f} s"
        self.get_logger().info(response.message)
        return response

    @_service
    def _on_inject_fault(self, request, response):
        index, health = int(request.thruster_index), float(request.health)
        try:
            self.sim.set_thruster_health(index, health)
        except ValueError as error:
            response.success, response.message = False, str(error)
        else:
            response.success = True
            response.message = f"thruster {index} ({spec.LEG_NAMES[index]}) health set to {health:.2f}"
        self._log_service(self.resolve_service_name(names.SIM_INJECT_FAULT), response)
        return response

    @_service
    def _on_set_disturbance(self, request, response):
        force = None if request.use_random_process else conv.vector3_to_array(request.force_n)
        try:
            response.message = self.sim.set_disturbance(force)
            response.success = True
        except ValueError as error:
            response.success, response.message = False, str(error)
        self._log_service(self.resolve_service_name(names.SIM_SET_DISTURBANCE), response)
        return response

    def _log_service(self, name: str, response) -> None:
        # (rclpy refuses one call site logging at two severities: two call sites)
        if response.success:
            self.get_logger().info(f"{name}: {response.message}")
        else:
            self.get_logger().warning(f"{name}: {response.message}")

    # ------------------------------------------------------------------------------------------
    # Main loops
    def run(self, executor: Executor) -> None:
        """Publish tick 0, then step in the configured mode until stopped."""
        self.publish_state()
        if self.mode == "lockstep":
            self._run_lockstep(executor)
        else:
            self._run_realtime(executor)

    def destroy_node(self) -> None:
        """Destroy the node and its command reader."""
        self.command_reader.destroy()
        super().destroy_node()

    def _run_lockstep(self, executor) -> None:
        published = time.monotonic()
        waiting_logged = False
        wait_for_subscribers = self.get_parameter("lockstep_wait_for_subscribers").value
        while running():
            self.command_reader.drain(self._on_command)
            timeout = self._p["lockstep_timeout_s"]
            waited = time.monotonic() - published
            holding = self.tick == 0 and self.pub_odom.get_subscription_count() < wait_for_subscribers
            if self._cmd_for_tick and not holding:
                self.advance()
                published = time.monotonic()
                continue
            if waited >= timeout:
                if holding or (self._last_cmd_tick is None and self._p["lockstep_wait_for_first_command"]):
                    if not waiting_logged:
                        waiting_logged = True
                        self.get_logger().info(
                            f"lockstep: waiting for the first {self.command_reader.topic} "
                            "(republishing the current tick)"
                        )
                    self.publish_state()
                else:
                    self.advance()  # missing command: the watchdog decides what is applied
                published = time.monotonic()
                continue
            executor.spin_once(timeout_sec=min(timeout - waited, COMMAND_POLL_S))

    def _run_realtime(self, executor) -> None:
        next_tick = time.monotonic()
        while running():
            period = spec.POLICY_DT_S / self._p["real_time_factor"]
            now = time.monotonic()
            self.command_reader.drain(self._on_command)
            if now >= next_tick:
                next_tick += period
                if now - next_tick > 5 * period:  # fell far behind (suspended?): do not burst
                    next_tick = now + period
                self.advance()
                continue
            executor.spin_once(timeout_sec=min(next_tick - now, COMMAND_POLL_S))


def main(args: list[str] | None = None) -> int:
    """``ros2 run apc_sim sim_node``."""
    return run_node(
        "sim_node",
        SimNode,
        startup_errors=(OSError,),
        spin=lambda node, executor: node.run(executor),
        close=lambda node: node.sim.close(),
        args=args,
    )


if __name__ == "__main__":
    sys.exit(main())
