"""The raw-CDR readers of the command messages give what rclpy's deserialisation gives."""

import math

import numpy as np
import pytest
from conftest import require_sourced_env

require_sourced_env()

from apc_common import ros_conversions as conv  # noqa: E402


@pytest.mark.parametrize("frame_id", ["", "b", "base_link", "a_longer_frame_name_"])
@pytest.mark.parametrize("lengths", [(12, 4), (0, 0), (0, 4), (12, 0), (3, 7)])
def test_actuator_command_from_cdr_matches_rclpy(frame_id, lengths):
    from rclpy.serialization import serialize_message

    from apc_msgs.msg import ActuatorCommand

    rng = np.random.default_rng(len(frame_id) * 10 + lengths[0])
    msg = ActuatorCommand()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = -3 if lengths == (3, 7) else 1234, 20_000_000
    msg.joint_position_targets_rad = rng.normal(size=lengths[0]).tolist()
    msg.thrusts_n = [math.nan, *rng.normal(size=max(lengths[1] - 1, 0)).tolist()][: lengths[1]]
    stamp_ns, joints, thrusts = conv.actuator_command_from_cdr(serialize_message(msg))
    assert stamp_ns == conv.time_to_ns(msg.header.stamp)
    np.testing.assert_array_equal(joints, msg.joint_position_targets_rad)
    np.testing.assert_array_equal(thrusts, msg.thrusts_n)


def test_velocity_command_from_cdr_matches_rclpy():
    from geometry_msgs.msg import Twist
    from rclpy.serialization import serialize_message

    msg = Twist()
    msg.linear.x, msg.linear.y, msg.linear.z = 0.5, -0.25, math.inf
    msg.angular.x, msg.angular.y, msg.angular.z = 9.0, 8.0, 0.3
    np.testing.assert_array_equal(conv.velocity_command_from_cdr(serialize_message(msg)), [0.5, -0.25, math.inf, 0.3])


@pytest.mark.parametrize("frame_id", ["", "b", "base_link", "a_frame_of_8"])
def test_velocity_command_stamped_from_cdr_matches_rclpy(frame_id):
    from geometry_msgs.msg import TwistStamped
    from rclpy.serialization import serialize_message

    msg = TwistStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = 77, 123
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = -0.5, 0.25, math.nan
    msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = 9.0, 8.0, -0.3
    values = conv.velocity_command_stamped_from_cdr(serialize_message(msg))
    np.testing.assert_array_equal(values, [-0.5, 0.25, math.nan, -0.3])


def test_a_twist_is_not_read_as_a_stamped_twist():
    """A plain Twist's 52 bytes are too short for a TwistStamped (header + 6 doubles)."""
    from geometry_msgs.msg import Twist
    from rclpy.serialization import serialize_message

    with pytest.raises(ValueError, match="truncated"):
        conv.velocity_command_stamped_from_cdr(serialize_message(Twist()))


@pytest.mark.parametrize("data", [b"", b"\x00", b"\x07\x01\x00\x00" + bytes(60), b"\x00\x01\x00\x00" + bytes(8)])
def test_bytes_that_are_no_command_are_refused(data):
    with pytest.raises(ValueError):
        conv.actuator_command_from_cdr(data)
    with pytest.raises(ValueError):
        conv.velocity_command_from_cdr(data)
    with pytest.raises(ValueError):
        conv.velocity_command_stamped_from_cdr(data)


def test_a_length_field_beyond_the_message_is_refused():
    from rclpy.serialization import serialize_message

    from apc_msgs.msg import ActuatorCommand

    msg = ActuatorCommand()
    msg.joint_position_targets_rad = [0.0] * 12
    data = bytearray(serialize_message(msg))
    data[20:24] = (10**6).to_bytes(4, "little")  # the joint count (after a 1-byte frame_id, aligned to 20)
    with pytest.raises(ValueError, match="truncated"):
        conv.actuator_command_from_cdr(bytes(data))
