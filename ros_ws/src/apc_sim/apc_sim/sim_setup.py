"""How ``sim_node`` builds its simulator, ROS-free (so tests and tools can build the identical env).

The simulator is a batch of one of the training env with its auto-reset disabled: episode length
1e9 s (never truncates) and termination angle 10 rad (never terminates). The random disturbance and
fault processes are those of training, with the node's defaults off (``disturbance_max_n`` 0,
``fault_probability`` 0); random commands are off (commands come from /cmd_vel to the controller).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from apc_sim import world_processes as world
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig, NoiseConfig
from apc_sim.water import WaterConfig


def make_sim_env_config(disturbance_max_n: float = 0.0, fault_probability: float = 0.0,
                        water_current=(0.0, 0.0, 0.0), noise_enabled: bool = True,
                        water_enabled: bool = True) -> EnvConfig:
    """The simulator's EnvConfig: training's defaults, no auto-reset, random processes as given."""
    cfg = EnvConfig(
        episode_length_s=1e9,  # never truncates
        termination_angle_rad=10.0,  # |roll|, |pitch| never exceed it: never terminates
        water=WaterConfig(enabled=bool(water_enabled), current_mps=tuple(float(c) for c in water_current)),
        noise=NoiseConfig(enabled=bool(noise_enabled)),
        disturbance_max_n=float(disturbance_max_n),
        fault_probability=float(fault_probability),
        floor_contact=not water_enabled,  # on land the robot needs the floor
    )
    cfg.validate()
    return cfg


def load_scenario(path: str | Path) -> world.Scenario:
    """A Scenario from a YAML or JSON file with Scenario.from_dict keys."""
    path = Path(path)
    text = path.read_text()
    if path.suffix == ".json":
        data = json.loads(text)
    else:
        import yaml
        data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise ValueError(f"scenario file {path} must hold a mapping of Scenario keys")
    return world.Scenario.from_dict(data)


def default_scenario() -> world.Scenario:
    """No scripted events; random disturbances/faults per the config (off by default), no random commands."""
    return world.Scenario(random_disturbances=True, random_faults=True, random_commands=False)


def make_sim_env(cfg: EnvConfig, seed: int = 0, scenario: world.Scenario | None = None) -> BatchedAmphibiousEnv:
    """The simulator's env (one robot, one thread), in its initial, seeded state."""
    env = BatchedAmphibiousEnv(1, cfg, seed=int(seed), nthread=1,
                               scenario=scenario if scenario is not None else default_scenario())
    env.set_commands(np.zeros(4))
    return env


def reset_sim_env(env: BatchedAmphibiousEnv, seed: int) -> None:
    """Reset to the seeded initial state (the same one every time, the same as make_sim_env's)."""
    env.rng = np.random.default_rng(int(seed))
    env.reset()
    env.set_commands(np.zeros(4))
