"""The allocation controller as a policy: observation in, the same 16 actions out.

:class:`AllocationPolicy` has a policy bundle's interface (``controller(num_envs)`` giving a stepper
with ``step(obs)`` and ``reset``), so :class:`~apc_controller.controller_step.ControllerStep`, the
evaluation and ``apc_node`` run it unchanged. Its inputs come from the 57-value observation itself
(:func:`apc_common.observation.unscaled_blocks`). The disturbance and health estimates come from an APC
bundle's student and predictor (its actions are not used), or, in the evaluation only, from the true
privileged vector (the oracle: ``estimator=None``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from apc_common import robot_spec as spec
from apc_common.observation import split_privileged, unscaled_blocks
from apc_controller.allocation.allocator import AllocatorConfig, ThrustAllocator
from apc_controller.allocation.velocity_loop import BodyVelocityLoop, VelocityLoopConfig
from apc_controller.controller_step import PolicyOutput


@dataclass
class AllocationConfig:
    """The allocation controller's whole configuration (plain data)."""

    velocity_loop: VelocityLoopConfig = field(default_factory=VelocityLoopConfig)
    allocator: AllocatorConfig = field(default_factory=AllocatorConfig)

    def to_dict(self) -> dict:
        """Plain data for reports."""
        return asdict(self)


#: The shipped bundle whose student and predictor feed the allocation controller (trained under it).
ESTIMATOR_BUNDLE = "apc32_allocation"


class AllocationPolicy:
    """Velocity loop + thrust allocation, fed by ``estimator``'s student and predictor (a
    :class:`~apc_controller.learning.bundle.PolicyBundle` of kind "apc") or by the true privileged vector
    (``estimator=None``: the evaluation's oracle)."""

    kind = "allocation"

    def __init__(self, estimator=None, cfg: AllocationConfig | None = None) -> None:
        if estimator is not None and getattr(estimator, "predictor", None) is None:
            raise ValueError("the allocation controller's estimator must be an APC bundle with a predictor")
        self.estimator = estimator
        self.cfg = cfg if cfg is not None else AllocationConfig()
        self.predictor = None if estimator is None else estimator.predictor
        self.latent_dim = 0 if estimator is None else estimator.latent_dim

    def controller(self, num_envs: int = 1) -> "AllocationStepper":
        """A fresh stateful controller for ``num_envs`` robots."""
        return AllocationStepper(self, num_envs)


class AllocationStepper:
    """The step interface of :class:`~apc_controller.learning.bundle.BundleController`."""

    def __init__(self, policy: AllocationPolicy, num_envs: int) -> None:
        self.policy = policy
        self.needs_privileged = policy.estimator is None
        self.estimator = None if policy.estimator is None else policy.estimator.controller(num_envs)
        self.loop = BodyVelocityLoop(num_envs, policy.cfg.velocity_loop)
        self.allocator = ThrustAllocator(num_envs, policy.cfg.allocator)

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Zero the integrators, return to the rest pose, forget the estimator's history."""
        self.loop.reset(env_mask)
        self.allocator.reset(env_mask)
        if self.estimator is not None:
            self.estimator.reset(env_mask)

    def step(self, obs: np.ndarray, privileged: np.ndarray | None = None) -> PolicyOutput:
        """Actions (N, 16) for observations (N, 57); ``privileged`` (N, 7) for the oracle only."""
        obs = np.asarray(obs, float).reshape(-1, obs.shape[-1])
        latent = None
        if self.estimator is not None:
            estimate = self.estimator.step(obs)
            force, health, latent = estimate.disturbance_force_body_n, estimate.thruster_health, estimate.latent
        elif privileged is not None:
            force, health = split_privileged(np.asarray(privileged, float))
        else:
            raise ValueError("the oracle allocation controller needs the true privileged vector")
        return PolicyOutput(self.act(obs, force, health), latent, force, health)

    def act(self, obs: np.ndarray, force_body_n: np.ndarray | None, health: np.ndarray) -> np.ndarray:
        """Actions (N, 16) for observations (N, 57), given disturbance-force (N, 3; None: no feed-forward)
        and thruster-health (N, 4) estimates."""
        blocks = unscaled_blocks(obs)
        # the previous action in the observation is what was applied: the allocation's warm start
        self.allocator.warm_start_from(*spec.action_to_commands(blocks["prev_actions"]))
        up_body = -blocks["projected_gravity"]
        wrench = self.loop.wrench(
            blocks["commands"], blocks["base_lin_vel"], blocks["base_ang_vel"], up_body, force_body_n
        )
        allocation = self.allocator.solve(wrench, up_body, health)
        return spec.commands_to_action(allocation.joint_targets_rad, allocation.thrusts_n)
