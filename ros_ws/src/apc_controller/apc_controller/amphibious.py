"""The amphibious controller, ROS-free: a land gait and a swimming policy, switched by the medium the
robot feels it is in.

:class:`MediumEstimator` estimates the submerged fraction (0 on dry land, 1 under water) from
proprioception alone, by the vertical balance of forces over a window of policy steps: buoyancy
carries what the legs' support (from the joint torques, :mod:`apc_common.leg_statics`) and the
thrusters' lift do not of the load the accelerometer reads. :class:`MediumSwitch` picks the mode from
it with hysteresis: swimming once the fraction has stayed at or above ``swim_above`` for ``hold_s``,
walking again once it has stayed at or below ``walk_below`` for ``hold_s``; at start it takes the
mode of its first window. :class:`AmphibiousStep` runs both policies every step on the same
observation (built with the action that was applied, so the idle policy's history stays current),
applies the acting one's action and reports the estimate and the mode. ``apc_node``
(``controller:=amphibious``) and the evaluation step through it.

A swimming robot and a robot standing fully submerged on the bottom both read 1 (the robot is
neutrally buoyant: its legs carry nothing either way), so the switch back to walking happens where
the water is shallow enough to put weight on the feet, not at the first touch of the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apc_common import leg_statics
from apc_common import robot_spec as spec
from apc_common.observation import Proprioception, projected_gravity
from apc_controller.controller_step import ControllerStep, StepResult

#: Mode codes, as published (apc_msgs/MediumEstimate).
MODE_WALK, MODE_SWIM = 0, 1
MODE_NAMES = {MODE_WALK: "walk", MODE_SWIM: "swim"}


@dataclass(frozen=True)
class MediumConfig:
    """The medium estimate's window and the switch's thresholds (submerged fraction, 0..1)."""

    window_s: float = 0.5  # the support is averaged over this long [s]
    swim_above: float = 0.85  # walk -> swim once the fraction stays at or above this for hold_s
    walk_below: float = 0.5  # swim -> walk once it stays at or below this for hold_s
    hold_s: float = 0.5  # [s]

    def __post_init__(self) -> None:
        if not 0.0 < self.window_s <= 10.0 or not 0.0 <= self.hold_s <= 10.0:
            raise ValueError(
                f"window_s must be in (0, 10] s and hold_s in [0, 10] s, got {self.window_s}, {self.hold_s}"
            )
        if not 0.0 <= self.walk_below < self.swim_above <= 1.0:
            raise ValueError(
                "need 0 <= walk_below < swim_above <= 1 (the hysteresis band), "
                f"got {self.walk_below}, {self.swim_above}"
            )

    @property
    def window_steps(self) -> int:
        """The window in policy steps (at least 1)."""
        return max(1, round(self.window_s / spec.POLICY_DT_S))

    @property
    def hold_steps(self) -> int:
        """The hold time in policy steps."""
        return round(self.hold_s / spec.POLICY_DT_S)


class MediumEstimator:
    """The submerged fraction of ``num_envs`` robots from their joint torques, over a sliding window.

    The window's median support, not its mean: a leg that strikes the ground, or a swimming leg held
    almost straight (its Jacobian near singular), gives single-step support readings of several
    times the weight, which a mean would carry for the whole window."""

    def __init__(self, num_envs: int = 1, config: MediumConfig = MediumConfig()) -> None:
        self.num_envs, self.config = int(num_envs), config
        self._terms = np.full((config.window_steps, self.num_envs, 2), np.nan)  # NaN: no sample yet
        self._next = 0
        self.fraction = np.zeros(self.num_envs)

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Forget the window (all robots, or those in ``env_mask``)."""
        mask = slice(None) if env_mask is None else np.asarray(env_mask, bool)
        self._terms[:, mask] = np.nan

    def update(
        self,
        joint_pos_rad: np.ndarray,
        joint_torque_nm: np.ndarray,
        quat_wxyz: np.ndarray,
        thrusts_n: np.ndarray,
        specific_force_body_mps2: np.ndarray,
    ) -> np.ndarray:
        """Add one step's readings (joint positions and torques (N, 12), orientations (N, 4), thrusts
        (N, 4), the accelerometer's specific force (N, 3), body frame); returns the fraction (N,) from
        the window's medians (over the samples so far while it fills)."""
        n = self.num_envs
        quat = np.reshape(quat_wxyz, (n, 4))
        up = -projected_gravity(quat)
        q = np.reshape(joint_pos_rad, (n, spec.NUM_JOINTS))
        thrusts = np.reshape(thrusts_n, (n, spec.NUM_THRUSTERS))
        terms = leg_statics.support_terms_n(q, np.reshape(joint_torque_nm, (n, spec.NUM_JOINTS)), up, thrusts)
        carried = leg_statics.apparent_weight_n(quat, np.reshape(specific_force_body_mps2, (n, 3)))
        # what buoyancy carries: the whole load less the legs' support and the thrusters' lift
        terms[:, 0] = carried - terms[:, 0] - leg_statics.thrust_lift_n(q, thrusts, up)
        if not np.all(np.isfinite(terms)):
            raise ValueError("non-finite readings (joint torques, positions, accelerometer): no medium estimate")
        self._terms[self._next] = terms
        self._next = (self._next + 1) % len(self._terms)
        filling = np.isnan(self._terms).any()  # nanmedian over the samples so far; it is slower
        median = np.nanmedian(self._terms, axis=0) if filling else np.median(self._terms, axis=0)
        self.fraction = leg_statics.submerged_fraction_from_support(0.0, median[:, 1], median[:, 0])
        return self.fraction


class MediumSwitch:
    """Walk or swim per robot from the submerged fraction, with the hysteresis of :class:`MediumConfig`.

    ``swimming`` is the mode at start and after a reset; None ("auto") finds it: until the estimate's
    first window is full, the mode follows the estimate so far against the band's middle, without
    hysteresis (a robot switched on afloat swims from its first step, one standing on land walks)."""

    def __init__(self, num_envs: int = 1, config: MediumConfig = MediumConfig(), swimming: bool | None = None) -> None:
        self.config = config
        self.initial = None if swimming is None else bool(swimming)
        self.swimming = np.full(int(num_envs), bool(self.initial))
        self._beyond = np.zeros(int(num_envs), dtype=int)  # steps the fraction has been past the threshold
        self._samples = np.zeros(int(num_envs), dtype=int)  # updates since the reset

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Back to the initial mode (all robots, or those in ``env_mask``)."""
        mask = slice(None) if env_mask is None else np.asarray(env_mask, bool)
        self.swimming[mask] = bool(self.initial)
        self._beyond[mask] = 0
        self._samples[mask] = 0

    def update(self, fraction: np.ndarray) -> np.ndarray:
        """One step's fraction (N,); returns the swimming mask (N,) after it."""
        config = self.config
        fraction = np.asarray(fraction, float)
        beyond = np.where(self.swimming, fraction <= config.walk_below, fraction >= config.swim_above)
        self._beyond = np.where(beyond, self._beyond + 1, 0)
        flip = self._beyond >= max(1, config.hold_steps)
        self.swimming = np.where(flip, ~self.swimming, self.swimming)
        self._beyond[flip] = 0
        self._samples += 1
        if self.initial is None:
            finding = self._samples <= config.window_steps
            middle = 0.5 * (config.swim_above + config.walk_below)
            self.swimming = np.where(finding, fraction >= middle, self.swimming)
            self._beyond[finding] = 0
        return self.swimming.copy()


@dataclass
class AmphibiousPolicy:
    """The two policies and the switch's settings: what :class:`AmphibiousStep` runs. ``walk`` and
    ``swim`` are what :class:`~apc_controller.controller_step.ControllerStep` takes (a loaded bundle,
    its ONNX export, or the allocation controller)."""

    walk: object
    swim: object
    medium: MediumConfig = MediumConfig()
    start_swimming: bool | None = None  # None: found from the first window (MediumSwitch)

    @property
    def predictor(self):
        """The swimming policy's predictor (its estimates are the ones published), or None."""
        return getattr(self.swim, "predictor", None)

    @property
    def has_predictor(self) -> bool:
        """Whether the swimming policy estimates disturbance and health."""
        return bool(getattr(self.swim, "has_predictor", False))


class AmphibiousStep:
    """The amphibious control step for ``num_envs`` robots: :class:`~apc_controller.controller_step.ControllerStep`'s
    interface, plus :meth:`update_medium` (the joint torques) before each :meth:`act`.
    After a step, :attr:`submerged_fraction` and :attr:`swimming` hold the estimate and the mode."""

    def __init__(self, policy: AmphibiousPolicy, num_envs: int = 1) -> None:
        self.policy = policy
        self.num_envs = int(num_envs)
        self.walk = ControllerStep(policy.walk, self.num_envs)
        self.swim = ControllerStep(policy.swim, self.num_envs)
        self.estimator = MediumEstimator(self.num_envs, policy.medium)
        self.switch = MediumSwitch(self.num_envs, policy.medium, policy.start_swimming)

    @property
    def prev_action(self) -> np.ndarray:
        """(N, 16) the last applied action."""
        return self.walk.prev_action

    @property
    def submerged_fraction(self) -> np.ndarray:
        """(N,) the medium estimate after the last :meth:`update_medium`."""
        return self.estimator.fraction.copy()

    @property
    def swimming(self) -> np.ndarray:
        """(N,) bool: the swimming policy acts (the last :meth:`act` used this mode)."""
        return self.switch.swimming.copy()

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Forget histories, previous actions and the estimate; back to the initial mode."""
        self.walk.reset(env_mask)
        self.swim.reset(env_mask)
        self.estimator.reset(env_mask)
        self.switch.reset(env_mask)

    def update_medium(self, *readings: np.ndarray) -> np.ndarray:
        """Feed one step's readings (:meth:`MediumEstimator.update`'s arguments) to the estimate and the
        switch; returns the fraction (N,)."""
        fraction = self.estimator.update(*readings)
        self.switch.update(fraction)
        return fraction

    def observe(self, sensors: Proprioception, command: np.ndarray) -> np.ndarray:
        """The observation (N, 57), as :meth:`ControllerStep.observe` builds it."""
        return self.walk.observe(sensors, command)

    def act(self, obs: np.ndarray) -> StepResult:
        """Both policies on one observation (N, 57) built with :attr:`prev_action`; the mode's action acts.
        The estimates are the swimming policy's."""
        walk, swim = self.walk.act(obs), self.swim.act(obs)
        swimming = self.switch.swimming
        pick = swimming[:, None]
        step = StepResult(
            action=np.where(pick, swim.action, walk.action),
            joint_targets_rad=np.where(pick, swim.joint_targets_rad, walk.joint_targets_rad),
            thrusts_n=np.where(pick, swim.thrusts_n, walk.thrusts_n),
            finite=np.where(swimming, swim.finite, walk.finite),
            latent=swim.latent,
            disturbance_force_body_n=swim.disturbance_force_body_n,
            thruster_health=swim.thruster_health,
        )
        # Both see the applied action as their previous one next step (as the env's observation does).
        self.walk.prev_action = step.action.copy()
        self.swim.prev_action = step.action.copy()
        return step

    def step(
        self,
        sensors: Proprioception,
        command: np.ndarray,
        joint_torque_nm: np.ndarray,
        specific_force_body_mps2: np.ndarray,
    ) -> StepResult:
        """One step on sensor readings, the measured joint torques (N, 12), the accelerometer (N, 3) and
        velocity commands (N, 4) or (4,)."""
        self.update_medium(
            sensors.joint_pos_rad,
            joint_torque_nm,
            sensors.quat_wxyz,
            sensors.thrust_feedback_n,
            specific_force_body_mps2,
        )
        return self.act(self.observe(sensors, command))

    def hold_safe(self) -> tuple[np.ndarray, np.ndarray]:
        """The safe output (nominal joints, zero thrust) as both policies' previous action."""
        self.swim.hold_safe()
        return self.walk.hold_safe()
