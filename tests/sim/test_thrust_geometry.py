"""The numpy wrench model (apc_common.thrust_geometry) against the simulator's own MuJoCo model."""

import mujoco
import numpy as np
import pytest

from apc_common import robot_spec as spec
from apc_common import thrust_geometry as geometry
from apc_sim import model_builder
from apc_sim.force_envelope import MujocoWrench
from apc_sim.water import WaterConfig, apply_medium


def _mujoco_pose(joint_pos_rad):
    model = model_builder.build_model()
    data = mujoco.MjData(model)
    data.qpos[:] = model_builder.nominal_qpos(model)
    data.qpos[:3], data.qpos[3:7], data.qpos[7:] = 0.0, (1.0, 0.0, 0.0, 0.0), joint_pos_rad
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    return model, data


@pytest.mark.parametrize("seed", range(5))
def test_thruster_frames_and_centre_of_mass_match_mujoco(seed):
    q = spec.NOMINAL_JOINT_POS_RAD + np.random.default_rng(seed).uniform(-1.5, 1.5, spec.NUM_JOINTS)
    model, data = _mujoco_pose(q)
    frames = geometry.leg_frames(q)
    for k, leg in enumerate(spec.LEG_NAMES):
        site = model.site(f"{leg}_thruster_site").id
        np.testing.assert_allclose(frames.thruster_pos_m[k], data.site_xpos[site], atol=1e-9)
        # the MJCF stores the site's quaternion with 6 significant digits
        np.testing.assert_allclose(frames.thruster_axis[k], data.site_xmat[site].reshape(3, 3)[:, 0], atol=2e-6)
    trunk = model.body(spec.TRUNK_BODY).id
    np.testing.assert_allclose(frames.com_m, data.subtree_com[trunk], atol=1e-9)
    assert geometry.TOTAL_MASS_KG == pytest.approx(model.body_subtreemass[trunk], rel=1e-12)


def test_centre_of_buoyancy_is_where_the_simulator_puts_it():
    model = model_builder.build_model()
    apply_medium(model, WaterConfig(), model_builder.nominal_qpos(model))
    np.testing.assert_allclose(geometry.CENTRE_OF_BUOYANCY_M, model.site_pos[model.site("cob").id], atol=1e-6)


def test_wrench_matches_mujoco_kinematics_and_jacobian_matches_finite_differences():
    rng = np.random.default_rng(7)
    q = spec.NOMINAL_JOINT_POS_RAD + rng.uniform(-1.0, 1.0, spec.NUM_JOINTS)
    thrusts, health = rng.uniform(-40, 50, 4), np.array([1.0, 0.5, 1.0, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    frames = geometry.leg_frames(q)
    wrench = geometry.thrust_wrench_matrix(frames) @ (thrusts * health) + geometry.hydrostatic_wrench(frames, up)
    np.testing.assert_allclose(wrench, MujocoWrench()(q, thrusts, health), atol=1e-3)

    tilted_up = np.array([0.1, -0.2, 0.97]) / np.linalg.norm([0.1, -0.2, 0.97])

    def total(pose):
        fr = geometry.leg_frames(pose)
        return geometry.thrust_wrench_matrix(fr) @ thrusts + geometry.hydrostatic_wrench(fr, tilted_up)

    analytic = geometry.wrench_jacobian(frames, thrusts, tilted_up)
    numeric = np.zeros_like(analytic)
    for column, joint in enumerate(np.concatenate([geometry.HIP_INDEX, geometry.THIGH_INDEX])):
        step = np.zeros(spec.NUM_JOINTS)
        step[joint] = 1e-6
        numeric[:, column] = (total(q + step) - total(q - step)) / 2e-6
    np.testing.assert_allclose(analytic, numeric, atol=1e-6)


def test_batched_frames_equal_one_by_one():
    q = np.random.default_rng(3).uniform(-1.0, 1.0, (6, spec.NUM_JOINTS))
    batched = geometry.leg_frames(q)
    for i, pose in enumerate(q):
        single = geometry.leg_frames(pose)
        np.testing.assert_array_equal(batched.com_m[i], single.com_m)
        np.testing.assert_array_equal(batched.thruster_axis[i], single.thruster_axis)
