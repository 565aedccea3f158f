"""The land gait's evaluation: command following and falls of a walking bundle in the batched env.

The task of the bundle's training (its manifest's stage-1 EnvConfig overrides: the commands, the
observation noise, the legged rewards and fall test), on two grounds, with deterministic actions
through the deployed control step (:class:`~apc_controller.controller_step.ControllerStep`):

- flat dry ground (the pool world's floor, no water):
  - held commands: each of a few fixed commands (0.5 m/s forward, sideways, a turn, standing) held
    for a whole episode; ``gain`` = mean achieved / commanded after ``settle_s`` over the episodes
    that did not fall (0.5 m/s forward is the issue's bar: gain >= 0.8);
  - command changes: the task's random commands, resampled every ``command_resample_s`` (Table I's
    10 s), 20 s episodes; the fraction of episodes without a fall (bar: >= 95 %) and the paper's
    normalised tracking over the steps alive;
- the slope: the shore world's 17 deg slope with the water taken away (its surface 5 m down), 0.5 m/s
  forward held facing downhill and uphill from a stance on the slope; gain and falls as above.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from apc_common import robot_spec as spec
from apc_controller.controller_step import ControllerStep
from apc_controller.evaluation.evaluate import policy_step
from apc_controller.evaluation.metrics import mean_ci95, wilson_ci95
from apc_controller.learning.config import make_env_config
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig
from apc_sim.robot_description import quat_multiply
from apc_sim.shore import SPAWN_CLEARANCE_M, ShoreConfig, ground_height_m
from apc_sim.water import WaterConfig

#: The trunk's height above the ground when standing at the nominal pose, the feet just touching [m].
STANDING_HEIGHT_M = 0.54

#: The held commands (vx, vy, vz [m/s], yaw rate [rad/s]) and the axis whose gain each measures
#: (0-2 body linear velocity, 3 yaw rate; None: standing, drift only).
HELD_COMMANDS: dict[str, tuple[tuple[float, float, float, float], int | None]] = {
    "forward_0.5": ((0.5, 0.0, 0.0, 0.0), 0),
    "backward_0.5": ((-0.5, 0.0, 0.0, 0.0), 0),
    "sideways_0.3": ((0.0, 0.3, 0.0, 0.0), 1),
    "turn_1.0": ((0.0, 0.0, 0.0, 1.0), 3),
    "stand": ((0.0, 0.0, 0.0, 0.0), None),
}


@dataclass
class WalkingProtocol:
    """How many episodes, how long, from which seed."""

    held_episodes: int = 20
    changes_episodes: int = 100
    episode_length_s: float = 20.0
    settle_s: float = 2.0  # the first seconds after a command (the start) are left out of the gains
    seed: int = 5000
    slope_episodes: int = 20
    slope_episode_length_s: float = 8.0
    slope_spawn_x_m: float = 3.0  # 2 m down the slope (ground 0.61 m below the land)


def training_env_config(manifest: dict) -> EnvConfig:
    """The EnvConfig the bundle's stage 1 trained in (from its manifest)."""
    return make_env_config(manifest["config"]["stage1"]["env_overrides"])


def _run(
    policy, cfg: EnvConfig, episodes: int, seed: int, command=None, yaw_rad: float | None = None
) -> dict[str, np.ndarray]:
    """One episode per env (no auto-reset counted: an env that fell stays marked), from a random
    heading or ``yaw_rad``. Time-major records."""
    env = BatchedAmphibiousEnv(episodes, cfg, seed=seed)
    controller = ControllerStep(policy, episodes)
    if yaw_rad is not None:
        env.qpos[:, 3:7] = heading_on_ground(cfg, yaw_rad)
        if cfg.shore is not None:  # standing height above the slope, along its normal
            x = env.qpos[:, 0]
            env.qpos[:, 2] = ground_height_m(cfg.shore, x) + STANDING_HEIGHT_M / np.cos(cfg.shore.slope_angle_rad)
    if command is not None:
        env.set_commands(np.asarray(command, float))  # the observation is rebuilt from here
    steps = cfg.episode_length_steps
    rec = {
        "lin_vel": np.zeros((steps, episodes, 3)),
        "ang_vel": np.zeros((steps, episodes, 3)),
        "commands": np.zeros((steps, episodes, 4)),
        "tracking": np.zeros((steps, episodes)),
        "alive": np.zeros((steps, episodes), dtype=bool),
    }
    alive = np.ones(episodes, dtype=bool)
    obs = env.obs
    try:
        for t in range(steps):
            rec["commands"][t] = env.commands
            out = policy_step(controller, obs, env)
            obs, _, terminated, _, info = env.step(out.action)
            rec["lin_vel"][t] = info["base_lin_vel_mps"]
            rec["ang_vel"][t] = info["base_ang_vel_radps"]
            rec["tracking"][t] = info["tracking"]
            rec["alive"][t] = alive
            alive &= ~terminated
    finally:
        env.close()
    rec["fell"] = ~alive
    return rec


def heading_on_ground(cfg: EnvConfig, yaw_rad: float) -> np.ndarray:
    """The trunk quaternion (w, x, y, z) heading ``yaw_rad``, parallel to the ground under the spawn
    point: level on flat ground, pitched with the slope in the shore world (nose down facing +x)."""
    pitch = 0.0
    if cfg.shore is not None and cfg.shore.spawn_x_m > cfg.shore.slope_start_x_m:
        pitch = cfg.shore.slope_angle_rad * np.cos(yaw_rad)
    yaw_q = np.array([np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)])
    return quat_multiply(yaw_q, np.array([np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0]))


def _fall_summary(fell: np.ndarray) -> dict:
    episodes, falls = fell.size, int(fell.sum())
    low, high = wilson_ci95(episodes - falls, episodes)
    return {"episodes": episodes, "falls": falls, "upright_fraction": 1 - falls / episodes, "upright_ci95": [low, high]}


def evaluate_held(policy, cfg: EnvConfig, protocol: WalkingProtocol, only: tuple[str, ...] | None = None) -> dict:
    """Each of :data:`HELD_COMMANDS` (or those named in ``only``) held for a whole episode: gain, drift
    on the other axes, falls."""
    cfg = dataclasses.replace(cfg, episode_length_s=protocol.episode_length_s, command_resample_s=1e9)
    settle = int(round(protocol.settle_s / spec.POLICY_DT_S))
    results = {}
    for offset, (name, (command, axis)) in enumerate(HELD_COMMANDS.items()):
        if only is not None and name not in only:
            continue
        rec = _run(policy, cfg, protocol.held_episodes, protocol.seed + 100 * offset, command)
        upright = ~rec["fell"]
        velocity = np.concatenate([rec["lin_vel"], rec["ang_vel"][..., 2:]], -1)[settle:, upright]  # (T, E, 4)
        per_episode = velocity.mean(0)  # (E, 4): vx, vy, vz, yaw rate
        entry = {"command": list(command), **_fall_summary(rec["fell"])}
        entry["mean_velocity"] = per_episode.mean(0).tolist() if upright.any() else [float("nan")] * 4
        if axis is not None and upright.any():
            entry["gain"] = mean_ci95(per_episode[:, axis] / command[axis])
        planar_speed = np.linalg.norm(velocity[..., :2], axis=-1)
        entry["planar_speed_mps"] = float(planar_speed.mean()) if upright.any() else float("nan")
        results[name] = entry
    return results


def evaluate_command_changes(policy, cfg: EnvConfig, protocol: WalkingProtocol) -> dict:
    """The training world's random commands, resampled on its clock: falls and tracking."""
    cfg = dataclasses.replace(cfg, episode_length_s=protocol.episode_length_s)
    rec = _run(policy, cfg, protocol.changes_episodes, protocol.seed + 1000)
    alive = rec["alive"]
    tracking = np.array([rec["tracking"][alive[:, e], e].mean() for e in range(alive.shape[1])])
    return {"command_resample_s": cfg.command_resample_s, "tracking": mean_ci95(tracking), **_fall_summary(rec["fell"])}


def flat_ground_config(cfg: EnvConfig) -> EnvConfig:
    """``cfg``'s task on flat dry ground: the pool world's floor, no water."""
    return dataclasses.replace(
        cfg, water=WaterConfig(enabled=False), shore=None, floor_contact=True, spawn_height_m=0.56
    )


def dry_slope_config(cfg: EnvConfig, protocol: WalkingProtocol) -> EnvConfig:
    """``cfg``'s task in the shore world with its surface 5 m down (out of reach), spawned on the slope."""
    ground = ShoreConfig(surface_height_m=-5.0, spawn_x_m=protocol.slope_spawn_x_m)
    return dataclasses.replace(
        cfg,
        water=dataclasses.replace(cfg.water, enabled=True),  # the shore world's water model; nothing gets wet
        shore=ground,
        spawn_height_m=ground.ground_under_spawn_m() + SPAWN_CLEARANCE_M + 0.01,
        episode_length_s=protocol.slope_episode_length_s,
        command_resample_s=1e9,
    )


def evaluate_slope(policy, cfg: EnvConfig, protocol: WalkingProtocol) -> dict:
    """0.5 m/s forward on the dry slope, facing downhill (+x) and uphill: gain and falls."""
    slope = dry_slope_config(cfg, protocol)
    settle = int(round(protocol.settle_s / spec.POLICY_DT_S))
    results = {}
    for offset, (name, yaw) in enumerate((("downhill", 0.0), ("uphill", np.pi))):
        command = (0.5, 0.0, 0.0, 0.0)
        rec = _run(policy, slope, protocol.slope_episodes, protocol.seed + 2000 + 100 * offset, command, yaw)
        upright = ~rec["fell"]
        entry = {"command": list(command), **_fall_summary(rec["fell"])}
        if upright.any():
            entry["gain"] = mean_ci95(rec["lin_vel"][settle:, upright, 0].mean(0) / command[0])
        results[name] = entry
    return results


def evaluate_walking(policy, manifest: dict, protocol: WalkingProtocol | None = None) -> dict:
    """Every protocol on a walking bundle: flat ground, then the dry slope."""
    protocol = protocol or WalkingProtocol()
    cfg = training_env_config(manifest)
    flat = flat_ground_config(cfg)
    return {
        "protocol": dataclasses.asdict(protocol),
        "held": evaluate_held(policy, flat, protocol),
        "command_changes": evaluate_command_changes(policy, flat, protocol),
        "slope": evaluate_slope(policy, cfg, protocol),
    }
