"""One 50 Hz controller step, ROS-free: sensors and a velocity command in, actuator commands out.

:class:`ControllerStep` owns what the deployed controller keeps between ticks (the 50-step history
inside the policy's controller, and the previous action), builds the observation with the one builder
training used (:func:`apc_common.observation.build_observation`), runs student encoder -> policy ->
predictor, and maps the action to physical commands with :func:`apc_common.robot_spec.action_to_commands`.
``apc_node``, the evaluation, the ROS benchmark and the tests all step through it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from apc_common import robot_spec as spec
from apc_common.observation import Proprioception, build_observation


@dataclass
class PolicyOutput:
    """One controller step's output: actions plus, when the bundle has them, latent and predictions."""

    actions: np.ndarray  # (N, 16) policy units (see robot_spec.action_to_commands)
    latent: np.ndarray | None  # (N, latent_dim) the student's z'
    disturbance_force_body_n: np.ndarray | None  # (N, 3) predicted, body frame
    thruster_health: np.ndarray | None  # (N, 4) predicted, clipped to [0, 1]


class PolicyStepper(Protocol):
    """What a loaded policy's controller provides (:class:`~apc_controller.learning.bundle.BundleController`,
    :class:`~apc_controller.deploy.onnx_policy.OnnxController`)."""

    def step(self, obs: np.ndarray, *privileged: np.ndarray) -> PolicyOutput:
        """Actions (N, 16) and estimates for observations (N, 57)."""

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Forget the history (all robots, or those in ``env_mask``)."""


@dataclass
class StepResult:
    """One step's output for N robots."""

    action: np.ndarray  # (N, 16) policy units, clipped to [ACTION_LOW, ACTION_HIGH]
    joint_targets_rad: np.ndarray  # (N, 12) JOINT_NAMES order
    thrusts_n: np.ndarray  # (N, 4) THRUSTER_NAMES order
    finite: np.ndarray  # (N,) False where the policy gave a non-finite action: the safe output instead
    latent: np.ndarray | None  # (N, latent_dim) the student's latent
    disturbance_force_body_n: np.ndarray | None  # (N, 3) predicted force, body frame
    thruster_health: np.ndarray | None  # (N, 4) predicted health in [0, 1]


class ControllerStep:
    """The deployed control step for ``num_envs`` robots (1 on a robot, many in the evaluation).

    ``policy`` is a loaded :class:`~apc_controller.learning.bundle.PolicyBundle`, its ONNX export
    (:class:`~apc_controller.deploy.onnx_policy.OnnxPolicy`), or anything with a ``controller(num_envs)``
    method returning a :class:`PolicyStepper`.
    """

    def __init__(self, policy, num_envs: int = 1) -> None:
        self.policy = policy
        self.num_envs = int(num_envs)
        self.stepper: PolicyStepper = policy.controller(self.num_envs)
        self.prev_action = np.zeros((self.num_envs, spec.NUM_ACTIONS))

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Forget the history and the previous action (all robots, or those in ``env_mask``)."""
        self.stepper.reset(env_mask)
        if env_mask is None:
            self.prev_action[:] = 0.0
        else:
            self.prev_action[np.asarray(env_mask, bool)] = 0.0

    def observe(self, sensors: Proprioception, command: np.ndarray) -> np.ndarray:
        """The observation (N, 57) of these sensor readings and velocity commands (N, 4) or (4,)."""
        n = self.num_envs
        return build_observation(
            np.reshape(sensors.base_lin_vel_mps, (n, 3)),
            np.reshape(sensors.base_ang_vel_radps, (n, 3)),
            np.reshape(sensors.quat_wxyz, (n, 4)),
            np.broadcast_to(command, (n, 4)),
            self.prev_action,
            np.reshape(sensors.joint_pos_rad, (n, spec.NUM_JOINTS)),
            np.reshape(sensors.joint_vel_radps, (n, spec.NUM_JOINTS)),
            np.reshape(sensors.thrust_feedback_n, (n, spec.NUM_THRUSTERS)),
        )

    def step(self, sensors: Proprioception, command: np.ndarray) -> StepResult:
        """One step on sensor readings and velocity commands (vx, vy, vz [m/s], yaw rate [rad/s])."""
        return self.act(self.observe(sensors, command))

    def act(self, obs: np.ndarray, privileged: np.ndarray | None = None) -> StepResult:
        """One step on an observation built by :func:`~apc_common.observation.build_observation` with this
        step's previous action (the batched env builds exactly that one). ``privileged`` goes to a policy
        that reads the true privileged vector (an evaluation-only teacher)."""
        out = self.stepper.step(obs) if privileged is None else self.stepper.step(obs, privileged)
        action = spec.clip_action(out.actions)  # as the env clips it
        finite = np.all(np.isfinite(action), axis=1)
        action[~finite] = 0.0  # zero action = zero thrust at the nominal pose, as the env replaces it
        joint_targets_rad, thrusts_n = spec.action_to_commands(action)
        self.prev_action = action
        return StepResult(
            action, joint_targets_rad, thrusts_n, finite, out.latent, out.disturbance_force_body_n, out.thruster_health
        )

    def hold_safe(self) -> tuple[np.ndarray, np.ndarray]:
        """The safe output (nominal joints, zero thrust) as the next previous action; returns its commands."""
        self.prev_action[:] = 0.0
        return spec.NOMINAL_JOINT_POS_RAD.copy(), np.zeros(spec.NUM_THRUSTERS)
