"""The deployed loop without ROS: sim_node's env (apc_sim.sim_setup) driven by apc_node's step logic.

Used by the sim-to-sim parity test: the same bundle, seed and command schedule through the two
nodes in lockstep and through this function must give the same velocity tracking.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from apc_sim import robot_spec as spec
from apc_sim.observation import build_observation
from apc_sim.sim_setup import make_sim_env, make_sim_env_config


def command_at(schedule, t_s: float) -> np.ndarray:
    """The command of a schedule [(start_s, (vx, vy, vz, yaw_rate)), ...] at time t_s (zero before the first)."""
    cmd = np.zeros(4)
    for start, value in schedule:
        if t_s + 1e-9 >= start:
            cmd = np.asarray(value, float)
    return cmd


def tracking_error(lin_vel: np.ndarray, commands: np.ndarray) -> float:
    """Mean over ticks of |v_body - v_cmd| (the 3 linear components) [m/s]."""
    return float(np.mean(np.linalg.norm(lin_vel[:, :3] - commands[:, :3], axis=1)))


def direct_rollout(bundle_path: Path, schedule, seconds: float, seed: int = 0, noise_enabled: bool = False) -> dict:
    """Run ``seconds`` of sim time; returns time-major arrays t, lin_vel (body, tick k), commands."""
    from apc_controller.learning.bundle import PolicyBundle
    import torch
    torch.set_num_threads(1)

    env = make_sim_env(make_sim_env_config(noise_enabled=noise_enabled), seed)
    controller = PolicyBundle(Path(bundle_path)).controller(1)
    prev_action = np.zeros(spec.NUM_ACTIONS)
    steps = int(round(seconds / spec.POLICY_DT_S))
    t = np.arange(steps) * spec.POLICY_DT_S
    lin_vel, commands = np.zeros((steps, 3)), np.zeros((steps, 4))
    try:
        for k in range(steps):
            r = env.readings  # what sim_node publishes for tick k
            quat = r.quat_wxyz[0] / np.linalg.norm(r.quat_wxyz[0])  # apc_node normalises the message's quaternion
            cmd = command_at(schedule, t[k])
            lin_vel[k], commands[k] = r.base_lin_vel_mps[0], cmd
            obs = build_observation(r.base_lin_vel_mps[0], r.base_ang_vel_radps[0], quat, cmd, prev_action,
                                    r.joint_pos_rad[0], r.joint_vel_radps[0], r.thrust_feedback_n[0])
            action = np.clip(controller.step(obs[None]).actions[0], spec.ACTION_LOW, spec.ACTION_HIGH)
            joint_targets, thrusts = spec.action_to_commands(action)
            prev_action = action
            env.step_commands(joint_targets, thrusts)
    finally:
        env.close()
    return {"t": t, "lin_vel": lin_vel, "commands": commands}
