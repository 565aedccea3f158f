"""Water: MuJoCo's inertia-box fluid model (the paper's eqs. 11-12), buoyancy and a uniform current.

MuJoCo's default fluid model computes, per body, from its equivalent inertia box of full sizes s:
density force_i = -1/2 rho s_j s_k |v_i| v_i, density torque_i = -1/64 rho s_i (s_j^4 + s_k^4) |w_i| w_i,
viscous force_i = -3 pi mu d v_i, viscous torque_i = -pi mu d^3 w_i (d = mean of s), with v the body's
velocity relative to the medium (``opt.wind``). That is exactly the paper's eqs. (11)-(12). MuJoCo has
no buoyancy, so we add a world-vertical force at a centre of buoyancy above the centre of mass: the
robot is (about) neutrally buoyant and gets a righting moment.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from apc_common import robot_spec as spec

WATER_DENSITY_KG_M3 = 1000.0
WATER_VISCOSITY_PA_S = 0.0009  # ~25 degC


@dataclass
class WaterConfig:
    """The medium the robot is in. ``enabled=False`` is land: no fluid forces, no buoyancy."""

    enabled: bool = True
    density_kg_m3: float = WATER_DENSITY_KG_M3
    viscosity_pa_s: float = WATER_VISCOSITY_PA_S
    buoyancy_ratio: float = 1.0  # buoyant force / weight; 1.0 = neutral
    cob_above_com_m: float = spec.METACENTRIC_HEIGHT_M  # gives the righting moment
    current_mps: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))  # world frame

    def validate(self) -> None:
        """Raise ValueError on a physically meaningless configuration."""
        if not self.density_kg_m3 >= 0:
            raise ValueError(f"water density must be >= 0 kg/m^3, got {self.density_kg_m3}")
        if not self.viscosity_pa_s >= 0:
            raise ValueError(f"water viscosity must be >= 0 Pa s, got {self.viscosity_pa_s}")
        if not self.buoyancy_ratio >= 0:
            raise ValueError(f"buoyancy ratio must be >= 0, got {self.buoyancy_ratio}")
        if not np.all(np.isfinite(self.current_mps)) or len(self.current_mps) != 3:
            raise ValueError(f"water current must be 3 finite numbers [m/s], got {self.current_mps}")


def apply_medium(model: mujoco.MjModel, water: WaterConfig, nominal_qpos: np.ndarray) -> float:
    """Configure ``model`` for the medium and return the buoyancy actuator's control [N].

    Places the centre-of-buoyancy site ``cob_above_com_m`` above the whole robot's centre of mass at
    the nominal pose (so at rest forces and moments balance).
    """
    water.validate()
    if not water.enabled:
        model.opt.density = 0.0
        model.opt.viscosity = 0.0
        model.opt.wind[:] = 0.0
        return 0.0
    model.opt.density = water.density_kg_m3
    model.opt.viscosity = water.viscosity_pa_s
    model.opt.wind[:] = water.current_mps
    data = mujoco.MjData(model)
    data.qpos[:] = nominal_qpos
    mujoco.mj_forward(model, data)
    trunk = model.body("trunk").id
    com_world = data.subtree_com[trunk]
    trunk_rot = data.xmat[trunk].reshape(3, 3)
    com_in_trunk = trunk_rot.T @ (com_world - data.xpos[trunk])
    model.site_pos[model.site("cob").id] = com_in_trunk + np.array([0.0, 0.0, water.cob_above_com_m])
    return buoyant_force_n(model, water)


def weight_n(model: mujoco.MjModel) -> float:
    """The whole robot's weight [N] (its mass as ``model`` has it)."""
    return float(model.body_subtreemass[model.body("trunk").id] * -model.opt.gravity[2])


def buoyant_force_n(model: mujoco.MjModel, water: WaterConfig) -> float:
    """The buoyancy actuator's control for ``model``: ``buoyancy_ratio`` x the robot's weight [N], 0 on land."""
    if not water.enabled:
        return 0.0
    return water.buoyancy_ratio * weight_n(model)


def scale_fluid(model: mujoco.MjModel, drag_scale: float) -> None:
    """Scale every fluid force and torque of ``model`` by ``drag_scale`` (the medium's density and
    viscosity: eqs. 11-12 are linear in both)."""
    model.opt.density *= drag_scale
    model.opt.viscosity *= drag_scale


def equivalent_box_sizes(model: mujoco.MjModel, body_id: int) -> np.ndarray:
    """Full sizes s (x, y, z) [m] of the box with the body's mass and principal inertia (MuJoCo's rule)."""
    mass = model.body_mass[body_id]
    inertia = model.body_inertia[body_id]
    sizes = np.empty(3)
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        sizes[i] = np.sqrt(max(inertia[j] + inertia[k] - inertia[i], 1e-12) / mass * 6.0)
    return sizes


def paper_fluid_wrench(
    sizes: np.ndarray, lin_vel: np.ndarray, ang_vel: np.ndarray, density: float, viscosity: float
) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (11)-(12) of the paper in the body's inertia frame: (force [N], torque [N m])."""
    force = np.empty(3)
    torque = np.empty(3)
    d = sizes.mean()
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        force[i] = -0.5 * density * sizes[j] * sizes[k] * abs(lin_vel[i]) * lin_vel[i]
        torque[i] = -density * sizes[i] * (sizes[j] ** 4 + sizes[k] ** 4) / 64.0 * abs(ang_vel[i]) * ang_vel[i]
    force += -3.0 * np.pi * viscosity * d * lin_vel
    torque += -np.pi * viscosity * d**3 * ang_vel
    return force, torque
