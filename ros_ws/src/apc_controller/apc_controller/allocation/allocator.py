"""Thrust allocation: a requested body wrench -> 8 hip/thigh targets and 4 thrusts, for N robots at once.

The over-actuated-ROV formulation with the legs as thruster mounts: the wrench is nonlinear in the hip
and thigh angles (they turn the thrust axes) and linear in the thrusts. Each call takes a few
Gauss-Newton steps of the regularised least-squares problem

    min  |S (w(q, f) - w*)|^2 + thrust_weight |f|^2 + pose_weight |q - q_rest|^2
         + pose_rate_weight |q - q_prev|^2 + thrust_rate_weight |f - f_prev|^2
    s.t. joint range (with a margin), THRUST_MIN_N <= f <= THRUST_MAX_N, f = 0 for a failed thruster

from the previous solution (warm start), projecting each step onto the bounds. w(q, f) is
:mod:`apc_common.thrust_geometry`'s wrench about the centre of mass, buoyancy moment included. The calves
are held at their rest angle. A wrench outside the attainable set gives the least-squares compromise
(moments weighted above forces, so the robot stays level when a push is too strong).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from apc_common import robot_spec as spec
from apc_common import thrust_geometry as geometry

HIP, THIGH = geometry.HIP_INDEX, geometry.THIGH_INDEX


@dataclass
class AllocatorConfig:
    """Weights and limits of the allocation problem (units: N, N m, rad)."""

    # The pose the legs return to when no force needs them: thighs pitched +-THIGH_REST_OFFSET in a
    # diagonal pattern, so that a hip abduction alone turns thrust sideways (at the nominal pose all
    # axes are parallel and the lateral force has a saddle: no gradient to follow).
    rest_thigh_offset_rad: tuple[float, float, float, float] = (0.3, -0.3, -0.3, 0.3)
    moment_weight: float = 100.0  # weight of a 1 N m moment error against a 1 N force error (squared)
    thrust_weight: float = 1e-3  # per N^2
    pose_weight: float = 20.0  # per rad^2 from the rest pose
    pose_rate_weight: float = 300.0  # per rad^2 of change from the previous targets
    thrust_rate_weight: float = 1e-2  # per N^2 of change from the previous thrusts
    joint_margin_rad: float = 0.1  # kept inside the joint range
    max_joint_step_rad: float = 0.1  # per call (per 20 ms policy step)
    failed_health: float = 0.5  # an estimated health below this: the thruster gets zero
    # A requested force is scaled down to this norm (direction kept) before allocation: the healthy
    # envelope holds more than 110 N in every direction (scripts/force_envelope.py), so the request
    # stays attainable and the moments (the trunk's attitude) are not traded for an impossible force.
    max_force_n: float = 100.0
    iterations: int = 3
    # Command each joint its load torque / kp beyond the solved angle (thrust on the thigh, the legs'
    # weight in water), so that the position servo settles where the allocation assumed.
    joint_load_compensation: float = 1.0  # fraction of the load deflection added (0 = none)
    rest_calf_rad: tuple[float, ...] = field(default=tuple(spec.NOMINAL_JOINT_POS_RAD[geometry.CALF_INDEX]))

    def rest_pose_rad(self) -> np.ndarray:
        """The rest pose (12,) in JOINT_NAMES order."""
        pose = spec.NOMINAL_JOINT_POS_RAD.copy()
        pose[THIGH] += np.asarray(self.rest_thigh_offset_rad)
        pose[geometry.CALF_INDEX] = np.asarray(self.rest_calf_rad)
        return pose


@dataclass
class Allocation:
    """One solution for N robots."""

    joint_targets_rad: np.ndarray  # (N, 12) to command (the solved pose plus the load compensation)
    pose_rad: np.ndarray  # (N, 12) the solved pose (calves at rest)
    thrusts_n: np.ndarray  # (N, 4) commanded
    wrench: np.ndarray  # (N, 6) what the solved pose and thrusts produce (model), force [N], moment [N m]


class ThrustAllocator:
    """Warm-started wrench allocation for ``num_envs`` robots."""

    def __init__(self, num_envs: int, cfg: AllocatorConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else AllocatorConfig()
        self.num_envs = int(num_envs)
        rest = self.cfg.rest_pose_rad()
        self._rest = rest
        self._lower = np.concatenate(
            [spec.JOINT_LOWER_RAD[HIP], spec.JOINT_LOWER_RAD[THIGH], np.full(4, spec.THRUST_MIN_N)]
        )
        self._upper = np.concatenate(
            [spec.JOINT_UPPER_RAD[HIP], spec.JOINT_UPPER_RAD[THIGH], np.full(4, spec.THRUST_MAX_N)]
        )
        self._lower[:8] += self.cfg.joint_margin_rad
        self._upper[:8] -= self.cfg.joint_margin_rad
        self._rest_x = np.concatenate([rest[HIP], rest[THIGH], np.zeros(4)])
        self._weights = np.array([1.0, 1.0, 1.0] + [self.cfg.moment_weight] * 3)
        self._reg_rest = np.array([self.cfg.pose_weight] * 8 + [self.cfg.thrust_weight] * 4)
        self._reg_prev = np.array([self.cfg.pose_rate_weight] * 8 + [self.cfg.thrust_rate_weight] * 4)
        self.x = np.tile(self._rest_x, (self.num_envs, 1))
        self._commanded = np.concatenate([np.tile(rest, (self.num_envs, 1)), np.zeros((self.num_envs, 4))], -1)

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Back to the rest pose and zero thrust (all robots, or those in ``env_mask``)."""
        mask = slice(None) if env_mask is None else np.asarray(env_mask, bool)
        self.x[mask] = self._rest_x
        self._commanded[mask] = np.concatenate([self._rest, np.zeros(4)])

    def warm_start_from(self, joint_targets_rad: np.ndarray, thrusts_n: np.ndarray) -> None:
        """Linearise the next solve about the commands actually applied last (they may come from another
        controller, or be clamped); the previous solution otherwise."""
        joints = np.asarray(joint_targets_rad, float).reshape(self.num_envs, spec.NUM_JOINTS)
        thrusts = np.reshape(thrusts_n, (self.num_envs, 4))
        # Where the applied command is this allocator's own (load compensation included), go on from its
        # solution; elsewhere from what was applied.
        own = np.all(np.abs(np.concatenate([joints, thrusts], -1) - self._commanded) < 1e-6, axis=1)
        applied = np.concatenate([joints[:, HIP], joints[:, THIGH], thrusts], -1)
        self.x = np.where(own[:, None], self.x, applied)

    def _pose(self, x: np.ndarray) -> np.ndarray:
        pose = np.tile(self._rest, (len(x), 1))
        pose[:, HIP], pose[:, THIGH] = x[:, :4], x[:, 4:8]
        return pose

    @staticmethod
    def model_wrench(frames: geometry.LegFrames, thrusts_n: np.ndarray, health: np.ndarray, up_body: np.ndarray):
        """(N, 6) the wrench the model predicts for a pose's frames, commanded thrusts and thruster health."""
        produced = np.asarray(thrusts_n) * np.asarray(health)
        return np.einsum("nij,nj->ni", geometry.thrust_wrench_matrix(frames), produced) + geometry.hydrostatic_wrench(
            frames, up_body
        )

    def solve(self, wrench: np.ndarray, up_body: np.ndarray, health: np.ndarray) -> Allocation:
        """Allocate body wrenches (N, 6) with the world's up direction in the body frame (N, 3) and the
        thrusters' health (N, 4, in [0, 1]); updates the warm start."""
        cfg, n = self.cfg, self.num_envs
        wrench = np.array(wrench, float).reshape(n, 6)
        norm = np.linalg.norm(wrench[:, :3], axis=1, keepdims=True)
        wrench[:, :3] *= np.minimum(1.0, cfg.max_force_n / np.maximum(norm, 1e-9))
        up_body = np.asarray(up_body, float).reshape(n, 3)
        health = np.clip(np.asarray(health, float).reshape(n, 4), 0.0, 1.0)
        failed = health < cfg.failed_health
        lower, upper = np.tile(self._lower, (n, 1)), np.tile(self._upper, (n, 1))
        lower[:, 8:][failed], upper[:, 8:][failed] = 0.0, 0.0
        previous = self.x
        step_limit = np.array([cfg.max_joint_step_rad] * 8 + [np.inf] * 4)
        lower = np.maximum(lower, previous - step_limit)
        upper = np.minimum(upper, previous + step_limit)
        x = np.clip(previous, lower, upper)
        regularisation = self._reg_rest + self._reg_prev
        for _ in range(cfg.iterations):
            pose = self._pose(x)
            frames = geometry.leg_frames(pose)
            thrust_matrix = geometry.thrust_wrench_matrix(frames) * health[:, None, :]  # per commanded N
            produced = x[:, 8:] * health
            residual = (
                np.einsum("nij,nj->ni", thrust_matrix, x[:, 8:]) + geometry.hydrostatic_wrench(frames, up_body) - wrench
            )
            jacobian = np.concatenate([geometry.wrench_jacobian(frames, produced, up_body), thrust_matrix], -1)
            weighted = jacobian * self._weights[None, :, None]
            hessian = np.einsum("nki,nkj->nij", weighted, jacobian)
            hessian[:, np.arange(12), np.arange(12)] += regularisation
            gradient = np.einsum("nki,nk->ni", weighted, residual)
            gradient += self._reg_rest * (x - self._rest_x) + self._reg_prev * (x - previous)
            x = np.clip(x - np.linalg.solve(hessian, gradient[..., None])[..., 0], lower, upper)
        self.x = x
        pose = self._pose(x)
        frames = geometry.leg_frames(pose)  # once per call, for the load compensation and the reported wrench
        targets = pose
        if cfg.joint_load_compensation:
            loads = geometry.joint_load_torques(frames, x[:, 8:] * health, up_body)
            deflection = cfg.joint_load_compensation * loads / spec.JOINT_KP_NM_PER_RAD
            targets = np.clip(pose - deflection, spec.JOINT_LOWER_RAD, spec.JOINT_UPPER_RAD)
        self._commanded = np.concatenate([targets, x[:, 8:]], -1)
        return Allocation(targets, pose, x[:, 8:].copy(), self.model_wrench(frames, x[:, 8:], health, up_body))
