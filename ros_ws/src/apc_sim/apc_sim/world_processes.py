"""World processes of Sec. IV-B: disturbances, thruster faults, commands, observation noise, scenarios.

Random processes run per environment on the policy-step clock of that environment's episode. A
:class:`Scenario` replaces them with scripted events (for evaluation, tests and the ROS simulator).
"""

from __future__ import annotations

import difflib
import json
import math
import numbers
import reprlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from apc_common import robot_spec as spec
from apc_sim.env_config import EnvConfig

#: The event lists of a scenario file, each with the shape of one entry (for the error messages).
SCENARIO_EVENT_KEYS = {
    "disturbances": "[time_s, [fx, fy, fz]]",
    "faults": "[time_s, thruster_index, health]",
    "commands": "[time_s, [vx, vy, vz, yaw_rate]]",
}
#: The boolean flags of a scenario file: which random processes still run.
SCENARIO_FLAG_KEYS = ("random_disturbances", "random_faults", "random_commands")
#: Keys a mission file of scripts/missions/ adds for scripts/run_mission.py. They are accepted (and checked)
#: so that one mission file also serves as sim_node's scenario_file; the Scenario does not use them.
MISSION_KEYS = ("description", "duration_s", "path")
#: A mission's path phase: from ``start_s`` [s] the mission hands the robot to path_follower with these
#: waypoints [m] (x forward, y left of the robot's pose at ``start_s``), followed at ``speed_mps``.
MISSION_PATH_KEYS = ("start_s", "waypoints_m", "speed_mps")
SCENARIO_KEYS = (*SCENARIO_EVENT_KEYS, *SCENARIO_FLAG_KEYS, *MISSION_KEYS)

# Values quoted in error messages stay short and on one line (repr escapes newlines).
_short = reprlib.Repr()
_short.maxstring, _short.maxother, _short.maxlist, _short.maxtuple, _short.maxdict = 40, 40, 6, 6, 6

#: The largest disturbance force per world axis [N] the simulator accepts, scripted, random or by
#: service: 20 times the paper's 50 N, about twice the robot's weight (~500 N) and eight times its
#: total thrust. MuJoCo integrates the robot stably up to it (tests/reliability/test_absurd_values.py
#: holds 1000 N on every axis); far beyond it (1e9 N) the integration diverges.
DISTURBANCE_LIMIT_N: float = 1000.0


def _show(value: object) -> str:
    """``value`` for an error message: a short one-line repr with its type."""
    return f"{' '.join(_short.repr(value).split())} ({type(value).__name__})"


def _number(value: object, where: str, what: str) -> float:
    """``value`` as a finite float; ValueError naming ``where`` and ``what`` otherwise (a bool is no number)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{where}: {what} must be a number, got {_show(value)}")
    try:
        number = float(value)
    except OverflowError:  # an int beyond float range
        number = math.inf
    if not math.isfinite(number):
        raise ValueError(f"{where}: {what} must be finite, got {_short.repr(value)}")
    return number


def _time(value: object, where: str) -> float:
    """An event time [s]: finite and >= 0, since events play on the episode clock, which starts at 0."""
    time_s = _number(value, where, "time")
    if time_s < 0:
        raise ValueError(f"{where}: time must be >= 0 s (the episode clock starts at 0), got {time_s}")
    return time_s


def _vector(value: object, names: tuple[str, ...], where: str, what: str) -> tuple[float, ...]:
    """One finite float per name of ``names`` (a list such as [fx, fy, fz])."""
    if not isinstance(value, (list, tuple, np.ndarray)) or np.ndim(value) != 1 or len(value) != len(names):
        raise ValueError(
            f"{where}: {what} must be a list of {len(names)} numbers [{', '.join(names)}], got {_show(value)}"
        )
    return tuple(_number(v, where, f"{what} {name}") for name, v in zip(names, value))


def _entry(value: object, size: int, where: str, key: str) -> tuple | list:
    """One event: a list of ``size`` items in the shape of ``SCENARIO_EVENT_KEYS[key]``."""
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise ValueError(f"{where}: an entry of {key} must be {SCENARIO_EVENT_KEYS[key]}, got {_show(value)}")
    return value


def _disturbance(value: object, where: str) -> tuple[float, tuple[float, float, float]]:
    time_s, force = _entry(value, 2, where, "disturbances")
    force = _vector(force, ("fx", "fy", "fz"), where, "force")
    if max(abs(f) for f in force) > DISTURBANCE_LIMIT_N:
        raise ValueError(f"{where}: force {list(force)} N exceeds the limit of {DISTURBANCE_LIMIT_N:g} N per axis")
    return _time(time_s, where), force


def _fault(value: object, where: str) -> tuple[float, int, float]:
    time_s, index, health = _entry(value, 3, where, "faults")
    time_s = _time(time_s, where)
    last = spec.NUM_THRUSTERS - 1
    bad_index = ValueError(f"{where}: thruster index must be an integer 0..{last}, got {_show(index)}")
    if isinstance(index, bool) or not isinstance(index, numbers.Real):
        raise bad_index
    try:
        integral = float(index).is_integer()
    except OverflowError:
        integral = False
    if not integral or not 0 <= index <= last:
        raise bad_index
    health = _number(health, where, "health")
    if not 0.0 <= health <= 1.0:
        raise ValueError(f"{where}: health must be in [0, 1] (0 failed, 1 healthy), got {health}")
    return time_s, int(index), health


def _command(value: object, where: str) -> tuple[float, tuple[float, float, float, float]]:
    time_s, command = _entry(value, 2, where, "commands")
    return _time(time_s, where), _vector(command, ("vx", "vy", "vz", "yaw_rate"), where, "command")


_EVENT_PARSERS: dict[str, Callable[[object, str], tuple]] = {
    "disturbances": _disturbance,
    "faults": _fault,
    "commands": _command,
}


def _events(value: object, key: str, source: str) -> list[tuple]:
    """The checked, normalised events of list ``key``; ValueError naming ``source``, key and entry."""
    if not isinstance(value, (list, tuple)):
        raise ValueError(
            f"{source}: {key} must be a list of {SCENARIO_EVENT_KEYS[key]} entries ([] for none), got {_show(value)}"
        )
    return [_EVENT_PARSERS[key](entry, f"{source}: {key}[{k}]") for k, entry in enumerate(value)]


def _check_keys(data: dict, source: str) -> None:
    """ValueError for the first key a scenario does not know, suggesting the closest known key."""
    for key in data:
        if key in SCENARIO_KEYS:
            continue
        close = difflib.get_close_matches(str(key), SCENARIO_KEYS, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ValueError(f"{source}: unknown key {_short.repr(key)} ({hint}known keys: {', '.join(SCENARIO_KEYS)})")


def _check_mission_keys(data: dict, source: str) -> None:
    """The mission-only keys, when present, have the types scripts/run_mission.py reads."""
    if "description" in data and not isinstance(data["description"], str):
        raise ValueError(f"{source}: description must be a string, got {_show(data['description'])}")
    if "duration_s" in data and _number(data["duration_s"], source, "duration_s") <= 0:
        raise ValueError(f"{source}: duration_s must be > 0, got {data['duration_s']}")
    if "path" in data:
        _check_mission_path(data["path"], f"{source}: path")


def _check_mission_path(path: object, where: str) -> None:
    """A mission's path phase: a mapping of MISSION_PATH_KEYS, start_s >= 0, at least two distinct
    waypoints of two numbers each, and 0 < speed_mps <= 1 (when given)."""
    if not isinstance(path, dict):
        raise ValueError(f"{where}: must be a mapping of {', '.join(MISSION_PATH_KEYS)}, got {_show(path)}")
    unknown = [k for k in path if k not in MISSION_PATH_KEYS]
    if unknown:
        raise ValueError(f"{where}: unknown key {_short.repr(unknown[0])} (known keys: {', '.join(MISSION_PATH_KEYS)})")
    if "start_s" not in path or "waypoints_m" not in path:
        raise ValueError(f"{where}: needs start_s and waypoints_m")
    if _number(path["start_s"], where, "start_s") < 0:
        raise ValueError(f"{where}: start_s must be >= 0, got {path['start_s']}")
    waypoints = path["waypoints_m"]
    if not isinstance(waypoints, list) or len(waypoints) < 2:
        raise ValueError(f"{where}: waypoints_m must be a list of at least two [x, y] points, got {_show(waypoints)}")
    points = []
    for i, point in enumerate(waypoints):
        if not isinstance(point, list) or len(point) != 2:
            raise ValueError(f"{where}: waypoints_m[{i}] must be [x, y] in metres, got {_show(point)}")
        points.append(tuple(_number(v, where, f"waypoints_m[{i}]") for v in point))
    if any(a == b for a, b in zip(points, points[1:])):
        raise ValueError(f"{where}: waypoints_m repeats a point (a segment needs a length)")
    if "speed_mps" in path and not 0.0 < _number(path["speed_mps"], where, "speed_mps") <= 1.0:
        raise ValueError(f"{where}: speed_mps must be in (0, 1] m/s, got {path['speed_mps']}")


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _parse_text(text: str, path: Path, source: str) -> object:
    """The data of a JSON (suffix .json) or YAML file; syntax errors as ValueError with line and column."""
    if path.suffix.lower() == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as error:
            raise ValueError(
                f"{source}: invalid JSON at line {error.lineno}, column {error.colno}: {error.msg}"
            ) from error
    import yaml  # only scenario files need it, not the training workers that import this module

    try:
        return yaml.safe_load(text)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = _one_line(error.problem or error.context or "syntax error")
        context = ""
        if error.context and error.problem and error.context_mark is not None:
            start = error.context_mark
            context = f" ({_one_line(error.context)} started at line {start.line + 1}, column {start.column + 1})"
        raise ValueError(f"{source}: invalid YAML{at}: {problem}{context}") from error
    except yaml.YAMLError as error:
        raise ValueError(f"{source}: invalid YAML: {_one_line(error)}") from error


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

    def validate(self, source: str = "scenario") -> None:
        """Raise ValueError naming the first malformed disturbance, fault or command event: times must be
        finite and >= 0, forces 3 and commands 4 finite numbers, thruster indices integers 0..3, health in
        [0, 1]."""
        for key in SCENARIO_EVENT_KEYS:
            _events(getattr(self, key), key, source)

    @classmethod
    def from_dict(cls, data: object, source: str = "scenario") -> Scenario:
        """Build from plain data (e.g. a YAML/JSON scenario file), checked against the scenario schema.

        ``data`` must be a mapping of :data:`SCENARIO_KEYS`; ValueError (one line, starting with
        ``source``) names the first unknown key (with the closest known one), wrong type or bad entry.
        """
        if data is None:
            raise ValueError(f"{source}: is empty (expected a mapping of scenario keys: {', '.join(SCENARIO_KEYS)})")
        if not isinstance(data, dict):
            raise ValueError(
                f"{source}: must be a mapping of scenario keys ({', '.join(SCENARIO_KEYS)}), got {_show(data)}"
            )
        _check_keys(data, source)
        _check_mission_keys(data, source)
        events = {key: _events(data.get(key, []), key, source) for key in SCENARIO_EVENT_KEYS}
        flags = {}
        for key in SCENARIO_FLAG_KEYS:
            flags[key] = data.get(key, False)
            if not isinstance(flags[key], bool):
                raise ValueError(f"{source}: {key} must be true or false, got {_show(flags[key])}")
        return cls(**events, **flags)

    @classmethod
    def from_file(cls, path: str | Path) -> Scenario:
        """Load a scenario file: JSON when its suffix is .json, else YAML, with :meth:`from_dict`'s keys.

        Every problem (unreadable file, syntax error with its line, schema violation) is a one-line
        ValueError that starts with ``scenario file <path>``.
        """
        path = Path(path)
        source = f"scenario file {path}"
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as error:
            raise ValueError(f"{source}: cannot read it ({_one_line(error)})") from error
        return cls.from_dict(_parse_text(text, path, source), source)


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
