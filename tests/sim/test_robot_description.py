"""The URDF and the frame tree (apc_sim.robot_description) against the simulator's compiled MuJoCo model.

The URDF is parsed back with ElementTree and its kinematics composed from its own joint origins and
axes only, so a wrong offset, axis, sign or order in the generator shows as a pose that differs from
MuJoCo's.
"""

import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from apc_common import robot_spec as spec
from apc_common import thrust_geometry as geometry
from apc_sim import model_builder
from apc_sim import robot_description as rd


@pytest.fixture(scope="module")
def model():
    return model_builder.build_model()


@pytest.fixture(scope="module")
def urdf(model):
    return ET.fromstring(rd.build_urdf(model))


def _floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()])


def _rpy_matrix(rpy) -> np.ndarray:
    """URDF's fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _axis_angle_matrix(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _quat_matrix(quat_wxyz) -> np.ndarray:
    matrix = np.zeros(9)
    mujoco.mju_quat2Mat(matrix, np.asarray(quat_wxyz, float))
    return matrix.reshape(3, 3)


def _urdf_link_poses(urdf, base_pos, base_rot, joint_angles: dict[str, float]) -> dict[str, tuple]:
    """Each link's (position, rotation matrix) in odom, composed from the URDF's joints alone."""
    poses = {spec.BASE_FRAME: (np.asarray(base_pos, float), base_rot)}
    joints = list(urdf.iter("joint"))
    while len(poses) < len(joints) + 1:
        progressed = False
        for joint in joints:
            parent, child = joint.find("parent").get("link"), joint.find("child").get("link")
            if parent not in poses or child in poses:
                continue
            origin = joint.find("origin")
            rot = _rpy_matrix(_floats(origin.get("rpy")))
            if joint.get("type") == "revolute":
                rot = rot @ _axis_angle_matrix(_floats(joint.find("axis").get("xyz")), joint_angles[joint.get("name")])
            parent_pos, parent_rot = poses[parent]
            poses[child] = (parent_pos + parent_rot @ _floats(origin.get("xyz")), parent_rot @ rot)
            progressed = True
        assert progressed, "the URDF's joints do not form one tree below base_link"
    return poses


def _random_configuration(model, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    qpos = model_builder.nominal_qpos(model)
    qpos[:3] = rng.uniform(-3, 3, 3)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    qpos[7:] = rng.uniform(spec.JOINT_LOWER_RAD, spec.JOINT_UPPER_RAD)
    return qpos


def _mujoco_frames(model, qpos) -> dict[str, tuple]:
    """Every URDF link's (position, rotation matrix) as MuJoCo's kinematics put it at ``qpos``."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    frames = {
        rd.link_name(model, b): (data.xpos[b].copy(), data.xmat[b].reshape(3, 3).copy()) for b in range(1, model.nbody)
    }
    frames[spec.IMU_FRAME] = (data.site_xpos[model.site("imu").id], data.site_xmat[model.site("imu").id].reshape(3, 3))
    for leg, thruster in zip(spec.LEG_NAMES, spec.THRUSTER_NAMES):
        site = model.site(f"{leg}_thruster_site").id
        frames[thruster] = (data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy())
        foot = model.geom(f"{leg}_foot").id
        frames[f"{leg}_foot"] = (data.geom_xpos[foot].copy(), data.geom_xmat[foot].reshape(3, 3).copy())
    return frames


def test_urdf_joints_names_order_limits_axes_and_offsets_are_the_models(model, urdf):
    revolute = [j for j in urdf.iter("joint") if j.get("type") == "revolute"]
    assert [j.get("name") for j in revolute] == list(spec.JOINT_NAMES)
    for k, joint in enumerate(revolute):
        mj = model.joint(joint.get("name"))
        body = int(mj.bodyid[0])
        assert joint.find("child").get("link") == rd.link_name(model, body)
        assert joint.find("parent").get("link") == rd.link_name(model, int(model.body_parentid[body]))
        limit = joint.find("limit")
        np.testing.assert_allclose([float(limit.get("lower")), float(limit.get("upper"))], mj.range, atol=1e-9)
        # (the MJCF writes the range with 6 significant digits)
        np.testing.assert_allclose(mj.range, [spec.JOINT_LOWER_RAD[k], spec.JOINT_UPPER_RAD[k]], atol=1e-5)
        assert float(limit.get("effort")) == spec.JOINT_TORQUE_LIMIT_NM[k]
        np.testing.assert_allclose(_floats(joint.find("axis").get("xyz")), mj.axis, atol=1e-12)
        origin = joint.find("origin")
        np.testing.assert_allclose(_floats(origin.get("xyz")), model.body_pos[body], atol=1e-9)
        np.testing.assert_allclose(
            _rpy_matrix(_floats(origin.get("rpy"))), _quat_matrix(model.body_quat[body]), atol=1e-9
        )
        assert float(joint.find("dynamics").get("damping")) == spec.JOINT_DAMPING_NMS_PER_RAD


def test_urdf_links_are_the_frames_and_the_masses_add_up(model, urdf):
    links = [link.get("name") for link in urdf.iter("link")]
    expected = {rd.link_name(model, b) for b in range(1, model.nbody)}
    expected |= {spec.IMU_FRAME, *spec.THRUSTER_NAMES, *(f"{leg}_foot" for leg in spec.LEG_NAMES)}
    assert len(links) == len(set(links)) and set(links) == expected
    assert spec.BASE_FRAME in links and spec.TRUNK_BODY not in links
    mass = sum(float(m.get("value")) for m in urdf.iter("mass"))
    assert mass == pytest.approx(geometry.TOTAL_MASS_KG, rel=1e-9)
    # every joint's child is a link, and each link but base_link is the child of exactly one joint
    children = [j.find("child").get("link") for j in urdf.iter("joint")]
    assert sorted(children) == sorted(set(links) - {spec.BASE_FRAME})


@pytest.mark.parametrize("seed", range(4))
def test_urdf_kinematics_put_every_link_where_mujoco_does(model, urdf, seed):
    qpos = _random_configuration(model, seed)
    angles = dict(zip(spec.JOINT_NAMES, qpos[7:]))
    poses = _urdf_link_poses(urdf, qpos[:3], _quat_matrix(qpos[3:7]), angles)
    frames = _mujoco_frames(model, qpos)
    assert set(poses) == set(frames)
    for name, (pos, rot) in frames.items():
        np.testing.assert_allclose(poses[name][0], pos, atol=1e-7, err_msg=name)
        np.testing.assert_allclose(poses[name][1], rot, atol=1e-7, err_msg=name)


@pytest.mark.parametrize("seed", range(4))
def test_frame_tree_transforms_compose_to_mujocos_poses(model, seed):
    tree = rd.FrameTree(model)
    qpos = _random_configuration(model, seed)
    translations, rotations = tree.moving_transforms(qpos)
    assert tree.moving_frames[0] == (spec.ODOM_FRAME, spec.BASE_FRAME)
    assert [child for _, child in tree.moving_frames[1:]] == [
        rd.link_name(model, model.joint(n).bodyid[0]) for n in spec.JOINT_NAMES
    ]
    poses = {spec.ODOM_FRAME: (np.zeros(3), np.eye(3))}
    edges = [(p, c, t, _quat_matrix(q)) for (p, c), t, q in zip(tree.moving_frames, translations, rotations)]
    edges += [(j.parent, j.child, np.array(j.xyz_m), _quat_matrix(j.quat_wxyz)) for j in tree.fixed]
    for parent, child, translation, rot in edges:  # parents come first in both lists
        parent_pos, parent_rot = poses[parent]
        poses[child] = (parent_pos + parent_rot @ translation, parent_rot @ rot)
    frames = _mujoco_frames(model, qpos)
    assert set(poses) - {spec.ODOM_FRAME} == set(frames)
    for name, (pos, rot) in frames.items():
        np.testing.assert_allclose(poses[name][0], pos, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(poses[name][1], rot, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(np.linalg.norm(rotations, axis=1), 1.0, atol=1e-12)


def test_thruster_frames_are_the_wrench_models_mounts_and_axes(model):
    fixed = {j.child: j for j in rd.fixed_joints(model)}
    for k, (leg, thruster) in enumerate(zip(spec.LEG_NAMES, spec.THRUSTER_NAMES)):
        joint = fixed[thruster]
        assert joint.parent == f"{leg}_thigh"
        np.testing.assert_allclose(joint.xyz_m, geometry.THRUSTER_POS_IN_THIGH_M[k], atol=1e-9)
        # the frame's x axis is the thrust axis (the MJCF stores the quaternion to 6 digits)
        np.testing.assert_allclose(_quat_matrix(joint.quat_wxyz)[:, 0], geometry.THRUSTER_AXIS_IN_THIGH[k], atol=2e-6)
    assert fixed[spec.IMU_FRAME].parent == spec.BASE_FRAME


@pytest.mark.parametrize("seed", range(3))
def test_quat_to_rpy_round_trips(seed):
    quat = np.random.default_rng(seed).normal(size=4)
    quat /= np.linalg.norm(quat)
    np.testing.assert_allclose(_rpy_matrix(rd.quat_wxyz_to_rpy(quat)), _quat_matrix(quat), atol=1e-12)


def test_the_plants_urdf_carries_its_masses():
    from apc_sim.env_config import PlantVariation
    from apc_sim.simulator import Simulator, make_sim_env_config

    sim = Simulator(make_sim_env_config(plant_variation=PlantVariation(mass_scale=1.5)))
    try:
        urdf = ET.fromstring(rd.build_urdf(sim.model))
    finally:
        sim.close()
    mass = sum(float(m.get("value")) for m in urdf.iter("mass"))
    assert mass == pytest.approx(1.5 * geometry.TOTAL_MASS_KG, rel=1e-9)
