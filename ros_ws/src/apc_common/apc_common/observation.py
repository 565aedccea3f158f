"""THE observation builder: the paper's 57-dim proprioceptive observation and the privileged vector.

The batched env (training) and the ROS controller both call :func:`build_observation` with the same
measured quantities, so the policy sees in ROS exactly what it saw in training.

Layout (Sec. III-C), each block scaled by OBS_SCALES before the policy's running normaliser:
  base linear velocity (body frame) 3 | angular velocity (body frame) 3 | projected gravity 3 |
  commands vx, vy, vz, yaw rate 4 | previous actions 16 | joint positions - nominal 12 |
  joint velocities 12 | current thrust (feedback) 4            = 57
Privileged p: disturbance force in the body frame / F_SCALE 3 | thruster health 4 = 7
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apc_common import robot_spec as spec

OBS_BLOCKS: tuple[tuple[str, int], ...] = (
    ("base_lin_vel", 3),
    ("base_ang_vel", 3),
    ("projected_gravity", 3),
    ("commands", 4),
    ("prev_actions", spec.NUM_ACTIONS),
    ("joint_pos", spec.NUM_JOINTS),
    ("joint_vel", spec.NUM_JOINTS),
    ("thrust", spec.NUM_THRUSTERS),
)
OBS_SLICES: dict[str, slice] = {}
_start = 0
for _name, _size in OBS_BLOCKS:
    OBS_SLICES[_name] = slice(_start, _start + _size)
    _start += _size
OBS_DIM: int = _start  # 57
assert OBS_DIM == 57

# Fixed scales bring every block to order 1 (legged_gym's convention).
OBS_SCALES: dict[str, float | np.ndarray] = {
    "base_lin_vel": 2.0,
    "base_ang_vel": 0.25,
    "projected_gravity": 1.0,
    "commands": np.array([2.0, 2.0, 2.0, 0.25]),
    "prev_actions": 1.0,
    "joint_pos": 1.0,
    "joint_vel": 0.05,
    "thrust": 1.0 / spec.THRUST_MAX_N,
}

DISTURBANCE_SCALE_N: float = 50.0  # privileged force is divided by this, the predictor's output multiplied
PRIVILEGED_DIM: int = 3 + spec.NUM_THRUSTERS  # 7
HISTORY_LENGTH: int = 50  # steps of observation the student encoder sees


def quat_wxyz_to_rotmat(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3), body to world, from unit quaternions (..., 4) in w, x, y, z order."""
    w, x, y, z = np.moveaxis(quat, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def projected_gravity(quat_wxyz: np.ndarray) -> np.ndarray:
    """The unit gravity direction in the body frame (..., 3): (0, 0, -1) when level."""
    rot = quat_wxyz_to_rotmat(quat_wxyz)
    return -rot[..., 2, :]  # R^T (0, 0, -1) = -(third row of R)


def roll_pitch(quat_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch [rad] (ZYX Euler angles) of the body."""
    w, x, y, z = np.moveaxis(quat_wxyz, -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def yaw(quat_wxyz: np.ndarray) -> np.ndarray:
    """Yaw [rad] (ZYX Euler angle) of the body: the heading of its x axis from world +x."""
    w, x, y, z = np.moveaxis(np.asarray(quat_wxyz, float), -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass
class Proprioception:
    """What the robot measures of itself, the observation's inputs besides the command and the previous
    action. Arrays may carry leading batch axes (the batched env has one per robot)."""

    base_lin_vel_mps: np.ndarray  # body frame (DVL-aided estimate)
    base_ang_vel_radps: np.ndarray  # body frame (gyro)
    quat_wxyz: np.ndarray  # orientation, body to world
    joint_pos_rad: np.ndarray  # robot_spec.JOINT_NAMES order
    joint_vel_radps: np.ndarray
    thrust_feedback_n: np.ndarray  # ESC feedback, robot_spec.THRUSTER_NAMES order


def build_observation(
    base_lin_vel_mps: np.ndarray,
    base_ang_vel_radps: np.ndarray,
    quat_wxyz: np.ndarray,
    commands: np.ndarray,
    prev_actions: np.ndarray,
    joint_pos_rad: np.ndarray,
    joint_vel_radps: np.ndarray,
    thrust_feedback_n: np.ndarray,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Assemble the 57-dim observation (..., 57) from measured quantities (body-frame velocities)."""
    batch_shape = np.shape(base_lin_vel_mps)[:-1]
    if out is None:
        out = np.empty(batch_shape + (OBS_DIM,), dtype=np.float32)
    blocks = {
        "base_lin_vel": base_lin_vel_mps,
        "base_ang_vel": base_ang_vel_radps,
        "projected_gravity": projected_gravity(quat_wxyz),
        "commands": commands,
        "prev_actions": prev_actions,
        "joint_pos": joint_pos_rad,
        "joint_vel": joint_vel_radps,
        "thrust": thrust_feedback_n,
    }
    for name, value in blocks.items():
        if np.shape(value)[-1] != OBS_SLICES[name].stop - OBS_SLICES[name].start:
            raise ValueError(
                f"observation block {name} needs {OBS_SLICES[name].stop - OBS_SLICES[name].start} "
                f"values, got shape {np.shape(value)}"
            )
        if name == "joint_pos":  # checked before subtracting, so a wrong size gets the message above
            value = value - spec.NOMINAL_JOINT_POS_RAD
        out[..., OBS_SLICES[name]] = value * OBS_SCALES[name]
    return out


def build_privileged(disturbance_force_body_n: np.ndarray, thruster_health: np.ndarray) -> np.ndarray:
    """Privileged vector p (..., 7): disturbance force in the body frame / 50 N, and thruster health."""
    return np.concatenate([disturbance_force_body_n / DISTURBANCE_SCALE_N, thruster_health], axis=-1).astype(np.float32)


def split_privileged(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`build_privileged`: (force_body_n (..., 3), thruster_health (..., 4))."""
    return p[..., :3] * DISTURBANCE_SCALE_N, p[..., 3:]


def unscaled_blocks(obs: np.ndarray) -> dict[str, np.ndarray]:
    """The inverse of :func:`build_observation`'s scaling: each block of observations (..., 57) in its
    physical unit (joint positions absolute [rad], thrust [N], velocities [m/s], [rad/s]). A model-based
    controller reads its inputs from the same observation the policy sees."""
    obs = np.asarray(obs, float)
    blocks = {name: obs[..., OBS_SLICES[name]] / OBS_SCALES[name] for name, _ in OBS_BLOCKS}
    blocks["joint_pos"] = blocks["joint_pos"] + spec.NOMINAL_JOINT_POS_RAD
    return blocks
