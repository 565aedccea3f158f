"""T200-class thrusters: first-order rotor lag, a health factor, and ESC-side feedback.

Health scales the force a rotor produces (a damaged propeller spins as commanded but pushes less);
the feedback reports what a healthy rotor at that speed would give, which is all an ESC can see.
A fault therefore has to be inferred from the robot's motion, as in the paper. A gain per thruster
(a plant variation: a propeller that pushes more or less than the nominal one) scales the produced
force the same way, and is just as invisible to the ESC.
"""

from __future__ import annotations

import math

import numpy as np

from apc_common import robot_spec as spec


class ThrusterBank:
    """The 4 thrusters of ``num_envs`` robots, stepped together at the physics rate."""

    def __init__(
        self,
        num_envs: int,
        time_constant_s: float = spec.THRUSTER_TIME_CONSTANT_S,
        physics_dt_s: float = spec.PHYSICS_DT_S,
    ) -> None:
        if not time_constant_s >= 0:
            raise ValueError(f"thruster time constant must be >= 0 s, got {time_constant_s}")
        self.num_envs = num_envs
        self.time_constant_s = time_constant_s
        # Exact discretisation of d(thrust)/dt = (cmd - thrust) / tau for a command held over dt.
        self.blend = 1.0 if time_constant_s == 0 else 1.0 - math.exp(-physics_dt_s / time_constant_s)
        self.rotor_thrust_n = np.zeros((num_envs, spec.NUM_THRUSTERS))
        self.health = np.ones((num_envs, spec.NUM_THRUSTERS))
        # Produced force / nominal force per thruster: a property of the plant, kept over resets.
        self.gain = np.ones((num_envs, spec.NUM_THRUSTERS))
        self._gain_applied = False  # any gain != 1 (else the nominal path, without the product)

    def reset(self, env_ids: np.ndarray) -> None:
        """Stop the rotors and restore full health for the given envs."""
        self.rotor_thrust_n[env_ids] = 0.0
        self.health[env_ids] = 1.0

    def set_health(self, env_ids: np.ndarray | slice, thruster_index: int, health: float) -> None:
        """Set one thruster's health in [0, 1] (1 healthy, 0 failed)."""
        if not (0 <= int(thruster_index) < spec.NUM_THRUSTERS) or int(thruster_index) != thruster_index:
            raise ValueError(f"thruster index must be an integer in 0..{spec.NUM_THRUSTERS - 1}, got {thruster_index}")
        if not (0.0 <= health <= 1.0):
            raise ValueError(f"thruster health must be in [0, 1], got {health}")
        self.health[env_ids, int(thruster_index)] = health

    def set_gain(self, env_ids: np.ndarray | slice, gain: np.ndarray) -> None:
        """Set the thrust gains (produced / nominal force, >= 0) of the given envs, (4,) or (k, 4)."""
        gain = np.asarray(gain, dtype=float)
        if not (np.all(np.isfinite(gain)) and np.all(gain >= 0)):
            raise ValueError(f"thrust gains must be finite and >= 0, got {gain.tolist()}")
        self.gain[env_ids] = gain
        self._gain_applied = bool(np.any(self.gain != 1.0))

    def advance(self, thrust_cmd_n: np.ndarray, substeps: int, out: np.ndarray) -> None:
        """Advance the rotors ``substeps`` physics steps under a held command (num_envs, 4), or a command
        per substep (num_envs, substeps, 4).

        Writes the force actually produced (health and gain applied) per substep into ``out``
        (num_envs, substeps, 4).
        """
        per_substep = thrust_cmd_n.ndim == 3
        for step in range(substeps):
            cmd = thrust_cmd_n[:, step] if per_substep else thrust_cmd_n
            self.rotor_thrust_n += self.blend * (cmd - self.rotor_thrust_n)
            np.multiply(self.rotor_thrust_n, self.health, out=out[:, step])
            if self._gain_applied:
                out[:, step] *= self.gain

    @property
    def produced_n(self) -> np.ndarray:
        """The force each thruster produces now [N]: its rotor's thrust with health and gain applied."""
        return self.rotor_thrust_n * self.health * self.gain

    @property
    def feedback_n(self) -> np.ndarray:
        """What the ESCs report: the thrust a healthy, nominal-gain rotor at the current speed gives [N]."""
        return self.rotor_thrust_n
