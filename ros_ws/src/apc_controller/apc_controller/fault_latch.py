"""A confirmed thruster failure stays confirmed: the latch on the predictor's health estimates.

The student sees the last 50 steps (1 s). Long after a failure, with the controller compensating, that
window may no longer show it, and the estimate drifts back towards healthy although the thruster is
still dead (the ROS mission showed it). Fault detection on vehicles therefore confirms a fault by
persistence and then holds it until it is cleared: here a thruster whose estimate stays below
``threshold`` for ``confirm_steps`` consecutive steps (0.5 s by default: long enough that the brief
false alarms of a healthy thruster do not latch) is reported at the mean of those estimates (or lower,
if the estimate falls further) until :meth:`FaultLatch.reset` (apc_node's ``~/reset``, a new episode).
A thruster that really recovers is that explicit reset. The latch acts on the reported estimates (the
published health, the allocation controller's input); the policy's latent is the student's own.
"""

from __future__ import annotations

import numpy as np


class FaultLatch:
    """Latches confirmed failures of ``num_thrusters`` thrusters for ``num_envs`` robots."""

    def __init__(self, num_envs: int, num_thrusters: int = 4, threshold: float = 0.5, confirm_steps: int = 25) -> None:
        if not (0.0 < threshold <= 1.0) or int(confirm_steps) < 1:
            raise ValueError(
                f"fault latch needs 0 < threshold <= 1 and confirm_steps >= 1, got {threshold}, {confirm_steps}"
            )
        self.threshold, self.confirm_steps = float(threshold), int(confirm_steps)
        self.below_steps = np.zeros((num_envs, num_thrusters), dtype=np.int64)
        self.below_sum = np.zeros((num_envs, num_thrusters))
        self.latched = np.zeros((num_envs, num_thrusters), dtype=bool)
        self.latched_health = np.ones((num_envs, num_thrusters))

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Clear every latched failure (all robots, or those in ``env_mask``)."""
        mask = slice(None) if env_mask is None else np.asarray(env_mask, bool)
        self.below_steps[mask], self.below_sum[mask] = 0, 0.0
        self.latched[mask], self.latched_health[mask] = False, 1.0

    def __call__(self, health: np.ndarray) -> np.ndarray:
        """The reported health (N, 4) for this step's estimates (N, 4), updating the latch."""
        health = np.asarray(health, float)
        below = health < self.threshold
        self.below_steps = np.where(below, self.below_steps + 1, 0)
        self.below_sum = np.where(below, self.below_sum + health, 0.0)
        confirmed = ~self.latched & (self.below_steps >= self.confirm_steps)
        self.latched_health = np.where(confirmed, self.below_sum / np.maximum(self.below_steps, 1), self.latched_health)
        self.latched |= confirmed
        return np.where(self.latched, np.minimum(health, self.latched_health), health)
