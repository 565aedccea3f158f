"""The paper's reward, eqs. (6)-(10), term by term.

r_vel     = sum_{x,y,z} exp(-2 (v - v_d)^2)                (6)   body-frame linear velocity
r_ang     = exp(-2 (w_yaw - w_yaw_d)^2)                     (7)
r_orn     = -(w_pitch^2 + w_roll^2)                         (8)
r_penalty = -0.0001 ||tau||^2 - 0.0001 ||f||^2 - 0.01 ||dq*||^2     (9)
            tau = the 12 joint torques [N m]; f = the 4 thrusts [N] (the paper takes thruster power as
            proportional to thrust squared but gives no weight for it); dq* = change of the joint
            targets [rad] since the last step
r_total   = 2 r_vel + 2 r_ang + 0.5 r_orn + r_penalty       (10)
"""

from __future__ import annotations

import numpy as np

REWARD_WEIGHTS: dict[str, float] = {"r_vel": 2.0, "r_ang": 2.0, "r_orn": 0.5, "r_penalty": 1.0}
TORQUE_PENALTY: float = 1e-4
# The paper weighs thruster power (~ thrust^2) without giving a weight; we use the torque weight. At
# 1e-4 four thrusters at full power cost 1.0 per step, more than the tracking gained by the last
# 0.2 m/s of a fast command, so policies undershoot fast commands (gain ~0.8). Smaller weights do not
# help: 10x smaller with canted thrusters makes no clear difference, and without cant (3000 stage-1
# iterations, teacher latent) 1e-5 and 3e-5 track worse (0.898 / 0.850 and 0.893 / 0.838 at 0 / 50 N
# against 0.906 / 0.874) and still ignore vy, although open-loop sideways manoeuvres would earn more
# reward than ignoring it at 1e-5 (docs/findings.md, scripts/analysis/diagnose_lateral_cost.py).
THRUST_PENALTY: float = 1e-4
TARGET_RATE_PENALTY: float = 1e-2
# Not the paper's: an optional training-only shaping term for precise tracking (EnvConfig.precision_*).
# exp(-2 e^2) is flat near e = 0 (0.92 at 0.2 m/s), so eq. (10) pays little for the last 0.2 m/s;
# r_precision = sum over vx, vy, vz of exp(-(e / sigma_v)^2) plus exp(-(e_yaw / sigma_yaw)^2) does.
# Weight 0 (the default) leaves eq. (10) exactly; the metrics never include it. The yaw width is wider
# than the linear one because turning costs body-frame linear precision: as narrow as 0.15 rad/s
# (weight 1), stage 1 stops turning (r_ang 0.25 against 0.8 by iteration 700). At weights 0.25 / 0.5
# the term does not improve the teacher's tracking or RMSE beyond the CIs (docs/findings.md).
PRECISION_SIGMA_MPS: float = 0.15
PRECISION_SIGMA_RADPS: float = 0.5


def velocity_terms_per_axis(base_lin_vel_mps: np.ndarray, commands: np.ndarray, sharpness: float = 2.0) -> np.ndarray:
    """The three summands of r_vel (6), body x, y, z (..., 3); each in (0, 1]. ``sharpness`` [s^2/m^2]
    is the 2 of exp(-2 e^2) (the paper's); the precision term uses 1 / PRECISION_SIGMA_MPS^2."""
    return np.exp(-sharpness * (base_lin_vel_mps - commands[..., :3]) ** 2)


def tracking_terms(
    base_lin_vel_mps: np.ndarray,
    base_ang_vel_radps: np.ndarray,
    commands: np.ndarray,
    linear_sharpness: float = 2.0,
    yaw_sharpness: float = 2.0,
) -> tuple[np.ndarray, np.ndarray]:
    """r_vel (6) and r_ang (7) from body-frame velocities and commands (vx, vy, vz, yaw rate); the
    sharpness defaults are the paper's (see :func:`velocity_terms_per_axis`)."""
    r_vel = velocity_terms_per_axis(base_lin_vel_mps, commands, linear_sharpness).sum(-1)
    r_ang = np.exp(-yaw_sharpness * (base_ang_vel_radps[..., 2] - commands[..., 3]) ** 2)
    return r_vel, r_ang


def reward_terms(
    base_lin_vel_mps: np.ndarray,
    base_ang_vel_radps: np.ndarray,
    commands: np.ndarray,
    joint_torques_nm: np.ndarray,
    thrusts_n: np.ndarray,
    joint_target_change_rad: np.ndarray,
    thrust_penalty: float = THRUST_PENALTY,
    precision_weight: float = 0.0,
    precision_sigma_mps: float = PRECISION_SIGMA_MPS,
    precision_sigma_radps: float = PRECISION_SIGMA_RADPS,
) -> dict[str, np.ndarray]:
    """Each term of eqs. (6)-(9) and the total (10), per environment (arrays of shape (N,)).
    ``thrust_penalty`` is the weight of ||f||^2 in eq. (9) (EnvConfig.thrust_penalty). With
    ``precision_weight`` > 0, ``r_total`` also gets ``precision_weight * r_precision`` (see
    :data:`PRECISION_SIGMA_MPS`) and ``r_precision`` is returned too."""
    r_vel, r_ang = tracking_terms(base_lin_vel_mps, base_ang_vel_radps, commands)
    r_orn = -(base_ang_vel_radps[..., 0] ** 2 + base_ang_vel_radps[..., 1] ** 2)
    r_penalty = (
        -TORQUE_PENALTY * (joint_torques_nm**2).sum(-1)
        - thrust_penalty * (thrusts_n**2).sum(-1)
        - TARGET_RATE_PENALTY * (joint_target_change_rad**2).sum(-1)
    )
    terms = {"r_vel": r_vel, "r_ang": r_ang, "r_orn": r_orn, "r_penalty": r_penalty}
    terms["r_total"] = sum(REWARD_WEIGHTS[name] * value for name, value in terms.items())
    if precision_weight > 0:
        # the same kernels as r_vel and r_ang, narrower
        linear, yaw = tracking_terms(
            base_lin_vel_mps, base_ang_vel_radps, commands, precision_sigma_mps**-2, precision_sigma_radps**-2
        )
        terms["r_precision"] = linear + yaw
        terms["r_total"] = terms["r_total"] + precision_weight * terms["r_precision"]
    return terms


def normalised_tracking(r_vel: np.ndarray, r_ang: np.ndarray) -> np.ndarray:
    """(r_vel + r_ang) / 4 in [0, 1]: 1 = perfect velocity and yaw-rate tracking."""
    return (r_vel + r_ang) / 4.0
