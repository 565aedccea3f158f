"""Every apc_msgs type imports and round-trips through rclpy serialization with fields intact."""

import math

import pytest
from conftest import require_sourced_env

require_sourced_env()

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402


def _vec(x, y, z):
    from geometry_msgs.msg import Vector3

    return Vector3(x=x, y=y, z=z)


def _point(x, y, z):
    from geometry_msgs.msg import Point

    return Point(x=x, y=y, z=z)


def _quat(w, x, y, z):
    from geometry_msgs.msg import Quaternion

    return Quaternion(w=w, x=x, y=y, z=z)


def _header(frame):
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    return Header(stamp=Time(sec=12, nanosec=345678901), frame_id=frame)


def _samples():
    from apc_msgs.msg import ActuatorCommand, DisturbanceEstimate, SimGroundTruth, ThrustFeedback
    from apc_msgs.srv import InjectFault, SetDisturbance

    return [
        ActuatorCommand(
            header=_header('base_link'),
            joint_position_targets_rad=[0.1 * i - 0.55 for i in range(12)],
            thrusts_n=[1.5, -2.25, 3.0, 40.125],
        ),
        ThrustFeedback(header=_header('base_link'), thrusts_n=[0.0, 1.0, -1.0, 1e-9]),
        DisturbanceEstimate(
            header=_header('odom'),
            force_n=_vec(1.0, -2.0, 3.5),
            thruster_health=[1.0, 0.5, 0.0, 0.75],
            latent=[0.25, -0.5, 1.0, 2.0, -4.0, 8.0, 0.125, 0.0],
        ),
        SimGroundTruth(
            header=_header('odom'),
            disturbance_force_n=_vec(-10.0, 0.5, 0.0),
            thruster_health=[1.0, 1.0, 0.25, 1.0],
            disturbance_force_body_n=_vec(0.5, 10.0, -0.0),
            base_position_m=_point(1.25, -3.5, 2.0),
            base_orientation=_quat(0.9, 0.1, -0.2, 0.3),
        ),
        InjectFault.Request(thruster_index=3, health=0.3),
        InjectFault.Response(success=True, message='thruster 3 (RR) health set to 0.30'),
        SetDisturbance.Request(use_random_process=False, force_n=_vec(5.0, 0.0, -1.0)),
        SetDisturbance.Response(success=False, message='bad force'),
    ]


def _fields(msg):
    """Plain nested python values of a message (arrays -> lists)."""
    out = {}
    for name in msg.get_fields_and_field_types():
        v = getattr(msg, name)
        if hasattr(v, 'get_fields_and_field_types'):
            v = _fields(v)
        elif not isinstance(v, (str, bytes, bool, int, float)):
            v = [float(x) for x in v]
        out[name] = v
    return out


@pytest.mark.parametrize('msg', _samples(), ids=lambda m: type(m).__name__)
def test_roundtrip(msg):
    data = serialize_message(msg)
    assert isinstance(data, bytes) and len(data) > 0
    back = deserialize_message(data, type(msg))
    assert _fields(back) == _fields(msg)
    assert back == msg


def test_float32_latent_precision():
    from apc_msgs.msg import DisturbanceEstimate

    m = DisturbanceEstimate(latent=[math.pi, -1e-3])
    back = deserialize_message(serialize_message(m), DisturbanceEstimate)
    assert back.latent.typecode == 'f'  # unbounded float32[] -> array.array('f')
    assert list(back.latent) == pytest.approx([math.pi, -1e-3], rel=1e-6)


def test_arrays_are_unbounded_and_documented_lengths():
    # Unbounded so that a wrong-length command can be sent (and rejected by the simulator).
    from apc_msgs.msg import ActuatorCommand

    types = ActuatorCommand.get_fields_and_field_types()
    assert types['joint_position_targets_rad'] == 'sequence<double>'
    assert types['thrusts_n'] == 'sequence<double>'
    wrong = ActuatorCommand(joint_position_targets_rad=[0.0] * 11, thrusts_n=[0.0] * 5)
    back = deserialize_message(serialize_message(wrong), ActuatorCommand)
    assert len(back.joint_position_targets_rad) == 11 and len(back.thrusts_n) == 5


def test_service_types_have_request_response():
    from apc_msgs.srv import InjectFault, SetDisturbance

    assert set(InjectFault.Request.get_fields_and_field_types()) == {'thruster_index', 'health'}
    assert set(SetDisturbance.Request.get_fields_and_field_types()) == {'use_random_process', 'force_n'}
    for srv in (InjectFault, SetDisturbance):
        assert set(srv.Response.get_fields_and_field_types()) == {'success', 'message'}
