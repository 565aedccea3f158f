"""The shore world: a water surface, dry flat land, a slope and a deep floor (ROS-free: numpy and MuJoCo).

Geometry (world frame, x towards the water): dry flat land with its top at z = 0 for
x <= ``slope_start_x_m``, a plane slope going down at ``slope_angle_rad`` from there to the deep floor
``deep_depth_m`` below the water surface (``surface_height_m``, below the land so the flat part is dry).

Water forces replace MuJoCo's global inertia-box model (density and viscosity 0 in this world) and
the buoyancy actuator (control 0): each body gets, through ``xfrc_applied``,

- drag: the paper's eqs. (11)-(12) (:func:`apc_sim.water.paper_fluid_wrench`) on its equivalent inertia
  box, relative to the current, times the body's submerged fraction;
- buoyancy: a world-vertical force, ``buoyant force x volume share x submerged fraction``, applied at
  the body's centre of mass shifted by one offset common to all bodies, chosen so that the fully
  submerged robot gets exactly the open-water world's force and moment about its centre of mass
  (its buoyancy at the ``cob`` site). As bodies leave the water their share goes, so the centre of
  buoyancy and the righting moment change as the robot wades in.

A body's submerged fraction is the part of its equivalent inertia box's vertical extent (the box
projected on world z) below the surface, clipped to [0, 1]: continuous in depth, exact for an upright
box, linear in depth in between for a tilted one.

The forces are computed from the state at the start of each policy step and held over its 4 physics
substeps (a 50 Hz update); in open water MuJoCo recomputes the drag every substep (200 Hz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from apc_sim.water import equivalent_box_sizes

#: Half-widths of the static floor geoms [m] (the robot never gets near their edges).
_FLOOR_HALF_EXTENT_M = 50.0
#: Thickness of the slope's box [m] (only its top face is ever touched).
_SLOPE_THICKNESS_M = 0.2
#: The least height of a spawned trunk above the ground [m]: its feet clear it at the nominal pose.
SPAWN_CLEARANCE_M = 0.55


@dataclass
class ShoreConfig:
    """Where the water and the ground are. Dry land's top is at z = 0 (the pool world's floor height)."""

    surface_height_m: float = -0.1  # world z of the water surface; < 0 keeps the flat land dry
    slope_angle_rad: float = math.radians(17.0)  # the slope's descent angle, towards +x
    slope_start_x_m: float = 1.0  # dry flat land for x <= this, the slope beyond
    deep_depth_m: float = 2.0  # deep floor below the surface [m], deeper than the robot is tall
    spawn_x_m: float = 0.0  # world x of the trunk at spawn and reset (EnvConfig.spawn_height_m is its z)

    def validate(self, prefix: str = "shore.") -> None:
        """Raise ValueError on an invalid value, naming the field."""
        for name in ("surface_height_m", "slope_angle_rad", "slope_start_x_m", "deep_depth_m", "spawn_x_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)):
                raise ValueError(f"{prefix}{name} must be a finite number, got {value!r}")
        if not -5.0 <= self.surface_height_m < 0.0:
            raise ValueError(
                f"{prefix}surface_height_m must be in [-5, 0) m (below the dry land at 0), got {self.surface_height_m}"
            )
        if not math.radians(5.0) <= self.slope_angle_rad <= math.radians(45.0):
            raise ValueError(
                f"{prefix}slope_angle_rad must be in [5, 45] deg, got {math.degrees(self.slope_angle_rad)}"
            )
        if not abs(self.slope_start_x_m) <= 20.0:
            raise ValueError(f"{prefix}slope_start_x_m must be in [-20, 20] m, got {self.slope_start_x_m}")
        if not 1.0 <= self.deep_depth_m <= 20.0:
            raise ValueError(
                f"{prefix}deep_depth_m must be in [1, 20] m (deeper than the robot), got {self.deep_depth_m}"
            )
        if not abs(self.spawn_x_m) <= 40.0:
            raise ValueError(f"{prefix}spawn_x_m must be in [-40, 40] m (on the ground's extent), got {self.spawn_x_m}")

    def check_spawn(self, spawn_height_m: float, clearance_m: float = SPAWN_CLEARANCE_M) -> None:
        """ValueError unless a trunk spawned at (spawn_x_m, 0, spawn_height_m) is at least ``clearance_m``
        above the ground within 0.5 m of it along x (the nominal legs reach about 0.53 m down)."""
        ground = self.ground_under_spawn_m()
        if not spawn_height_m >= ground + clearance_m:
            raise ValueError(
                f"spawn_height_m {spawn_height_m} puts the robot into the shore's ground (at z = {ground:.3g} m "
                f"near x = {self.spawn_x_m} m): it must be at least {clearance_m} m above it"
            )

    def ground_under_spawn_m(self) -> float:
        """The highest ground [m] within 0.5 m along x of the spawn point (the robot's footprint)."""
        return float(ground_height_m(self, self.spawn_x_m + np.linspace(-0.5, 0.5, 11)).max())

    @property
    def deep_floor_z_m(self) -> float:
        """World z of the deep floor [m]."""
        return self.surface_height_m - self.deep_depth_m

    @property
    def slope_end_x_m(self) -> float:
        """World x where the slope meets the deep floor [m]."""
        return self.slope_start_x_m - self.deep_floor_z_m / math.tan(self.slope_angle_rad)

    @property
    def waterline_x_m(self) -> float:
        """World x where the water surface meets the slope [m]."""
        return self.slope_start_x_m - self.surface_height_m / math.tan(self.slope_angle_rad)


def ground_height_m(shore: ShoreConfig, x_m) -> np.ndarray:
    """World z [m] of the ground's top at world x ``x_m`` (land, slope or deep floor)."""
    x = np.asarray(x_m, float)
    slope_z = -(x - shore.slope_start_x_m) * math.tan(shore.slope_angle_rad)
    return np.clip(slope_z, shore.deep_floor_z_m, 0.0)


def floor_mjcf(shore: ShoreConfig) -> str:
    """The worldbody geoms of the shore's ground: deep floor (a plane named ``floor``), land and slope boxes."""
    shore.validate()
    half = _FLOOR_HALF_EXTENT_M
    deep_z, x0, angle = shore.deep_floor_z_m, shore.slope_start_x_m, shore.slope_angle_rad
    # Land: a box from the deep floor up to z = 0, ending at the slope's start.
    land = f'pos="{x0 - half / 2:.6g} 0 {deep_z / 2:.6g}" size="{half / 2:.6g} {half:.6g} {-deep_z / 2:.6g}"'
    # Slope: a thin box turned about y by the angle; its top face runs from (x0, 0) down past the deep
    # floor (the overshoot is below the plane, never reached).
    overshoot = 0.5
    length = -deep_z / math.sin(angle) + overshoot
    direction = np.array([math.cos(angle), 0.0, -math.sin(angle)])
    normal = np.array([math.sin(angle), 0.0, math.cos(angle)])
    centre = np.array([x0, 0.0, 0.0]) + 0.5 * length * direction - 0.5 * _SLOPE_THICKNESS_M * normal
    quat = (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)
    slope = (
        f'pos="{centre[0]:.12g} 0 {centre[2]:.12g}" quat="{" ".join(f"{q:.12g}" for q in quat)}" '
        f'size="{length / 2:.12g} {half:.6g} {_SLOPE_THICKNESS_M / 2:.6g}"'
    )
    common = 'contype="0" conaffinity="1"'
    return (
        f'<geom name="floor" type="plane" pos="0 0 {deep_z:.6g}" size="{half:.6g} {half:.6g} 0.1" {common}/>\n'
        f'    <geom name="shore_land" type="box" {land} {common}/>\n'
        f'    <geom name="shore_slope" type="box" {slope} {common}/>'
    )


# ----------------------------------------------------------------------------------------------
# Per-body constants of a model


def _geom_volume_m3(geom_type: int, size: np.ndarray) -> float:
    if geom_type == mujoco.mjtGeom.mjGEOM_BOX:
        return 8.0 * size[0] * size[1] * size[2]
    if geom_type == mujoco.mjtGeom.mjGEOM_SPHERE:
        return 4.0 / 3.0 * math.pi * size[0] ** 3
    if geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return math.pi * size[0] ** 2 * 2.0 * size[1] + 4.0 / 3.0 * math.pi * size[0] ** 3
    if geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return math.pi * size[0] ** 2 * 2.0 * size[1]
    if geom_type == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return 4.0 / 3.0 * math.pi * size[0] * size[1] * size[2]
    raise ValueError(f"no volume for geom type {geom_type}")


@dataclass
class BodyWaterModel:
    """Per-body constants of the water forces for one model: bodies 1..nbody-1 (all but the world)."""

    body_ids: np.ndarray  # (B,)
    box_sizes_m: np.ndarray  # (B, 3) equivalent inertia box full sizes (drag and submerged fraction)
    volume_share: np.ndarray  # (B,) the body's share of the robot's geom volume (sums to 1)

    def __post_init__(self) -> None:
        # Eqs. (11)-(12)'s geometric factors, force row then torque row: quadratic (times density) and
        # linear (times viscosity).
        s = self.box_sizes_m
        sj, sk = np.roll(s, -1, axis=-1), np.roll(s, -2, axis=-1)
        d = s.mean(axis=-1, keepdims=True)
        self.quadratic_coeff = np.stack([0.5 * sj * sk, s * (sj**4 + sk**4) / 64.0], axis=-2)  # (B, 2, 3)
        self.linear_coeff = np.stack([3.0 * np.pi * d, np.pi * d**3], axis=-2)  # (B, 2, 1)


def body_water_model(model: mujoco.MjModel) -> BodyWaterModel:
    """The bodies' inertia boxes and volume shares (from their geoms' analytic volumes)."""
    body_ids = np.arange(1, model.nbody)
    sizes = np.array([equivalent_box_sizes(model, int(b)) for b in body_ids])
    volume = np.zeros(model.nbody)
    for g in range(model.ngeom):
        body = int(model.geom_bodyid[g])
        if body > 0:
            volume[body] += _geom_volume_m3(int(model.geom_type[g]), model.geom_size[g])
    volume = volume[body_ids]
    if not volume.sum() > 0:
        raise ValueError("the robot's geoms have no volume")
    return BodyWaterModel(body_ids, sizes, volume / volume.sum())


# ----------------------------------------------------------------------------------------------
# Pure, batched functions (leading env axis N, body axis B)


def submerged_fractions(
    box_sizes_m: np.ndarray, com_z_m: np.ndarray, inertia_rot: np.ndarray, surface_height_m: float
) -> np.ndarray:
    """(N, B) fraction of each body's inertia box's vertical extent below the surface, in [0, 1].

    ``com_z_m`` (N, B) the bodies' centre-of-mass heights, ``inertia_rot`` (N, B, 3, 3) their inertia
    frames' rotations (columns = box axes in world). The extent is the box projected on world z.
    """
    half_height = 0.5 * np.einsum("nbk,bk->nb", np.abs(inertia_rot[..., 2, :]), box_sizes_m)
    bottom = com_z_m - half_height
    return np.clip((surface_height_m - bottom) / np.maximum(2.0 * half_height, 1e-9), 0.0, 1.0)


def box_fluid_wrench(
    box_sizes_m: np.ndarray, lin_vel: np.ndarray, ang_vel: np.ndarray, density, viscosity
) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (11)-(12), batched: (force [N], torque [N m]) (..., B, 3) in each body's inertia frame.

    ``lin_vel``, ``ang_vel`` (..., B, 3) the body's velocity relative to the water and its angular
    velocity, in its inertia frame; ``density``, ``viscosity`` scalars or (...,) arrays.
    """
    s = box_sizes_m
    sj, sk = np.roll(s, -1, axis=-1), np.roll(s, -2, axis=-1)
    rho = np.asarray(density, float)[..., None, None]
    mu = np.asarray(viscosity, float)[..., None, None]
    d = s.mean(axis=-1, keepdims=True)
    force = -0.5 * rho * sj * sk * np.abs(lin_vel) * lin_vel - 3.0 * np.pi * mu * d * lin_vel
    torque = -rho * s * (sj**4 + sk**4) / 64.0 * np.abs(ang_vel) * ang_vel - np.pi * mu * d**3 * ang_vel
    return force, torque


@dataclass
class BodyStates:
    """World-frame states of the bodies of N envs (B bodies: 1..nbody-1)."""

    com_pos_m: np.ndarray  # (N, B, 3) centres of mass (xipos)
    inertia_rot: np.ndarray  # (N, B, 3, 3) inertia frames (ximat)
    com_lin_vel_mps: np.ndarray  # (N, B, 3) velocity of the centre of mass
    ang_vel_radps: np.ndarray  # (N, B, 3) angular velocity
    cob_pos_m: np.ndarray  # (N, 3) the cob site (open water's centre of buoyancy)


class BodyStateReader:
    """Forward kinematics and body velocities of N configurations with MuJoCo's own routines
    (mj_kinematics, mj_comPos, mj_comVel), one env after another in a scratch MjData. (Faster than
    the same in batched numpy for any batch: numpy's stacked 3 x 3 products cost more than the calls.)"""

    def __init__(self, model: mujoco.MjModel, cob_site_id: int) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.cob_site_id = int(cob_site_id)
        self._root = int(model.body_rootid[1])

    def __call__(self, qpos: np.ndarray, qvel: np.ndarray) -> BodyStates:
        """The states of bodies 1..nbody-1 for qpos (N, nq), qvel (N, nv)."""
        model, data = self.model, self.data
        n, nb = qpos.shape[0], model.nbody - 1
        com = np.empty((n, nb, 3))
        rot = np.empty((n, nb, 9))
        cvel = np.empty((n, nb, 6))
        root_com = np.empty((n, 3))
        cob = np.empty((n, 3))
        # the arrays' views, fetched once: MjData's attributes make a new view at every access
        d_qpos, d_qvel, xipos, ximat = data.qpos, data.qvel, data.xipos, data.ximat
        d_cvel, subtree_com, site_xpos = data.cvel, data.subtree_com, data.site_xpos
        root, site = self._root, self.cob_site_id
        kinematics, com_pos, com_vel = mujoco.mj_kinematics, mujoco.mj_comPos, mujoco.mj_comVel
        for i in range(n):
            d_qpos[:] = qpos[i]
            d_qvel[:] = qvel[i]
            kinematics(model, data)
            com_pos(model, data)
            com_vel(model, data)
            com[i] = xipos[1:]
            rot[i] = ximat[1:]
            cvel[i] = d_cvel[1:]
            root_com[i] = subtree_com[root]
            cob[i] = site_xpos[site]
        ang = cvel[..., :3]
        # cvel's linear part is the velocity of the point at the root's subtree centre of mass
        lin = cvel[..., 3:] + np.cross(ang, com - root_com[:, None, :])
        return BodyStates(com, rot.reshape(n, nb, 3, 3), lin, ang, cob)


def water_wrenches(
    bodies: BodyWaterModel,
    states: BodyStates,
    buoyant_force_n: np.ndarray,
    density_kg_m3: np.ndarray,
    viscosity_pa_s: np.ndarray,
    current_mps,
    surface_height_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(force (N, B, 3) [N], torque (N, B, 3) [N m], submerged fraction (N, B)): world-frame wrenches
    at each body's centre of mass (what ``xfrc_applied`` takes) of drag and buoyancy.

    ``buoyant_force_n`` (N,) the fully submerged robot's buoyant force; ``density_kg_m3`` and
    ``viscosity_pa_s`` (N,) the water's (drag scale included); ``current_mps`` (3,) world frame.
    """
    rot = states.inertia_rot
    fraction = submerged_fractions(bodies.box_sizes_m, states.com_pos_m[..., 2], rot, surface_height_m)
    # (linear, angular) velocity rows relative to the water, into each inertia frame (row @ R = R^T v)
    motion = np.stack([states.com_lin_vel_mps - np.asarray(current_mps, float), states.ang_vel_radps], axis=-2)
    local = motion @ rot  # (N, B, 2, 3)
    rho = (np.asarray(density_kg_m3, float)[:, None] * fraction)[..., None, None]
    mu = (np.asarray(viscosity_pa_s, float)[:, None] * fraction)[..., None, None]
    drag = -(rho * bodies.quadratic_coeff * np.abs(local) + mu * bodies.linear_coeff) * local
    force = np.einsum("nbij,nbj->nbi", rot, drag[:, :, 0])
    torque = np.einsum("nbij,nbj->nbi", rot, drag[:, :, 1])
    # Buoyancy: every body's point is its centre of mass plus the offset that puts the volume-weighted
    # centroid of the points at the cob site, so fully submerged the total moment is open water's.
    share = bodies.volume_share
    lift = np.asarray(buoyant_force_n, float)[:, None] * share * fraction  # (N, B), world +z
    offset = states.cob_pos_m - np.einsum("b,nbk->nk", share, states.com_pos_m)  # (N, 3)
    force[..., 2] += lift
    # offset x (0, 0, lift)
    torque[..., 0] += offset[:, None, 1] * lift
    torque[..., 1] -= offset[:, None, 0] * lift
    return force, torque, fraction


@dataclass
class GeomBounds:
    """The robot's colliding geoms as spheres in their bodies' inertia frames (G geoms)."""

    body_index: np.ndarray  # (G,) index on the body axis B (body id - 1)
    offset_m: np.ndarray  # (G, 3) the geom's centre in its body's inertia frame
    radius_m: np.ndarray  # (G,) its bounding sphere's radius plus its contact margin


def geom_bounds(model: mujoco.MjModel) -> GeomBounds:
    """Bounding spheres of the geoms of bodies 1..nbody-1 that collide with anything (contype != 0)."""
    geoms = np.flatnonzero((model.geom_bodyid > 0) & (model.geom_contype != 0))
    body = model.geom_bodyid[geoms]
    # geom centre in the body frame, then in the inertia frame: R_i^T (p - ipos)
    irot = np.empty((geoms.size, 9))
    for k, b in enumerate(body):
        mujoco.mju_quat2Mat(irot[k], model.body_iquat[b])
    irot = irot.reshape(-1, 3, 3)
    offset = np.einsum("gji,gj->gi", irot, model.geom_pos[geoms] - model.body_ipos[body])
    return GeomBounds(body - 1, offset, model.geom_rbound[geoms] + model.geom_margin[geoms])


#: Slack of :func:`may_touch_ground` [m] on top of twice the fastest geom's travel in the horizon.
GROUND_SLACK_M = 0.05


def may_touch_ground(bounds: GeomBounds, states: BodyStates, shore: ShoreConfig, horizon_s: float) -> np.ndarray:
    """(N,) whether any colliding geom of the robot can reach the ground within ``horizon_s``.

    False only when the lowest bounding sphere is above the highest ground under the robot's x extent
    by more than twice the distance its fastest point covers at the current speeds in the horizon,
    plus :data:`GROUND_SLACK_M` (twice: speeds may grow during the horizon). The ground never rises
    with x, so its highest point under [x_lo, x_hi] is at x_lo.
    """
    b = bounds.body_index
    rot = states.inertia_rot[:, b]
    centre = states.com_pos_m[:, b] + np.einsum("ngij,gj->ngi", rot, bounds.offset_m)
    lever = np.linalg.norm(bounds.offset_m, axis=-1) + bounds.radius_m
    speed = (
        np.linalg.norm(states.com_lin_vel_mps[:, b], axis=-1)
        + np.linalg.norm(states.ang_vel_radps[:, b], axis=-1) * lever
    )
    reach = 2.0 * horizon_s * speed.max(axis=-1) + GROUND_SLACK_M
    lowest = (centre[..., 2] - bounds.radius_m).min(axis=-1)
    x_lo = (centre[..., 0] - bounds.radius_m).min(axis=-1) - reach
    return lowest - reach <= ground_height_m(shore, x_lo)


def robot_submerged_fraction(bodies: BodyWaterModel, fraction: np.ndarray) -> np.ndarray:
    """(N,) the whole robot's submerged fraction: the bodies' fractions weighted by volume share."""
    return np.clip(fraction @ bodies.volume_share, 0.0, 1.0)  # the shares' sum rounds to 1 +- 1 ulp
