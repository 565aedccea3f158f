"""The robot's wrench model in numpy: where each thruster sits and points, and where the mass is.

For the allocation controller and the attainable-force envelope: the body wrench that thrusts and the
hydrostatic (buoyancy minus weight) forces produce at a leg pose, and its derivatives with respect to the
hip and thigh angles. Everything is in the trunk frame, about the whole robot's centre of mass, built
from :mod:`apc_common.robot_spec` exactly as :mod:`apc_sim.model_builder` builds the MJCF
(``tests/sim/test_thrust_geometry.py`` checks the positions, axes and centre of mass against MuJoCo's
kinematics). No MuJoCo here: the controller on the robot imports it.

Chain per leg (trunk frame): hip joint about x at the hip mount -> thigh joint about y at
(0, +-THIGH_OFFSET_Y_M, 0) in the hip frame -> calf joint about y at (0, 0, -THIGH_LENGTH_M) in the thigh
frame. The thruster sits on the thigh at (0, +-THRUSTER_MOUNT_OUTBOARD_M, -THRUSTER_MOUNT_ALONG_THIGH_M).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apc_common import robot_spec as spec

GRAVITY_MPS2: float = 9.81
_LEG_SIGNS = {"FL": (1, 1), "FR": (1, -1), "RL": (-1, 1), "RR": (-1, -1)}
HIP_INDEX = np.arange(spec.NUM_THRUSTERS) * 3  # hip joints in JOINT_NAMES order
THIGH_INDEX = HIP_INDEX + 1
CALF_INDEX = HIP_INDEX + 2


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products over the last axis (3) with broadcasting: np.cross's result at a fraction of its
    per-call overhead, which dominates the allocation of a single robot."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def _rot_y(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, zero, s], -1), np.stack([zero, one, zero], -1), np.stack([-s, zero, c], -1)], -2)


def _thruster_axis_in_thigh(leg_index: int) -> np.ndarray:
    """The thrust axis in the thigh frame (model_builder's site orientation applied to x)."""
    side = _LEG_SIGNS[spec.LEG_NAMES[leg_index]][1]
    cant = side * spec.THRUSTER_CANT_OUTWARD_RAD
    pitch = spec.THRUSTER_PITCH_SIGNS[leg_index] * spec.THRUSTER_PITCH_DOWN_RAD
    canted = np.array([math.cos(cant), math.sin(cant), 0.0])
    return _rot_y(np.asarray(pitch - spec.NOMINAL_JOINT_POS_RAD[3 * leg_index + 1])) @ canted


# Per-leg constants, shape (4, 3): mounts, offsets and link centres of mass in their own frames.
_SIDE = np.array([_LEG_SIGNS[leg][1] for leg in spec.LEG_NAMES], float)
HIP_POS_M = np.array([[_LEG_SIGNS[leg][0] * spec.HIP_OFFSET_M[0], _LEG_SIGNS[leg][1] * spec.HIP_OFFSET_M[1], 0.0]
                      for leg in spec.LEG_NAMES])  # fmt: skip
THIGH_OFFSET_M = np.stack([np.zeros(4), _SIDE * spec.THIGH_OFFSET_Y_M, np.zeros(4)], -1)
THRUSTER_POS_IN_THIGH_M = np.stack(
    [np.zeros(4), _SIDE * spec.THRUSTER_MOUNT_OUTBOARD_M, np.full(4, -spec.THRUSTER_MOUNT_ALONG_THIGH_M)], -1
)
THRUSTER_AXIS_IN_THIGH = np.stack([_thruster_axis_in_thigh(k) for k in range(spec.NUM_THRUSTERS)])
CALF_OFFSET_M = np.array([0.0, 0.0, -spec.THIGH_LENGTH_M])
# The thigh body holds the thigh capsule and the thruster; the calf body the calf capsule and the foot.
THIGH_BODY_MASS_KG = spec.THIGH_MASS_KG + spec.THRUSTER_MASS_KG
THIGH_BODY_COM_M = (
    spec.THIGH_MASS_KG * np.array([0.0, 0.0, -spec.THIGH_LENGTH_M / 2])[None, :]
    + spec.THRUSTER_MASS_KG * THRUSTER_POS_IN_THIGH_M
) / THIGH_BODY_MASS_KG
CALF_BODY_MASS_KG = spec.CALF_MASS_KG + spec.FOOT_MASS_KG
CALF_BODY_COM_M = (
    spec.CALF_MASS_KG * np.array([0.0, 0.0, -spec.CALF_LENGTH_M / 2])
    + spec.FOOT_MASS_KG * np.array([0.0, 0.0, -spec.CALF_LENGTH_M])
) / CALF_BODY_MASS_KG
TOTAL_MASS_KG = spec.TRUNK_MASS_KG + spec.NUM_THRUSTERS * (spec.HIP_MASS_KG + THIGH_BODY_MASS_KG + CALF_BODY_MASS_KG)
WEIGHT_N = TOTAL_MASS_KG * GRAVITY_MPS2


@dataclass
class LegFrames:
    """Kinematics of the four legs at a pose; arrays (..., 4, 3) in the trunk frame."""

    thruster_pos_m: np.ndarray
    thruster_axis: np.ndarray  # unit
    hip_axis: np.ndarray  # joint axes (unit) and the points they pass through
    thigh_axis: np.ndarray
    hip_origin_m: np.ndarray
    thigh_origin_m: np.ndarray
    thigh_com_m: np.ndarray  # the thigh body's centre of mass (thigh capsule + thruster)
    calf_com_m: np.ndarray  # the calf body's (calf capsule + foot)
    calf_origin_m: np.ndarray  # the calf joint
    com_m: np.ndarray  # (..., 3): the whole robot's centre of mass


def _rotate_x(cos: np.ndarray, sin: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) about x by the angles whose cosines and sines are given (...)."""
    y = cos * v[..., 1] - sin * v[..., 2]
    return np.stack([np.broadcast_to(v[..., 0], y.shape), y, sin * v[..., 1] + cos * v[..., 2]], -1)


def _rotate_y(cos: np.ndarray, sin: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) about y."""
    x = cos * v[..., 0] + sin * v[..., 2]
    return np.stack([x, np.broadcast_to(v[..., 1], x.shape), cos * v[..., 2] - sin * v[..., 0]], -1)


# Vectors fixed in the thigh frame, rotated together: thruster position, thrust axis, thigh-body COM,
# calf joint position; (4 legs, 4 vectors, 3).
_THIGH_VECTORS = np.stack(
    [THRUSTER_POS_IN_THIGH_M, THRUSTER_AXIS_IN_THIGH, THIGH_BODY_COM_M, np.broadcast_to(CALF_OFFSET_M, (4, 3))], 1
)


def leg_frames(joint_pos_rad: np.ndarray) -> LegFrames:
    """Kinematics at joint positions (..., 12) in JOINT_NAMES order (vector rotations, no matrices: the
    allocation of one robot is dominated by numpy's per-call overhead)."""
    q = np.asarray(joint_pos_rad, float)
    hip, thigh, calf = q[..., HIP_INDEX], q[..., THIGH_INDEX], q[..., CALF_INDEX]
    ch, sh = np.cos(hip)[..., None], np.sin(hip)[..., None]  # (..., 4, 1): one angle per leg, all vectors
    ct, st = np.cos(thigh)[..., None], np.sin(thigh)[..., None]
    in_hip = _rotate_y(ct, st, _THIGH_VECTORS)  # (..., 4, 4, 3) in the hip frame, about the thigh origin
    ctc, stc = np.cos(thigh + calf), np.sin(thigh + calf)
    calf_com_in_hip = in_hip[..., 3, :] + _rotate_y(ctc, stc, CALF_BODY_COM_M)
    points = np.concatenate([in_hip, calf_com_in_hip[..., None, :]], -2)  # (..., 4, 5, 3)
    points[..., [0, 2, 3, 4], :] += THIGH_OFFSET_M[:, None, :]
    in_trunk = _rotate_x(ch, sh, points)
    thruster_pos = in_trunk[..., 0, :] + HIP_POS_M
    thruster_axis = in_trunk[..., 1, :]
    thigh_com = in_trunk[..., 2, :] + HIP_POS_M
    calf_com = in_trunk[..., 4, :] + HIP_POS_M
    calf_origin = in_trunk[..., 3, :] + HIP_POS_M
    thigh_origin = _rotate_x(ch[..., 0], sh[..., 0], THIGH_OFFSET_M) + HIP_POS_M
    leg_moment = spec.HIP_MASS_KG * HIP_POS_M + THIGH_BODY_MASS_KG * thigh_com + CALF_BODY_MASS_KG * calf_com
    com = leg_moment.sum(-2) / TOTAL_MASS_KG  # the trunk's own centre is the origin
    zeros = np.zeros_like(ch[..., 0])
    return LegFrames(
        thruster_pos_m=thruster_pos,
        thruster_axis=thruster_axis,
        hip_axis=np.broadcast_to(np.array([1.0, 0.0, 0.0]), thruster_axis.shape),
        thigh_axis=np.stack([zeros, ch[..., 0], sh[..., 0]], -1),
        hip_origin_m=np.broadcast_to(HIP_POS_M, thruster_pos.shape),
        thigh_origin_m=thigh_origin,
        thigh_com_m=thigh_com,
        calf_com_m=calf_com,
        calf_origin_m=calf_origin,
        com_m=com,
    )


NOMINAL_COM_M: np.ndarray = leg_frames(spec.NOMINAL_JOINT_POS_RAD).com_m
#: The centre of buoyancy in the trunk frame: METACENTRIC_HEIGHT_M above the nominal centre of mass, where
#: apc_sim.water puts it.
CENTRE_OF_BUOYANCY_M: np.ndarray = NOMINAL_COM_M + np.array([0.0, 0.0, spec.METACENTRIC_HEIGHT_M])


def thrust_wrench_matrix(frames: LegFrames) -> np.ndarray:
    """(..., 6, 4): the body wrench (force [N], moment about the centre of mass [N m]) per newton of each
    thruster's thrust."""
    lever = frames.thruster_pos_m - frames.com_m[..., None, :]
    moment = cross(lever, frames.thruster_axis)
    return np.swapaxes(np.concatenate([frames.thruster_axis, moment], -1), -1, -2)


def hydrostatic_wrench(frames: LegFrames, up_body: np.ndarray, buoyancy_n: float = WEIGHT_N) -> np.ndarray:
    """(..., 6): buoyancy at the centre of buoyancy and weight at the centre of mass, in the trunk frame.

    ``up_body`` (..., 3) is the world's up direction in the trunk frame (minus the projected gravity).
    """
    up = np.asarray(up_body, float)
    force = (buoyancy_n - WEIGHT_N) * up
    moment = cross(CENTRE_OF_BUOYANCY_M - frames.com_m, buoyancy_n * up)
    return np.concatenate([force, moment], -1)


def wrench_jacobian(frames: LegFrames, thrusts_n: np.ndarray, up_body: np.ndarray, buoyancy_n: float = WEIGHT_N):
    """(..., 6, 8): d wrench / d (hip angles 4, thigh angles 4) at a pose, thrusts (..., 4) and the calves held.

    A revolute joint with unit axis w through point o moves a point p at w x (p - o) and turns a vector a
    at w x a per radian; the centre of mass moves with the mass it carries.
    """
    f = np.asarray(thrusts_n, float)
    com = frames.com_m
    columns = []
    for axis, origin in ((frames.hip_axis, frames.hip_origin_m), (frames.thigh_axis, frames.thigh_origin_m)):
        d_axis = cross(axis, frames.thruster_axis)  # (..., 4, 3)
        d_pos = cross(axis, frames.thruster_pos_m - origin)
        carried = THIGH_BODY_MASS_KG * (frames.thigh_com_m - origin) + CALF_BODY_MASS_KG * (frames.calf_com_m - origin)
        d_com = cross(axis, carried) / TOTAL_MASS_KG  # (..., 4, 3): per joint of each leg
        lever = frames.thruster_pos_m - com[..., None, :]
        d_force = f[..., None] * d_axis
        # moment of leg k's thrust changes with its own lever and axis; every thrust's lever with the COM
        total_force = np.einsum("...k,...ki->...i", f, frames.thruster_axis)
        d_moment = f[..., None] * (cross(d_pos, frames.thruster_axis) + cross(lever, d_axis))
        d_moment -= cross(d_com, total_force[..., None, :])
        d_moment -= cross(d_com, buoyancy_n * np.asarray(up_body, float)[..., None, :])  # hydrostatic part
        columns.append(np.concatenate([d_force, d_moment], -1))  # (..., 4, 6)
    return np.swapaxes(np.concatenate(columns, -2), -1, -2)


def joint_load_torques(frames: LegFrames, thrusts_n: np.ndarray, up_body: np.ndarray) -> np.ndarray:
    """(..., 12) the static torque [N m] about each joint axis (JOINT_NAMES order) from the thrust on its
    thigh and the in-water weight of the links it carries (buoyancy acts on the trunk only). A position
    servo of stiffness kp settles ``torque / kp`` off its target: the allocation adds that back."""
    gravity = -GRAVITY_MPS2 * np.asarray(up_body, float)[..., None, :]  # (..., 1, 3)
    thrust = np.asarray(thrusts_n, float)[..., None] * frames.thruster_axis
    thigh_weight, calf_weight = THIGH_BODY_MASS_KG * gravity, CALF_BODY_MASS_KG * gravity
    torques = []
    for axis, origin in ((frames.hip_axis, frames.hip_origin_m), (frames.thigh_axis, frames.thigh_origin_m)):
        moment = (
            cross(frames.thruster_pos_m - origin, thrust)
            + cross(frames.thigh_com_m - origin, thigh_weight)
            + cross(frames.calf_com_m - origin, calf_weight)
        )
        torques.append(np.sum(moment * axis, -1))
    calf_moment = cross(frames.calf_com_m - frames.calf_origin_m, calf_weight)
    torques.append(np.sum(calf_moment * frames.thigh_axis, -1))  # the calf axis is parallel to the thigh's
    return np.stack(torques, -1).reshape(*torques[0].shape[:-1], spec.NUM_JOINTS)
