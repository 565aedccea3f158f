"""The one definition of the amphibious B1-class robot: names, order, limits, masses, mounts, scaling.

Everything else (the MJCF builder, the simulator, the training pipeline, the ROS controller and the
README) imports these constants; nothing re-declares them.

Figures and their sources
-------------------------
- Unitree B1 (https://shop.unitree.com/products/unitree-b1, product page): about 50 kg, about 1.1 m
  long standing. The link lengths and the split of the mass over the links below are our own B1-class
  choices (B1-like proportions), not published figures.
- Blue Robotics T200 at 16 V (https://bluerobotics.com/store/thrusters/t100-t200-thrusters/t200-thruster-r2-rp,
  performance charts): 5.25 kgf (51.5 N) forward, 4.07 kgf (39.9 N) reverse; 344 g in air.
  We use the rounded -40 N .. +50 N of the paper (its "maximum thrust of 50 N").
- Joint range: the paper's [-pi/2, pi/2] about the initial (nominal) position of each joint.
"""

from __future__ import annotations

import math

import numpy as np

# ----------------------------------------------------------------------------------------------
# Names and order. Joint order is leg-major: FL, FR, RL, RR, each hip (abduction), thigh (hip
# flexion), calf (knee). Thrusters follow the same leg order. ROS messages use these orders.
LEG_NAMES: tuple[str, ...] = ("FL", "FR", "RL", "RR")
JOINT_KINDS: tuple[str, ...] = ("hip", "thigh", "calf")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{kind}_joint" for leg in LEG_NAMES for kind in JOINT_KINDS)
THRUSTER_NAMES: tuple[str, ...] = tuple(f"{leg}_thruster" for leg in LEG_NAMES)
NUM_JOINTS: int = len(JOINT_NAMES)  # 12
NUM_THRUSTERS: int = len(THRUSTER_NAMES)  # 4
TRUNK_BODY: str = "trunk"
BASE_FRAME: str = "base_link"
ODOM_FRAME: str = "odom"
IMU_FRAME: str = "imu_link"

# ----------------------------------------------------------------------------------------------
# Joints. Nominal pose = the swimming/standing crouch the robot is initialised in.
NOMINAL_JOINT_POS_RAD: np.ndarray = np.array([0.0, 0.8, -1.5] * 4)
JOINT_RANGE_ABOUT_NOMINAL_RAD: float = math.pi / 2  # paper: [-0.5 pi, 0.5 pi]
JOINT_LOWER_RAD: np.ndarray = NOMINAL_JOINT_POS_RAD - JOINT_RANGE_ABOUT_NOMINAL_RAD
JOINT_UPPER_RAD: np.ndarray = NOMINAL_JOINT_POS_RAD + JOINT_RANGE_ABOUT_NOMINAL_RAD
# Torque limits per joint kind (hip, thigh, calf): B1-class actuators, chosen (not a published figure).
JOINT_TORQUE_LIMIT_NM: np.ndarray = np.array([90.0, 90.0, 140.0] * 4)
# Position PD at the physics rate (MuJoCo position actuators).
JOINT_KP_NM_PER_RAD: float = 80.0
JOINT_KD_NMS_PER_RAD: float = 2.0
JOINT_DAMPING_NMS_PER_RAD: float = 0.5
JOINT_ARMATURE_KGM2: float = 0.01

# ----------------------------------------------------------------------------------------------
# Thrusters (T200 class), one on each thigh.
THRUST_MIN_N: float = -40.0
THRUST_MAX_N: float = 50.0
THRUSTER_TIME_CONSTANT_S: float = 0.05  # first-order rotor lag; T200 publishes none, so a parameter
THRUSTER_MASS_KG: float = 0.344
# Mount on the thigh, in the thigh body frame: a little below the hip and outboard of the thigh.
THRUSTER_MOUNT_ALONG_THIGH_M: float = 0.10
THRUSTER_MOUNT_OUTBOARD_M: float = 0.07
# Outward cant of each thrust axis in the trunk's horizontal plane at the nominal pose (left
# thrusters to the left, right ones to the right), as on vectored ROVs. 0 = all four axes parallel
# to the trunk's x: sideways thrust then needs a hip flexion and an abduction together (see
# docs/findings.md). Every trained policy depends on it (the bundle manifest records it).
THRUSTER_CANT_OUTWARD_RAD: float = 0.0
# Downward pitch of each thrust axis below the trunk's x at the nominal pose (0 = horizontal; the
# axis is fixed in the thigh frame, so it turns with the thigh). With a pitch, hip abduction alone
# turns thrust sideways, at the price of a downward component at the nominal pose.
THRUSTER_PITCH_DOWN_RAD: float = 0.0
# Sign of that pitch per thruster (LEG_NAMES order; +1 down, -1 up). All +1 puts a net downward force
# on the robot at full forward thrust; the diagonal pattern (+1, -1, -1, +1) cancels the net force
# and the roll and pitch torques at the nominal pose, as the cant's left/right symmetry does.
THRUSTER_PITCH_SIGNS: tuple[int, ...] = (1, 1, 1, 1)

# ----------------------------------------------------------------------------------------------
# Geometry and masses (B1 class; total about 50 kg, about 1.1 m long with the legs).
TRUNK_SIZE_M: tuple[float, float, float] = (0.80, 0.28, 0.18)  # full box sizes x, y, z
TRUNK_MASS_KG: float = 30.0
HIP_OFFSET_M: tuple[float, float] = (0.33, 0.09)  # |x|, |y| of the hip joints from the trunk centre
HIP_MASS_KG: float = 1.6
HIP_RADIUS_M: float = 0.05
HIP_LENGTH_M: float = 0.08
THIGH_OFFSET_Y_M: float = 0.11  # lateral offset of the thigh from the hip axis
THIGH_LENGTH_M: float = 0.35
THIGH_RADIUS_M: float = 0.035
THIGH_MASS_KG: float = 2.4
CALF_LENGTH_M: float = 0.35
CALF_RADIUS_M: float = 0.022
CALF_MASS_KG: float = 0.7
FOOT_RADIUS_M: float = 0.03
FOOT_MASS_KG: float = 0.1
# Centre of buoyancy above the whole robot's centre of mass at the nominal pose (the metacentric height,
# which gives the righting moment; apc_sim.water places the buoyancy there).
METACENTRIC_HEIGHT_M: float = 0.05

# ----------------------------------------------------------------------------------------------
# Action: 4 thrusts then 12 joint targets, each in [-1, 1]-ish policy units.
#   thrust_n        = clip(THRUST_ACTION_SCALE_N * a[0:4], THRUST_MIN_N, THRUST_MAX_N)
#   joint_target_rad = clip(NOMINAL + JOINT_ACTION_SCALE_RAD * a[4:16], JOINT_LOWER, JOINT_UPPER)
NUM_ACTIONS: int = NUM_THRUSTERS + NUM_JOINTS  # 16
THRUST_ACTION_SCALE_N: float = 50.0
JOINT_ACTION_SCALE_RAD: float = 0.5
ACTION_LOW: np.ndarray = np.concatenate(
    [
        np.full(NUM_THRUSTERS, THRUST_MIN_N / THRUST_ACTION_SCALE_N),
        np.full(NUM_JOINTS, -JOINT_RANGE_ABOUT_NOMINAL_RAD / JOINT_ACTION_SCALE_RAD),
    ]
)
ACTION_HIGH: np.ndarray = np.concatenate(
    [
        np.full(NUM_THRUSTERS, THRUST_MAX_N / THRUST_ACTION_SCALE_N),
        np.full(NUM_JOINTS, JOINT_RANGE_ABOUT_NOMINAL_RAD / JOINT_ACTION_SCALE_RAD),
    ]
)

# ----------------------------------------------------------------------------------------------
# Velocity command envelope (Table I): vx, vy, vz [m/s] and yaw rate [rad/s] in body frame, the
# ranges training draws commands from. The controller clamps /cmd_vel to it.
COMMAND_LOW: tuple[float, float, float, float] = (-1.0, -0.5, -0.5, -math.pi)
COMMAND_HIGH: tuple[float, float, float, float] = (1.0, 0.5, 0.5, math.pi)

# ----------------------------------------------------------------------------------------------
# Timing: physics at 200 Hz, policy at 50 Hz (legged_gym's 0.005 s x 4).
PHYSICS_DT_S: float = 0.005
POLICY_SUBSTEPS: int = 4
POLICY_DT_S: float = PHYSICS_DT_S * POLICY_SUBSTEPS


def clip_action(action: np.ndarray) -> np.ndarray:
    """Policy actions (..., 16) clipped to [ACTION_LOW, ACTION_HIGH]: what is applied, and what the policy
    sees as its previous action."""
    return np.clip(action, ACTION_LOW, ACTION_HIGH)


def action_to_commands(action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map clipped policy actions (..., 16) (:func:`clip_action`) to (joint_targets_rad (..., 12),
    thrusts_n (..., 4)).

    Within [ACTION_LOW, ACTION_HIGH] the scaled values lie inside the joint range and the thrust limits,
    so no clamp is needed. Used by the batched env and by the controller step, so both apply the same
    scaling.
    """
    thrusts_n = THRUST_ACTION_SCALE_N * action[..., :NUM_THRUSTERS]
    joint_targets_rad = NOMINAL_JOINT_POS_RAD + JOINT_ACTION_SCALE_RAD * action[..., NUM_THRUSTERS:]
    return joint_targets_rad, thrusts_n


def commands_to_action(joint_targets_rad: np.ndarray, thrusts_n: np.ndarray) -> np.ndarray:
    """The inverse of :func:`action_to_commands`: physical commands (..., 12), (..., 4) -> actions (..., 16)."""
    return np.concatenate(
        [
            np.asarray(thrusts_n, float) / THRUST_ACTION_SCALE_N,
            (np.asarray(joint_targets_rad, float) - NOMINAL_JOINT_POS_RAD) / JOINT_ACTION_SCALE_RAD,
        ],
        -1,
    )


def _command_values(values, what: str) -> tuple[float, ...]:
    """A command array's values as a tuple (a tuple passes through untouched: the cheap path)."""
    if isinstance(values, tuple):
        return values
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:
        raise ValueError(f"actuator command {what} must be a flat array, got shape {array.shape}")
    return tuple(array.tolist())


def check_actuator_commands(joint_targets_rad, thrusts_n) -> tuple[np.ndarray, np.ndarray]:
    """(joint targets (12,), thrusts (4,)) as float arrays; ValueError naming what is wrong (sizes,
    non-finite values). The simulator checks every command with it, whoever sends it. Tuples (what
    the raw-message reader gives) are checked before any array is made, so that rejecting a bad
    command costs about a microsecond."""
    joints = _command_values(joint_targets_rad, "joint targets")
    thrusts = _command_values(thrusts_n, "thrusts")
    if len(joints) != NUM_JOINTS or len(thrusts) != NUM_THRUSTERS:
        raise ValueError(
            f"actuator command needs {NUM_JOINTS} joint targets and {NUM_THRUSTERS} thrusts, "
            f"got {len(joints)} and {len(thrusts)}"
        )
    if not (all(map(math.isfinite, joints)) and all(map(math.isfinite, thrusts))):
        raise ValueError("actuator command contains non-finite values")
    return np.array(joints), np.array(thrusts)


def clamp_commands(joint_targets_rad: np.ndarray, thrusts_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clamp physical actuator commands to the joint range and the thrust limits."""
    return (
        np.clip(joint_targets_rad, JOINT_LOWER_RAD, JOINT_UPPER_RAD),
        np.clip(thrusts_n, THRUST_MIN_N, THRUST_MAX_N),
    )
