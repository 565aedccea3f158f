"""What both ROS nodes of the stack share: command QoS, executor choice, signal handling, descriptors."""

from __future__ import annotations

import signal
import threading

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy

#: Reliable, keep-last-10: commands (what the controller publishes and the simulator takes).
COMMAND_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=10,
                         reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE)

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
    return not STOP.is_set() and rclpy.ok()


def declare_executor_parameter(node: Node) -> None:
    """The read-only ``executor`` parameter that :func:`make_executor` reads."""
    node.declare_parameter("executor", "events", descriptor(
        "rclpy executor: 'events' (rclpy.experimental.EventsExecutor, lower overhead) or 'single' "
        "(SingleThreadedExecutor)", read_only=True))


def make_executor(node: Node):
    """The executor named by the node's ``executor`` parameter."""
    kind = node.get_parameter("executor").value
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if kind != "single":
        raise ValueError(f"parameter executor must be 'events' or 'single', got {kind!r}")
    return SingleThreadedExecutor()


def descriptor(description: str, read_only: bool = False, low: float | None = None,
               high: float | None = None) -> ParameterDescriptor:
    """A parameter descriptor with an optional floating-point range."""
    d = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None and high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return d
