"""A test-side ROS 2 participant: records the stack's topics, publishes cmd_vel, calls services.

It runs in its own rclpy Context with its executor spinning in a background thread, so tests can
poll what it recorded with ``conftest.wait_for``. Topics and services are named as the stack names
them (apc_common.names): ``"odom"``, or ``"/odom"`` as it resolves without a namespace, both mean
the stack's odometry in the probe's ``namespace`` (``Probe(namespace="/robot1")`` records
``/robot1/odom``); ``/clock`` and ``/diagnostics`` are global unless ``remap`` says otherwise.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict, deque

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from apc_common import names
from apc_common import robot_spec as spec
from apc_common import ros_conversions as conv
from apc_controller.service_calls import call_with_resend, poll_future
from apc_msgs.msg import ActuatorCommand, DisturbanceEstimate, MediumEstimate, SimGroundTruth, ThrustFeedback
from apc_msgs.srv import InjectFault, SetDisturbance

# Deep reader queues: the probe must not drop what it is slow to take.
SENSOR = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=200, reliability=QoSReliabilityPolicy.BEST_EFFORT)
RELIABLE = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=200, reliability=QoSReliabilityPolicy.RELIABLE)
TOPICS = {
    names.CLOCK: (Clock, RELIABLE),
    names.JOINT_STATES: (JointState, SENSOR),
    names.IMU: (Imu, SENSOR),
    names.ODOM: (Odometry, SENSOR),
    names.THRUST_FEEDBACK: (ThrustFeedback, SENSOR),
    names.GROUND_TRUTH: (SimGroundTruth, RELIABLE),
    names.ACTUATOR_CMD: (ActuatorCommand, RELIABLE),
    names.DISTURBANCE_ESTIMATE: (DisturbanceEstimate, RELIABLE),
    names.MEDIUM_ESTIMATE: (MediumEstimate, RELIABLE),
    names.DIAGNOSTICS: (DiagnosticArray, RELIABLE),
    # path_follower's outputs (tests/ros/test_path_follower.py).
    names.CMD_VEL: (Twist, RELIABLE),
    names.PATH_FOLLOWER_CROSS_TRACK: (Float64, RELIABLE),
}
SERVICES = {
    names.SIM_RESET: Trigger,
    names.SIM_INJECT_FAULT: InjectFault,
    names.SIM_SET_DISTURBANCE: SetDisturbance,
    names.APC_RESET: Trigger,
}
#: path_follower's services: clients only in a probe made with ``Probe(path_follower=True)``.
PATH_FOLLOWER_SERVICES = {
    names.PATH_FOLLOWER_STOP: Trigger,
    names.PATH_FOLLOWER_FOLLOW: Trigger,
}


def stack_name(topic: str) -> str:
    """The stack's name (apc_common.names) of ``topic`` given either way: ``/odom`` or ``odom`` -> ``odom``."""
    return topic if topic in (names.CLOCK, names.DIAGNOSTICS) else topic.lstrip("/")


#: What most tests need.
DEFAULT_TOPICS = (
    names.CLOCK,
    names.ODOM,
    names.THRUST_FEEDBACK,
    names.GROUND_TRUTH,
    names.ACTUATOR_CMD,
    names.DISTURBANCE_ESTIMATE,
    names.DIAGNOSTICS,
)


def stamp_s(msg) -> float:
    """header.stamp (or Clock.clock) in seconds."""
    t = msg.clock if isinstance(msg, Clock) else msg.header.stamp
    return t.sec + t.nanosec * 1e-9


class Probe:
    def __init__(
        self,
        name: str = "apc_test_probe",
        topics=None,
        maxlen: int = 50000,
        namespace: str = "/",
        remap: dict[str, str] | None = None,
        path_follower: bool = False,
    ):
        """Record ``topics`` (default DEFAULT_TOPICS) in ``namespace``; ``remap`` maps a stack name to
        the name used instead (e.g. ``{"/clock": "/robot1/clock"}``); ``path_follower`` adds clients of
        path_follower's services."""
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node(name, namespace=namespace, context=self.ctx)
        remap = remap or {}
        self._lock = threading.Lock()
        self._msgs: dict[str, deque] = defaultdict(lambda: deque(maxlen=maxlen))
        for topic in topics or DEFAULT_TOPICS:
            key = stack_name(topic)
            msg_type, qos = TOPICS[key]
            self.node.create_subscription(msg_type, remap.get(key, key), self._recorder(key), qos)
        self.cmd_vel_pub = self.node.create_publisher(Twist, names.CMD_VEL, 10)
        self.actuator_pub = self.node.create_publisher(ActuatorCommand, names.ACTUATOR_CMD, 10)
        # Clients are made before the executor thread starts (and kept: destroying one while it spins is racy).
        services = {**SERVICES, **(PATH_FOLLOWER_SERVICES if path_follower else {})}
        self._clients = {name: self.node.create_client(srv_type, name) for name, srv_type in services.items()}
        self._cmd = None
        self._cmd_rate = 100.0
        self._stop = threading.Event()
        self._executor = SingleThreadedExecutor(context=self.ctx)
        self._executor.add_node(self.node)
        self._spin_thread = threading.Thread(target=self._spin, daemon=True)
        self._spin_thread.start()
        self._cmd_thread = threading.Thread(target=self._publish_cmd_vel, daemon=True)
        self._cmd_thread.start()

    # -- recording -------------------------------------------------------------------------
    def _recorder(self, topic):
        def record(msg):
            with self._lock:
                self._msgs[topic].append((time.monotonic(), msg))

        return record

    def _spin(self):
        while not self._stop.is_set():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down at close()
                if self._stop.is_set():
                    return
                raise

    def messages(self, topic: str) -> list:
        """The messages received on ``topic`` so far (oldest first)."""
        with self._lock:
            return [m for _, m in self._msgs[stack_name(topic)]]

    def timed(self, topic: str) -> list:
        """(monotonic arrival time, message) pairs received on ``topic``."""
        with self._lock:
            return list(self._msgs[stack_name(topic)])

    def count(self, topic: str) -> int:
        with self._lock:
            return len(self._msgs[stack_name(topic)])

    def latest(self, topic: str):
        with self._lock:
            q = self._msgs[stack_name(topic)]
            return q[-1][1] if q else None

    def clear(self, topic: str | None = None) -> None:
        with self._lock:
            for t in [stack_name(topic)] if topic else list(self._msgs):
                self._msgs[t].clear()

    def sim_time(self) -> float:
        """The latest /clock [s] (-1 before any)."""
        msg = self.latest(names.CLOCK)
        return stamp_s(msg) if msg is not None else -1.0

    def wait_sim_time(self, t_s: float, timeout: float = 120.0) -> float:
        from ._util import wait_for

        wait_for(
            lambda: self.sim_time() >= t_s, timeout=timeout, what=f"sim time {t_s:.2f} s (at {self.sim_time():.2f})"
        )
        return self.sim_time()

    def window(self, topic: str, t0: float, t1: float) -> list:
        """Messages whose stamp lies in [t0, t1] (seconds)."""
        return [m for m in self.messages(topic) if t0 - 1e-9 <= stamp_s(m) <= t1 + 1e-9]

    # -- /cmd_vel ----------------------------------------------------------------------------
    def set_cmd_vel(self, vx=0.0, vy=0.0, vz=0.0, yaw_rate=0.0, rate_hz: float = 100.0) -> None:
        """Publish this Twist continuously at ``rate_hz`` (wall clock) until changed or ``stop_cmd_vel``."""
        msg = Twist()
        msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.z = float(vx), float(vy), float(vz), float(yaw_rate)
        self._cmd_rate = rate_hz
        self._cmd = msg

    def stop_cmd_vel(self) -> None:
        self._cmd = None

    def _publish_cmd_vel(self):
        while not self._stop.is_set():
            cmd = self._cmd
            if cmd is not None:
                try:
                    self.cmd_vel_pub.publish(cmd)
                except Exception:
                    if self._stop.is_set():
                        return
                    raise
            time.sleep(1.0 / self._cmd_rate)

    # -- services ------------------------------------------------------------------------------
    def call(self, srv_type, name: str, request, timeout: float = 30.0, resend_s: float = 5.0):
        """Call a service, re-sending an unanswered request every ``resend_s`` (Fast DDS's discovery
        race, apc_controller.service_calls); every service called here is idempotent."""
        client = self._clients[stack_name(name)]
        if not client.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f"service {name} not available after {timeout} s")
        response = call_with_resend(client, request, poll_future, timeout, resend_s)
        if response is None:
            raise AssertionError(f"service {name} did not answer within {timeout} s")
        return response

    def close(self) -> None:
        self._stop.set()
        self._cmd = None
        self._cmd_thread.join(2.0)
        self._spin_thread.join(2.0)
        self._executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


class TickAnswerer:
    """A controller in the test: answers every new /joint_states tick with nominal joints and
    ``thrust_of(tick)`` N on every thruster, stamped ``stamp_of(tick)``, until ``stop_after`` ticks
    have been answered (the ticks are in ``answered``)."""

    def __init__(self, probe, stop_after: int, thrust_of, stamp_of=conv.tick_to_time) -> None:
        self.probe, self.stop_after, self.thrust_of, self.stamp_of = probe, stop_after, thrust_of, stamp_of
        self.answered: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last = None
        while not self._stop.is_set() and len(self.answered) < self.stop_after:
            msg = self.probe.latest(names.JOINT_STATES)
            if msg is not None and conv.time_to_ns(msg.header.stamp) != last:
                last = conv.time_to_ns(msg.header.stamp)
                tick = round(last / conv.NANOSECONDS_PER_TICK)
                cmd = ActuatorCommand()
                cmd.header.stamp = self.stamp_of(tick)
                cmd.joint_position_targets_rad = spec.NOMINAL_JOINT_POS_RAD.tolist()
                cmd.thrusts_n = [float(self.thrust_of(tick))] * spec.NUM_THRUSTERS
                self.probe.actuator_pub.publish(cmd)
                self.answered.append(tick)
            self._stop.wait(0.0005)

    def close(self) -> None:
        """Stop answering."""
        self._stop.set()
        self._thread.join(2.0)
