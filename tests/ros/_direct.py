"""The deployed loop without ROS: sim_node's Simulator driven by apc_node's ControllerStep.

Used by the sim-to-sim parity test: the same bundle, seed and command schedule through the two
nodes in lockstep and through this function must give the same velocity tracking.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from apc_common import robot_spec as spec
from apc_sim.simulator import Simulator, make_sim_env_config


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
    import torch

    from apc_controller.controller_step import ControllerStep
    from apc_controller.learning.bundle import PolicyBundle

    torch.set_num_threads(1)
    sim = Simulator(make_sim_env_config(noise_enabled=noise_enabled), seed)
    controller = ControllerStep(PolicyBundle(Path(bundle_path)), 1)
    steps = int(round(seconds / spec.POLICY_DT_S))
    t = np.arange(steps) * spec.POLICY_DT_S
    lin_vel, commands = np.zeros((steps, 3)), np.zeros((steps, 4))
    try:
        for k in range(steps):
            sensors = sim.sensors()  # what sim_node publishes for tick k
            sensors.quat_wxyz = sensors.quat_wxyz / np.linalg.norm(sensors.quat_wxyz)  # as apc_node normalises it
            cmd = command_at(schedule, t[k])
            lin_vel[k], commands[k] = sensors.base_lin_vel_mps, cmd
            out = controller.step(sensors, cmd)
            sim.apply_command(out.joint_targets_rad[0], out.thrusts_n[0])
    finally:
        sim.close()
    return {"t": t, "lin_vel": lin_vel, "commands": commands}
