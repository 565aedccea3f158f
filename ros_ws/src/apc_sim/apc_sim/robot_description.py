"""The robot description (URDF) and the frame tree, read from the compiled MuJoCo model; ROS-free.

One source of truth: :mod:`apc_sim.model_builder` builds the MJCF from :mod:`apc_common.robot_spec`,
MuJoCo compiles it, and everything here is read back from that compiled model (body offsets, joint
axes and ranges, actuator force limits, damping, masses and inertias, geometry), so the URDF and the
simulated robot cannot disagree. Run ``python -m apc_sim.robot_description > robot.urdf`` to see it.

Frames (each a URDF link; ``tests/sim/test_robot_description.py`` checks them against MuJoCo):

- ``base_link``: the trunk body (the free joint's frame; ``odom -> base_link`` is the robot's pose);
- ``<leg>_hip``, ``<leg>_thigh``, ``<leg>_calf``: the leg bodies, children of the revolute joints
  ``<leg>_hip_joint``, ``<leg>_thigh_joint``, ``<leg>_calf_joint`` (robot_spec.JOINT_NAMES);
- fixed frames: ``imu_link`` (the imu site, on the trunk), ``<leg>_thruster`` (the thruster site on
  the thigh; its x axis is the thrust axis, + = the direction a positive thrust pushes the robot) and
  ``<leg>_foot`` (the centre of the foot sphere, on the calf).

The URDF has visuals (capsules become a cylinder with a sphere at each end: URDF has no capsule) and
inertials, no collisions (MuJoCo simulates the contacts). A joint's ``<limit velocity>`` is 0: the
model has no velocity limit, and URDF has no way to say so.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np

from apc_common import observation
from apc_common import robot_spec as spec

#: The MuJoCo site of each fixed frame on a body, and the foot geoms whose centres are frames too.
_SITE_FRAMES: dict[str, str] = {
    "imu": spec.IMU_FRAME,
    **{f"{leg}_thruster_site": name for leg, name in zip(spec.LEG_NAMES, spec.THRUSTER_NAMES)},
}
_FOOT_GEOMS: dict[str, str] = {f"{leg}_foot": f"{leg}_foot" for leg in spec.LEG_NAMES}
#: URDF material of each geom: thruster housings orange, the trunk light grey, the legs dark grey.
_MATERIALS: dict[str, tuple[float, float, float, float]] = {
    "trunk": (0.75, 0.75, 0.78, 1.0),
    "leg": (0.25, 0.25, 0.28, 1.0),
    "thruster": (0.95, 0.5, 0.1, 1.0),
}


@dataclass(frozen=True)
class FrameJoint:
    """One edge of the frame tree: the ``child`` frame's pose in ``parent`` at joint angle 0."""

    name: str  # the URDF joint's name (robot_spec.JOINT_NAMES for the revolute ones)
    parent: str
    child: str
    xyz_m: tuple[float, float, float]  # the child's origin in the parent frame
    quat_wxyz: tuple[float, float, float, float]  # the child's orientation in the parent frame
    axis: tuple[float, float, float] | None = None  # revolute: the rotation axis in the child frame
    lower_rad: float = 0.0
    upper_rad: float = 0.0
    effort_nm: float = 0.0
    damping_nms_per_rad: float = 0.0

    @property
    def fixed(self) -> bool:
        """Whether the joint is fixed (no axis): its transform never changes."""
        return self.axis is None


def link_name(model: mujoco.MjModel, body_id: int) -> str:
    """The frame (URDF link) name of a MuJoCo body: ``base_link`` for the trunk, else the body's name."""
    name = model.body(body_id).name
    return spec.BASE_FRAME if name == spec.TRUNK_BODY else name


def _tuple(values) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


def revolute_joints(model: mujoco.MjModel) -> list[FrameJoint]:
    """The 12 leg joints in robot_spec.JOINT_NAMES order, as the compiled model defines them."""
    effort = {
        int(model.actuator_trnid[a, 0]): float(model.actuator_forcerange[a, 1])
        for a in range(model.nu)
        if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)
    }
    joints = []
    for name in spec.JOINT_NAMES:
        joint = model.joint(name)
        body = int(joint.bodyid[0])
        if np.any(model.jnt_pos[joint.id]):
            raise ValueError(f"joint {name} is not at its body's origin: a URDF joint origin cannot express it")
        joints.append(
            FrameJoint(
                name=name,
                parent=link_name(model, int(model.body_parentid[body])),
                child=link_name(model, body),
                xyz_m=_tuple(model.body_pos[body]),
                quat_wxyz=_tuple(model.body_quat[body]),
                axis=_tuple(model.jnt_axis[joint.id]),
                lower_rad=float(model.jnt_range[joint.id, 0]),
                upper_rad=float(model.jnt_range[joint.id, 1]),
                effort_nm=effort.get(joint.id, 0.0),
                damping_nms_per_rad=float(model.dof_damping[model.jnt_dofadr[joint.id]]),
            )
        )
    return joints


def fixed_joints(model: mujoco.MjModel) -> list[FrameJoint]:
    """The fixed frames: imu_link and the 4 thruster frames (sites), the 4 feet (foot geoms)."""
    joints = []
    for site, frame in _SITE_FRAMES.items():
        s = model.site(site)
        joints.append(
            FrameJoint(
                f"{frame}_joint",
                link_name(model, int(s.bodyid[0])),
                frame,
                _tuple(s.pos),
                _tuple(s.quat),
            )
        )
    for geom, frame in _FOOT_GEOMS.items():
        g = model.geom(geom)
        joints.append(
            FrameJoint(f"{frame}_joint", link_name(model, int(g.bodyid[0])), frame, _tuple(g.pos), _tuple(g.quat))
        )
    return joints


def frame_joints(model: mujoco.MjModel) -> list[FrameJoint]:
    """Every edge of the frame tree below base_link: the revolute joints, then the fixed ones."""
    return revolute_joints(model) + fixed_joints(model)


# ----------------------------------------------------------------------------------------------
# URDF
def quat_wxyz_to_rpy(quat_wxyz) -> tuple[float, float, float]:
    """URDF's roll, pitch, yaw [rad] (R = Rz(yaw) Ry(pitch) Rx(roll)) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    roll, pitch = observation.roll_pitch(np.array([w, x, y, z]))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return float(roll), float(pitch), yaw


def _fmt(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _origin(parent: ET.Element, xyz, quat_wxyz) -> None:
    ET.SubElement(parent, "origin", xyz=_fmt(xyz), rpy=_fmt(quat_wxyz_to_rpy(quat_wxyz)))


def _material_of(model: mujoco.MjModel, geom_id: int) -> str:
    if "thruster" in model.geom(geom_id).name:
        return "thruster"
    return "trunk" if model.body(int(model.geom_bodyid[geom_id])).name == spec.TRUNK_BODY else "leg"


def _visuals(link: ET.Element, model: mujoco.MjModel, geom_id: int) -> None:
    """The URDF visuals of one geom (a capsule: a cylinder and two spheres)."""
    kind, size = mujoco.mjtGeom(int(model.geom_type[geom_id])), model.geom_size[geom_id]
    pos, quat = model.geom_pos[geom_id], model.geom_quat[geom_id]
    material = _material_of(model, geom_id)
    shapes: list[tuple[str, dict, np.ndarray]] = []
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        shapes.append(("box", {"size": _fmt(2 * size)}, pos))
    elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        shapes.append(("sphere", {"radius": _fmt(size[:1])}, pos))
    elif kind in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
        shapes.append(("cylinder", {"radius": _fmt(size[:1]), "length": _fmt([2 * size[1]])}, pos))
        if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis = np.zeros(3)
            mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, float(size[1])]), quat)
            shapes += [("sphere", {"radius": _fmt(size[:1])}, pos + sign * axis) for sign in (1.0, -1.0)]
    else:
        raise ValueError(f"geom {geom_id} of type {kind} has no URDF shape here")
    for shape, attributes, centre in shapes:
        visual = ET.SubElement(link, "visual")
        _origin(visual, centre, quat)
        ET.SubElement(ET.SubElement(visual, "geometry"), shape, **attributes)
        ET.SubElement(visual, "material", name=material)


def _inertial(link: ET.Element, model: mujoco.MjModel, body_id: int) -> None:
    inertial = ET.SubElement(link, "inertial")
    _origin(inertial, model.body_ipos[body_id], model.body_iquat[body_id])
    ET.SubElement(inertial, "mass", value=_fmt([model.body_mass[body_id]]))
    ixx, iyy, izz = (f"{float(v):.9g}" for v in model.body_inertia[body_id])
    ET.SubElement(inertial, "inertia", ixx=ixx, iyy=iyy, izz=izz, ixy="0", ixz="0", iyz="0")


def _urdf_joint(robot: ET.Element, joint: FrameJoint) -> None:
    element = ET.SubElement(robot, "joint", name=joint.name, type="fixed" if joint.fixed else "revolute")
    _origin(element, joint.xyz_m, joint.quat_wxyz)
    ET.SubElement(element, "parent", link=joint.parent)
    ET.SubElement(element, "child", link=joint.child)
    if not joint.fixed:
        ET.SubElement(element, "axis", xyz=_fmt(joint.axis))
        ET.SubElement(
            element,
            "limit",
            lower=_fmt([joint.lower_rad]),
            upper=_fmt([joint.upper_rad]),
            effort=_fmt([joint.effort_nm]),
            velocity="0",
        )
        ET.SubElement(element, "dynamics", damping=_fmt([joint.damping_nms_per_rad]))


def model_name(model: mujoco.MjModel) -> str:
    """The MJCF's model name (MuJoCo stores it first in its name buffer)."""
    return bytes(model.names).split(b"\0", 1)[0].decode()


def build_urdf(model: mujoco.MjModel | None = None) -> str:
    """The URDF of the compiled model (default: :func:`apc_sim.model_builder.build_model`'s) as a string.

    Pass the simulator's own model to describe the plant it runs (a plant variation scales the masses).
    """
    if model is None:
        from apc_sim.model_builder import build_model

        model = build_model()
    robot = ET.Element("robot", name=model_name(model))
    for material, rgba in _MATERIALS.items():
        ET.SubElement(ET.SubElement(robot, "material", name=material), "color", rgba=_fmt(rgba))
    for body_id in range(1, model.nbody):  # body 0 is the world
        link = ET.SubElement(robot, "link", name=link_name(model, body_id))
        for geom_id in np.flatnonzero(model.geom_bodyid == body_id):
            _visuals(link, model, int(geom_id))
        _inertial(link, model, body_id)
    for joint in fixed_joints(model):
        ET.SubElement(robot, "link", name=joint.child)
    for joint in frame_joints(model):
        _urdf_joint(robot, joint)
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


# ----------------------------------------------------------------------------------------------
# The frame tree's transforms at a configuration
def _hamilton_tensor() -> np.ndarray:
    """H with (a b)_i = H_ijk a_j b_k for quaternions in (w, x, y, z) order (one einsum per product)."""
    tensor = np.zeros((4, 4, 4))
    # (i, j, k, sign): the 16 terms of the Hamilton product.
    terms = (
        (0, 0, 0, 1), (0, 1, 1, -1), (0, 2, 2, -1), (0, 3, 3, -1),
        (1, 0, 1, 1), (1, 1, 0, 1), (1, 2, 3, 1), (1, 3, 2, -1),
        (2, 0, 2, 1), (2, 1, 3, -1), (2, 2, 0, 1), (2, 3, 1, 1),
        (3, 0, 3, 1), (3, 1, 2, 1), (3, 2, 1, -1), (3, 3, 0, 1),
    )  # fmt: skip
    for i, j, k, sign in terms:
        tensor[i, j, k] = sign
    return tensor


_HAMILTON = _hamilton_tensor()
#: conj(a) b = _CONJUGATE_HAMILTON_ijk a_j b_k (the conjugation folded into the tensor).
_CONJUGATE_HAMILTON = _HAMILTON * np.array([1.0, -1.0, -1.0, -1.0])[None, :, None]


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a b of quaternions (..., 4) in (w, x, y, z) order."""
    return np.einsum("ijk,...j,...k->...i", _HAMILTON, a, b)


class FrameTree:
    """The transforms of the frame tree at a configuration, from MuJoCo's forward kinematics.

    ``moving_transforms(qpos)`` gives ``odom -> base_link`` (the trunk in the world) and, for each
    revolute joint, its parent link -> child link, computed from the body poses MuJoCo's kinematics
    produce; the fixed joints' transforms never change (:attr:`fixed`).
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self._data = mujoco.MjData(model)
        self.revolute = revolute_joints(model)
        self.fixed = fixed_joints(model)
        #: (parent, child) frame names of moving_transforms' rows: odom -> base_link first.
        self.moving_frames: list[tuple[str, str]] = [(spec.ODOM_FRAME, spec.BASE_FRAME)] + [
            (j.parent, j.child) for j in self.revolute
        ]
        # Row 0 is the trunk in the world body (odom), the others each leg body in its parent body.
        trunk = model.body(spec.TRUNK_BODY).id
        self._child = np.array([trunk] + [model.joint(j.name).bodyid[0] for j in self.revolute], dtype=int)
        self._parent = model.body_parentid[self._child].astype(int)
        # MjData's arrays, fetched once: each attribute access builds a new numpy view.
        data = self._data
        self._qpos, self._xpos, self._xquat = data.qpos, data.xpos, data.xquat
        self._xmat = data.xmat.reshape(-1, 3, 3)

    def moving_transforms(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Translations (13, 3) [m] and rotations (13, 4) (w, x, y, z) of :attr:`moving_frames` at ``qpos``
        (the model's qpos: the free joint's position and quaternion, then the joint angles)."""
        self._qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self._data)
        parent, child, xpos, xquat = self._parent, self._child, self._xpos, self._xquat
        # each child in its parent: p = R_parent^T (x_child - x_parent), q = conj(q_parent) q_child
        translations = np.einsum("nji,nj->ni", self._xmat[parent], xpos[child] - xpos[parent])
        rotations = np.einsum("ijk,nj,nk->ni", _CONJUGATE_HAMILTON, xquat[parent], xquat[child])
        return translations, rotations


if __name__ == "__main__":
    print(build_urdf(), end="")
