"""recorder_node: records topics as they arrive (raw CDR, no re-serialisation) into a rosbag2 MCAP bag.

PyPI has no ``ros2 bag``; this node is the project's recorder (parameters: docs/ros_interface.md).
Timestamps are the receive time on the node's clock (sim time with use_sim_time). The first message
on each topic is logged ("first message on /odom"), so a driver can tell when recording has begun.
"""

from __future__ import annotations

import dataclasses
import importlib
import sys

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from apc_common.node_runtime import EXECUTOR_PARAMETER, Parameter, declare_parameters, run_node
from apc_controller.bags import BagWriter

DEFAULT_TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/imu": "sensor_msgs/msg/Imu",
    "/odom": "nav_msgs/msg/Odometry",
    "/thrust_feedback": "apc_msgs/msg/ThrustFeedback",
    "/sim/ground_truth": "apc_msgs/msg/SimGroundTruth",
    "/apc/actuator_cmd": "apc_msgs/msg/ActuatorCommand",
    "/apc/disturbance_estimate": "apc_msgs/msg/DisturbanceEstimate",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
SENSOR_TOPICS = {"/joint_states", "/imu", "/odom", "/thrust_feedback", "/sim/ground_truth"}


def get_message(msgtype: str):
    """The Python class of 'pkg/msg/Type' (rosidl_runtime_py is not on PyPI)."""
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


#: Every recorder_node parameter (docs/ros_interface.md lists them with these defaults).
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("output", "", "bag directory to create (required)", read_only=True),
    Parameter("topics", list(DEFAULT_TOPICS), "topics to record (default: the APC stack's topics)", read_only=True),
    # The single-threaded executor, as rclpy.spin_once uses: raw (CDR) subscriptions are well trodden there.
    dataclasses.replace(EXECUTOR_PARAMETER, default="single"),
)


class RecorderNode(Node):
    """Writes every message of the chosen topics, as received, into a new rosbag2 MCAP bag."""

    def __init__(self) -> None:
        super().__init__("recorder_node")
        declare_parameters(self, PARAMETERS)
        output = self.get_parameter("output").value
        topics = self.get_parameter("topics").value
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
            qos = (
                qos_profile_sensor_data
                if topic in SENSOR_TOPICS
                else QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
            )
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
    """``ros2 run apc_controller recorder_node --ros-args -p output:=BAG_DIR``."""

    def close(node: RecorderNode) -> None:
        node.bag.close()
        print(f"recorder_node: wrote {node.bag.count} messages", file=sys.stderr)

    return run_node("recorder_node", RecorderNode, startup_errors=(FileExistsError,), close=close, args=args)


if __name__ == "__main__":
    sys.exit(main())
