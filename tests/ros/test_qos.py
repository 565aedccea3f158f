"""A subscriber with the default (reliable) QoS, as most tools use, receives the simulator's topics."""

from __future__ import annotations

from ._util import require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import threading

import rclpy
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState


def test_a_default_reliable_subscriber_receives_odom_and_joint_states(stack):
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("apc_test_default_qos", context=ctx)
    received = {"/odom": 0, "/joint_states": 0}

    def count(topic):
        def callback(_msg):
            received[topic] += 1

        return callback

    node.create_subscription(Odometry, "/odom", count("/odom"), 10)  # depth 10: rclpy's default, reliable
    node.create_subscription(JointState, "/joint_states", count("/joint_states"), 10)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [executor.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)])
    spinner.start()
    try:
        stack.sim(mode="realtime")
        wait_for(lambda: min(received.values()) >= 20, timeout=60, what=f"20 messages on each topic ({received})")
    finally:
        stop.set()
        spinner.join(5.0)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
