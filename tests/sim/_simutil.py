"""Helpers shared by the simulation tests (states are edited in ``env.state`` after reset)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from apc_common import robot_spec as spec
from apc_sim import batched_env, water
from apc_sim.env_config import EnvConfig
from apc_sim.world_processes import Scenario

_NO_SCENARIO = object()


def quiet_cfg(**overrides) -> EnvConfig:
    """EnvConfig with observation noise off and no initial joint/velocity noise, plus ``overrides``."""
    cfg = EnvConfig(**overrides)
    cfg.noise.enabled = False
    cfg.initial_joint_noise_rad = 0.0
    cfg.initial_velocity_noise_mps = 0.0
    return cfg


def new_env(
    num_envs: int = 1,
    cfg: EnvConfig | None = None,
    seed: int = 0,
    scenario=_NO_SCENARIO,
    level: bool = True,
    nthread: int | None = None,
) -> batched_env.BatchedAmphibiousEnv:
    """A batched env; by default quiet and with a Scenario() (no random processes), trunks at yaw 0."""
    cfg = quiet_cfg() if cfg is None else cfg
    scenario = Scenario() if scenario is _NO_SCENARIO else scenario
    env = batched_env.BatchedAmphibiousEnv(num_envs, cfg, seed=seed, scenario=scenario, nthread=nthread)
    if level:
        for i in range(num_envs):
            set_quat(env, i, (1.0, 0.0, 0.0, 0.0))
    return env


def set_quat(env, i: int, quat) -> None:
    env.state[i, env._qpos][3:7] = quat


def set_joints(env, i: int, joint_pos) -> None:
    env.state[i, env._qpos][7:] = joint_pos


def quat_roll(angle: float) -> tuple:
    return (math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0)


def quat_pitch(angle: float) -> tuple:
    return (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)


def mjdata(env, i: int = 0, with_control: bool = True) -> mujoco.MjData:
    """An MjData holding env ``i``'s state (and last applied control), forwarded."""
    data = mujoco.MjData(env.model)
    mujoco.mj_setState(env.model, data, env.state[i], batched_env._STATE_SPEC)
    if with_control:
        mujoco.mj_setState(env.model, data, env._control[i, -1], batched_env._CONTROL_SPEC)
    mujoco.mj_forward(env.model, data)
    mujoco.mj_subtreeVel(env.model, data)
    return data


def com_velocity(env, i: int = 0) -> np.ndarray:
    """World-frame velocity of the whole robot's centre of mass."""
    return mjdata(env, i, with_control=False).subtree_linvel[env._trunk_id].copy()


def thruster_axis_world(model: mujoco.MjModel, data: mujoco.MjData, k: int) -> np.ndarray:
    """World direction of thruster ``k``'s thrust (its site's x axis)."""
    site = model.site(f"{spec.LEG_NAMES[k]}_thruster_site").id
    return data.site_xmat[site].reshape(3, 3)[:, 0].copy()


def zeros_action(env) -> np.ndarray:
    return np.zeros((env.num_envs, spec.NUM_ACTIONS))


def hand_fluid_wrench(
    s, v, w, rho: float = water.WATER_DENSITY_KG_M3, mu: float = water.WATER_VISCOSITY_PA_S
) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (11)-(12) for a box of full sizes ``s`` written out axis by axis (independent of
    water.paper_fluid_wrench): (force [N], torque [N m]) at body velocity ``v`` and rate ``w``."""
    sx, sy, sz = s
    d = (sx + sy + sz) / 3
    force = np.array(
        [
            -0.5 * rho * sy * sz * abs(v[0]) * v[0] - 3 * math.pi * mu * d * v[0],
            -0.5 * rho * sz * sx * abs(v[1]) * v[1] - 3 * math.pi * mu * d * v[1],
            -0.5 * rho * sx * sy * abs(v[2]) * v[2] - 3 * math.pi * mu * d * v[2],
        ]
    )
    torque = np.array(
        [
            -rho * sx * (sy**4 + sz**4) / 64 * abs(w[0]) * w[0] - math.pi * mu * d**3 * w[0],
            -rho * sy * (sz**4 + sx**4) / 64 * abs(w[1]) * w[1] - math.pi * mu * d**3 * w[1],
            -rho * sz * (sx**4 + sy**4) / 64 * abs(w[2]) * w[2] - math.pi * mu * d**3 * w[2],
        ]
    )
    return force, torque
