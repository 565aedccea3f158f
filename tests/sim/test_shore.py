"""The shore world: ground geometry, per-body submerged fractions, buoyancy and drag scaled by them
(by hand for a box, against the open-water model fully under, zero above), and the robot standing
on the dry land and floating in the deep water."""

import math

import mujoco
import numpy as np
import pytest

from apc_common import observation
from apc_common import robot_spec as spec
from apc_sim import model_builder, shore, water
from apc_sim.env_config import EnvConfig
from apc_sim.shore import ShoreConfig

from ._simutil import hand_fluid_wrench, mjdata, quiet_cfg, zeros_action

RHO, MU = water.WATER_DENSITY_KG_M3, water.WATER_VISCOSITY_PA_S
BOX = np.array([0.8, 0.28, 0.18])  # full sizes, the trunk's
BOX_MASS_KG = 30.0


def _box_model() -> mujoco.MjModel:
    hx, hy, hz = BOX / 2
    return mujoco.MjModel.from_xml_string(f"""
<mujoco>
  <worldbody>
    <body name="box"><freejoint/><geom type="box" size="{hx} {hy} {hz}" mass="{BOX_MASS_KG}"/>
      <site name="cob" pos="0 0 0.05"/></body>
  </worldbody>
</mujoco>""")


def _states(model, qpos, qvel, site="cob"):
    """The bodies' states of the configurations (N, nq), (N, nv)."""
    return shore.BodyStateReader(model, model.site(site).id)(np.atleast_2d(qpos), np.atleast_2d(qvel))


def _wrenches(model, qpos, qvel, buoyancy_n, current=(0.0, 0.0, 0.0), surface=0.0):
    states = _states(model, qpos, qvel)
    n = states.com_pos_m.shape[0]
    return shore.water_wrenches(
        shore.body_water_model(model), states, np.full(n, buoyancy_n), np.full(n, RHO), np.full(n, MU), current, surface
    )


# ----------------------------------------------------------------------------------------------
# Configuration and geometry


def test_config_validation_and_dicts():
    ShoreConfig().validate()
    for bad in (
        {"slope_angle_rad": math.radians(60)},
        {"surface_height_m": 0.1},
        {"deep_depth_m": 0.5},
        {"slope_start_x_m": float("nan")},
    ):
        with pytest.raises(ValueError):
            ShoreConfig(**bad).validate()
    cfg = EnvConfig(shore={"slope_angle_rad": math.radians(15)})  # JSON objects become the dataclass
    assert isinstance(cfg.shore, ShoreConfig) and cfg.shore.deep_depth_m == ShoreConfig().deep_depth_m
    cfg.validate()
    with pytest.raises(ValueError, match="water.enabled"):
        EnvConfig(shore=ShoreConfig(), water=water.WaterConfig(enabled=False)).validate()
    with pytest.raises(ValueError, match="shore"):
        EnvConfig(shore=3).validate()
    with pytest.raises(ValueError, match="into the shore's ground"):
        EnvConfig(shore=ShoreConfig(), spawn_height_m=0.3).validate()  # feet in the land
    with pytest.raises(ValueError, match="into the shore's ground"):
        EnvConfig(shore=ShoreConfig(spawn_x_m=4.0), spawn_height_m=-1.5).validate()  # in the slope
    EnvConfig(shore=ShoreConfig(spawn_x_m=15.0), spawn_height_m=-1.1).validate()  # deep water


def test_pool_world_has_no_shore_geoms():
    model = model_builder.build_model()
    names = {model.geom(g).name for g in range(model.ngeom)}
    assert "floor" in names and not any(n.startswith("shore_") for n in names)
    assert model.geom("floor").pos[2] == 0.0


def test_ground_geometry_matches_the_model():
    """A ray cast down at several x hits the compiled ground where ground_height_m says."""
    cfg = ShoreConfig()
    model = model_builder.build_model(shore=cfg)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geomid = np.zeros(1, dtype=np.int32)
    xs = [-5.0, 0.0, cfg.slope_start_x_m, 2.0, 4.0, 6.0, cfg.slope_end_x_m + 0.5, 15.0]
    for x in xs:
        start = np.array([x, 0.3, 5.0])
        dist = mujoco.mj_ray(model, data, start, np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
        assert abs((5.0 - dist) - float(shore.ground_height_m(cfg, x))) < 1e-6, x
    assert shore.ground_height_m(cfg, -3.0) == 0.0
    assert shore.ground_height_m(cfg, 20.0) == pytest.approx(cfg.surface_height_m - cfg.deep_depth_m)
    slope = (shore.ground_height_m(cfg, 3.0) - shore.ground_height_m(cfg, 2.0)) / 1.0
    assert slope == pytest.approx(-math.tan(math.radians(17.0)))


# ----------------------------------------------------------------------------------------------
# Forces: a box by hand


def test_batched_fluid_wrench_is_the_paper_formula():
    rng = np.random.default_rng(0)
    sizes = rng.uniform(0.05, 0.8, (5, 3))
    v, w = rng.normal(size=(3, 5, 3)), rng.normal(size=(3, 5, 3))
    rho, mu = np.array([1000.0, 800.0, 0.0]), np.array([0.0009, 0.002, 0.0])
    force, torque = shore.box_fluid_wrench(sizes, v, w, rho, mu)
    for n in range(3):
        for b in range(5):
            f, t = water.paper_fluid_wrench(sizes[b], v[n, b], w[n, b], rho[n], mu[n])
            np.testing.assert_allclose(force[n, b], f, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(torque[n, b], t, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("depth_m", [-0.05, 0.0, 0.03, 0.09, 0.15, 0.18, 0.3])
def test_box_partial_submersion_by_hand(depth_m):
    """An upright box whose bottom is ``depth_m`` under the surface (z = 0), moving at a known velocity:
    fraction = depth / height clipped, buoyancy = fraction x B at the cob point, drag = fraction x eqs."""
    model = _box_model()
    qpos = np.zeros(7)
    qpos[2] = BOX[2] / 2 - depth_m  # centre height
    qpos[3] = 1.0
    v, w = np.array([0.4, -0.3, 0.2]), np.array([0.5, -0.2, 0.7])
    qvel = np.concatenate([v, w])  # upright: world = body frame
    buoyancy = 250.0
    force, torque, fraction = _wrenches(model, qpos, qvel, buoyancy)
    expected_fraction = min(max(depth_m / BOX[2], 0.0), 1.0)
    assert fraction[0, 0] == pytest.approx(expected_fraction, abs=1e-12)
    drag, drag_torque = hand_fluid_wrench(BOX, v, w)
    lift = expected_fraction * buoyancy
    np.testing.assert_allclose(force[0, 0], expected_fraction * drag + [0, 0, lift], rtol=1e-9, atol=1e-12)
    # a single body: its buoyancy acts at the cob site, 5 cm straight above the centre (no moment)
    np.testing.assert_allclose(torque[0, 0], expected_fraction * drag_torque, rtol=1e-9, atol=1e-12)


def test_tilted_box_fraction_and_moment():
    """Pitched 30 deg: the vertical extent is sx sin + sz cos; the buoyancy acts at the tilted cob site."""
    model = _box_model()
    angle = math.radians(30)
    half_height = 0.5 * (BOX[0] * math.sin(angle) + BOX[2] * math.cos(angle))
    qpos = np.array([0.0, 0.0, half_height - 0.1, math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0])
    force, torque, fraction = _wrenches(model, qpos, np.zeros(6), 100.0)
    f = 0.1 / (2 * half_height)
    assert fraction[0, 0] == pytest.approx(f, rel=1e-9)
    np.testing.assert_allclose(force[0, 0], [0.0, 0.0, 100.0 * f], atol=1e-9)
    lever = 0.05 * np.array([math.sin(angle), 0.0, math.cos(angle)])  # cob site in world, from the centre
    np.testing.assert_allclose(torque[0, 0], np.cross(lever, [0.0, 0.0, 100.0 * f]), atol=1e-9)


# ----------------------------------------------------------------------------------------------
# Forces: the robot


def _robot_model():
    model = model_builder.build_model()
    nominal = model_builder.nominal_qpos(model)
    buoyancy = water.apply_medium(model, water.WaterConfig(current_mps=(0.2, -0.1, 0.05)), nominal)
    return model, nominal, buoyancy


def _random_state(model, nominal, seed=3):
    rng = np.random.default_rng(seed)
    qpos = nominal.copy()
    qpos[3:7] = np.array([0.9, 0.1, 0.3, -0.2]) / np.linalg.norm([0.9, 0.1, 0.3, -0.2])
    qpos[7:] += rng.uniform(-0.3, 0.3, model.nq - 7)
    qvel = rng.normal(size=model.nv)
    return qpos, qvel


def _generalised(model, data, force, torque, com):
    """The bodies' world wrenches at their centres of mass mapped to joint space."""
    out = np.zeros(model.nv)
    for b in range(1, model.nbody):
        mujoco.mj_applyFT(model, data, force[b - 1], torque[b - 1], com[b - 1], b, out)
    return out


def test_fully_submerged_equals_the_open_water_model():
    """Deep under, the drag is MuJoCo's qfrc_fluid on every dof, and with the buoyancy the total force
    and moment (the free joint's dofs, and by hand about the CoM) are open water's. (The joints' dofs
    differ by design: each leg carries its own buoyancy, where open water puts it all on the trunk.)"""
    model, nominal, buoyancy = _robot_model()
    qpos, qvel = _random_state(model, nominal)
    qpos[2] = -3.0  # the whole robot far below the surface at z = 0
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(model, data)
    fluid = data.qfrc_fluid.copy()
    idle = data.qfrc_actuator.copy()
    data.ctrl[model_builder.BUOYANCY_ACTUATOR_INDEX] = buoyancy
    mujoco.mj_forward(model, data)
    lift_qfrc = data.qfrc_actuator - idle
    com = data.xipos[1:]

    force, torque, fraction = _wrenches(model, qpos, qvel, 0.0, current=model.opt.wind.copy())
    assert np.all(fraction == 1.0)
    assert np.abs(fluid).max() > 10.0  # not vacuous: drag matters at these speeds
    np.testing.assert_allclose(_generalised(model, data, force[0], torque[0], com), fluid, rtol=1e-3, atol=2e-3)

    force, torque, _ = _wrenches(model, qpos, qvel, buoyancy, current=model.opt.wind.copy())
    got = _generalised(model, data, force[0], torque[0], com)
    np.testing.assert_allclose(got[:6], fluid[:6] + lift_qfrc[:6], rtol=1e-3, atol=2e-3)

    # total force and moment about the robot's CoM
    robot_com = data.subtree_com[1]
    total_force = force[0].sum(axis=0)
    total_moment = torque[0].sum(axis=0) + np.cross(com - robot_com, force[0]).sum(axis=0)
    cob = data.site_xpos[model.site("cob").id]
    drag_force = np.zeros(3)
    drag_moment = np.zeros(3)
    for b in range(1, model.nbody):  # MuJoCo's drag on each body, at its CoM (hand: qfrc = J^T wrench)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b, vel, 1)
        rot = data.ximat[b].reshape(3, 3)
        f, t = water.paper_fluid_wrench(
            water.equivalent_box_sizes(model, b), vel[3:] - rot.T @ model.opt.wind, vel[:3], RHO, MU
        )
        drag_force += rot @ f
        drag_moment += rot @ t + np.cross(data.xipos[b] - robot_com, rot @ f)
    lift = np.array([0.0, 0.0, buoyancy])
    np.testing.assert_allclose(total_force, drag_force + lift, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(total_moment, drag_moment + np.cross(cob - robot_com, lift), rtol=1e-9, atol=1e-9)


def test_zero_above_and_continuous_in_depth():
    """Lowering the robot through the surface in 1 mm steps: nothing fully above, the open-water total
    fully under, and no jump between steps (every body's fraction is continuous in depth)."""
    model, nominal, buoyancy = _robot_model()
    qpos, qvel = _random_state(model, nominal, seed=5)
    heights = np.arange(1.5, -1.5, -0.001)
    qposes = np.tile(qpos, (heights.size, 1))
    qposes[:, 2] = heights
    force, torque, fraction = _wrenches(model, qposes, np.tile(qvel, (heights.size, 1)), buoyancy)
    total = force.sum(axis=1)
    moment = torque.sum(axis=1)
    assert np.all(fraction[0] == 0.0) and np.all(force[0] == 0.0) and np.all(torque[0] == 0.0)
    assert np.all(fraction[-1] == 1.0)
    assert total[-1, 2] > 0.5 * buoyancy  # buoyancy dominates the vertical drag here
    assert np.all(np.diff(fraction, axis=0) >= 0.0)  # deeper never means less submerged
    lift = buoyancy * fraction @ shore.body_water_model(model).volume_share
    assert np.all(np.diff(lift) >= 0.0)
    step_force = np.linalg.norm(np.diff(total, axis=0), axis=-1)
    step_moment = np.linalg.norm(np.diff(moment, axis=0), axis=-1)
    assert step_force.max() < 0.01 * buoyancy, step_force.max()  # < 1 % of the weight per mm
    assert step_moment.max() < 0.01 * buoyancy * 0.5, step_moment.max()
    assert robot_fraction_is_volume_weighted(model, fraction)


def robot_fraction_is_volume_weighted(model, fraction) -> bool:
    bodies = shore.body_water_model(model)
    whole = shore.robot_submerged_fraction(bodies, fraction)
    return bool(whole[0] == 0.0 and whole[-1] == pytest.approx(1.0) and np.all(np.diff(whole) >= 0))


def test_body_states_match_mujoco_object_velocity():
    model, nominal, _ = _robot_model()
    qpos, qvel = _random_state(model, nominal, seed=7)
    states = _states(model, qpos, qvel)
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(model, data)
    for b in range(1, model.nbody):
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)  # world frame
        np.testing.assert_allclose(states.ang_vel_radps[0, b - 1], vel[:3], atol=1e-9)
        np.testing.assert_allclose(states.com_lin_vel_mps[0, b - 1], vel[3:], atol=1e-9)
        np.testing.assert_allclose(states.com_pos_m[0, b - 1], data.xipos[b], atol=1e-12)


# ----------------------------------------------------------------------------------------------
# The shore world in the env

STEPS_PER_S = int(round(1.0 / spec.POLICY_DT_S))


def test_robot_stands_on_the_dry_land(make_env):
    """Dropped from 0.6 m on the flat land it lands and rests on its feet, out of the water."""
    cfg = quiet_cfg(shore=ShoreConfig(), spawn_height_m=0.6, termination_angle_rad=3.0)
    env = make_env(1, cfg)
    assert env.model.opt.density == 0.0 and env.model.opt.viscosity == 0.0
    assert env._control[0, 0, model_builder.BUOYANCY_ACTUATOR_INDEX] == 0.0
    heights = []
    for _ in range(3 * STEPS_PER_S):
        _, _, terminated, _, _ = env.step(zeros_action(env))
        assert not terminated.any()
        heights.append(env.state[0, env._qpos][2])
    heights = np.array(heights)
    assert heights.min() > 0.1 and heights[10] < 0.55  # it fell and never went through the ground
    data = mjdata(env, 0)
    ground = {env.model.geom(name).id for name in ("floor", "shore_land", "shore_slope")}
    touching = {env.model.geom(int(g)).name for pair in data.contact.geom[: data.ncon] for g in pair if g not in ground}
    assert {f"{leg}_foot" for leg in spec.LEG_NAMES} <= touching, touching
    assert np.linalg.norm(env.state[0, env._qvel][:3]) < 0.05  # at rest
    assert np.ptp(heights[-50:]) < 0.01
    assert env.submerged_fraction[0] == 0.0
    assert np.all(env._control[0, :, env._xfrc_all] == 0.0)  # dry: no water force at all


def _float_run(env, seconds):
    z, roll, pitch = [], [], []
    for _ in range(int(seconds * STEPS_PER_S)):
        _, _, terminated, truncated, _ = env.step(zeros_action(env))
        assert not (terminated.any() or truncated.any())
        qpos = env.state[:, env._qpos]
        r, p = observation.roll_pitch(qpos[:, 3:7])
        z.append(qpos[:, 2].copy())
        roll.append(np.degrees(r))
        pitch.append(np.degrees(p))
    return np.array(z)[:, 0], np.array(roll)[:, 0], np.array(pitch)[:, 0]


def test_robot_floats_in_deep_water_like_open_water(make_env):
    """A metre under the surface over the deep floor, zero action for 4 s: the height and attitude stay
    close to the open-water world's from the same start. (The legs carry their own buoyancy here, so
    they sag less on their joints than in open water and the pitch trim differs by a few degrees.)"""
    cfg = ShoreConfig(spawn_x_m=ShoreConfig().slope_end_x_m + 5.0)
    z0 = cfg.surface_height_m - 1.0
    env = make_env(1, quiet_cfg(shore=cfg, spawn_height_m=z0, termination_angle_rad=3.0))
    assert env.state[0, env._qpos][0] == pytest.approx(cfg.spawn_x_m)
    assert env.submerged_fraction[0] == pytest.approx(1.0)
    assert env._control[0, 0, model_builder.BUOYANCY_ACTUATOR_INDEX] == 0.0
    reference = make_env(1, quiet_cfg(spawn_height_m=z0, termination_angle_rad=3.0))
    z, roll, pitch = _float_run(env, 4.0)
    z_ref, roll_ref, pitch_ref = _float_run(reference, 4.0)
    assert env.submerged_fraction[0] == pytest.approx(1.0)
    assert np.abs(z - z0).max() < 0.02 and np.abs(z_ref - z0).max() < 0.02
    assert np.abs(z - z_ref).max() < 0.01
    assert np.abs(roll).max() < 0.5 and np.abs(roll_ref).max() < 0.5
    late = slice(2 * STEPS_PER_S, None)
    assert abs(pitch[late].mean() - pitch_ref[late].mean()) < 4.0, (pitch[late].mean(), pitch_ref[late].mean())
    assert np.abs(pitch).max() < 6.0


def test_positively_buoyant_robot_floats_at_the_surface(make_env):
    """Buoyancy ratio 1.2: released 0.6 m under the surface the robot rises and floats in it, with
    its submerged fraction oscillating about 1 / 1.2 (weight = lift) and the heave dying out."""
    cfg = ShoreConfig(spawn_x_m=15.0)
    env = make_env(
        1,
        quiet_cfg(
            shore=cfg,
            water=water.WaterConfig(buoyancy_ratio=1.2),
            spawn_height_m=cfg.surface_height_m - 0.6,
            termination_angle_rad=3.0,
        ),
    )
    fraction, heave = [], []
    for _ in range(7 * STEPS_PER_S):
        _, _, terminated, _, info = env.step(zeros_action(env))
        assert not (terminated.any() or info["unstable"].any())
        fraction.append(env.submerged_fraction[0])
        heave.append(env.state[0, env._qvel][2])
    fraction, heave = np.array(fraction), np.abs(heave)
    assert fraction.min() < 0.9 and fraction.max() == pytest.approx(1.0)  # it started under, then surfaced
    late = slice(4 * STEPS_PER_S, None)
    assert abs(fraction[late].mean() - 1.0 / 1.2) < 0.03, fraction[late].mean()
    assert 0.7 < fraction[late].min() and fraction[late].max() < 0.95
    assert heave[-STEPS_PER_S:].max() < 0.6 * heave[STEPS_PER_S : 2 * STEPS_PER_S].max()  # no energy pumped in
    _, pitch = observation.roll_pitch(env.state[:, env._qpos][:, 3:7])
    assert abs(math.degrees(pitch[0])) < 8.0


def test_current_drag_scale_and_disturbance_reach_the_shore_forces(make_env):
    """In the deep water at rest: buoyancy alone in still water, a current drags the robot along it, a
    plant drag scale scales that drag, and the disturbance is added to the trunk's water wrench in the applied xfrc."""
    deep = ShoreConfig(spawn_x_m=15.0)
    base = dict(shore=deep, spawn_height_m=deep.surface_height_m - 1.0)
    env = make_env(1, quiet_cfg(**base))
    scaled = make_env(1, quiet_cfg(plant_variation={"drag_scale": 2.0}, **base))
    still = env._shore_wrenches()[0][0]
    np.testing.assert_allclose(still.sum(axis=0), [0.0, 0.0, env._buoyancy_total_n[0]], rtol=1e-9, atol=1e-9)
    for e in (env, scaled):
        e.set_current((0.3, 0.0, 0.0))
    trunk = env._trunk_id - 1
    force = env._shore_wrenches()[0][0]
    force_scaled = scaled._shore_wrenches()[0][0]
    assert force[:, 0].sum() > 0.5  # along the current [N]
    np.testing.assert_allclose(force_scaled[:, 0], 2.0 * force[:, 0], rtol=1e-9)

    env.set_disturbance(np.array([10.0, -5.0, 2.0]))
    expected_force, expected_torque, _ = env._shore_wrenches()
    env.step(zeros_action(env))
    xfrc = env._control[0, :, env._xfrc_all].reshape(spec.POLICY_SUBSTEPS, -1, 6)
    np.testing.assert_allclose(
        xfrc[:, trunk, :3], np.broadcast_to(expected_force[0, trunk] + [10.0, -5.0, 2.0], (4, 3))
    )
    np.testing.assert_allclose(xfrc[:, trunk, 3:], np.broadcast_to(expected_torque[0, trunk], (4, 3)), atol=1e-12)
    np.testing.assert_allclose(xfrc[:, trunk + 1 :, :3], np.broadcast_to(expected_force[0, trunk + 1 :], (4, 12, 3)))


def test_may_touch_ground():
    """The contact gate: on for a robot near the ground or moving fast towards it, off in open water."""
    cfg = ShoreConfig()
    model = model_builder.build_model(shore=cfg)
    nominal = model_builder.nominal_qpos(model)
    bounds = shore.geom_bounds(model)
    assert {model.geom(int(g)).name for g in range(model.ngeom) if model.geom_contype[g]} >= {"trunk_box", "FL_foot"}
    assert bounds.radius_m.size == sum(1 for g in range(model.ngeom) if model.geom_bodyid[g] > 0)
    qpos = np.tile(nominal, (5, 1))
    qvel = np.zeros((5, model.nv))
    deep_floor = cfg.surface_height_m - cfg.deep_depth_m
    qpos[:, 0] = [0.0, 15.0, 15.0, 15.0, cfg.slope_end_x_m - 1.5]
    qpos[:, 2] = [0.56, deep_floor + 1.0, deep_floor + 0.6, deep_floor + 1.0, deep_floor + 1.0]
    qvel[3, 2] = -30.0  # falling fast
    near = shore.may_touch_ground(bounds, _states(model, qpos, qvel), cfg, spec.POLICY_DT_S)
    # on the land; free in deep water; feet 5 cm over the floor; falling fast; the slope rises ahead
    np.testing.assert_array_equal(near, [True, False, True, True, True])


def test_contact_gating_changes_nothing(make_env):
    """Gated (collision detection off while the ground is out of reach) and ungated envs step alike:
    a robot falling onto the land, one swimming in the deep water with random actions."""
    deep = ShoreConfig(spawn_x_m=15.0)
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1.0, 1.0, (80, 2, spec.NUM_ACTIONS))
    runs = []
    for gate in (True, False):
        land = make_env(1, quiet_cfg(shore=ShoreConfig(), spawn_height_m=1.2, termination_angle_rad=3.0))
        water_env = make_env(1, quiet_cfg(shore=deep, spawn_height_m=deep.surface_height_m - 0.8))
        states = []
        for k in range(80):
            for env, a in ((land, zeros_action(land)), (water_env, actions[k, 1:])):
                env.contact_gating = gate
                env.step(a)
                states.append(env.state.copy())
        runs.append(np.array(states))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_randomised_plant_in_the_shore_world(make_env):
    """Drawn plants (mass, drag, buoyancy offset) reach the shore forces; the buoyancy actuator stays idle."""
    deep = ShoreConfig(spawn_x_m=15.0)
    cfg = quiet_cfg(
        shore=deep,
        spawn_height_m=deep.surface_height_m - 1.0,
        plant_randomisation={"enabled": True, "model_variants": 3},
    )
    env = make_env(4, cfg, seed=1)
    for _ in range(3):
        env.step(zeros_action(env))
    assert np.all(env._control[:, :, model_builder.BUOYANCY_ACTUATOR_INDEX] == 0.0)
    for i in range(env.num_envs):
        model, buoyancy, _ = env._variant(tuple(float(v) for v in env.plant_model_scales[i]))
        assert model.opt.density == 0.0 and env._models[i] is model
        assert env._buoyancy_total_n[i] == pytest.approx(buoyancy + env.plant_buoyancy_offset_n[i])
    still = env._shore_wrenches(
        shore.BodyStateReader(env.model, env.model.site("cob").id)(
            env.state[:, env._qpos], np.zeros((env.num_envs, env.model.nv))
        )
    )[0]
    np.testing.assert_allclose(still[..., 2].sum(axis=1), env._buoyancy_total_n, rtol=1e-9)


def test_open_water_world_reports_full_submersion(make_env):
    env = make_env(2)
    np.testing.assert_array_equal(env.submerged_fraction, [1.0, 1.0])
    assert env._shore is None and env.model.opt.density == RHO


def test_thrust_scales_with_the_thighs_depth(make_env):
    """Full forward thrust moves a robot in the deep water, and does nothing to one standing on the dry
    land (the rotors still report their force, as a real ESC would)."""
    deep = ShoreConfig(spawn_x_m=ShoreConfig().slope_end_x_m + 5.0)
    for cfg, moves in (
        (quiet_cfg(shore=deep, spawn_height_m=deep.surface_height_m - 1.0, termination_angle_rad=3.0), True),
        (quiet_cfg(shore=ShoreConfig(), spawn_height_m=0.56, termination_angle_rad=3.0), False),
    ):
        env = make_env(2, cfg)
        actions = zeros_action(env)
        actions[0, :4] = 1.0  # robot 0 thrusts, robot 1 does not
        for _ in range(STEPS_PER_S):
            env.step(actions)
        apart_m = np.linalg.norm(env.qpos[0, :3] - env.qpos[1, :3])
        assert (apart_m > 0.1) if moves else (apart_m == 0.0), apart_m
        assert env.thrusters.feedback_n[0] == pytest.approx(np.full(4, spec.THRUST_MAX_N), rel=0.01)
