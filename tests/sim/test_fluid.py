"""MuJoCo's inertia-box fluid forces are the paper's eqs. (11)-(12) (checked within 1 %)."""

import math

import mujoco
import numpy as np
import pytest

from apc_sim import model_builder, water

from ._simutil import hand_fluid_wrench

RHO, MU = water.WATER_DENSITY_KG_M3, water.WATER_VISCOSITY_PA_S
BOX = np.array([0.8, 0.28, 0.18])  # full sizes, the trunk's


def _box_model(current=(0.0, 0.0, 0.0)) -> mujoco.MjModel:
    hx, hy, hz = BOX / 2
    return mujoco.MjModel.from_xml_string(f"""
<mujoco>
  <option density="{RHO}" viscosity="{MU}" wind="{current[0]} {current[1]} {current[2]}" gravity="0 0 0"/>
  <worldbody>
    <body name="box"><freejoint/><geom type="box" size="{hx} {hy} {hz}" mass="30"/></body>
  </worldbody>
</mujoco>""")


def _rotation(quat):
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, float))
    return mat.reshape(3, 3)


@pytest.mark.parametrize(
    "v_body, w_body",
    [
        ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        ((0.3, -0.7, 0.2), (0.0, 0.0, 0.0)),
        ((0.0, 0.0, 0.0), (1.5, -0.4, 0.8)),
        ((-0.6, 0.25, -1.1), (-0.9, 2.0, 0.3)),
    ],
)
def test_box_drag_matches_eqs_11_12(v_body, w_body):
    """A free box moving at a known body-frame velocity: qfrc_fluid = eqs. (11)-(12) within 1 %."""
    model = _box_model()
    data = mujoco.MjData(model)
    quat = np.array([0.8, 0.2, -0.3, 0.4]) / np.linalg.norm([0.8, 0.2, -0.3, 0.4])
    rot = _rotation(quat)
    data.qpos[3:7] = quat
    data.qvel[:3] = rot @ np.array(v_body)  # free joint: world linear velocity ...
    data.qvel[3:6] = w_body  # ... and body-frame angular velocity
    mujoco.mj_forward(model, data)

    np.testing.assert_allclose(water.equivalent_box_sizes(model, 1), BOX, rtol=1e-9)
    force_body = rot.T @ data.qfrc_fluid[:3]
    torque_body = data.qfrc_fluid[3:6]
    exp_force, exp_torque = hand_fluid_wrench(BOX, v_body, w_body)
    scale_f = max(np.abs(exp_force).max(), 1e-9)
    scale_t = max(np.abs(exp_torque).max(), 1e-9)
    assert np.abs(force_body - exp_force).max() <= 0.01 * scale_f, (force_body, exp_force)
    assert np.abs(torque_body - exp_torque).max() <= 0.01 * scale_t, (torque_body, exp_torque)
    # and water.paper_fluid_wrench is the same formula
    f2, t2 = water.paper_fluid_wrench(BOX, np.array(v_body), np.array(w_body), RHO, MU)
    np.testing.assert_allclose(f2, exp_force, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(t2, exp_torque, rtol=1e-12, atol=1e-12)


def test_box_drag_value_by_hand():
    """1 m/s along x: 1/2 rho s_y s_z v^2 + 3 pi mu d v = 25.2 N + 3.6 mN, opposing the motion."""
    model = _box_model()
    data = mujoco.MjData(model)
    data.qvel[0] = 1.0
    mujoco.mj_forward(model, data)
    expected = 0.5 * 1000 * 0.28 * 0.18 + 3 * math.pi * 0.0009 * (0.8 + 0.28 + 0.18) / 3
    assert data.qfrc_fluid[0] == pytest.approx(-expected, rel=1e-6)
    assert abs(expected - 25.2036) < 1e-3
    np.testing.assert_allclose(data.qfrc_fluid[1:], 0.0, atol=1e-12)


def test_current_is_relative_velocity():
    """A body at rest in a current feels the drag of moving at minus the current through still water."""
    current = np.array([0.4, -0.2, 0.1])
    model = _box_model(current)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    exp_force, _ = hand_fluid_wrench(BOX, -current, np.zeros(3))
    np.testing.assert_allclose(data.qfrc_fluid[:3], exp_force, rtol=1e-9)
    assert np.all(np.sign(data.qfrc_fluid[:3]) == np.sign(current))


def test_whole_robot_fluid_force_is_sum_of_per_body_eqs():
    """On the robot model (water via apply_medium, with a current) qfrc_fluid equals, for every dof,
    the sum over bodies of eqs. (11)-(12) at each body's COM velocity relative to the water, in its
    equivalent inertia box (water.equivalent_box_sizes), mapped to joint space."""
    model = model_builder.build_model()
    nominal = model_builder.nominal_qpos(model)
    water.apply_medium(model, water.WaterConfig(current_mps=(0.2, -0.1, 0.05)), nominal)
    assert model.opt.density == RHO and model.opt.viscosity == MU
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    data.qpos[:] = nominal
    data.qpos[3:7] = np.array([0.9, 0.1, 0.3, -0.2]) / np.linalg.norm([0.9, 0.1, 0.3, -0.2])
    data.qpos[7:] += rng.uniform(-0.3, 0.3, model.nq - 7)
    data.qvel[:] = rng.normal(size=model.nv)
    mujoco.mj_forward(model, data)

    expected = np.zeros(model.nv)
    for body in range(1, model.nbody):
        vel = np.zeros(6)  # (angular, linear) at the body's COM, in its inertia frame
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 1)
        rot = data.ximat[body].reshape(3, 3)
        force, torque = water.paper_fluid_wrench(
            water.equivalent_box_sizes(model, body), vel[3:] - rot.T @ model.opt.wind, vel[:3], RHO, MU
        )
        mujoco.mj_applyFT(model, data, rot @ force, rot @ torque, data.xipos[body], body, expected)
    assert np.abs(data.qfrc_fluid).max() > 10.0  # the check is not vacuous
    assert np.abs(data.qfrc_fluid - expected).max() <= 0.01 * np.abs(expected).max()
    np.testing.assert_allclose(data.qfrc_fluid, expected, rtol=0.01, atol=1e-6 * np.abs(expected).max())


def test_land_has_no_fluid_force():
    model = model_builder.build_model()
    buoyancy = water.apply_medium(model, water.WaterConfig(enabled=False), model_builder.nominal_qpos(model))
    data = mujoco.MjData(model)
    data.qvel[:] = 1.0
    mujoco.mj_forward(model, data)
    assert buoyancy == 0.0
    assert np.all(data.qfrc_fluid == 0.0)
