"""apc_common.leg_statics against MuJoCo: foot positions, and the ground's forces on the feet recovered
from the joint torques that hold them (MuJoCo's own statics), at random poses and trunk attitudes."""

import mujoco
import numpy as np
import pytest

from apc_common import leg_statics
from apc_common import robot_spec as spec
from apc_common import thrust_geometry as geometry
from apc_sim import model_builder


def _posed(seed: int):
    rng = np.random.default_rng(seed)
    model = model_builder.build_model()
    data = mujoco.MjData(model)
    data.qpos[:] = model_builder.nominal_qpos(model)
    data.qpos[7:] += rng.uniform(-0.4, 0.4, spec.NUM_JOINTS)
    quat = rng.normal(size=4)
    data.qpos[3:7] = quat / np.linalg.norm(quat)
    mujoco.mj_forward(model, data)
    return rng, model, data


@pytest.mark.parametrize("seed", range(5))
def test_foot_positions_match_mujoco(seed):
    _, model, data = _posed(seed)
    trunk = model.body(spec.TRUNK_BODY).id
    rot, origin = data.xmat[trunk].reshape(3, 3), data.xpos[trunk]
    joints = data.qpos[7:]
    feet = leg_statics.foot_positions_m(geometry.leg_frames(joints), joints)
    for k, leg in enumerate(spec.LEG_NAMES):
        expected = rot.T @ (data.geom_xpos[model.geom(f"{leg}_foot").id] - origin)
        np.testing.assert_allclose(feet[k], expected, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_ground_forces_from_the_torques_that_hold_them(seed):
    """Forces at the four feet and gravity on the links, balanced by joint torques at rest: the torques
    give the forces back (trunk frame), and their sum along the world's up."""
    rng, model, data = _posed(seed)
    trunk = model.body(spec.TRUNK_BODY).id
    rot = data.xmat[trunk].reshape(3, 3)
    forces_world = rng.uniform(-60.0, 60.0, (4, 3)) + np.array([0.0, 0.0, 100.0])
    applied = np.zeros(model.nv)
    for k, leg in enumerate(spec.LEG_NAMES):
        foot = data.geom_xpos[model.geom(f"{leg}_foot").id]
        mujoco.mj_applyFT(model, data, forces_world[k], np.zeros(3), foot, model.body(f"{leg}_calf").id, applied)
    # at rest: actuator torque + generalised foot forces - gravity bias = 0 on the leg joints
    torque = data.qfrc_bias[6:] - applied[6:]
    up_body = rot.T @ np.array([0.0, 0.0, 1.0])
    recovered = leg_statics.ground_forces_n(data.qpos[7:], torque, up_body)
    np.testing.assert_allclose(recovered, forces_world @ rot, atol=0.01)  # rows: R^T f
    support = leg_statics.support_force_n(data.qpos[7:], torque, up_body)
    assert support == pytest.approx(forces_world[:, 2].sum(), abs=0.01)


def test_medium_from_support():
    weight = geometry.WEIGHT_N
    fractions = leg_statics.submerged_fraction_from_support(np.array([weight, 0.5 * weight, 0.0, -10.0, 1.2 * weight]))
    np.testing.assert_allclose(fractions, [0.0, 0.5, 1.0, 1.0, 0.0])


def test_medium_removes_the_legs_own_weight_under_water():
    """Fully submerged and swimming, the joints hold no weight, yet the support computed in air counts
    the legs' weight (N = N_l): that is s = 1, not 1 - N_l / W."""
    weight, legs = geometry.WEIGHT_N, 80.0
    assert leg_statics.submerged_fraction_from_support(legs, legs) == pytest.approx(1.0)
    assert leg_statics.submerged_fraction_from_support(weight, legs) == pytest.approx(0.0)  # on land
    # half under: the ground carries W / 2, and the torques' support in air adds the half of the legs'
    # weight that their buoyancy carries
    in_air = weight / 2 + 0.5 * legs
    assert leg_statics.submerged_fraction_from_support(in_air, legs) == pytest.approx(0.5)
