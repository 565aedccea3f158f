"""recorder_node: records topics as they arrive (raw CDR, no re-serialisation) into a rosbag2 MCAP bag.

PyPI has no ``ros2 bag``; this node is the project's recorder (parameters: docs/ros_interface.md).
Timestamps are the receive time on the node's clock (sim time with use_sim_time). The first message
on each topic is logged ("first message on /odom"), so a driver can tell when recording has begun.

How it keeps from losing messages:
  - QoS per topic, as rosbag2 chooses it: a topic is subscribed once its first publisher is seen
    (checked every 0.1 s of wall time), reliable when every publisher then offers reliable (so what a
    stall made it miss is resent), else best effort; transient local only when every publisher is.
    Each subscription keeps ``queue_depth`` messages, enough for seconds of the stack's rates.
  - On SIGINT/SIGTERM it first takes what the middleware already received (until nothing came for
    0.5 s, at most ``drain_timeout_s``), then closes the bag.
  - The bag is flushed to disk every ``flush_period_s`` (apc_controller.bags), so a SIGKILL loses at
    most that much; ``scripts/recover_bag.py`` turns what a kill left into a complete bag.

Each topic's ``offered_qos_profiles`` (metadata.yaml and the MCAP channel) are the QoS its publishers
offered when it was subscribed, as rosbag2 records them (``ros2 bag play`` adapts its publishers to
them); chunks are zstd-compressed unless ``compression`` is ``none``.
"""

from __future__ import annotations

import importlib
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from apc_common import names
from apc_common.node_runtime import EXECUTOR_PARAMETER, Parameter, declare_parameters, run_node, spin_until_stopped
from apc_controller.bags import COMPRESSIONS, DEFAULT_COMPRESSION, DEFAULT_FLUSH_PERIOD_S, BagWriter

#: The stack's topics (relative: they resolve in the recorder's namespace) and their types.
DEFAULT_TOPICS = names.RECORDED_TOPICS
#: Wall-clock period of the check for new publishers [s] (wall: before /clock, sim time stands still).
DISCOVERY_PERIOD_S = 0.1
#: Every this many discovery checks, subscribed topics are checked for publishers they cannot hear.
MISMATCH_CHECK_EVERY = 10
#: The drain at shutdown ends once nothing arrived for this long [s] (long enough for the middleware's
#: threads, themselves just resumed after a stall, to hand over what they hold on a loaded machine).
DRAIN_IDLE_S = 0.5


def stack_topic_type(resolved: str) -> str | None:
    """The type of the stack's topic ``resolved`` (a fully qualified name, in any namespace), or None.

    ``/odom``, ``/robot1/odom`` and ``/robot2/sim/ground_truth`` are the stack's; so is ``/diagnostics``.
    """
    for name, msgtype in DEFAULT_TOPICS.items():
        if resolved == name or (not name.startswith("/") and resolved.endswith("/" + name)):
            return msgtype
    return None


def get_message(msgtype: str):
    """The Python class of 'pkg/msg/Type' (rosidl_runtime_py is not on PyPI)."""
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


#: Every recorder_node parameter (docs/ros_interface.md lists them with these defaults).
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("output", "", "bag directory to create (required)", read_only=True),
    Parameter(
        "topics",
        list(DEFAULT_TOPICS),
        "topics to record, resolved in the node's namespace (default: the APC stack's topics there)",
        read_only=True,
    ),
    # 2000: a 1 s stall at the lockstep simulator's up to ~250 ticks/s is 250 messages a topic.
    Parameter("queue_depth", 2000, "keep-last depth of each subscription", read_only=True),
    Parameter(
        "flush_period_s",
        DEFAULT_FLUSH_PERIOD_S,
        "wall time between flushes of the bag to disk: the most a SIGKILL loses [s]",
        read_only=True,
        low=0.0,
        high=60.0,
    ),
    Parameter(
        "drain_timeout_s",
        2.0,
        "on SIGINT/SIGTERM: the most wall time spent recording what was already received [s]",
        read_only=True,
        low=0.0,
        high=60.0,
    ),
    Parameter(
        "compression",
        DEFAULT_COMPRESSION,
        f"chunk compression of the bag: {' or '.join(repr(c) for c in COMPRESSIONS)}",
        read_only=True,
    ),
    EXECUTOR_PARAMETER,
)


def adapted_qos(publishers: list[TopicEndpointInfo], depth: int) -> QoSProfile | None:
    """The subscription QoS that hears every publisher (rosbag2's rule), or None without publishers.

    Reliable when every publisher offers reliable (a best-effort one would not match), else best
    effort; transient local when every publisher is (a volatile one would not match), else volatile.
    """
    if not publishers:
        return None
    reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    transient = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


def hears(subscription: QoSProfile, publisher: QoSProfile) -> bool:
    """Whether a subscription with this QoS matches the publisher (reliability and durability)."""
    reliability_ok = (
        subscription.reliability != ReliabilityPolicy.RELIABLE or publisher.reliability == ReliabilityPolicy.RELIABLE
    )
    durability_ok = (
        subscription.durability != DurabilityPolicy.TRANSIENT_LOCAL
        or publisher.durability == DurabilityPolicy.TRANSIENT_LOCAL
    )
    return reliability_ok and durability_ok


def _qos_time(duration) -> QosTime:
    ns = int(duration.nanoseconds)
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def to_bag_qos(profile: QoSProfile) -> Qos:
    """A publisher's QoS as rosbag2 metadata stores it (offered_qos_profiles)."""

    def enum(cls, value, unknown):
        try:
            return cls(int(value))
        except ValueError:
            return unknown

    return Qos(
        enum(QosHistory, profile.history, QosHistory.UNKNOWN),
        int(profile.depth),
        enum(QosReliability, profile.reliability, QosReliability.UNKNOWN),
        enum(QosDurability, profile.durability, QosDurability.UNKNOWN),
        _qos_time(profile.deadline),
        _qos_time(profile.lifespan),
        enum(QosLiveliness, profile.liveliness, QosLiveliness.UNKNOWN),
        _qos_time(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


class RecorderNode(Node):
    """Writes every message of the chosen topics, as received, into a new rosbag2 MCAP bag."""

    def __init__(self) -> None:
        super().__init__("recorder_node")
        declare_parameters(self, PARAMETERS)
        output = self.get_parameter("output").value
        topics = list(self.get_parameter("topics").value)
        self.queue_depth = int(self.get_parameter("queue_depth").value)
        self.drain_timeout_s = float(self.get_parameter("drain_timeout_s").value)
        if not output:
            raise ValueError("recorder_node needs the 'output' parameter (a new bag directory)")
        resolved = {topic: self.resolve_topic_name(topic) for topic in topics}  # namespace and remapping
        types = {topic: stack_topic_type(name) for topic, name in resolved.items()}
        unknown = [topic for topic, msgtype in types.items() if msgtype is None]
        if unknown:
            raise ValueError(
                f"recorder_node knows the types of the stack's topics {list(DEFAULT_TOPICS)} (in any namespace), "
                f"not of {unknown}"
            )
        if self.queue_depth < 1:
            raise ValueError(f"parameter queue_depth must be >= 1, got {self.queue_depth}")
        compression = self.get_parameter("compression").value
        if compression not in COMPRESSIONS:
            raise ValueError(f"parameter compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
        self.bag = BagWriter(output, flush_period_s=self.get_parameter("flush_period_s").value, compression=compression)
        self._pending = {resolved[topic]: types[topic] for topic in topics}  # not subscribed yet
        self._qos: dict[str, QoSProfile] = {}  # topic -> its subscription's QoS
        self._warned: set[str] = set()
        self._seen: set[str] = set()
        self._checks = 0
        self.last_receive_s = time.monotonic()
        # Wall-clock timers: under use_sim_time the node clock stands still before /clock and after the
        # simulator stops, and flushing or subscribing must go on then.
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DISCOVERY_PERIOD_S, self._discover, clock=wall)
        self.create_timer(max(self.bag.flush_period_s, 0.05), self._flush, clock=wall)
        self._discover()
        self.get_logger().info(f"recorder_node started: {len(topics)} topics -> {output} ({compression} chunks)")

    # -- subscriptions -------------------------------------------------------------------------
    def _discover(self) -> None:
        """Subscribe each pending topic once it has a publisher; warn about publishers a subscription misses."""
        for topic, msgtype in list(self._pending.items()):
            publishers = self.get_publishers_info_by_topic(topic)
            qos = adapted_qos(publishers, self.queue_depth)
            if qos is None:
                continue
            del self._pending[topic]
            msgtype = self._published_type(topic, msgtype, publishers)
            self.bag.add_connection(topic, msgtype, offered_qos=[to_bag_qos(p.qos_profile) for p in publishers])
            self.create_subscription(get_message(msgtype), topic, self._callback(topic, msgtype), qos, raw=True)
            self._qos[topic] = qos
            reliable = qos.reliability == ReliabilityPolicy.RELIABLE
            self.get_logger().info(
                f"subscribed to {topic} ({'reliable' if reliable else 'best effort'}, depth {self.queue_depth})"
            )
        self._checks += 1
        if self._checks % MISMATCH_CHECK_EVERY == 0:
            for topic in set(self._qos) - self._warned:
                unheard = [
                    p for p in self.get_publishers_info_by_topic(topic) if not hears(self._qos[topic], p.qos_profile)
                ]
                if unheard:
                    self._warned.add(topic)
                    self.get_logger().warning(
                        f"{topic}: a publisher appeared whose QoS the subscription cannot match "
                        f"({unheard[0].node_name}); its messages are not recorded"
                    )

    def _published_type(self, topic: str, expected: str, publishers: list[TopicEndpointInfo]) -> str:
        """The type the publishers use when they agree and it imports (e.g. geometry_msgs/msg/TwistStamped
        on cmd_vel for apc_node's cmd_vel_stamped), else ``expected``: a subscription of another type
        would hear nothing."""
        offered = {p.topic_type for p in publishers}
        if len(offered) != 1 or offered == {expected}:
            return expected
        (msgtype,) = offered
        try:
            get_message(msgtype)
        except (ImportError, AttributeError, ValueError):
            self.get_logger().warning(f"{topic}: cannot import its type {msgtype}; subscribing as {expected}")
            return expected
        return msgtype

    def _flush(self) -> None:
        self.bag.flush_if_due()

    def _callback(self, topic: str, msgtype: str):
        def record(data: bytes) -> None:
            self.bag.write(topic, msgtype, data, self.get_clock().now().nanoseconds)
            self.last_receive_s = time.monotonic()
            if topic not in self._seen:  # tells operators (and run_mission.py) the topic is matched
                self._seen.add(topic)
                self.get_logger().info(f"first message on {topic}")

        return record

    # -- shutdown --------------------------------------------------------------------------------
    def drain(self, executor: Executor) -> None:
        """Record what the middleware already holds: spin until nothing arrived for DRAIN_IDLE_S, at
        most ``drain_timeout_s`` (publishers still running would otherwise keep it going)."""
        start_s = time.monotonic()
        before = self.bag.count
        self.last_receive_s = start_s
        while True:
            now_s = time.monotonic()
            if now_s - self.last_receive_s >= DRAIN_IDLE_S or now_s - start_s >= self.drain_timeout_s:
                break
            executor.spin_once(timeout_sec=0.02)
        if self.bag.count > before:
            self.get_logger().info(
                f"drained {self.bag.count - before} messages in {time.monotonic() - start_s:.2f} s before closing"
            )


def spin_and_drain(node: RecorderNode, executor: Executor) -> None:
    """Spin until SIGINT/SIGTERM, then drain what was received before the bag is closed."""
    spin_until_stopped(node, executor)
    if node.context.ok():
        node.drain(executor)


def main(args: list[str] | None = None) -> int:
    """``ros2 run apc_controller recorder_node --ros-args -p output:=BAG_DIR``."""

    def close(node: RecorderNode) -> None:
        node.bag.close()
        print(f"recorder_node: wrote {node.bag.count} messages", file=sys.stderr)

    return run_node(
        "recorder_node", RecorderNode, startup_errors=(FileExistsError,), spin=spin_and_drain, close=close, args=args
    )


if __name__ == "__main__":
    sys.exit(main())
