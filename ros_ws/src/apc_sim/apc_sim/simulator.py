"""The simulator ``sim_node`` runs, ROS-free: one robot of the training env behind a small interface.

The simulator is a batch of one of :class:`~apc_sim.batched_env.BatchedAmphibiousEnv` with its
auto-reset disabled: episode length 1e9 s (never truncates) and termination angle 10 rad (never
terminates). The random disturbance and fault processes are those of training, off by default
(``disturbance_max_n`` 0, ``fault_probability`` 0); random commands are off (commands come from
/cmd_vel to the controller). Tests and tools build the identical simulator with :class:`Simulator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from apc_common import robot_spec as spec
from apc_sim import world_processes as world
from apc_sim.batched_env import BatchedAmphibiousEnv, Readings
from apc_sim.env_config import EnvConfig, NoiseConfig, PlantVariation
from apc_sim.shore import SPAWN_CLEARANCE_M, ShoreConfig
from apc_sim.water import WaterConfig


def make_sim_env_config(
    disturbance_max_n: float = 0.0,
    fault_probability: float = 0.0,
    water_current=(0.0, 0.0, 0.0),
    noise_enabled: bool = True,
    water_enabled: bool = True,
    plant_variation: PlantVariation | None = None,
    shore_spawn_x_m: float | None = None,
) -> EnvConfig:
    """The simulator's EnvConfig: training's defaults, no auto-reset, random processes and the plant
    variation (None: the nominal robot) as given. ``shore_spawn_x_m``: the shore world
    (:class:`apc_sim.shore.ShoreConfig`'s defaults) with the trunk spawned there [m], its legs'
    reach plus a margin above the ground under it, facing the water (+x); None: open water, or with
    ``water_enabled`` false land, the trunk spawned at the same height above the floor."""
    shore = None
    spawn = {}
    if shore_spawn_x_m is not None:
        if not water_enabled:
            raise ValueError("the shore world has water: it cannot be combined with water_enabled false")
        shore = ShoreConfig(spawn_x_m=float(shore_spawn_x_m))
        shore.validate()
        spawn["spawn_height_m"] = shore.ground_under_spawn_m() + SPAWN_CLEARANCE_M + 0.05
        spawn["spawn_yaw_rad"] = 0.0  # facing the water (+x)
    elif not water_enabled:  # on land: standing height above the floor, not dropped from the pool's 2 m
        spawn["spawn_height_m"] = SPAWN_CLEARANCE_M + 0.05
    cfg = EnvConfig(
        episode_length_s=1e9,  # never truncates
        termination_angle_rad=10.0,  # |roll|, |pitch| never exceed it: never terminates
        water=WaterConfig(enabled=bool(water_enabled), current_mps=tuple(float(c) for c in water_current)),
        noise=NoiseConfig(enabled=bool(noise_enabled)),
        disturbance_max_n=float(disturbance_max_n),
        fault_probability=float(fault_probability),
        floor_contact=not water_enabled,  # on land the robot needs the floor
        plant_variation=plant_variation,
        shore=shore,
        **spawn,
    )
    cfg.validate()
    return cfg


def load_scenario(path: str | Path) -> world.Scenario:
    """A Scenario from a YAML or JSON file with Scenario.from_dict keys; a malformed file is a one-line
    ValueError naming the file and the problem (see :meth:`~apc_sim.world_processes.Scenario.from_file`)."""
    return world.Scenario.from_file(path)


def default_scenario() -> world.Scenario:
    """No scripted events; random disturbances/faults per the config (off by default), no random commands."""
    return world.Scenario(random_disturbances=True, random_faults=True, random_commands=False)


def check_current(current_mps) -> tuple[float, float, float]:
    """A water current [m/s] as 3 floats; ValueError unless 3 finite values."""
    current = tuple(float(v) for v in current_mps)
    if len(current) != 3 or not all(math.isfinite(v) for v in current):
        raise ValueError(f"water current must be 3 finite values [m/s], got {list(current_mps)}")
    return current


def check_disturbance_max(disturbance_max_n: float) -> float:
    """The random disturbance bound [N]; ValueError unless finite and in [0, world.DISTURBANCE_LIMIT_N]."""
    if not (math.isfinite(disturbance_max_n) and 0 <= disturbance_max_n <= world.DISTURBANCE_LIMIT_N):
        raise ValueError(f"disturbance_max_n must be in [0, {world.DISTURBANCE_LIMIT_N:g}] N, got {disturbance_max_n}")
    return float(disturbance_max_n)


def check_disturbance_force(force_world_n) -> np.ndarray:
    """A held disturbance force [N] as (3,); ValueError unless 3 finite values within the limit per axis."""
    force = np.asarray(force_world_n, dtype=float)
    if force.shape != (3,) or not np.all(np.isfinite(force)):
        raise ValueError(f"disturbance force must be 3 finite values [N], got {np.asarray(force_world_n).tolist()}")
    if np.abs(force).max() > world.DISTURBANCE_LIMIT_N:
        raise ValueError(
            f"disturbance force {force.tolist()} N exceeds the simulator's limit of "
            f"{world.DISTURBANCE_LIMIT_N:g} N per axis"
        )
    return force


def check_fault_probability(fault_probability: float) -> float:
    """A fault probability per thruster per world period; ValueError unless in [0, 1]."""
    if not 0.0 <= fault_probability <= 1.0:
        raise ValueError(f"fault_probability must be in [0, 1], got {fault_probability}")
    return float(fault_probability)


@dataclass
class GroundTruth:
    """What only the simulator knows (for evaluation; a controller must not use it)."""

    disturbance_force_world_n: np.ndarray  # (3,) odom frame
    disturbance_force_body_n: np.ndarray  # (3,) base_link frame
    thruster_health: np.ndarray  # (4,) 1 healthy, 0 failed
    base_position_m: np.ndarray  # (3,) trunk centre, odom frame
    base_quat_wxyz: np.ndarray  # (4,) base_link orientation in odom
    submerged_fraction: float = 1.0  # of the whole robot (BatchedAmphibiousEnv.submerged_fraction)


class Simulator:
    """One robot in water, stepped one 50 Hz tick per actuator command.

    Everything ``sim_node`` does to the physics goes through these methods; validation of values
    happens here, once, whatever the caller.
    """

    def __init__(self, cfg: EnvConfig | None = None, seed: int = 0, scenario: world.Scenario | None = None) -> None:
        self.seed = int(seed)
        self._env = BatchedAmphibiousEnv(
            1,
            cfg if cfg is not None else make_sim_env_config(),
            seed=self.seed,
            nthread=1,
            scenario=scenario if scenario is not None else default_scenario(),
        )
        self._env.set_commands(np.zeros(4))

    # ------------------------------------------------------------------------------------------
    # Reading
    @property
    def config(self) -> EnvConfig:
        """The env configuration (read it; change it through the set_* methods)."""
        return self._env.cfg

    @property
    def noise(self) -> NoiseConfig:
        """The sensor noise in force (its half-widths give the messages' covariances)."""
        return self._env.cfg.noise

    def sensors(self) -> Readings:
        """The robot's noisy sensor readings of the current tick (what training's observation used)."""
        r = self._env.readings
        return Readings(**{name: np.array(getattr(r, name)[0]) for name in r.__dataclass_fields__})

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled MuJoCo model the physics runs (the robot description is read from it)."""
        return self._env.model

    def qpos(self) -> np.ndarray:
        """The true configuration of the current tick (the model's qpos: trunk position and quaternion in
        odom, then the joint angles in robot_spec.JOINT_NAMES order), noise-free."""
        return self._env.qpos[0].copy()

    def thrusts(self) -> tuple[np.ndarray, np.ndarray]:
        """(commanded, delivered) thrusts [N] of the current tick, FL, FR, RL, RR: the command as applied
        (clamped, after the watchdog), and the force each thruster produces (rotor lag, health, gain)."""
        env = self._env
        return env.thrust_cmd_n[0].copy(), env.thrusters.produced_n[0]

    def ground_truth(self) -> GroundTruth:
        """The disturbance force, thruster health and base pose of the current tick."""
        env = self._env
        qpos = env.qpos[0]
        return GroundTruth(
            env.disturbance_force_world_n[0].copy(),
            env.disturbance_force_body_n[0].copy(),
            env.thrusters.health[0].copy(),
            qpos[:3].copy(),
            qpos[3:7].copy(),
            float(env.submerged_fraction[0]),
        )

    # ------------------------------------------------------------------------------------------
    # Acting
    def apply_command(self, joint_targets_rad: np.ndarray, thrusts_n: np.ndarray) -> bool:
        """Advance one tick under physical commands (12 joint targets [rad], 4 thrusts [N]).

        Values are clamped to the joint range and the thrust limits; ValueError for wrong sizes or
        non-finite values (nothing is stepped then). Returns False when MuJoCo could not integrate the
        tick (unstable): the robot is then back at the seeded initial state, as after :meth:`reset`.
        """
        joint_targets_rad, thrusts_n = spec.check_actuator_commands(joint_targets_rad, thrusts_n)
        *_, info = self._env.step_commands(joint_targets_rad, thrusts_n)
        if info["unstable"][0]:
            self.reset()
            return False
        return True

    def set_current(self, current_mps) -> None:
        """A uniform water current [m/s] in the odom frame (3 finite values)."""
        self._env.set_current(check_current(current_mps))

    def set_disturbance(self, force_world_n) -> str:
        """Hold a world-frame force [N] at the trunk centre, or ``None`` to hand the force back to the
        random process (a fresh draw now; no force if the scenario runs no random process). Returns a
        one-line description of what now acts."""
        env = self._env
        if force_world_n is not None:
            force = check_disturbance_force(force_world_n)
            env.set_disturbance(force)
            return f"constant disturbance {force.tolist()} N (odom frame) at the trunk centre"
        env.set_disturbance(None)
        if env.scenario is None or env.scenario.random_disturbances:
            force, point = world.sample_disturbances(env.rng, env.cfg, 1)
        else:  # the scenario has no random process: back to no force (until its next event)
            force, point = np.zeros((1, 3)), np.zeros((1, 3))
        env.disturbance_force_world_n[0] = force[0]
        env.disturbance_point_body_m[0] = point[0]
        return f"random disturbance process (disturbance_max_n={env.cfg.disturbance_max_n} N)"

    def set_thruster_health(self, index: int, health: float) -> None:
        """Set one thruster's health (index 0..3 in FL, FR, RL, RR order; health in [0, 1])."""
        if int(index) != index or not 0 <= index < spec.NUM_THRUSTERS:
            raise ValueError(f"thruster_index must be 0..{spec.NUM_THRUSTERS - 1} (FL, FR, RL, RR), got {index}")
        if not (math.isfinite(health) and 0.0 <= health <= 1.0):
            raise ValueError(f"health must be in [0, 1], got {health}")
        self._env.thrusters.set_health(0, int(index), float(health))

    def set_random_processes(
        self, disturbance_max_n: float | None = None, fault_probability: float | None = None
    ) -> None:
        """Change the random disturbance bound [N] and fault probability (per thruster per 4 s)."""
        if disturbance_max_n is not None:
            self._env.cfg.disturbance_max_n = check_disturbance_max(disturbance_max_n)
        if fault_probability is not None:
            self._env.cfg.fault_probability = check_fault_probability(fault_probability)

    def set_noise_enabled(self, enabled: bool) -> None:
        """Table I's sensor noise on or off."""
        self._env.cfg.noise.enabled = bool(enabled)

    def reset(self) -> None:
        """Back to the seeded initial state (the same one every time, the same as a new Simulator's)."""
        env = self._env
        env.reseed(self.seed)
        env.reset()
        env.set_commands(np.zeros(4))

    def close(self) -> None:
        """Stop the physics thread pool."""
        self._env.close()
