"""Conversions between the ROS-free simulator core and ROS 2 messages (shared by sim_node and apc_node).

Only message filling and reading lives here: no node, no timing. Conventions (REP 103 / REP 105):
  - ``odom`` is the world-fixed frame (ENU, z up), ``base_link`` the trunk (x forward, y left, z up),
    ``imu_link`` coincides with ``base_link`` in this model;
  - quaternions are (w, x, y, z) in the core and (x, y, z, w) fields in ROS messages;
  - /odom twist is expressed in ``child_frame_id`` = base_link (body frame), as nav_msgs specifies.
"""

from __future__ import annotations

import functools
import math
import struct

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion, Vector3

from apc_common import robot_spec as spec
from apc_common.observation import quat_wxyz_to_rotmat

NANOSECONDS_PER_TICK: int = int(round(spec.POLICY_DT_S * 1e9))  # 20 000 000


# ----------------------------------------------------------------------------------------------
# Time
def tick_to_time(tick: int) -> Time:
    """Simulation time of tick ``tick`` (tick * POLICY_DT_S) as a builtin_interfaces/Time, exactly."""
    return ns_to_time(int(tick) * NANOSECONDS_PER_TICK)


def time_to_ns(stamp: Time) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int) -> Time:
    """Integer nanoseconds as a builtin_interfaces/Time (sec, nanosec)."""
    ns = int(ns)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# ----------------------------------------------------------------------------------------------
# Geometry
def vector3(values) -> Vector3:
    """Three numbers (x, y, z) as a geometry_msgs/Vector3."""
    x, y, z = (float(v) for v in values)
    return Vector3(x=x, y=y, z=z)


def vector3_to_array(v: Vector3) -> np.ndarray:
    """A geometry_msgs/Vector3 as a float array (3,)."""
    return np.array([v.x, v.y, v.z], dtype=float)


def quat_wxyz_to_msg(quat_wxyz) -> Quaternion:
    """The core's (w, x, y, z) quaternion as a geometry_msgs/Quaternion (not normalised)."""
    w, x, y, z = (float(q) for q in quat_wxyz)
    return Quaternion(x=x, y=y, z=z, w=w)


def quat_msg_to_wxyz(q: Quaternion) -> np.ndarray:
    """A ROS quaternion (x, y, z, w fields) as the core's (w, x, y, z) array, normalised."""
    quat = np.array([q.w, q.x, q.y, q.z], dtype=float)
    norm = float(np.linalg.norm(quat))
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"invalid orientation quaternion {quat.tolist()}")
    return quat / norm


def body_to_world(quat_wxyz, vec_body) -> np.ndarray:
    """Rotate a body-frame vector into the world (odom) frame."""
    return quat_wxyz_to_rotmat(np.asarray(quat_wxyz, float)) @ np.asarray(vec_body, float)


def diagonal_covariance(variances) -> list[float]:
    """A row-major n x n covariance with the given diagonal (as the flat list ROS messages use)."""
    variances = [float(v) for v in variances]
    n = len(variances)
    cov = [0.0] * (n * n)
    for i, v in enumerate(variances):
        cov[i * n + i] = v
    return cov


def uniform_variance(half_width: float, floor: float = 1e-12) -> float:
    """Variance of uniform noise in [-a, a] (a^2 / 3); a tiny floor instead of 0 ("unknown" in ROS)."""
    return max(float(half_width) ** 2 / 3.0, floor)


# ----------------------------------------------------------------------------------------------
# Joint states
def joint_arrays_by_name(names, values, what: str = "position") -> np.ndarray:
    """Reorder a JointState array given with ``names`` into robot_spec.JOINT_NAMES order.

    Raises ValueError when a joint is missing or the array is too short or not finite.
    """
    names = list(names)
    values = list(values)
    if len(values) < len(names):
        raise ValueError(f"joint_states {what} has {len(values)} values for {len(names)} names")
    if names == list(spec.JOINT_NAMES):
        out = np.asarray(values[: spec.NUM_JOINTS], dtype=float)
    else:
        index = {name: i for i, name in enumerate(names)}
        missing = [name for name in spec.JOINT_NAMES if name not in index]
        if missing:
            raise ValueError(f"joint_states lacks joints {missing}")
        out = np.array([values[index[name]] for name in spec.JOINT_NAMES], dtype=float)
    if not np.all(np.isfinite(out)):
        raise ValueError(f"joint_states {what} is not finite")
    return out


# ----------------------------------------------------------------------------------------------
# Sensor messages -> the arrays the observation needs (ValueError naming what is wrong)
def imu_arrays(msg) -> tuple[np.ndarray, np.ndarray]:
    """(orientation quaternion w, x, y, z normalised, angular velocity (3,) [rad/s]) of a sensor_msgs/Imu."""
    quat = quat_msg_to_wxyz(msg.orientation)
    ang = vector3_to_array(msg.angular_velocity)
    if not np.all(np.isfinite(ang)):
        raise ValueError("angular velocity is not finite")
    return quat, ang


def imu_specific_force(msg) -> np.ndarray:
    """The accelerometer's specific force (3,) [m/s^2] of a sensor_msgs/Imu (its linear_acceleration,
    body frame: about 9.81 up at rest); ValueError when not finite."""
    accel = vector3_to_array(msg.linear_acceleration)
    if not np.all(np.isfinite(accel)):
        raise ValueError("linear acceleration is not finite")
    return accel


def odom_arrays(msg) -> tuple[np.ndarray, np.ndarray]:
    """(body-frame linear velocity (3,) [m/s], orientation w, x, y, z) of a nav_msgs/Odometry."""
    lin = vector3_to_array(msg.twist.twist.linear)
    if not np.all(np.isfinite(lin)):
        raise ValueError("twist is not finite")
    return lin, quat_msg_to_wxyz(msg.pose.pose.orientation)


def thrust_feedback_array(msg) -> np.ndarray:
    """The 4 thrusts [N] of an apc_msgs/ThrustFeedback."""
    thrust = np.asarray(msg.thrusts_n, dtype=float)
    if thrust.shape != (spec.NUM_THRUSTERS,) or not np.all(np.isfinite(thrust)):
        raise ValueError(f"needs {spec.NUM_THRUSTERS} finite values, got {thrust.tolist()}")
    return thrust


def joint_state_arrays(msg) -> tuple[np.ndarray, np.ndarray]:
    """(positions [rad], velocities [rad/s]) of a sensor_msgs/JointState in robot_spec.JOINT_NAMES order."""
    return (
        joint_arrays_by_name(msg.name, msg.position, "position"),
        joint_arrays_by_name(msg.name, msg.velocity, "velocity"),
    )


def joint_effort_array(msg) -> np.ndarray:
    """Efforts [N m] of a sensor_msgs/JointState in robot_spec.JOINT_NAMES order (ValueError without them)."""
    return joint_arrays_by_name(msg.name, msg.effort, "effort")


# ----------------------------------------------------------------------------------------------
# Command messages read straight from their CDR bytes (raw subscriptions): a node rejects a flood of
# invalid commands at a few microseconds each, where building the Python message costs ~30 us.
# The layouts are those of the .msg files; tests/foundation/test_cdr.py checks them against rclpy.
_CDR_HEADER_BYTES = 4  # encapsulation: 0x00, 0x01 (little endian) or 0x00 (big endian), options


def _cdr_endian(data: bytes) -> str:
    if len(data) < _CDR_HEADER_BYTES or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError("not a CDR-encoded message")
    return "<" if data[1] == 1 else ">"


def _cdr_align(pos: int, alignment: int) -> int:
    """``pos`` rounded up so that the payload offset (after the encapsulation) is a multiple of alignment."""
    offset = pos - _CDR_HEADER_BYTES
    return _CDR_HEADER_BYTES + (offset + alignment - 1) // alignment * alignment


@functools.lru_cache(maxsize=64)
def _float64_struct(endian: str, count: int) -> struct.Struct:
    return struct.Struct(f"{endian}{count}d")


def _cdr_float64_sequence(data: bytes, pos: int, endian: str) -> tuple[tuple[float, ...], int]:
    pos = _cdr_align(pos, 4)
    if pos + 4 > len(data):
        raise ValueError("truncated message")
    (count,) = struct.unpack_from(endian + "I", data, pos)
    pos += 4
    if count:
        pos = _cdr_align(pos, 8)
    if pos + 8 * count > len(data):
        raise ValueError("truncated message")
    return _float64_struct(endian, count).unpack_from(data, pos), pos + 8 * count


def actuator_command_from_cdr(data: bytes) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
    """(header stamp [ns], joint targets, thrusts) of a serialised apc_msgs/ActuatorCommand.

    The value tuples keep the lengths on the wire (the caller checks them); ValueError for bytes that
    are not such a message.
    """
    endian = _cdr_endian(data)
    if len(data) < 16:
        raise ValueError("truncated message")
    sec, nanosec, frame_id_bytes = struct.unpack_from(endian + "iII", data, _CDR_HEADER_BYTES)
    joints, pos = _cdr_float64_sequence(data, 16 + frame_id_bytes, endian)
    thrusts, _ = _cdr_float64_sequence(data, pos, endian)
    return sec * 1_000_000_000 + nanosec, joints, thrusts


def velocity_command_stamped_from_cdr(data: bytes) -> np.ndarray:
    """(vx, vy, vz [m/s], yaw rate [rad/s]) of a serialised geometry_msgs/TwistStamped (cmd_vel_stamped).

    The header is skipped (the node times commands by their arrival, as for a plain Twist); ValueError
    for bytes that are not such a message.
    """
    endian = _cdr_endian(data)
    if len(data) < 16:
        raise ValueError("truncated message")
    (frame_id_bytes,) = struct.unpack_from(endian + "I", data, 12)  # after the stamp's sec, nanosec
    pos = _cdr_align(16 + frame_id_bytes, 8)
    if pos + 48 > len(data):
        raise ValueError("truncated message")
    linear_x, linear_y, linear_z, _, _, angular_z = struct.unpack_from(endian + "6d", data, pos)
    return np.array([linear_x, linear_y, linear_z, angular_z])


def velocity_command_from_cdr(data: bytes) -> np.ndarray:
    """(vx, vy, vz [m/s], yaw rate [rad/s]) of a serialised geometry_msgs/Twist (the fields /cmd_vel uses)."""
    endian = _cdr_endian(data)
    if len(data) < _CDR_HEADER_BYTES + 48:
        raise ValueError("truncated message")
    linear_x, linear_y, linear_z, _, _, angular_z = struct.unpack_from(endian + "6d", data, _CDR_HEADER_BYTES)
    return np.array([linear_x, linear_y, linear_z, angular_z])
