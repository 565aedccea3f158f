"""Environment configuration as plain data (defaults = the paper's Table I and Sec. IV-B)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

from apc_common import robot_spec as spec
from apc_sim import reward
from apc_sim.locomotion import LocomotionConfig
from apc_sim.shore import ShoreConfig
from apc_sim.water import WaterConfig


@dataclass
class CommandRanges:
    """Uniform command ranges (Table I): body-frame velocities [m/s] and yaw rate [rad/s]."""

    vx_mps: tuple[float, float] = (spec.COMMAND_LOW[0], spec.COMMAND_HIGH[0])
    vy_mps: tuple[float, float] = (spec.COMMAND_LOW[1], spec.COMMAND_HIGH[1])
    vz_mps: tuple[float, float] = (spec.COMMAND_LOW[2], spec.COMMAND_HIGH[2])
    yaw_rate_radps: tuple[float, float] = (spec.COMMAND_LOW[3], spec.COMMAND_HIGH[3])

    def as_bounds(self) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
        """(low, high) of the 4 commands in observation order vx, vy, vz, yaw rate."""
        ranges = (self.vx_mps, self.vy_mps, self.vz_mps, self.yaw_rate_radps)
        return tuple(r[0] for r in ranges), tuple(r[1] for r in ranges)


@dataclass
class NoiseConfig:
    """Uniform observation noise half-widths (Table I)."""

    enabled: bool = True
    joint_pos_rad: float = 0.1
    joint_vel_radps: float = 1.5
    lin_vel_mps: float = 0.02
    ang_vel_radps: float = 0.05


#: The longest actuation latency the env models, fixed part and random draw together [policy steps]
#: (the command FIFO's depth; 0.2 s, far beyond a real robot's).
MAX_LATENCY_STEPS = 10


def _finite(value) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_range(name: str, value, low_bound: float | None = None) -> None:
    """ValueError unless ``value`` is (low, high), both finite, low <= high (and low >= low_bound)."""
    if not (isinstance(value, (tuple, list)) and len(value) == 2 and all(_finite(v) for v in value)):
        raise ValueError(f"{name} must be (low, high), two finite numbers, got {value!r}")
    low, high = float(value[0]), float(value[1])
    if not low <= high:
        raise ValueError(f"{name} must have low <= high, got ({low}, {high})")
    if low_bound is not None and not low >= low_bound:
        raise ValueError(f"{name} must lie in [{low_bound}, inf), got ({low}, {high})")


@dataclass
class PlantVariation:
    """How the simulated robot differs from the nominal model: fixed values, the same in every env and
    episode. The defaults are the nominal robot (the simulation is then exactly the unvaried one)."""

    # Actuation latency: a command (joint targets and thrusts) reaches the actuators this many whole
    # policy steps (0.02 s each) after it is sent, plus this many of the 4 physics substeps (5 ms each)
    # of the step it lands in, which still run the command before it.
    actuation_latency_steps: int = 0
    actuation_latency_substeps: int = 0
    buoyancy_offset_n: float = 0.0  # added to the buoyant force (buoyancy_ratio x weight), + = up [N]
    cob_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # centre of buoyancy moved, trunk frame [m]
    mass_scale: float = 1.0  # every body's mass and inertia (the buoyant force keeps its ratio to the weight)
    # Produced force / the rotor's nominal force, per thruster (FL, FR, RL, RR); the ESC feedback
    # still reports the nominal force, as it does for a thruster's health.
    thrust_gain: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    drag_scale: float = 1.0  # fluid density and viscosity: every fluid force and torque

    def __post_init__(self) -> None:
        # JSON (train.py --set) gives lists: stored as tuples, like the defaults.
        for name in ("cob_offset_m", "thrust_gain"):
            if isinstance(getattr(self, name), list):
                setattr(self, name, tuple(getattr(self, name)))

    @property
    def latency_substeps(self) -> int:
        """The whole fixed latency in physics substeps."""
        return self.actuation_latency_steps * spec.POLICY_SUBSTEPS + self.actuation_latency_substeps

    def is_nominal(self) -> bool:
        """Whether this is the nominal robot (every field at its default)."""
        return self == PlantVariation()

    def validate(self, prefix: str = "plant_variation.") -> None:
        """Raise ValueError on an invalid value, naming the field."""
        steps, substeps = self.actuation_latency_steps, self.actuation_latency_substeps
        if not (_is_int(steps) and 0 <= steps <= MAX_LATENCY_STEPS):
            raise ValueError(
                f"{prefix}actuation_latency_steps must be an integer in 0..{MAX_LATENCY_STEPS}, got {steps!r}"
            )
        if not (_is_int(substeps) and 0 <= substeps < spec.POLICY_SUBSTEPS):
            raise ValueError(
                f"{prefix}actuation_latency_substeps must be an integer in 0..{spec.POLICY_SUBSTEPS - 1}, "
                f"got {substeps!r}"
            )
        if not _finite(self.buoyancy_offset_n):
            raise ValueError(f"{prefix}buoyancy_offset_n must be a finite number [N], got {self.buoyancy_offset_n!r}")
        cob = self.cob_offset_m
        if not (isinstance(cob, (tuple, list)) and len(cob) == 3 and all(_finite(v) for v in cob)):
            raise ValueError(f"{prefix}cob_offset_m must be 3 finite numbers [m], got {cob!r}")
        if not (_finite(self.mass_scale) and self.mass_scale > 0):
            raise ValueError(f"{prefix}mass_scale must be a finite number > 0, got {self.mass_scale!r}")
        gain = self.thrust_gain
        if not (
            isinstance(gain, (tuple, list))
            and len(gain) == spec.NUM_THRUSTERS
            and all(_finite(v) and float(v) >= 0 for v in gain)
        ):
            raise ValueError(f"{prefix}thrust_gain must be {spec.NUM_THRUSTERS} finite numbers >= 0, got {gain!r}")
        if not (_finite(self.drag_scale) and self.drag_scale >= 0):
            raise ValueError(f"{prefix}drag_scale must be a finite number >= 0, got {self.drag_scale!r}")


@dataclass
class PlantRandomisation:
    """Domain randomisation of the plant: fresh draws for each env at every reset (episode), on top of
    :class:`PlantVariation` (latencies and offsets add, scales and gains multiply). Off by default."""

    enabled: bool = False
    # Uniform over the multiples of the physics step (5 ms) in [low, high] [s].
    latency_s: tuple[float, float] = (0.0, 0.04)
    buoyancy_offset_weight_fraction: tuple[float, float] = (-0.1, 0.1)  # offset = fraction x the env's weight
    mass_scale: tuple[float, float] = (0.9, 1.1)
    thrust_gain: tuple[float, float] = (0.7, 1.1)  # each thruster drawn on its own
    drag_scale: tuple[float, float] = (0.8, 1.2)
    # Mass and drag scales need their own MuJoCo model: they come as a fixed Latin hypercube of this
    # many (mass, drag) pairs over the two ranges, one pair drawn per episode.
    model_variants: int = 8

    def __post_init__(self) -> None:
        for f in fields(self):
            if isinstance(getattr(self, f.name), list):
                setattr(self, f.name, tuple(getattr(self, f.name)))

    def latency_substep_range(self) -> tuple[int, int]:
        """(low, high) of the drawn latency in physics substeps (the multiples of 5 ms in latency_s)."""
        low, high = (float(v) / spec.PHYSICS_DT_S for v in self.latency_s)
        return math.ceil(low - 1e-9), math.floor(high + 1e-9)

    def validate(self, prefix: str = "plant_randomisation.") -> None:
        """Raise ValueError on an invalid value, naming the field."""
        if not isinstance(self.enabled, bool):
            raise ValueError(f"{prefix}enabled must be true or false, got {self.enabled!r}")
        _check_range(f"{prefix}latency_s", self.latency_s, 0.0)
        low, high = self.latency_substep_range()
        if low > high:
            raise ValueError(
                f"{prefix}latency_s {self.latency_s} contains no multiple of the physics step ({spec.PHYSICS_DT_S} s)"
            )
        _check_range(f"{prefix}buoyancy_offset_weight_fraction", self.buoyancy_offset_weight_fraction)
        _check_range(f"{prefix}mass_scale", self.mass_scale)
        if not float(self.mass_scale[0]) > 0:
            raise ValueError(f"{prefix}mass_scale must be > 0, got {self.mass_scale}")
        _check_range(f"{prefix}thrust_gain", self.thrust_gain, 0.0)
        _check_range(f"{prefix}drag_scale", self.drag_scale, 0.0)
        if not (_is_int(self.model_variants) and 1 <= self.model_variants <= 64):
            raise ValueError(f"{prefix}model_variants must be an integer in 1..64, got {self.model_variants!r}")


@dataclass
class EnvConfig:
    """Everything that defines the task. Plain data: serialisable to the policy manifest."""

    episode_length_s: float = 20.0
    water: WaterConfig = field(default_factory=WaterConfig)
    commands: CommandRanges = field(default_factory=CommandRanges)
    command_resample_s: float = 10.0
    # Training-only command mix, not the paper's: the probability that a resampled command is a pure
    # sideways one (vx = vz = yaw rate = 0, |vy| uniform in the upper half of its range, either sign),
    # so that following vy is rewarded without the other axes' noise (world_processes.sample_commands).
    # 0 = Table I's uniform commands (the evaluation always uses those).
    lateral_command_probability: float = 0.0
    # Training-only as well: the probability that a resampled command is all zero (hold station), drawn
    # after the sideways mix. Under Table I's 4-D uniform draw a command near zero on every axis is rare,
    # so a policy trained on it alone drifts when told to hold still (scripts/analysis/command_response.py).
    # 0 = Table I's commands, the same random stream.
    zero_command_probability: float = 0.0
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    # World processes (Sec. IV-B): every period a new disturbance and a fault draw per thruster.
    world_period_s: float = 4.0
    disturbance_max_n: float = 50.0  # each world axis uniform in [-F, F]
    # A new disturbance every this many seconds; None = every world period (Table I's setting). Its
    # own clock lets stage 2 vary how long a force holds without changing the fault process.
    disturbance_period_s: float | None = None
    # "period": a new force exactly every disturbance period; "any_step": at any policy step with
    # hazard 1 / period steps (Poisson, holds of random length with that mean), like fault_onset.
    disturbance_onset: str = "period"
    # Where the force acts: "random_point" (a random point in the trunk box each period, so it also
    # twists the body like a flow would), or "centre" (trunk centre, no torque).
    disturbance_application: str = "random_point"
    fault_probability: float = 0.01  # per thruster per period
    # When a fault can begin: "period" (only at the start of a world period, together with the new
    # disturbance), or "any_step" (at any policy step, hazard fault_probability / period steps: the same
    # mean rate, onsets decoupled from force changes, as in the evaluation and on the ROS stack).
    fault_onset: str = "period"
    # A failed thruster comes back (health 1) with this probability per period, on the same clock as
    # the onsets (so a mean fault duration of world_period_s / p). 0 = faults last to the episode end
    # (Table I). Used in stage 2: more onsets for the same failed fraction of thruster-time.
    fault_recovery_probability: float = 0.0
    failed_health: float = 0.0
    thruster_time_constant_s: float = spec.THRUSTER_TIME_CONSTANT_S
    termination_angle_rad: float = 0.4  # |roll| or |pitch| beyond this ends the episode
    reward_scale: float = spec.POLICY_DT_S  # PPO sees r_total * dt (a constant scale of eq. 10)
    thrust_penalty: float = reward.THRUST_PENALTY  # weight of ||f||^2 [1/N^2] in eq. (9)
    # Training-only shaping for precise tracking, not the paper's (reward.PRECISION_SIGMA_MPS); 0 = eq. (10).
    precision_weight: float = 0.0
    precision_sigma_mps: float = reward.PRECISION_SIGMA_MPS
    precision_sigma_radps: float = reward.PRECISION_SIGMA_RADPS
    initial_joint_noise_rad: float = 0.1
    initial_velocity_noise_mps: float = 0.1
    spawn_height_m: float = 2.0
    # The trunk's heading at spawn and reset [rad about world z]; None = uniform in [-pi, pi).
    spawn_yaw_rad: float | None = None
    # Open water by default: the robot swims far above the pool floor, and skipping collision
    # detection against it makes stepping ~35 % faster (measured). Land mode needs it on.
    floor_contact: bool = False
    # The simulated robot's deviations from the nominal model and their randomisation per episode.
    # None = nominal / off (so that train.py --set stageN.env.plant_variation={...} can set them: JSON
    # objects become the dataclasses, with the keys given and the defaults for the rest).
    plant_variation: PlantVariation | None = None
    plant_randomisation: PlantRandomisation | None = None
    # The privileged force also carries the plant's net buoyancy imbalance against the nominal robot
    # (buoyancy offset, and the weight change of a mass scale), as a vertical world force: the teacher
    # sees it, and the student and predictor learn to estimate it, like any steady push. Off = the
    # external disturbance alone (the paper's privileged force).
    privileged_buoyancy_imbalance: bool = False
    # The privileged thruster health also carries each thruster's plant thrust gain (health x gain): a
    # weak thruster is a partial fault, which the teacher sees and the predictor learns to estimate from
    # the history (commanded thrust against the motion it gives). Off = the fault's health alone.
    privileged_thrust_gain: bool = False
    # The world: None = open water (the pool, MuJoCo's global fluid model). A ShoreConfig = the shore
    # world (apc_sim.shore): dry land, a slope and deep water below a surface, per-body buoyancy and
    # drag scaled by each body's submerged fraction, floor contact always on. Needs water enabled.
    shore: ShoreConfig | None = None
    # The task: None = swimming (the paper's reward, eqs. 6-10). A LocomotionConfig = the land gait
    # (apc_sim.locomotion): legged-robot rewards and a fall test on the trunk's height.
    locomotion: LocomotionConfig | None = None

    def __post_init__(self) -> None:
        # JSON (train.py --set, a manifest) gives dicts for the nested groups: made into the dataclasses.
        for name, cls in (
            ("plant_variation", PlantVariation),
            ("plant_randomisation", PlantRandomisation),
            ("shore", ShoreConfig),
            ("locomotion", LocomotionConfig),
            ("water", WaterConfig),
            ("commands", CommandRanges),
            ("noise", NoiseConfig),
        ):
            value = getattr(self, name)
            if isinstance(value, dict):
                try:
                    setattr(self, name, cls(**value))
                except TypeError as error:
                    raise TypeError(f"{name}: {error}") from None

    @property
    def plant_variation_in_force(self) -> PlantVariation:
        """The fixed plant variation (the nominal robot when ``plant_variation`` is None)."""
        return PlantVariation() if self.plant_variation is None else self.plant_variation

    @property
    def plant_randomisation_in_force(self) -> PlantRandomisation:
        """The plant randomisation (its defaults, disabled, when ``plant_randomisation`` is None)."""
        return PlantRandomisation() if self.plant_randomisation is None else self.plant_randomisation

    def validate(self) -> None:
        """Raise ValueError on an invalid configuration, naming the field."""
        self.water.validate()
        if self.spawn_yaw_rad is not None and not (
            isinstance(self.spawn_yaw_rad, (int, float)) and math.isfinite(self.spawn_yaw_rad)
        ):
            raise ValueError(f"spawn_yaw_rad must be a finite number [rad] or None, got {self.spawn_yaw_rad!r}")
        for name, cls in (("plant_variation", PlantVariation), ("plant_randomisation", PlantRandomisation)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, cls):
                raise ValueError(f"{name} must be a {cls.__name__}, a dict of its fields or None, got {value!r}")
        if self.shore is not None:
            if not isinstance(self.shore, ShoreConfig):
                raise ValueError(f"shore must be a ShoreConfig, a dict of its fields or None, got {self.shore!r}")
            self.shore.validate()
            self.shore.check_spawn(self.spawn_height_m)
            if not self.water.enabled:
                raise ValueError("shore needs water.enabled (land alone is water.enabled=False with floor_contact)")
        if self.locomotion is not None:
            if not isinstance(self.locomotion, LocomotionConfig):
                raise ValueError(
                    f"locomotion must be a LocomotionConfig, a dict of its fields or None, got {self.locomotion!r}"
                )
            self.locomotion.validate()
        variation, randomisation = self.plant_variation_in_force, self.plant_randomisation_in_force
        variation.validate()
        randomisation.validate()
        most = variation.latency_substeps + (randomisation.latency_substep_range()[1] if randomisation.enabled else 0)
        if most > (MAX_LATENCY_STEPS + 1) * spec.POLICY_SUBSTEPS - 1:
            raise ValueError(
                f"plant_variation and plant_randomisation.latency_s give up to {most * spec.PHYSICS_DT_S:g} s of "
                f"actuation latency, more than the {MAX_LATENCY_STEPS} policy steps (plus 3 substeps) modelled"
            )
        if not self.episode_length_s > 0:
            raise ValueError(f"episode_length_s must be > 0, got {self.episode_length_s}")
        if not self.world_period_s > 0:
            raise ValueError(f"world_period_s must be > 0, got {self.world_period_s}")
        if self.disturbance_period_s is not None and not self.disturbance_period_s > 0:
            raise ValueError(f"disturbance_period_s must be > 0 s or None, got {self.disturbance_period_s}")
        if self.disturbance_onset not in ("period", "any_step"):
            raise ValueError(f"disturbance_onset must be 'period' or 'any_step', got {self.disturbance_onset!r}")
        if not self.command_resample_s > 0:
            raise ValueError(f"command_resample_s must be > 0, got {self.command_resample_s}")
        if not 0.0 <= self.lateral_command_probability <= 1.0:
            raise ValueError(f"lateral_command_probability must be in [0, 1], got {self.lateral_command_probability}")
        if not 0.0 <= self.zero_command_probability <= 1.0:
            raise ValueError(f"zero_command_probability must be in [0, 1], got {self.zero_command_probability}")
        if not self.disturbance_max_n >= 0:
            raise ValueError(f"disturbance_max_n must be >= 0 N, got {self.disturbance_max_n}")
        if self.disturbance_application not in ("random_point", "centre"):
            raise ValueError(
                f"disturbance_application must be 'random_point' or 'centre', got {self.disturbance_application!r}"
            )
        if not 0.0 <= self.fault_probability <= 1.0:
            raise ValueError(f"fault_probability must be in [0, 1], got {self.fault_probability}")
        if not 0.0 <= self.fault_recovery_probability <= 1.0:
            raise ValueError(f"fault_recovery_probability must be in [0, 1], got {self.fault_recovery_probability}")
        if self.fault_onset not in ("period", "any_step"):
            raise ValueError(f"fault_onset must be 'period' or 'any_step', got {self.fault_onset!r}")
        if not 0.0 <= self.failed_health <= 1.0:
            raise ValueError(f"failed_health must be in [0, 1], got {self.failed_health}")
        if not self.thrust_penalty >= 0:
            raise ValueError(f"thrust_penalty must be >= 0, got {self.thrust_penalty}")
        if not self.precision_weight >= 0:
            raise ValueError(f"precision_weight must be >= 0, got {self.precision_weight}")
        if not (self.precision_sigma_mps > 0 and self.precision_sigma_radps > 0):
            raise ValueError(
                f"precision_sigma_mps and precision_sigma_radps must be > 0, got "
                f"{self.precision_sigma_mps}, {self.precision_sigma_radps}"
            )
        if not self.thruster_time_constant_s >= 0:
            raise ValueError(f"thruster_time_constant_s must be >= 0, got {self.thruster_time_constant_s}")
        if not self.termination_angle_rad > 0:
            raise ValueError(f"termination_angle_rad must be > 0, got {self.termination_angle_rad}")
        for name, (low, high) in zip(("vx", "vy", "vz", "yaw_rate"), zip(*self.commands.as_bounds())):
            if not low <= high:
                raise ValueError(f"command range {name} must have low <= high, got ({low}, {high})")
        for name in ("joint_pos_rad", "joint_vel_radps", "lin_vel_mps", "ang_vel_radps"):
            if not getattr(self.noise, name) >= 0:
                raise ValueError(f"noise.{name} must be >= 0, got {getattr(self.noise, name)}")

    @property
    def episode_length_steps(self) -> int:
        """Policy steps per episode."""
        return int(round(self.episode_length_s / spec.POLICY_DT_S))

    @property
    def world_period_steps(self) -> int:
        """Policy steps per world period (new disturbance and fault draws)."""
        return max(1, int(round(self.world_period_s / spec.POLICY_DT_S)))

    @property
    def disturbance_period_steps(self) -> int:
        """Policy steps between new disturbances (the world period unless set apart)."""
        if self.disturbance_period_s is None:
            return self.world_period_steps
        return max(1, int(round(self.disturbance_period_s / spec.POLICY_DT_S)))

    @property
    def command_resample_steps(self) -> int:
        """Policy steps between command resamples."""
        return max(1, int(round(self.command_resample_s / spec.POLICY_DT_S)))

    def to_dict(self) -> dict:
        """Plain data for the manifest."""
        return asdict(self)
