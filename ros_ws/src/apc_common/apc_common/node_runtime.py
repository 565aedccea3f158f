"""What the stack's ROS nodes share: command QoS, executor choice, signal handling, parameters, main loop."""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

#: Reliable, keep-last-500: what the nodes publish every tick (sensors, ground truth, commands,
#: estimates). Reliable, so that a default (reliable) subscriber receives them and a recorder can have
#: what it missed resent (REP 2003: publish sensor data reliable, subscribe with the sensor-data
#: profile); 500 samples, so that a reader stalled for a second still gets every sample resent while
#: the lockstep simulator runs at up to ~5x real time (250 ticks/s). Writes never block on a slow
#: reader: past 500 unacknowledged samples the oldest are dropped for it.
STREAM_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=500,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)

#: Set by SIGINT/SIGTERM. The handlers only set it (never raise), so no callback is interrupted
#: half-way; the spin loops check it at least every 0.1 s and the node exits 0.
STOP = threading.Event()


def _on_signal(signum, frame) -> None:
    STOP.set()


def install_signal_handlers() -> None:
    """SIGINT and SIGTERM end the spin loop (rclpy's own handler must be off: SignalHandlerOptions.NO)."""
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)


def ignore_signals() -> None:
    """During shutdown: a second signal must not interrupt the clean-up."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def running() -> bool:
    """True until a signal arrived or rclpy was shut down."""
    return not STOP.is_set() and rclpy.ok()


# ----------------------------------------------------------------------------------------------
# Parameters: each node declares its parameters from one table of these (docs/ros_interface.md
# lists the same names and defaults; tests/ros/test_parameters_documented.py checks it).
@dataclass(frozen=True)
class Parameter:
    """One node parameter: name, default, what it means, and whether it may change at run time."""

    name: str
    default: object
    description: str
    read_only: bool = False
    low: float | None = None  # floating-point range, when both are given
    high: float | None = None

    def descriptor(self) -> ParameterDescriptor:
        """The rclpy descriptor (description, read-only flag, range)."""
        d = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.low is not None and self.high is not None:
            d.floating_point_range = [
                FloatingPointRange(from_value=float(self.low), to_value=float(self.high), step=0.0)
            ]
        return d


EXECUTOR_PARAMETER = Parameter(
    "executor",
    "events",
    "rclpy executor: 'events' (rclpy.experimental.EventsExecutor, lower overhead) or 'single' (SingleThreadedExecutor)",
    read_only=True,
)


def declare_parameters(node: Node, table: tuple[Parameter, ...]) -> None:
    """Declare every parameter of ``table`` on ``node``."""
    for prm in table:
        node.declare_parameter(prm.name, prm.default, prm.descriptor())


class CommandReader:
    """A raw subscription read on demand, outside any executor: :meth:`drain` takes what has arrived.

    It lives on its own node (``<node>_<topic>_reader`` in the owner's namespace, never added to an
    executor), so its messages raise no executor events: a flood costs only the messages read, at most
    ``limit`` per drain, and the DDS queue (``qos.depth``) drops the rest before Python sees them.
    ``topic`` is resolved by the owner (its namespace and remapping rules), so the reader subscribes
    to the name the owner would.
    """

    def __init__(self, owner: Node, topic: str, msg_type, qos: QoSProfile, limit: int = 200) -> None:
        # Its own arguments only: the owner's parameters and node-name remapping (e.g. __node) are not
        # for it. The owner resolves the topic instead, so its namespace and remappings still apply.
        self.topic = owner.resolve_topic_name(topic)
        self.node = Node(
            f"{owner.get_name()}_{topic.strip('/~').replace('/', '_')}_reader",
            namespace=owner.get_namespace(),
            context=owner.context,
            use_global_arguments=False,
        )
        self.subscription = self.node.create_subscription(msg_type, self.topic, lambda _data: None, qos, raw=True)
        self.limit = int(limit)

    def drain(self, callback) -> int:
        """Call ``callback(cdr_bytes)`` for each message waiting (oldest first, at most ``limit``)."""
        count = 0
        with self.subscription.handle:  # rclpy's own take, as its executors call it
            while count < self.limit:
                taken = self.subscription.handle.take_message(self.subscription.msg_type, True)
                if taken is None:
                    break
                callback(taken[0])
                count += 1
        return count

    def destroy(self) -> None:
        """Destroy the helper node."""
        self.node.destroy_node()


def make_executor(node: Node) -> Executor:
    """The executor named by the node's ``executor`` parameter."""
    kind = node.get_parameter("executor").value
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind != "single":
        raise ValueError(f"parameter executor must be 'events' or 'single', got {kind!r}")
    return SingleThreadedExecutor()


def spin_until_stopped(node: Node, executor: Executor) -> None:
    """Spin with a short timeout (so the Python signal handlers run) until a signal or shutdown."""
    while running():
        executor.spin_once(timeout_sec=0.1)


def run_node(
    name: str,
    make_node: Callable[[], Node],
    startup_errors: tuple[type[BaseException], ...] = (),
    spin: Callable[[Node, Executor], None] = spin_until_stopped,
    close: Callable[[Node], None] | None = None,
    args: list[str] | None = None,
) -> int:
    """A node's ``main``: init, build the node, spin, shut down cleanly; returns the exit code.

    SIGINT and SIGTERM are ours (rclpy's handler off): both end the spin loop, exit code 0. An error
    of ``startup_errors`` while building the node (bad parameters, a bad policy bundle or scenario
    file) prints one line and returns 1.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    install_signal_handlers()
    node = None
    try:
        try:
            node = make_node()
            executor = make_executor(node)
        except (*startup_errors, ValueError, ParameterException) as error:
            print(f"[{name}] ERROR: cannot start: {error}", file=sys.stderr, flush=True)
            return 1
        executor.add_node(node)
        spin(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        ignore_signals()
        if node is not None:
            if node.context.ok():
                node.get_logger().info(f"{name} shutting down")
            if close is not None:
                close(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def publish_status(
    node: Node,
    publisher,
    status: DiagnosticStatus,
    values: dict[str, str],
    totals: dict[str, int],
    window: dict[str, int],
) -> None:
    """Publish ``status`` on /diagnostics with ``values`` and the counters as key values: each total as
    ``<name>_total`` and each count of the last window as ``<name>_in_window``, stamped now."""
    values = dict(values)
    values.update({f"{k}_total": str(v) for k, v in totals.items()})
    values.update({f"{k}_in_window": str(v) for k, v in window.items()})
    status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = node.get_clock().now().to_msg()
    publisher.publish(msg)
