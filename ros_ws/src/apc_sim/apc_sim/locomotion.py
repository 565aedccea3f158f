"""The land gait's task: legged-robot rewards, foot air time and the fall test, as pure functions.

The terms are legged_gym's (Rudin et al., "Learning to walk in minutes", 2022), the field's usual set,
with weights for this 50 kg robot (``LocomotionConfig.weights``). Per policy step, per env:

  tracking_lin_vel  exp(-|v_xy - v*_xy|^2 / sigma)        body-frame planar velocity
  tracking_ang_vel  exp(-(w_z - w*_z)^2 / sigma)          yaw rate
  lin_vel_z         v_z^2                                 bouncing
  ang_vel_xy        w_x^2 + w_y^2                         rocking
  orientation       g_x^2 + g_y^2                         the trunk's tilt (projected gravity)
  torques           ||tau||^2                             [N^2 m^2]
  action_rate       ||a_t - a_{t-1}||^2                   all 16 actions, thrusts included
  feet_air_time     sum_feet clip(t_air - T, 0, 0.4) at   stepping: each foot that was up longer
                    touch-down                            than T; only when the planar command
                                                          exceeds 0.1 m/s
  thrust            ||f||^2                               [N^2]; propellers in air push nothing, so
                                                          on land the policy learns to idle them
  base_height       (h - h*)^2                            trunk height above the ground [m^2]
  collision         legs touching the ground above the    knees and shins: the robot must stand on
                    foot (0-4)                            its feet
  total             sum of weight x term

A fall ends the episode: the trunk below ``min_trunk_height_m`` above the ground (or the env's
roll / pitch bound).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: legged_gym's weights, scaled for this robot (torques: a 50 kg robot's are ~4x an A1's).
DEFAULT_WEIGHTS: dict[str, float] = {
    "tracking_lin_vel": 1.5,
    "tracking_ang_vel": 0.75,
    "lin_vel_z": -2.0,
    "ang_vel_xy": -0.05,
    "orientation": -2.0,
    "torques": -1e-5,
    "action_rate": -0.01,
    "feet_air_time": 1.0,
    "thrust": -1e-5,
    "base_height": -10.0,
    "collision": -1.0,
}


#: The most one touch-down earns in the air-time term [s above the target].
AIR_TIME_REWARD_CAP_S = 0.4


@dataclass
class LocomotionConfig:
    """The land-gait task (plain data). Set as ``EnvConfig.locomotion`` it replaces the swimming
    reward (eqs. 6-10) with these terms and adds the fall test."""

    weights: dict = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    tracking_sigma: float = 0.25  # [m^2/s^2] and [rad^2/s^2]
    feet_air_time_target_s: float = 0.1
    # Commands with a planar speed below this get no air-time reward (standing still is allowed).
    air_time_min_command_mps: float = 0.1
    base_height_target_m: float = 0.45
    min_trunk_height_m: float = 0.22  # below this above the ground = a fall

    def validate(self, prefix: str = "locomotion.") -> None:
        """Raise ValueError on an invalid value, naming the field."""
        unknown = set(self.weights) - set(DEFAULT_WEIGHTS)
        if unknown:
            raise ValueError(f"{prefix}weights has unknown terms {sorted(unknown)}; known: {sorted(DEFAULT_WEIGHTS)}")
        if not all(np.isfinite(float(w)) for w in self.weights.values()):
            raise ValueError(f"{prefix}weights must be finite numbers, got {self.weights}")
        for name in ("tracking_sigma", "feet_air_time_target_s", "base_height_target_m", "min_trunk_height_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{prefix}{name} must be a finite number > 0, got {value!r}")
        if not self.air_time_min_command_mps >= 0:
            raise ValueError(f"{prefix}air_time_min_command_mps must be >= 0, got {self.air_time_min_command_mps}")


def update_air_time(
    in_contact: np.ndarray, air_time_s: np.ndarray, dt_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of the feet's air clocks (N, 4): returns (touch-down this step, air time at that
    touch-down [s] (0 elsewhere), the clocks after the step). A foot's clock runs while it is off
    the ground and restarts at each touch-down."""
    air_time_s = air_time_s + dt_s
    touchdown = in_contact & (air_time_s > dt_s)  # it was in the air before this step
    landed_after_s = np.where(touchdown, air_time_s, 0.0)
    return touchdown, landed_after_s, np.where(in_contact, 0.0, air_time_s)


def reward_terms(
    cfg: LocomotionConfig,
    base_lin_vel_mps: np.ndarray,
    base_ang_vel_radps: np.ndarray,
    projected_gravity: np.ndarray,
    commands: np.ndarray,
    joint_torques_nm: np.ndarray,
    thrusts_n: np.ndarray,
    action_change: np.ndarray,
    touchdown: np.ndarray,
    landed_after_s: np.ndarray,
    trunk_height_m: np.ndarray,
    legs_touching: np.ndarray,
) -> dict[str, np.ndarray]:
    """Every term of the module docstring per env (N,), unweighted, and their weighted ``total``.
    ``legs_touching`` (N, 4): whether a leg's thigh or calf (not its foot) touches the ground."""
    planar_error = ((base_lin_vel_mps[:, :2] - commands[:, :2]) ** 2).sum(-1)
    yaw_error = (base_ang_vel_radps[:, 2] - commands[:, 3]) ** 2
    moving = np.linalg.norm(commands[:, :2], axis=-1) > cfg.air_time_min_command_mps
    # legged_gym's (t_air - T) without its negative side: taps shorter than T cost nothing, so that
    # lifting a foot is never worse than standing while the gait is still being found.
    step_reward = np.clip(landed_after_s - cfg.feet_air_time_target_s, 0.0, AIR_TIME_REWARD_CAP_S)
    air_time = (step_reward * touchdown).sum(-1) * moving
    terms = {
        "tracking_lin_vel": np.exp(-planar_error / cfg.tracking_sigma),
        "tracking_ang_vel": np.exp(-yaw_error / cfg.tracking_sigma),
        "lin_vel_z": base_lin_vel_mps[:, 2] ** 2,
        "ang_vel_xy": (base_ang_vel_radps[:, :2] ** 2).sum(-1),
        "orientation": (projected_gravity[:, :2] ** 2).sum(-1),
        "torques": (joint_torques_nm**2).sum(-1),
        "action_rate": (action_change**2).sum(-1),
        "feet_air_time": air_time,
        "thrust": (thrusts_n**2).sum(-1),
        "base_height": (trunk_height_m - cfg.base_height_target_m) ** 2,
        "collision": np.asarray(legs_touching, float).sum(-1),
    }
    weights = {**DEFAULT_WEIGHTS, **cfg.weights}
    terms["total"] = sum(weights[name] * value for name, value in terms.items())
    return terms


def fell(cfg: LocomotionConfig, trunk_height_m: np.ndarray) -> np.ndarray:
    """(N,) whether each trunk is below the fall height above the ground."""
    return trunk_height_m < cfg.min_trunk_height_m
