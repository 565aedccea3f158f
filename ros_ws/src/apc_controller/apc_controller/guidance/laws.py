"""Guidance laws: a path or a pose in, a body-velocity command (vx, vy, vz [m/s], yaw rate [rad/s]) out.

Two laws, each a pure function of a plain-data configuration, the robot's pose and a small state that
the caller carries from one call to the next (MuJoCo Playground style: no hidden state):

- :func:`los_command`: path following by (integral) line-of-sight guidance, Fossen's lookahead-based
  LOS with the integral term of Borhaug, Pavlov and Pettersen (ILOS) for steady pushes and currents;
- :func:`station_keeping_command`: hold a pose (position and yaw) by a saturated PI law with
  anti-windup.

The robot's pose is its position in the world frame (``odom``, ENU, z up) [m] and its yaw (heading of
the body x axis from world +x, counter-clockwise) [rad]. A position of 2 values leaves depth alone
(vz = 0); 3 values hold the path's (or the target's) z. The trunk is taken as level (roll and pitch
small, as the policy keeps them), so a world-vertical velocity is commanded as body vz and a horizontal
world velocity is turned into body vx, vy by the yaw alone. Every command is clipped to the velocity
envelope the policy was trained on (:data:`apc_common.robot_spec.COMMAND_LOW` / ``COMMAND_HIGH``);
non-finite inputs raise ValueError.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from apc_common import robot_spec as spec
from apc_controller.guidance.paths import Path, PathPoint, wrap_angle

COMMAND_LOW = np.asarray(spec.COMMAND_LOW, dtype=float)
COMMAND_HIGH = np.asarray(spec.COMMAND_HIGH, dtype=float)


def clip_command(command: np.ndarray) -> np.ndarray:
    """(vx, vy, vz [m/s], yaw rate [rad/s]) clipped to the trained command envelope, per component."""
    return np.clip(np.asarray(command, dtype=float), COMMAND_LOW, COMMAND_HIGH)


def _check_pose(position_m, yaw_rad: float) -> np.ndarray:
    position = np.asarray(position_m, dtype=float).reshape(-1)
    if position.size not in (2, 3) or not np.all(np.isfinite(position)):
        raise ValueError(f"position must be 2 or 3 finite numbers [m], got {position_m!r}")
    if not math.isfinite(float(yaw_rad)):
        raise ValueError(f"yaw must be finite [rad], got {yaw_rad!r}")
    return position


def _check_positive(config, *names: str, allow_zero: tuple[str, ...] = ()) -> None:
    for name in names:
        value = getattr(config, name)
        low_ok = value >= 0.0 if name in allow_zero else value > 0.0
        if not (math.isfinite(value) and low_ok):
            bound = ">= 0" if name in allow_zero else "> 0"
            raise ValueError(f"{type(config).__name__}.{name} must be finite and {bound}, got {value}")


def heading_hold_yaw_rate(
    yaw_rad: np.ndarray | float, heading_rad: np.ndarray | float, gain_per_s: float = 1.0, limit_radps: float = 0.5
) -> np.ndarray:
    """The yaw rate [rad/s] that turns a robot at ``yaw_rad`` towards ``heading_rad`` (world, about z):
    proportional to the wrapped heading error, clipped to +-``limit_radps``; elementwise."""
    error = np.angle(np.exp(1j * (np.asarray(heading_rad, float) - np.asarray(yaw_rad, float))))
    return np.clip(gain_per_s * error, -limit_radps, limit_radps)


def world_to_body(velocity_world: np.ndarray, yaw_rad: float) -> np.ndarray:
    """A horizontal world velocity (vx, vy) [m/s] in the frame of a level body at ``yaw_rad``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([c * velocity_world[0] + s * velocity_world[1], -s * velocity_world[0] + c * velocity_world[1]])


# ----------------------------------------------------------------------------------------------
# Path following: (integral) line of sight


@dataclass(frozen=True)
class LosConfig:
    """Gains of :func:`los_command` (see docs/guidance.md for the equations).

    The defaults are tuned for the shipped policies, which follow surge and yaw rate but hardly sway
    (apc32's vy gain is 0.06): the heading turns onto the LOS course, so surge corrects the cross-track
    error; the LOS velocity's sideways part is sent as vy too, which a robot that sways uses directly.
    """

    lookahead_m: float = 0.7  # Delta: distance ahead on the path the LOS vector aims at [m]
    integral_gain: float = 0.1  # sigma: weight of the ILOS integral (0 = plain LOS) [-]
    integral_limit_m: float = 5.0  # |y_int| cap [m]: sigma x this is the largest offset the integral holds
    integral_band_m: float = 0.5  # y_int grows only while |e| is below this (or while it unwinds) [m]
    max_speed_mps: float = 0.6  # cap on the speed when away from the path (<= the desired speed: no boost)
    heading_gain_per_s: float = 1.5  # k_psi: yaw rate per rad of heading error [1/s]
    max_yaw_rate_radps: float = 1.0  # |yaw rate| cap of the heading loop (the envelope allows pi) [rad/s]
    heading_blend: float = 1.0  # heading target: 0 = path tangent, 1 = LOS course [-]
    sway_weight: float = 1.0  # fraction of the LOS velocity's body-y part commanded as vy [-]
    curvature_feedforward: float = 1.0  # fraction of speed x curvature added to the yaw rate [-]
    depth_gain_per_s: float = 0.5  # k_z: vz per m of height error [1/s]
    depth_integral_gain_per_s2: float = 0.1  # ki_z: vz per m s of integrated height error [1/s^2]
    max_vz_mps: float = 0.3  # |vz| cap of the depth loop (the integral's share is capped at it too) [m/s]
    dt_s: float = spec.POLICY_DT_S  # call period, for the integrals [s]

    def validate(self) -> None:
        """Raise ValueError for a gain out of its range."""
        _check_positive(
            self,
            "lookahead_m",
            "integral_gain",
            "integral_limit_m",
            "integral_band_m",
            "max_speed_mps",
            "heading_gain_per_s",
            "max_yaw_rate_radps",
            "curvature_feedforward",
            "depth_gain_per_s",
            "depth_integral_gain_per_s2",
            "max_vz_mps",
            "dt_s",
            allow_zero=(
                "integral_gain",
                "integral_limit_m",
                "max_speed_mps",
                "curvature_feedforward",
                "depth_gain_per_s",
                "depth_integral_gain_per_s2",
            ),
        )
        for name in ("heading_blend", "sway_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"LosConfig.{name} must be in [0, 1], got {value}")


@dataclass(frozen=True)
class LosState:
    """What :func:`los_command` carries between calls: the ILOS integral, the active path piece and the
    depth loop's integral."""

    integral_m: float = 0.0  # y_int [m]
    segment: int = 0  # the path's active piece (polyline segment, figure-eight lap), see paths.py
    depth_integral_m_s: float = 0.0  # integrated height error [m s]


@dataclass(frozen=True)
class LosOutput:
    """One call's result."""

    command: np.ndarray  # (4,) vx, vy, vz [m/s], yaw rate [rad/s], body frame, within the envelope
    state: LosState  # the state for the next call
    point: PathPoint  # where the robot stands against the path
    course_rad: float  # the LOS course chi_d [rad]


def los_command(
    path: Path,
    position_m,
    yaw_rad: float,
    speed_mps: float,
    config: LosConfig = LosConfig(),
    state: LosState = LosState(),
) -> LosOutput:
    """The body-velocity command that follows ``path`` at ``speed_mps`` [m/s] (ILOS).

    With e the cross-track error (+ = left), gamma the path tangent, kappa its curvature and psi the yaw:
    chi_d = gamma - atan((e + sigma y_int) / Delta), d(y_int)/dt = Delta e / ((e + sigma y_int)^2 + Delta^2);
    heading target psi_d = gamma + b wrap(chi_d - gamma); yaw rate = k_psi wrap(psi_d - psi) (capped)
    + f U kappa; speed U' = min(U sqrt(1 + ((e + sigma y_int) / Delta)^2), max(U, U_max)), so the
    along-track part of the LOS velocity stays U while the robot is away from the path;
    (vx, vy) = U' (cos(chi_d - psi), w sin(chi_d - psi)); vz = k_z (z_path - z) + sat(ki_z I_z), capped.
    """
    config.validate()
    position = _check_pose(position_m, yaw_rad)
    speed = float(speed_mps)
    if not (math.isfinite(speed) and 0.0 <= speed <= COMMAND_HIGH[0]):
        raise ValueError(f"speed must be finite and in [0, {COMMAND_HIGH[0]}] m/s, got {speed_mps!r}")
    if not (math.isfinite(state.integral_m) and math.isfinite(state.depth_integral_m_s)):
        raise ValueError(f"LOS state must be finite, got {state!r}")
    point = path.project(position, state.segment)
    e, delta, sigma = point.cross_track_m, config.lookahead_m, config.integral_gain
    effective = e + sigma * state.integral_m
    course = wrap_angle(point.tangent_rad - math.atan2(effective, delta))
    # Borhaug et al.'s integral: its rate falls off with the error, so a large transient (a start
    # far from the path) winds it up little; the cap bounds the crab angle it can hold.
    # A push that carries the robot far off winds it up no further (the band): it is for what stays,
    # a current or a bias, and what a 5 s push wound up would otherwise overshoot the path after it.
    integral = state.integral_m
    if sigma > 0.0 and (abs(e) < config.integral_band_m or e * integral < 0.0):
        integral += config.dt_s * delta * e / (effective**2 + delta**2)
        integral = min(max(integral, -config.integral_limit_m), config.integral_limit_m)

    heading_target = point.tangent_rad + config.heading_blend * wrap_angle(course - point.tangent_rad)
    yaw_rate = config.heading_gain_per_s * wrap_angle(heading_target - float(yaw_rad))
    yaw_rate = min(max(yaw_rate, -config.max_yaw_rate_radps), config.max_yaw_rate_radps)
    # The tangent turns at U kappa on a curved path: feeding it forward removes the lag a P law leaves.
    yaw_rate += config.curvature_feedforward * speed * point.curvature_1pm

    # Away from the path, speed up so that the LOS vector's along-track part stays U: the approach
    # is not bought with progress, and a pushed robot gets back sooner (capped at max_speed_mps).
    boost = math.hypot(1.0, effective / delta)
    speed_out = min(speed * boost, max(speed, config.max_speed_mps))
    # The LOS velocity vector U' (cos chi_d, sin chi_d) seen from the body: surge carries it along the
    # heading, sway (weighted) its sideways part, so a robot that sways corrects e without turning.
    relative = course - float(yaw_rad)
    vx = speed_out * math.cos(relative)
    vy = config.sway_weight * speed_out * math.sin(relative)
    vz, depth_integral = 0.0, state.depth_integral_m_s
    if position.size == 3:
        height_error = float(point.closest_m[2]) - float(position[2])
        vz, depth_integral = _depth_pi(
            height_error,
            depth_integral,
            config.depth_gain_per_s,
            config.depth_integral_gain_per_s2,
            config.max_vz_mps,
            config.dt_s,
        )
    command = clip_command(np.array([vx, vy, vz, yaw_rate]))
    return LosOutput(command, LosState(integral, point.segment, depth_integral), point, course)


def _depth_pi(error: float, integral: float, kp: float, ki: float, limit: float, dt: float) -> tuple[float, float]:
    """Saturated PI on the height error [m]: (vz [m/s], the new integral [m s]). The integral grows only
    while the output is not saturated or while the error unwinds it, and its share is capped at ``limit``."""
    unsaturated = abs(kp * error + ki * integral) < limit
    if ki > 0.0 and (unsaturated or np.sign(error) != np.sign(integral)):
        integral = min(max(integral + error * dt, -limit / ki), limit / ki)
    elif ki == 0.0:
        integral = 0.0
    vz = min(max(kp * error + ki * integral, -limit), limit)
    return vz, integral


# ----------------------------------------------------------------------------------------------
# Station keeping: PI on the pose


@dataclass(frozen=True)
class StationKeepingConfig:
    """Gains of :func:`station_keeping_command` (see docs/guidance.md)."""

    position_gain_per_s: float = 0.8  # kp: horizontal velocity per m of position error [1/s]
    integral_gain_per_s2: float = 0.15  # ki: horizontal velocity per m s of integrated error [1/s^2]
    integral_limit_mps: float = 0.3  # cap on the integral's share of the velocity (each axis) [m/s]
    max_speed_mps: float = 0.3  # cap on the commanded horizontal speed [m/s]
    depth_gain_per_s: float = 0.8  # kp_z [1/s]
    depth_integral_gain_per_s2: float = 0.15  # ki_z [1/s^2]
    max_vz_mps: float = 0.3  # cap on |vz| [m/s]
    yaw_gain_per_s: float = 1.0  # k_psi: yaw rate per rad of yaw error [1/s]
    yaw_integral_gain_per_s2: float = 0.1  # ki_psi [1/s^2]
    max_yaw_rate_radps: float = 1.0  # cap on |yaw rate| [rad/s]
    # A robot that hardly sways turns its surge axis (forward or backward) onto the commanded velocity,
    # by at most this much from the target yaw (0 = hold the yaw exactly, for a robot that sways) [rad]
    max_heading_offset_rad: float = math.pi / 2.0
    heading_offset_speed_mps: float = 0.05  # commanded speed from which the full offset applies [m/s]
    dt_s: float = spec.POLICY_DT_S  # call period [s]

    def validate(self) -> None:
        """Raise ValueError for a gain out of its range."""
        _check_positive(
            self,
            *(f.name for f in dataclasses.fields(self)),
            allow_zero=(
                "position_gain_per_s",
                "integral_gain_per_s2",
                "integral_limit_mps",
                "depth_gain_per_s",
                "depth_integral_gain_per_s2",
                "yaw_integral_gain_per_s2",
                "max_heading_offset_rad",
            ),
        )


@dataclass(frozen=True)
class StationKeepingState:
    """The PI integrals :func:`station_keeping_command` carries: the world-frame position error
    integrated over time (x, y, z) [m s] and the yaw error's [rad s]. World frame: a current or a
    push is fixed in the world, so what the integral learned stays valid while the robot turns."""

    integral_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_integral_rad_s: float = 0.0


@dataclass(frozen=True)
class StationKeepingOutput:
    """One call's result."""

    command: np.ndarray  # (4,) vx, vy, vz [m/s], yaw rate [rad/s], body frame, within the envelope
    state: StationKeepingState
    distance_m: float  # horizontal distance to the target [m]


def station_keeping_command(
    target_position_m,
    target_yaw_rad: float,
    position_m,
    yaw_rad: float,
    config: StationKeepingConfig = StationKeepingConfig(),
    state: StationKeepingState = StationKeepingState(),
) -> StationKeepingOutput:
    """The body-velocity command that holds the pose (``target_position_m`` [m], ``target_yaw_rad``).

    World-frame PI with e = p_d - p: v = kp e + sat(ki I), I = integral of e dt; the horizontal v is
    capped at ``max_speed_mps`` (direction kept) and turned into body vx, vy by the yaw; vz likewise
    with the depth gains (when both positions have z); yaw rate = k_psi wrap(psi_d - psi) + ki_psi I_psi,
    capped, where psi_d may leave the target yaw by up to ``max_heading_offset_rad`` to point the surge
    axis along v (for a robot that hardly sways). Anti-windup: an integral only grows while its output
    is not saturated or while the error unwinds it, and its share is capped.
    """
    config.validate()
    position = _check_pose(position_m, yaw_rad)
    target = _check_pose(target_position_m, target_yaw_rad)
    integral = np.asarray(state.integral_m_s, dtype=float)
    if integral.shape != (3,) or not np.all(np.isfinite(integral)) or not math.isfinite(state.yaw_integral_rad_s):
        raise ValueError(f"station-keeping state must be finite, got {state!r}")
    use_depth = position.size == 3 and target.size == 3
    error = np.zeros(3)
    error[:2] = target[:2] - position[:2]
    if use_depth:
        error[2] = target[2] - position[2]
    dt = config.dt_s

    def pi_velocity(integ: np.ndarray) -> np.ndarray:
        kp = np.array([config.position_gain_per_s] * 2 + [config.depth_gain_per_s])
        ki = np.array([config.integral_gain_per_s2] * 2 + [config.depth_integral_gain_per_s2])
        share = np.clip(ki * integ, -config.integral_limit_mps, config.integral_limit_mps)
        return kp * error + share

    def saturate(v: np.ndarray) -> np.ndarray:
        out = v.copy()
        speed = float(np.hypot(v[0], v[1]))
        if speed > config.max_speed_mps:
            out[:2] *= config.max_speed_mps / speed  # keep the direction: the robot heads for the target
        out[2] = min(max(v[2], -config.max_vz_mps), config.max_vz_mps)
        return out

    velocity = pi_velocity(integral)
    saturated = saturate(velocity)
    # Conditional integration (anti-windup): integrate an axis only while its output is not cut by the
    # cap, or while its error points back from the cap (the integral then unwinds).
    candidate = integral + error * dt
    horizontal_cut = float(np.hypot(velocity[0], velocity[1])) > config.max_speed_mps
    grow = np.ones(3, dtype=bool)
    if horizontal_cut:
        grow[:2] = np.sign(error[:2]) != np.sign(integral[:2])
    if saturated[2] != velocity[2]:
        grow[2] = np.sign(error[2]) != np.sign(integral[2])
    if not use_depth:
        grow[2] = False
    integral = np.where(grow, candidate, integral)
    # The integral's share is capped: keep the stored integral at that cap too, so it unwinds at once.
    ki = np.array([config.integral_gain_per_s2] * 2 + [config.depth_integral_gain_per_s2])
    bound = np.where(ki > 0, config.integral_limit_mps / np.where(ki > 0, ki, 1.0), 0.0)
    integral = np.clip(integral, -bound, bound)
    velocity = saturate(pi_velocity(integral))

    body = world_to_body(velocity[:2], float(yaw_rad))
    yaw_goal = float(target_yaw_rad)
    speed = float(np.hypot(body[0], body[1]))
    if config.max_heading_offset_rad > 0.0 and speed > 0.0:
        # The velocity's direction in the body, folded onto the surge axis (ahead or astern, whichever
        # is nearer); turning by it makes surge do what sway would. Weighted by the speed, so that the
        # heading settles on the target yaw as the robot settles on the target.
        beta = math.atan2(body[1], body[0])
        if beta > math.pi / 2.0:
            beta -= math.pi
        elif beta < -math.pi / 2.0:
            beta += math.pi
        weight = min(1.0, speed / config.heading_offset_speed_mps)
        offset = wrap_angle(float(yaw_rad) + beta - yaw_goal)
        yaw_goal += weight * min(max(offset, -config.max_heading_offset_rad), config.max_heading_offset_rad)
    yaw_error = wrap_angle(yaw_goal - float(yaw_rad))
    yaw_rate_p = config.yaw_gain_per_s * yaw_error
    yaw_integral = state.yaw_integral_rad_s
    unsaturated = abs(yaw_rate_p + config.yaw_integral_gain_per_s2 * yaw_integral) < config.max_yaw_rate_radps
    if unsaturated or np.sign(yaw_error) != np.sign(yaw_integral):
        yaw_integral += yaw_error * dt
    if config.yaw_integral_gain_per_s2 > 0.0:
        yaw_bound = config.max_yaw_rate_radps / config.yaw_integral_gain_per_s2
        yaw_integral = min(max(yaw_integral, -yaw_bound), yaw_bound)
    else:
        yaw_integral = 0.0
    yaw_rate = yaw_rate_p + config.yaw_integral_gain_per_s2 * yaw_integral
    yaw_rate = min(max(yaw_rate, -config.max_yaw_rate_radps), config.max_yaw_rate_radps)

    vz = float(velocity[2]) if use_depth else 0.0
    command = clip_command(np.array([body[0], body[1], vz, yaw_rate]))
    new_state = StationKeepingState(tuple(float(v) for v in integral), float(yaw_integral))
    return StationKeepingOutput(command, new_state, float(np.hypot(error[0], error[1])))
