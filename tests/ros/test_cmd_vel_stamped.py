"""apc_node with ``cmd_vel_stamped:=true`` follows a geometry_msgs/TwistStamped cmd_vel, does not hear a
plain Twist, and rejects and counts a non-finite one (sim_node + apc_node + the probe over Fast DDS)."""

from __future__ import annotations

from ._util import require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import threading

import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.context import Context
from rclpy.node import Node

from apc_common import names


def _controller_values(probe) -> dict[str, str]:
    """apc_node's latest diagnostics key/values of a window with control steps (empty before)."""
    wanted = names.diagnostic_name("/apc_node", names.CONTROL_COMPONENT)
    for msg in reversed(probe.messages(names.DIAGNOSTICS)):
        for status in msg.status:
            if status.name == wanted:
                values = {kv.key: kv.value for kv in status.values}
                if int(values.get("steps_in_window", 0)) > 0:
                    return values
    return {}


def test_cmd_vel_stamped_follows_twist_stamped_only(stack, probe, bundle_path):
    stack.sim()
    apc = stack.apc(bundle_path, cmd_vel_stamped=True, cmd_vel_timeout_s=5.0)
    types = wait_for(
        lambda: {i.topic_type for i in probe.node.get_subscriptions_info_by_topic("/cmd_vel")},
        timeout=60,
        what="apc_node's cmd_vel subscription",
    )
    assert types == {"geometry_msgs/msg/TwistStamped"}, types

    # A plain Twist (the probe's own publisher) is another type: never delivered, so the command times out.
    probe.set_cmd_vel(vx=0.3)
    wait_for(lambda: _controller_values(probe), timeout=120, what="apc_node's diagnostics with control steps")
    probe.clear(names.DIAGNOSTICS)
    values = wait_for(lambda: _controller_values(probe), timeout=30, what="a later diagnostics report")
    assert values["cmd_vel_timed_out"] == "true" and values["cmd_vel_rejected_total"] == "0", values
    probe.stop_cmd_vel()

    # A participant of its own: one participant cannot have a topic of two types (the probe's Twist).
    context = Context()
    rclpy.init(context=context)
    teleop = Node("apc_test_stamped_teleop", context=context)
    publisher = teleop.create_publisher(TwistStamped, names.CMD_VEL, 10)
    command = {"value": (0.3, -0.1, 0.0, 0.2)}
    stop = threading.Event()

    def publish() -> None:
        while not stop.is_set():
            msg = TwistStamped()
            msg.header.stamp = teleop.get_clock().now().to_msg()
            msg.header.frame_id = "base_link"
            vx, vy, vz, yaw_rate = command["value"]
            msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z, msg.twist.angular.z = vx, vy, vz, yaw_rate
            publisher.publish(msg)
            stop.wait(0.02)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        values = wait_for(
            lambda: (v := _controller_values(probe)).get("cmd_vel_in_use") == "0.300 -0.100 0.000 0.200" and v,
            timeout=60,
            what="apc_node following the TwistStamped cmd_vel",
        )
        assert values["cmd_vel_timed_out"] == "false"
        command["value"] = (float("nan"), 0.0, 0.0, 0.0)
        apc.wait_for_line(r"ignored \d+ invalid messages .*/cmd_vel: non-finite", timeout=30)
        wait_for(
            lambda: int(_controller_values(probe).get("cmd_vel_rejected_total", 0)) > 0,
            timeout=30,
            what="the rejected TwistStamped counted on /diagnostics",
        )
    finally:
        stop.set()
        thread.join(2.0)
        teleop.destroy_node()
        rclpy.try_shutdown(context=context)
    assert apc.proc.poll() is None and "Traceback" not in apc.output
