"""The body-velocity loop of the allocation controller: velocity error -> the body wrench to ask for.

Per axis, as on ROV autopilots: PI on the body velocity (vx, vy, vz) and the yaw rate, a feed-forward of
the hydrodynamic drag at the commanded velocity and of the estimated disturbance force (its negative),
and a PD that keeps the trunk level (roll and pitch to zero) with a slow integral for moments the model
does not know (a push off the centre). Vectorised over N robots.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apc_common import robot_spec as spec


@dataclass
class VelocityLoopConfig:
    """Gains of the body-velocity loop (body frame; N, N m, m/s, rad)."""

    velocity_gain_n_per_mps: tuple[float, float, float] = (150.0, 150.0, 150.0)
    velocity_integral_n_per_m: tuple[float, float, float] = (150.0, 150.0, 150.0)
    velocity_integral_limit_n: tuple[float, float, float] = (100.0, 100.0, 60.0)  # per axis, as force_limit_n
    # Quadratic drag feed-forward F = c |v| v: the trunk's box (0.5 rho s_j s_k, the fluid model) plus legs.
    drag_n_s2_per_m2: tuple[float, float, float] = (35.0, 90.0, 130.0)
    disturbance_feedforward: float = 1.0  # fraction of the estimated disturbance force cancelled
    yaw_rate_gain_nm_s: float = 80.0
    yaw_rate_integral_nm: float = 80.0
    yaw_integral_limit_nm: float = 30.0
    yaw_drag_nm_s2: float = 5.0  # feed-forward c |r| r of the rotational drag at the commanded yaw rate
    level_gain_nm_per_rad: float = 200.0
    level_rate_gain_nm_s: float = 30.0
    level_integral_nm_per_rad_s: float = 300.0
    level_integral_limit_nm: float = 40.0
    # The demand is clipped to what the robot can hold (scripts/force_envelope.py: more than 100 N in
    # every direction), so that a command step far beyond it does not drive the allocation to the joint
    # limits. Sideways 100 N: the legs' servos deflect under load and the allocated force falls short of
    # the model's, so a held 50 N push needs a demand above 60 N (a 60 N cap left 0.13-0.17 m/s of
    # drift). Vertical 60 N: 100 N tipped the robot under upward pushes (docs/findings.md).
    force_limit_n: tuple[float, float, float] = (100.0, 100.0, 60.0)
    moment_limit_nm: tuple[float, float, float] = (60.0, 60.0, 60.0)


class BodyVelocityLoop:
    """Holds the integrators of ``num_envs`` robots."""

    def __init__(self, num_envs: int, cfg: VelocityLoopConfig | None = None, dt_s: float = spec.POLICY_DT_S) -> None:
        self.cfg = cfg if cfg is not None else VelocityLoopConfig()
        self.num_envs, self.dt_s = int(num_envs), float(dt_s)
        self.velocity_integral_n = np.zeros((self.num_envs, 3))
        self.moment_integral_nm = np.zeros((self.num_envs, 3))

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Zero the integrators (all robots, or those in ``env_mask``)."""
        mask = slice(None) if env_mask is None else np.asarray(env_mask, bool)
        self.velocity_integral_n[mask] = 0.0
        self.moment_integral_nm[mask] = 0.0

    def wrench(
        self,
        command: np.ndarray,
        lin_vel_mps: np.ndarray,
        ang_vel_radps: np.ndarray,
        up_body: np.ndarray,
        disturbance_force_body_n: np.ndarray | None,
    ) -> np.ndarray:
        """The body wrench (N, 6) for commands (N, 4: vx, vy, vz [m/s], yaw rate [rad/s]), the measured body
        velocities (N, 3), (N, 3), the world's up direction in the body frame (N, 3) and the estimated
        disturbance force in the body frame (N, 3) or None."""
        cfg, dt = self.cfg, self.dt_s
        command = np.asarray(command, float)
        velocity_error = command[:, :3] - lin_vel_mps
        self.velocity_integral_n = np.clip(
            self.velocity_integral_n + np.asarray(cfg.velocity_integral_n_per_m) * velocity_error * dt,
            -np.asarray(cfg.velocity_integral_limit_n),
            np.asarray(cfg.velocity_integral_limit_n),
        )
        force = (
            np.asarray(cfg.velocity_gain_n_per_mps) * velocity_error
            + self.velocity_integral_n
            + np.asarray(cfg.drag_n_s2_per_m2) * np.abs(command[:, :3]) * command[:, :3]
        )
        if disturbance_force_body_n is not None:
            force -= cfg.disturbance_feedforward * np.asarray(disturbance_force_body_n, float)
        # Level: the rotation that takes the body's z to the world's up, as a small-angle vector (x, y).
        tilt = np.stack([-up_body[:, 1], up_body[:, 0]], -1)  # z x up
        yaw_error = command[:, 3] - ang_vel_radps[:, 2]
        integral = self.moment_integral_nm
        integral[:, :2] = np.clip(
            integral[:, :2] + cfg.level_integral_nm_per_rad_s * tilt * dt,
            -cfg.level_integral_limit_nm,
            cfg.level_integral_limit_nm,
        )
        integral[:, 2] = np.clip(
            integral[:, 2] + cfg.yaw_rate_integral_nm * yaw_error * dt,
            -cfg.yaw_integral_limit_nm,
            cfg.yaw_integral_limit_nm,
        )
        moment = np.zeros((self.num_envs, 3))
        moment[:, :2] = cfg.level_gain_nm_per_rad * tilt - cfg.level_rate_gain_nm_s * ang_vel_radps[:, :2]
        moment[:, 2] = cfg.yaw_rate_gain_nm_s * yaw_error + cfg.yaw_drag_nm_s2 * np.abs(command[:, 3]) * command[:, 3]
        moment += integral
        force = np.clip(force, -np.asarray(cfg.force_limit_n), cfg.force_limit_n)
        moment = np.clip(moment, -np.asarray(cfg.moment_limit_nm), cfg.moment_limit_nm)
        return np.concatenate([force, moment], -1)
