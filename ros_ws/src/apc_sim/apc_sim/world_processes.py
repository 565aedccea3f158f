"""World processes of Sec. IV-B: disturbances, thruster faults, commands, observation noise, scenarios.

Random processes run per environment on the policy-step clock of that environment's episode. A
:class:`Scenario` replaces them with scripted events (for evaluation, tests and the ROS simulator).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from apc_common import robot_spec as spec
from apc_sim.env_config import EnvConfig


@dataclass
class Scenario:
    """Scripted events at episode times [s]. Processes not scripted stay random unless disabled.

    disturbances: (time_s, (fx, fy, fz) world N) — the force holds until the next event.
    faults: (time_s, thruster_index, health).
    commands: (time_s, (vx, vy, vz, yaw_rate)).
    """

    disturbances: list[tuple[float, tuple[float, float, float]]] = field(default_factory=list)
    faults: list[tuple[float, int, float]] = field(default_factory=list)
    commands: list[tuple[float, tuple[float, float, float, float]]] = field(default_factory=list)
    random_disturbances: bool = False
    random_faults: bool = False
    random_commands: bool = False

    def validate(self) -> None:
        """Raise ValueError naming the first malformed disturbance, fault or command event."""
        for time_s, force in self.disturbances:
            if len(force) != 3 or not np.all(np.isfinite(force)) or not np.isfinite(time_s):
                raise ValueError(f"scenario disturbance must be (time_s, (fx, fy, fz)), got {(time_s, force)}")
        for time_s, index, health in self.faults:
            if (
                not np.isfinite(time_s)
                or not (0 <= index < spec.NUM_THRUSTERS)
                or int(index) != index
                or not (0.0 <= health <= 1.0)
            ):
                raise ValueError(
                    f"scenario fault needs a finite time, an integer thruster index 0..3 and "
                    f"health in [0, 1], got {(time_s, index, health)}"
                )
        for time_s, command in self.commands:
            if len(command) != 4 or not np.all(np.isfinite(command)) or not np.isfinite(time_s):
                raise ValueError(f"scenario command must be (time_s, (vx, vy, vz, yaw_rate)), got {(time_s, command)}")

    @classmethod
    def from_dict(cls, data: dict) -> "Scenario":
        """Build from plain data (e.g. a YAML/JSON scenario file)."""
        scenario = cls(
            disturbances=[(float(t), tuple(map(float, f))) for t, f in data.get("disturbances", [])],
            faults=[(float(t), int(i), float(h)) for t, i, h in data.get("faults", [])],
            commands=[(float(t), tuple(map(float, c))) for t, c in data.get("commands", [])],
            random_disturbances=bool(data.get("random_disturbances", False)),
            random_faults=bool(data.get("random_faults", False)),
            random_commands=bool(data.get("random_commands", False)),
        )
        scenario.validate()
        return scenario


def sample_commands(rng: np.random.Generator, cfg: EnvConfig, count: int) -> np.ndarray:
    """Uniform commands (count, 4) over Table I's ranges; with ``cfg.lateral_command_probability`` > 0,
    that fraction (drawn per command) is replaced by pure sideways commands (0, vy, 0, 0) with |vy| in
    the upper half of the vy range; with ``cfg.zero_command_probability`` > 0, that fraction (drawn
    after) becomes all zero (hold station). At 0 the random stream is exactly that of the uniform draw."""
    low, high = cfg.commands.as_bounds()
    commands = rng.uniform(low, high, size=(count, 4))
    if cfg.lateral_command_probability > 0:
        lateral = rng.random(count) < cfg.lateral_command_probability
        sign = rng.choice((-1.0, 1.0), size=count)
        bound = np.where(sign > 0, high[1], -low[1])  # the range's end on that side
        magnitude = rng.uniform(0.5, 1.0, size=count) * bound
        commands[lateral] = 0.0
        commands[lateral, 1] = (sign * magnitude)[lateral]
    if cfg.zero_command_probability > 0:
        commands[rng.random(count) < cfg.zero_command_probability] = 0.0
    return commands


def sample_disturbances(rng: np.random.Generator, cfg: EnvConfig, count: int) -> tuple[np.ndarray, np.ndarray]:
    """New world-frame forces (count, 3) uniform in [-F, F] per axis and trunk-frame application points."""
    force = rng.uniform(-cfg.disturbance_max_n, cfg.disturbance_max_n, size=(count, 3))
    if cfg.disturbance_application == "random_point":
        half = np.asarray(spec.TRUNK_SIZE_M) / 2
        point = rng.uniform(-half, half, size=(count, 3))
    else:
        point = np.zeros((count, 3))
    return force, point


def disturbances_due(rng: np.random.Generator, cfg: EnvConfig, step: np.ndarray) -> np.ndarray:
    """Boolean per env at episode steps ``step``: a new disturbance starts now. Every disturbance period
    ("period"), or with hazard 1 / period steps after the episode's first force ("any_step")."""
    if cfg.disturbance_onset == "any_step":
        return (step == 0) | (rng.random(step.shape) < 1.0 / cfg.disturbance_period_steps)
    return step % cfg.disturbance_period_steps == 0


def _per_draw(cfg: EnvConfig, probability_per_period: float) -> float:
    """A per-period probability as the probability of one draw: once per period with
    ``fault_onset="period"``, every policy step with "any_step" (hazard p / period steps, same mean rate)."""
    if cfg.fault_onset == "any_step":
        return probability_per_period / cfg.world_period_steps
    return probability_per_period


def sample_faults(rng: np.random.Generator, cfg: EnvConfig, count: int) -> np.ndarray:
    """Boolean (count, 4): which thrusters fail now (fault_probability per thruster per period)."""
    return rng.random((count, spec.NUM_THRUSTERS)) < _per_draw(cfg, cfg.fault_probability)


def sample_recoveries(rng: np.random.Generator, cfg: EnvConfig, count: int) -> np.ndarray:
    """Boolean (count, 4): which failed thrusters come back now (fault_recovery_probability per period).
    Draws nothing when recovery is off, so the random stream of the default configuration is unchanged."""
    if cfg.fault_recovery_probability == 0.0:
        return np.zeros((count, spec.NUM_THRUSTERS), dtype=bool)
    return rng.random((count, spec.NUM_THRUSTERS)) < _per_draw(cfg, cfg.fault_recovery_probability)


def uniform_noise(rng: np.random.Generator, half_width: float, shape: tuple[int, ...]) -> np.ndarray:
    """Uniform noise in [-half_width, half_width]."""
    if half_width == 0:
        return np.zeros(shape)
    return rng.uniform(-half_width, half_width, size=shape)


def events_due(events: list, step: int, dt_s: float) -> list:
    """The scenario events whose time falls in policy step ``step`` (time in [step dt, (step + 1) dt))."""
    return [event for event in events if step * dt_s - 1e-9 <= event[0] < (step + 1) * dt_s - 1e-9]
