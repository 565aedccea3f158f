"""recorder_node: records topics as they arrive (raw CDR, no re-serialisation) into a rosbag2 MCAP bag.

PyPI has no ``ros2 bag``; this node is the project's recorder. Parameters:
  output (string, required): bag directory to create
  topics (string[]): topics to record (default: the APC stack's topics)
Timestamps are the receive time on the node's clock (sim time with use_sim_time). The first message
on each topic is logged ("first message on /odom"), so a driver can tell when recording has begun.
"""

from __future__ import annotations

import importlib
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions

from apc_controller.bags import BagWriter
from apc_sim.node_runtime import ignore_signals, install_signal_handlers, running

DEFAULT_TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState", "/imu": "sensor_msgs/msg/Imu", "/odom": "nav_msgs/msg/Odometry",
    "/thrust_feedback": "apc_msgs/msg/ThrustFeedback", "/sim/ground_truth": "apc_msgs/msg/SimGroundTruth",
    "/apc/actuator_cmd": "apc_msgs/msg/ActuatorCommand", "/apc/disturbance_estimate": "apc_msgs/msg/DisturbanceEstimate",
    "/cmd_vel": "geometry_msgs/msg/Twist", "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
SENSOR_TOPICS = {"/joint_states", "/imu", "/odom", "/thrust_feedback", "/sim/ground_truth"}


def get_message(msgtype: str):
    """The Python class of 'pkg/msg/Type' (rosidl_runtime_py is not on PyPI)."""
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("recorder_node")
        output = self.declare_parameter("output", "").value
        topics = self.declare_parameter("topics", list(DEFAULT_TOPICS)).value
        if not output:
            raise ValueError("recorder_node needs the 'output' parameter (a new bag directory)")
        unknown = [t for t in topics if t not in DEFAULT_TOPICS]
        if unknown:
            raise ValueError(f"recorder_node knows the types of {sorted(DEFAULT_TOPICS)}, not of {unknown}")
        self.bag = BagWriter(output)
        self._seen: set[str] = set()
        for topic in topics:
            msgtype = DEFAULT_TOPICS[topic]
            # Best effort matches both best-effort and reliable publishers.
            qos = qos_profile_sensor_data if topic in SENSOR_TOPICS else QoSProfile(
                depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
            self.create_subscription(get_message(msgtype), topic, self._callback(topic, msgtype), qos, raw=True)
        self.get_logger().info(f"recorder_node started: {len(topics)} topics -> {output}")

    def _callback(self, topic: str, msgtype: str):
        def record(data: bytes) -> None:
            self.bag.write(topic, msgtype, data, self.get_clock().now().nanoseconds)
            if topic not in self._seen:  # tells operators (and run_mission.py) the topic is matched
                self._seen.add(topic)
                self.get_logger().info(f"first message on {topic}")
        return record


def main(args: list[str] | None = None) -> int:
    # SIGINT and SIGTERM only set a flag (rclpy's handler off), as in sim_node and apc_node: an
    # exception raised by a signal in the middle of a bag write left the MCAP writer half-way and made
    # the close fail (exit 1, seen once in a fresh-clone test run).
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    install_signal_handlers()
    node = None
    try:
        node = RecorderNode()
        while running():
            rclpy.spin_once(node, timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    except (ValueError, FileExistsError) as error:
        print(f"recorder_node: {error}", file=sys.stderr)
        return 2
    finally:
        ignore_signals()
        if node is not None:
            node.bag.close()
            print(f"recorder_node: wrote {node.bag.count} messages", file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
