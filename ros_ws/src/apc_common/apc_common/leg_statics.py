"""What the legs carry, from proprioception alone: foot positions, leg Jacobians, the ground's force on
each foot from the joint torques, and the medium estimate it gives (numpy; no MuJoCo).

A leg at rest balances its actuators' torques, the weight of its links and the ground's force on the
foot: tau + tau_links + J^T f = 0, so f = -J^-T (tau + tau_links) (J: d foot position / d joint angles,
trunk frame; tau_links from :func:`apc_common.thrust_geometry.joint_load_torques`). Summed over the four
feet and projected on the world's up, that is the ground's support N. Over a window the trunk's vertical
momentum does not grow, so N + B = W on average, and with a neutrally buoyant robot (B = W fully under
water, the buoyancy of each body in proportion to its submerged part) the submerged fraction is
s = 1 - N / W: 0 standing on land, 1 swimming or standing on the bottom, in between while wading
(:func:`submerged_fraction_from_support` also removes the legs' own weight that their buoyancy carries).
Thrust that lifts (:func:`thrust_lift_n`) carries weight as the support does, and is added to it; the
accelerometer (:func:`apparent_weight_n`) tells what is carried in all, so a robot in free fall (just
spawned, or stepping off a ledge) reads dry, not afloat.
"""

from __future__ import annotations

import numpy as np

from apc_common import robot_spec as spec
from apc_common import thrust_geometry as geometry
from apc_common.observation import projected_gravity


def foot_positions_m(frames: geometry.LegFrames, joint_pos_rad: np.ndarray) -> np.ndarray:
    """(..., 4, 3) the foot centres in the trunk frame at joint positions (..., 12)."""
    q = np.asarray(joint_pos_rad, float)
    hip = q[..., geometry.HIP_INDEX]
    knee_line = q[..., geometry.THIGH_INDEX] + q[..., geometry.CALF_INDEX]  # the calf's angle about y
    length = spec.CALF_LENGTH_M
    calf = np.stack(
        [
            -length * np.sin(knee_line),
            length * np.sin(hip) * np.cos(knee_line),
            -length * np.cos(hip) * np.cos(knee_line),
        ],
        -1,
    )
    return frames.calf_origin_m + calf


def foot_jacobians(frames: geometry.LegFrames, foot_m: np.ndarray) -> np.ndarray:
    """(..., 4, 3, 3) d foot position / d (hip, thigh, calf angle) of each leg, trunk frame (columns:
    axis x (foot - joint) of the hip, thigh and calf joints; the calf's axis is the thigh's)."""
    columns = [
        geometry.cross(frames.hip_axis, foot_m - frames.hip_origin_m),
        geometry.cross(frames.thigh_axis, foot_m - frames.thigh_origin_m),
        geometry.cross(frames.thigh_axis, foot_m - frames.calf_origin_m),
    ]
    return np.stack(columns, -1)


def ground_forces_n(
    joint_pos_rad: np.ndarray,
    joint_torque_nm: np.ndarray,
    up_body: np.ndarray,
    link_weight_share: float = 1.0,
    thrusts_n: np.ndarray | None = None,
) -> np.ndarray:
    """(..., 4, 3) the ground's force on each foot [N], trunk frame, from the joint positions and the
    actuators' torques (..., 12) and the world's up in the trunk frame (..., 3), the legs at rest.
    ``link_weight_share``: the part of the leg links' weight the joints carry (1 in air; under water
    their buoyancy carries the rest). ``thrusts_n`` (..., 4): the thrusts on the thighs, whose moments
    the joints also hold (none when omitted)."""
    return _foot_forces_n(joint_pos_rad, joint_torque_nm, up_body, (link_weight_share,), thrusts_n)[..., 0]


def _foot_forces_n(
    joint_pos_rad: np.ndarray,
    joint_torque_nm: np.ndarray,
    up_body: np.ndarray,
    link_weight_shares: tuple[float, ...],
    thrusts_n: np.ndarray | None,
) -> np.ndarray:
    """(..., 4, 3, S) :func:`ground_forces_n` for each of S link-weight shares, from one set of leg
    frames and one solve (the forces are linear in the share)."""
    q = np.asarray(joint_pos_rad, float)
    frames = geometry.leg_frames(q)
    jacobian = foot_jacobians(frames, foot_positions_m(frames, q))
    zero_thrust = np.zeros(q.shape[:-1] + (spec.NUM_THRUSTERS,))
    links = geometry.joint_load_torques(frames, zero_thrust, up_body)
    base = np.asarray(joint_torque_nm, float)
    if thrusts_n is not None:
        zero_up = np.zeros_like(np.asarray(up_body, float))  # the thrusts' moments alone, no weight
        base = base + geometry.joint_load_torques(frames, np.asarray(thrusts_n, float), zero_up)
    load = np.stack([base + share * links for share in link_weight_shares], -1)
    load = load.reshape(*q.shape[:-1], spec.NUM_THRUSTERS, 3, len(link_weight_shares))
    # J^T f = -load per leg; a leg stretched straight is singular: least squares keeps it finite there
    return -np.linalg.solve(np.swapaxes(jacobian, -1, -2) + 1e-6 * np.eye(3), load)


def support_force_n(
    joint_pos_rad: np.ndarray,
    joint_torque_nm: np.ndarray,
    up_body: np.ndarray,
    link_weight_share: float = 1.0,
    thrusts_n: np.ndarray | None = None,
) -> np.ndarray:
    """(...) the ground's total force on the feet along the world's up [N] (``link_weight_share`` and
    ``thrusts_n`` as in :func:`ground_forces_n`)."""
    forces = ground_forces_n(joint_pos_rad, joint_torque_nm, up_body, link_weight_share, thrusts_n)
    return np.einsum("...ki,...i->...", forces, np.asarray(up_body, float))


def support_terms_n(
    joint_pos_rad: np.ndarray, joint_torque_nm: np.ndarray, up_body: np.ndarray, thrusts_n: np.ndarray | None = None
) -> np.ndarray:
    """(..., 2): the support in air (the legs' whole weight on the joints) and the part of it that the
    legs' own weight accounts for; both linear in the torques, so they can be averaged over a window
    before :func:`submerged_fraction_from_support`. ``thrusts_n`` as in :func:`ground_forces_n`."""
    forces = _foot_forces_n(joint_pos_rad, joint_torque_nm, up_body, (1.0, 0.0), thrusts_n)
    in_air, weightless = np.moveaxis(np.einsum("...kis,...i->...s", forces, np.asarray(up_body, float)), -1, 0)
    return np.stack([in_air, in_air - weightless], -1)


def thrust_lift_n(joint_pos_rad: np.ndarray, thrusts_n: np.ndarray, up_body: np.ndarray) -> np.ndarray:
    """(...) the thrusters' total force along the world's up [N], from the joint positions (..., 12), the
    thrusts (..., 4) along their axes and the world's up in the trunk frame (..., 3): what the
    thrusters carry of the weight (a swimming robot partly out of the water holds itself up so)."""
    frames = geometry.leg_frames(np.asarray(joint_pos_rad, float))
    along_up = np.einsum("...ki,...i->...k", frames.thruster_axis, np.asarray(up_body, float))
    return np.sum(np.asarray(thrusts_n, float) * along_up, -1)


def apparent_weight_n(quat_wxyz: np.ndarray, specific_force_body_mps2: np.ndarray) -> np.ndarray:
    """(...) the robot's mass times the accelerometer's specific force along the world's up [N]: what
    support, lift and buoyancy carry together (the weight W at rest, 0 in free fall)."""
    up = -projected_gravity(np.asarray(quat_wxyz, float))
    return geometry.TOTAL_MASS_KG * np.einsum("...i,...i->...", up, np.asarray(specific_force_body_mps2, float))


def submerged_fraction_from_support(
    support_n: np.ndarray, link_support_n: np.ndarray | float = 0.0, carried_n: np.ndarray | float | None = None
) -> np.ndarray:
    """The submerged fraction s from the support N computed in air and the legs' own part of it N_l,
    clipped to [0, 1]. The legs' weight is carried by their buoyancy in the same proportion s, so the
    true support is N - s N_l and s = 1 - (N - s N_l) / W, i.e. s = (W - N) / (W - N_l); with N_l = 0
    this is the module docstring's 1 - N / W. ``carried_n``: what everything carries together in place
    of W (:func:`apparent_weight_n`; W when omitted, the robot at rest on average)."""
    weight, link = geometry.WEIGHT_N, np.asarray(link_support_n, float)
    carried = weight if carried_n is None else np.asarray(carried_n, float)
    return np.clip((carried - np.asarray(support_n, float)) / (weight - link), 0.0, 1.0)
