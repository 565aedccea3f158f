"""ActuatorCommand crosses a process boundary over Fast DDS with every field intact."""

import json
import sys
import time

from conftest import require_sourced_env, wait_for

require_sourced_env()

SUBSCRIBER = r'''
import json, sys
import rclpy
from rclpy.node import Node
from apc_msgs.msg import ActuatorCommand

rclpy.init()
node = Node('apc_test_subscriber')
got = []
node.create_subscription(ActuatorCommand, '/apc/actuator_cmd', got.append, 10)
print('READY', flush=True)
while rclpy.ok() and not got:
    rclpy.spin_once(node, timeout_sec=0.1)
m = got[0]
print('MSG ' + json.dumps({
    'stamp': [m.header.stamp.sec, m.header.stamp.nanosec],
    'frame_id': m.header.frame_id,
    'joint_position_targets_rad': [float(x) for x in m.joint_position_targets_rad],
    'thrusts_n': [float(x) for x in m.thrusts_n],
}), flush=True)
node.destroy_node()
rclpy.shutdown()
'''


def test_actuator_command_over_fast_dds(start_node):
    import rclpy
    from builtin_interfaces.msg import Time
    from rclpy.context import Context
    from rclpy.node import Node

    from apc_msgs.msg import ActuatorCommand

    sub = start_node([sys.executable, '-c', SUBSCRIBER])
    sub.wait_for_line(r'^READY', timeout=30)

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = Node('apc_test_publisher', context=ctx)
        pub = node.create_publisher(ActuatorCommand, '/apc/actuator_cmd', 10)
        wait_for(lambda: pub.get_subscription_count() > 0, timeout=20, what='the subscriber process to match')
        msg = ActuatorCommand()
        msg.header.stamp = Time(sec=1700000000, nanosec=123456789)
        msg.header.frame_id = 'base_link'
        msg.joint_position_targets_rad = [0.0, 0.8, -1.6, -0.0, 0.81, -1.61, 0.05, 0.9, -1.7, -0.05, 0.91, -1.71]
        msg.thrusts_n = [10.5, -3.25, 0.0, 1e-6]
        # Matching is done: one publish suffices, but republish until received (robust on a
        # loaded machine; the subscriber exits after the first message).
        line = None
        deadline = time.monotonic() + 20
        while line is None and time.monotonic() < deadline:
            pub.publish(msg)
            try:
                line = sub.wait_for_line(r'^MSG ', timeout=1.0)
            except AssertionError:
                if sub.proc.poll() is not None:
                    raise
        assert line is not None, f'no message received; subscriber output:\n{sub.output}'
        got = json.loads(line[4:])
        assert got == {
            'stamp': [1700000000, 123456789],
            'frame_id': 'base_link',
            'joint_position_targets_rad': list(msg.joint_position_targets_rad),
            'thrusts_n': list(msg.thrusts_n),
        }
        assert sub.wait(timeout=15) == 0
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
