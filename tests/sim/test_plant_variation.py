"""The plant can differ from the nominal robot (EnvConfig.plant_variation) and be randomised per episode
(EnvConfig.plant_randomisation): each perturbation does what it names, the defaults are the nominal env
bit for bit, the draws stay in their ranges and follow the seed, and get_state / set_state carry it all."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from apc_common import robot_spec as spec
from apc_sim import batched_env, model_builder
from apc_sim.env_config import MAX_LATENCY_STEPS, EnvConfig, PlantRandomisation, PlantVariation

from ._simutil import quiet_cfg, zeros_action

DT = spec.POLICY_DT_S
THRUST_ACTION = 0.6  # x 50 N = 30 N per thruster
THRUSTERS = model_builder.THRUSTER_ACTUATOR_SLICE
JOINTS = model_builder.JOINT_ACTUATOR_SLICE
BUOYANCY = model_builder.BUOYANCY_ACTUATOR_INDEX


def _cfg(variation: PlantVariation | None = None, randomisation: PlantRandomisation | None = None, **kw):
    return dataclasses.replace(quiet_cfg(**kw), plant_variation=variation, plant_randomisation=randomisation)


def _step_action(step: int, start: int) -> np.ndarray:
    """Zero actions before ``start``; from then on 30 N on every thruster and the joints off nominal."""
    action = np.zeros((1, spec.NUM_ACTIONS))
    if step >= start:
        action[0, :4] = THRUST_ACTION
        action[0, 4:] = 0.2
    return action


def _mjdata(env, i: int = 0) -> mujoco.MjData:
    """MjData of env ``i``'s own model holding its state and last control, forwarded."""
    model = env._models[i]
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, env.state[i], batched_env._STATE_SPEC)
    mujoco.mj_setState(model, data, env._control[i, -1], batched_env._CONTROL_SPEC)
    mujoco.mj_forward(model, data)
    mujoco.mj_subtreeVel(model, data)
    return data


def _com_velocity(env, i: int = 0) -> np.ndarray:
    return _mjdata(env, i).subtree_linvel[env._trunk_id].copy()


def _total_mass(model: mujoco.MjModel) -> float:
    return float(model.body_subtreemass[model.body(spec.TRUNK_BODY).id])


# --------------------------------------------------------------------------------------------
# Defaults: the nominal env, bit for bit
def _trajectory(cfg: EnvConfig, steps: int = 50, seed: int = 3, force_paths: bool = False) -> list[bytes]:
    """50 steps of 3 envs with noise, random faults and disturbances and auto-resets: every array's bytes."""
    env = batched_env.BatchedAmphibiousEnv(3, cfg, seed=seed, nthread=2)
    if force_paths:  # the latency FIFO and the gain product on, with neutral values
        env._latency_on = True
        env.thrusters._gain_applied = True
    rng = np.random.default_rng(0)
    out = []
    try:
        for _ in range(steps):
            obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, (3, spec.NUM_ACTIONS)))
            out += [a.tobytes() for a in (obs, reward, terminated, truncated, env.state, env.privileged, env._control)]
    finally:
        env.close()
    return out


def _busy_cfg(**plant) -> EnvConfig:
    cfg = dataclasses.replace(
        EnvConfig(), fault_probability=0.5, world_period_s=0.2, episode_length_s=0.5, termination_angle_rad=0.3
    )
    return dataclasses.replace(cfg, **plant)


def test_off_is_the_nominal_env_bit_for_bit():
    """None, explicit defaults with randomisation disabled (whatever its ranges), and the general code
    paths (randomisation on with point ranges at the neutral values, the latency FIFO and the gain
    product forced on) all give the same 50 steps, byte for byte."""
    reference = _trajectory(_busy_cfg())
    explicit = _busy_cfg(
        plant_variation=PlantVariation(),
        plant_randomisation=PlantRandomisation(enabled=False, mass_scale=(0.5, 2.0), latency_s=(0.1, 0.2)),
    )
    assert _trajectory(explicit) == reference
    neutral = PlantRandomisation(
        enabled=True,
        latency_s=(0.0, 0.0),
        buoyancy_offset_weight_fraction=(0.0, 0.0),
        mass_scale=(1.0, 1.0),
        thrust_gain=(1.0, 1.0),
        drag_scale=(1.0, 1.0),
    )
    assert _trajectory(_busy_cfg(plant_randomisation=neutral), force_paths=True) == reference
    # the comparison can fail: a gain of 1 + 1e-12 on one thruster changes the bytes
    tiny = _busy_cfg(plant_variation=PlantVariation(thrust_gain=(1.0, 1.0, 1.0, 1.0 + 1e-12)))
    assert _trajectory(tiny) != reference


def test_nominal_env_uses_one_model_and_no_plant_state():
    env = batched_env.BatchedAmphibiousEnv(4, EnvConfig(), seed=0)
    try:
        assert all(m is env.model for m in env._models)
        assert not env._plant_used and not env._latency_on and not env.thrusters._gain_applied
        np.testing.assert_array_equal(env._control[:, :, BUOYANCY], env.buoyancy_n)
    finally:
        env.close()


# --------------------------------------------------------------------------------------------
# Latency
def _ctrl_run(make_env, cfg: EnvConfig, steps: int, start: int):
    """Thrust and joint controls per call (steps, substeps, ...) and the state after each call."""
    env = make_env(1, cfg)
    thrust, joints, states = [], [], []
    for t in range(steps):
        env.step(_step_action(t, start))
        thrust.append(env._control[0, :, THRUSTERS].copy())
        joints.append(env._control[0, :, JOINTS].copy())
        states.append(env.state[0].copy())
    return np.array(thrust), np.array(joints), np.array(states)


@pytest.mark.parametrize("k", [0, 1, 3])
def test_latency_steps_delay_the_command_by_whole_policy_steps(make_env, k):
    """Rotor lag 0: the thrust and joint targets sent at step 5 reach MuJoCo's controls at step 5 + k;
    until then the state is that of a robot never commanded, bit for bit."""
    start, steps = 5, 12
    cfg = _cfg(PlantVariation(actuation_latency_steps=k), thruster_time_constant_s=0.0)
    thrust, joints, states = _ctrl_run(make_env, cfg, steps, start)
    _, _, idle = _ctrl_run(make_env, _cfg(thruster_time_constant_s=0.0), steps, steps)
    target = spec.NOMINAL_JOINT_POS_RAD + 0.5 * 0.2
    np.testing.assert_array_equal(thrust[: start + k], 0.0)
    np.testing.assert_allclose(thrust[start + k :], 50.0 * THRUST_ACTION, rtol=1e-12)
    np.testing.assert_array_equal(
        joints[: start + k], np.broadcast_to(spec.NOMINAL_JOINT_POS_RAD, joints[: start + k].shape)
    )
    np.testing.assert_allclose(joints[start + k :], np.broadcast_to(target, joints[start + k :].shape), rtol=1e-12)
    np.testing.assert_array_equal(states[: start + k], idle[: start + k])
    assert not np.array_equal(states[start + k], idle[start + k])


@pytest.mark.parametrize("k, m", [(0, 1), (0, 3), (2, 2)])
def test_latency_substeps_run_the_previous_command_first(make_env, k, m):
    """The step the command lands in runs the command before it for its first m of 4 substeps."""
    start, steps = 4, 10
    cfg = _cfg(PlantVariation(actuation_latency_steps=k, actuation_latency_substeps=m), thruster_time_constant_s=0.0)
    thrust, joints, _ = _ctrl_run(make_env, cfg, steps, start)
    landing = start + k
    np.testing.assert_array_equal(thrust[:landing], 0.0)
    np.testing.assert_array_equal(thrust[landing, :m], 0.0)
    np.testing.assert_allclose(thrust[landing, m:], 50.0 * THRUST_ACTION, rtol=1e-12)
    np.testing.assert_allclose(thrust[landing + 1 :], 50.0 * THRUST_ACTION, rtol=1e-12)
    np.testing.assert_array_equal(joints[landing, :m], np.broadcast_to(spec.NOMINAL_JOINT_POS_RAD, (m, 12)))
    np.testing.assert_allclose(joints[landing, m:, 0], spec.NOMINAL_JOINT_POS_RAD[0] + 0.1, rtol=1e-12)


def test_latency_fifo_starts_each_episode_at_rest(make_env):
    """A new episode does not inherit the last one's commands in flight: with 2 steps of latency and
    0.1 s (5-step) episodes, each episode's first 2 steps run zero thrust, whatever was sent before."""
    cfg = _cfg(PlantVariation(actuation_latency_steps=2), thruster_time_constant_s=0.0, episode_length_s=0.1)
    thrust, _, _ = _ctrl_run(make_env, cfg, 10, 0)
    for episode_start in (0, 5):
        np.testing.assert_array_equal(thrust[episode_start : episode_start + 2], 0.0)
        np.testing.assert_allclose(thrust[episode_start + 2 : episode_start + 5], 50.0 * THRUST_ACTION, rtol=1e-12)


def test_latency_goes_through_the_rotor_lag(make_env):
    """With the rotor lag on, the delayed command drives it: sent at call 1 with 1 step + 2 substeps of
    latency, the rotors see it for the last 2 substeps of call 2 and all 4 of call 3."""
    env = make_env(1, _cfg(PlantVariation(actuation_latency_steps=1, actuation_latency_substeps=2)))
    feedback = []
    for t in range(4):
        env.step(_step_action(t, 1))
        feedback.append(env.thrusters.feedback_n[0].copy())
    decay = 1.0 - env.thrusters.blend
    np.testing.assert_array_equal(feedback[:2], 0.0)
    np.testing.assert_allclose(feedback[2], 50.0 * THRUST_ACTION * (1 - decay**2), rtol=1e-12)
    np.testing.assert_allclose(feedback[3], 50.0 * THRUST_ACTION * (1 - decay**6), rtol=1e-12)


# --------------------------------------------------------------------------------------------
# Buoyancy
def test_buoyancy_offset_gives_its_vertical_acceleration(make_env):
    """+30 N of buoyancy on the neutral robot: the control is the buoyant force + 30 N exactly, and the
    centre of mass accelerates upward at 30 N / M (one step from rest, drag negligible), against a
    nominal robot that stays (almost) still."""
    offset = 30.0
    nominal, lifted = make_env(1), make_env(1, _cfg(PlantVariation(buoyancy_offset_n=offset)))
    assert lifted._control[0, 0, BUOYANCY] == nominal.buoyancy_n + offset
    for env in (nominal, lifted):
        env.step(zeros_action(env))
    mass = _total_mass(lifted.model)
    accel = (_com_velocity(lifted)[2] - _com_velocity(nominal)[2]) / DT
    assert accel == pytest.approx(offset / mass, rel=0.01), (accel, offset / mass)
    assert abs(_com_velocity(nominal)[2]) < 0.05 * offset / mass * DT


def test_cob_offset_moves_the_buoyancy_moment(make_env):
    """The centre of buoyancy 2 cm forward: the site moves by exactly that, and the buoyant force F_b
    pitches the level trunk nose-up with a moment of -0.02 m x F_b about y (base_link)."""
    shift = 0.02
    nominal, shifted = make_env(1), make_env(1, _cfg(PlantVariation(cob_offset_m=(shift, 0.0, 0.0))))
    cob = nominal.model.site("cob").id
    np.testing.assert_allclose(shifted.model.site_pos[cob] - nominal.model.site_pos[cob], (shift, 0.0, 0.0), atol=1e-15)
    moments = []
    for env in (nominal, shifted):
        data = _mjdata(env)
        data.ctrl[:] = 0.0
        data.ctrl[BUOYANCY] = env.buoyancy_n
        mujoco.mj_forward(env.model, data)
        moments.append(data.qfrc_actuator[3:6].copy())
    np.testing.assert_allclose(moments[1] - moments[0], (0.0, -shift * nominal.buoyancy_n, 0.0), atol=1e-9)
    assert nominal.buoyancy_n > 400.0  # the check is not vacuous


# --------------------------------------------------------------------------------------------
# Thrust gain
def test_thrust_gain_scales_the_produced_force_not_the_feedback(make_env):
    gain = (1.0, 0.7, 1.1, 0.0)
    nominal, scaled = make_env(1), make_env(1, _cfg(PlantVariation(thrust_gain=gain)))
    for t in range(6):
        for env in (nominal, scaled):
            env.step(_step_action(t, 0))
    np.testing.assert_array_equal(scaled.thrusters.feedback_n, nominal.thrusters.feedback_n)  # the ESC's view
    rotor = scaled.thrusters.rotor_thrust_n[0]
    assert rotor.min() > 25.0
    np.testing.assert_allclose(scaled._control[0, -1, THRUSTERS], rotor * np.array(gain), rtol=1e-15)
    np.testing.assert_allclose(nominal._control[0, -1, THRUSTERS], rotor, rtol=1e-15)
    # and health still applies on top
    scaled.thrusters.set_health(0, 2, 0.5)
    scaled.step(_step_action(9, 0))
    assert scaled._control[0, -1, THRUSTERS][2] == pytest.approx(0.5 * 1.1 * scaled.thrusters.rotor_thrust_n[0, 2])


# --------------------------------------------------------------------------------------------
# Mass and drag
def test_mass_scale_scales_total_mass_inertia_and_buoyancy(make_env):
    """mass_scale 1.1: every body's mass and inertia x 1.1, the buoyant force x 1.1 (still neutral), and
    the same 30 N per thruster gives 1 / 1.1 of the nominal robot's acceleration."""
    nominal, heavy = make_env(1), make_env(1, _cfg(PlantVariation(mass_scale=1.1), thruster_time_constant_s=0.0))
    light = make_env(1, _cfg(thruster_time_constant_s=0.0))
    assert _total_mass(heavy.model) == pytest.approx(1.1 * _total_mass(nominal.model), rel=1e-12)
    np.testing.assert_allclose(heavy.model.body_mass, 1.1 * nominal.model.body_mass, rtol=1e-12)
    np.testing.assert_allclose(heavy.model.body_inertia, 1.1 * nominal.model.body_inertia, rtol=1e-12)
    assert heavy.buoyancy_n == pytest.approx(1.1 * nominal.buoyancy_n, rel=1e-12)
    assert heavy._control[0, 0, BUOYANCY] == heavy.buoyancy_n
    action = np.zeros((1, spec.NUM_ACTIONS))
    action[0, :4] = THRUST_ACTION
    for env in (heavy, light):
        env.step(action)
    ratio = np.linalg.norm(_com_velocity(heavy)) / np.linalg.norm(_com_velocity(light))
    assert ratio == pytest.approx(1 / 1.1, rel=0.01), ratio


@pytest.mark.parametrize("drag_scale", [0.8, 1.5])
def test_drag_scale_scales_the_fluid_force_at_a_set_velocity(make_env, drag_scale):
    """The same state at 0.5 m/s forward and 0.3 rad/s yaw: the fluid forces of the env's model are
    drag_scale x the nominal ones, and so is one step's velocity loss (within 2 %)."""
    nominal, scaled = make_env(1), make_env(1, _cfg(PlantVariation(drag_scale=drag_scale)))
    fluid, loss = [], []
    for env in (nominal, scaled):
        env.state[0, env._qvel] = 0.0
        env.state[0, env._qvel.start] = 0.5  # world x (the trunk is level at yaw 0)
        env.state[0, env._qvel.start + 5] = 0.3  # yaw rate
        fluid.append(_mjdata(env).qfrc_fluid.copy())
        v0 = _com_velocity(env)[0]
        env.step(zeros_action(env))
        loss.append(v0 - _com_velocity(env)[0])
    assert scaled._models[0].opt.density == pytest.approx(drag_scale * nominal.model.opt.density, rel=1e-15)
    assert scaled._models[0].opt.viscosity == pytest.approx(drag_scale * nominal.model.opt.viscosity, rel=1e-15)
    assert np.abs(fluid[0][:3]).max() > 1.0  # the check is not vacuous
    np.testing.assert_allclose(fluid[1], drag_scale * fluid[0], rtol=1e-9, atol=1e-12)
    assert loss[0] > 0
    assert loss[1] / loss[0] == pytest.approx(drag_scale, rel=0.02)


# --------------------------------------------------------------------------------------------
# Randomisation
def _randomised(make_env, seed: int, n: int = 64, **env_fields):
    return make_env(n, _cfg(randomisation=PlantRandomisation(enabled=True), **env_fields), seed=seed)


def test_randomisation_draws_within_the_ranges(make_env):
    env = _randomised(make_env, seed=5)
    r = PlantRandomisation()
    latency_s = env.plant_latency_substeps * spec.PHYSICS_DT_S
    assert latency_s.min() >= r.latency_s[0] and latency_s.max() <= r.latency_s[1] + 1e-12
    assert len(np.unique(env.plant_latency_substeps)) >= 6  # 0..8 substeps, most of them drawn
    weights = np.array([_total_mass(m) * 9.81 for m in env._models])
    fraction = env.plant_buoyancy_offset_n / weights
    assert fraction.min() >= -0.1 - 1e-12 and fraction.max() <= 0.1 + 1e-12 and np.ptp(fraction) > 0.1
    gain = env.thrusters.gain
    assert gain.min() >= 0.7 and gain.max() <= 1.1 and np.ptp(gain) > 0.3
    mass, drag = env.plant_model_scales.T
    assert mass.min() >= 0.9 and mass.max() <= 1.1 and drag.min() >= 0.8 and drag.max() <= 1.2
    table = env.variant_table(r)
    assert table.shape == (8, 2) and 2 <= len({id(m) for m in env._models}) <= 8
    # a Latin hypercube: each of the 8 strata of each range holds one pair
    for axis, (low, high) in enumerate((r.mass_scale, r.drag_scale)):
        assert sorted(np.floor((table[:, axis] - low) / (high - low) * 8).astype(int)) == list(range(8))
    # each env steps with the model of its draw, its buoyancy the configured ratio of that weight + offset
    nominal_mass = _total_mass(env.model)
    for i in range(env.num_envs):
        model = env._models[i]
        assert _total_mass(model) == pytest.approx(mass[i] * nominal_mass, rel=1e-12)
        assert model.opt.density == pytest.approx(drag[i] * 1000.0, rel=1e-12)
        expected = _total_mass(model) * 9.81 + env.plant_buoyancy_offset_n[i]
        assert env._control[i, 0, BUOYANCY] == pytest.approx(expected, rel=1e-12)


def test_randomisation_is_deterministic_for_a_seed_and_redrawn_at_reset(make_env):
    a, b, c = (_randomised(make_env, seed=s, n=8, episode_length_s=0.1) for s in (5, 5, 6))
    arrays = ("plant_latency_substeps", "plant_buoyancy_offset_n", "plant_model_scales")
    first = {name: getattr(a, name).copy() for name in arrays}
    for name in arrays:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(a.thrusters.gain, b.thrusters.gain)
    assert not np.array_equal(a.thrusters.gain, c.thrusters.gain)
    for _ in range(5):  # 0.1 s episodes: every env resets once
        for env in (a, b):
            env.step(zeros_action(env))
    for name in arrays:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.plant_buoyancy_offset_n, first["plant_buoyancy_offset_n"])  # new episodes, new draws
    np.testing.assert_array_equal(a.state, b.state)


def test_randomisation_leaves_the_world_streams_of_a_seed_alone(make_env):
    """The plant draws have their own random stream: commands and initial states of a seed are the same
    with and without randomisation."""
    plain = make_env(8, dataclasses.replace(EnvConfig()), seed=4, scenario=None, level=False)
    drawn = make_env(
        8,
        dataclasses.replace(EnvConfig(), plant_randomisation=PlantRandomisation(enabled=True)),
        seed=4,
        scenario=None,
        level=False,
    )
    np.testing.assert_array_equal(plain.commands, drawn.commands)
    np.testing.assert_array_equal(plain.state, drawn.state)


def test_randomisation_adds_to_the_fixed_variation(make_env):
    variation = PlantVariation(actuation_latency_steps=2, thrust_gain=(0.5, 1.0, 1.0, 1.0), buoyancy_offset_n=-20.0)
    env = make_env(32, _cfg(variation, PlantRandomisation(enabled=True)), seed=1)
    assert env.plant_latency_substeps.min() >= 8 and env.plant_latency_substeps.max() <= 16
    assert env.thrusters.gain[:, 0].max() <= 0.55 and env.thrusters.gain[:, 0].min() >= 0.35
    weights = np.array([_total_mass(m) * 9.81 for m in env._models])
    fraction = (env.plant_buoyancy_offset_n + 20.0) / weights
    assert np.all(np.abs(fraction) <= 0.1 + 1e-12)


def test_set_task_config_switches_randomisation_on_for_new_episodes(make_env):
    env = make_env(4, _cfg(episode_length_s=0.06))
    env.set_task_config(_cfg(randomisation=PlantRandomisation(enabled=True), episode_length_s=0.06))
    np.testing.assert_array_equal(env.thrusters.gain, 1.0)  # running episodes keep their plant
    for _ in range(3):
        env.step(zeros_action(env))
    assert np.all(env.thrusters.gain != 1.0)  # every env reset at 0.06 s and drew
    with pytest.raises(ValueError, match="plant_variation"):
        env.set_task_config(_cfg(PlantVariation(mass_scale=1.2), episode_length_s=0.06))
    env.set_task_config(_cfg(PlantVariation(), episode_length_s=0.06))  # the same (nominal) plant


def test_current_reaches_every_model_variant(make_env):
    env = _randomised(make_env, seed=2, n=16)
    env.set_current((0.3, -0.1, 0.0))
    assert len({id(m) for m in env._models}) > 1
    for model in env._models:
        np.testing.assert_array_equal(model.opt.wind, (0.3, -0.1, 0.0))


def test_simulator_applies_the_latency_and_reset_clears_the_commands_in_flight():
    """The ROS simulator's core: a 30 N step reaches the (ESC) feedback 2 ticks late; after reset()
    the commands still in flight are gone and the seeded episode starts again at rest."""
    from apc_sim.simulator import Simulator, make_sim_env_config

    sim = Simulator(make_sim_env_config(noise_enabled=False, plant_variation=PlantVariation(actuation_latency_steps=2)))
    try:
        feedback = []
        for _ in range(4):
            sim.apply_command(spec.NOMINAL_JOINT_POS_RAD, np.full(4, 30.0))
            feedback.append(sim.sensors().thrust_feedback_n.copy())
        np.testing.assert_array_equal(feedback[:2], 0.0)
        assert np.all(feedback[2] > 0) and np.all(feedback[3] > feedback[2])
        sim.reset()
        sim.apply_command(spec.NOMINAL_JOINT_POS_RAD, np.zeros(4))
        sim.apply_command(spec.NOMINAL_JOINT_POS_RAD, np.zeros(4))
        np.testing.assert_array_equal(sim.sensors().thrust_feedback_n, 0.0)
    finally:
        sim.close()


# --------------------------------------------------------------------------------------------
# get_state / set_state
def test_state_round_trip_with_the_plant_varied_and_randomised(make_env):
    """A varied, randomised env's state restored into one built with another seed continues bit for bit,
    through resets (0.3 s episodes) that draw new plants."""
    variation = PlantVariation(actuation_latency_steps=1, actuation_latency_substeps=2, mass_scale=1.05, drag_scale=1.1)
    cfg = dataclasses.replace(
        EnvConfig(),
        episode_length_s=0.3,
        plant_variation=variation,
        plant_randomisation=PlantRandomisation(enabled=True),
    )
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (50, 3, spec.NUM_ACTIONS))
    source = make_env(3, cfg, seed=1, scenario=None, level=False)
    for a in actions[:20]:
        source.step(a)
    copy = make_env(3, cfg, seed=99, scenario=None, level=False)
    assert not np.array_equal(copy.thrusters.gain, source.thrusters.gain)
    copy.set_state(source.get_state())
    np.testing.assert_array_equal(copy.thrusters.gain, source.thrusters.gain)
    np.testing.assert_array_equal(copy._control[:, :, BUOYANCY], source._control[:, :, BUOYANCY])
    assert [_total_mass(m) for m in copy._models] == [_total_mass(m) for m in source._models]
    drawn = set()
    for a in actions[20:]:
        obs_a, rew_a, _, _, _ = source.step(a)
        obs_b, rew_b, _, _, _ = copy.step(a)
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(rew_a, rew_b)
        np.testing.assert_array_equal(source.state, copy.state)
        drawn.update(source.plant_buoyancy_offset_n.tolist())
    assert len(drawn) > 6  # resets drew new plants after the restore


def test_state_without_plant_part(make_env):
    """A state saved without the plant part (an older checkpoint) restores into a nominal env, and is
    refused by a varied one."""
    nominal = make_env(2)
    state = nominal.get_state()
    del state["plant"]
    nominal.set_state(state)
    varied = make_env(2, _cfg(PlantVariation(actuation_latency_steps=1)))
    with pytest.raises(ValueError, match="plant"):
        varied.set_state(state)


# --------------------------------------------------------------------------------------------
# Configuration
@pytest.mark.parametrize(
    "plant, match",
    [
        ({"plant_variation": PlantVariation(actuation_latency_steps=-1)}, "plant_variation.actuation_latency_steps"),
        ({"plant_variation": PlantVariation(actuation_latency_steps=1.5)}, "plant_variation.actuation_latency_steps"),
        (
            {"plant_variation": PlantVariation(actuation_latency_substeps=4)},
            "plant_variation.actuation_latency_substeps",
        ),
        ({"plant_variation": PlantVariation(buoyancy_offset_n=float("nan"))}, "plant_variation.buoyancy_offset_n"),
        ({"plant_variation": PlantVariation(cob_offset_m=(0.0, 0.0))}, "plant_variation.cob_offset_m"),
        ({"plant_variation": PlantVariation(mass_scale=0.0)}, "plant_variation.mass_scale"),
        ({"plant_variation": PlantVariation(thrust_gain=(1.0, 1.0, 1.0))}, "plant_variation.thrust_gain"),
        ({"plant_variation": PlantVariation(thrust_gain=(1.0, -0.1, 1.0, 1.0))}, "plant_variation.thrust_gain"),
        ({"plant_variation": PlantVariation(drag_scale=-1.0)}, "plant_variation.drag_scale"),
        ({"plant_randomisation": PlantRandomisation(mass_scale=(1.1, 0.9))}, "plant_randomisation.mass_scale"),
        ({"plant_randomisation": PlantRandomisation(mass_scale=(0.0, 1.1))}, "plant_randomisation.mass_scale"),
        ({"plant_randomisation": PlantRandomisation(latency_s=(0.001, 0.004))}, "plant_randomisation.latency_s"),
        ({"plant_randomisation": PlantRandomisation(thrust_gain=(-0.5, 1.0))}, "plant_randomisation.thrust_gain"),
        ({"plant_randomisation": PlantRandomisation(drag_scale=(0.8,))}, "plant_randomisation.drag_scale"),
        ({"plant_randomisation": PlantRandomisation(model_variants=0)}, "plant_randomisation.model_variants"),
        ({"plant_randomisation": "yes"}, "plant_randomisation must be"),
        (
            {
                "plant_variation": PlantVariation(actuation_latency_steps=MAX_LATENCY_STEPS),
                "plant_randomisation": PlantRandomisation(enabled=True),
            },
            "latency",
        ),
    ],
)
def test_invalid_plant_config_names_the_field(plant, match):
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(EnvConfig(), **plant).validate()


def test_plant_groups_are_settable_from_the_training_command_line():
    """train.py --set stage1.env.plant_randomisation={...} (JSON: lists for tuples) gives the dataclass,
    the keys not given at their defaults; an unknown key or a bad value is refused naming it."""
    from apc_controller.learning.config import apply_override, make_config, make_env_config

    cfg = make_config("apc32")
    apply_override(cfg, 'stage1.env.plant_randomisation={"enabled": true, "thrust_gain": [0.6, 1.2]}')
    apply_override(cfg, 'stage1.env.plant_variation={"actuation_latency_steps": 1, "thrust_gain": [1, 1, 0.9, 1]}')
    env_cfg = make_env_config(cfg.stage1.env_overrides)
    env_cfg.validate()
    assert env_cfg.plant_randomisation == PlantRandomisation(enabled=True, thrust_gain=(0.6, 1.2))
    assert env_cfg.plant_variation == PlantVariation(actuation_latency_steps=1, thrust_gain=(1, 1, 0.9, 1))
    assert isinstance(env_cfg.plant_randomisation.thrust_gain, tuple)
    assert env_cfg.to_dict()["plant_randomisation"]["mass_scale"] == (0.9, 1.1)
    with pytest.raises(ValueError, match="plant_randomisation.*massscale"):
        apply_override(cfg, 'stage1.env.plant_randomisation={"massscale": [0.9, 1.1]}')
    with pytest.raises(ValueError, match="plant_variation.mass_scale"):
        apply_override(cfg, 'stage1.env.plant_variation={"mass_scale": -1}')


# --------------------------------------------------------------------------------------------
# The buoyancy imbalance in the privileged force (EnvConfig.privileged_buoyancy_imbalance)
def test_privileged_force_is_the_disturbance_alone_by_default(make_env):
    """Off (the default): a buoyancy offset changes the plant, not the privileged vector."""
    env = make_env(2, _cfg(PlantVariation(buoyancy_offset_n=40.0)))
    env.step(zeros_action(env))
    force = env.privileged[:, :3] * 50.0
    np.testing.assert_allclose(force, env.disturbance_force_body_n, rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize(
    ("variation", "expected_up_n"),
    [
        (PlantVariation(buoyancy_offset_n=40.0), 40.0),
        (PlantVariation(buoyancy_offset_n=-25.0, mass_scale=1.1), -25.0),  # buoyancy keeps its ratio
        (PlantVariation(mass_scale=0.9), 0.0),
    ],
)
def test_privileged_force_carries_the_buoyancy_imbalance(make_env, variation, expected_up_n):
    """On: the privileged force is the disturbance plus the net buoyancy-minus-weight change against the
    nominal robot, as a world-vertical force seen in the trunk frame."""
    cfg = dataclasses.replace(_cfg(variation), privileged_buoyancy_imbalance=True)
    env = make_env(2, cfg)
    env.step(zeros_action(env))
    assert env.plant_buoyancy_imbalance_n == pytest.approx([expected_up_n] * 2, abs=1e-6)
    from apc_common import observation

    rot = observation.quat_wxyz_to_rotmat(env.state[:, env._qpos][:, 3:7])
    world = env.disturbance_force_world_n.copy()
    world[:, 2] += expected_up_n
    expected_body = np.einsum("nji,nj->ni", rot, world)
    np.testing.assert_allclose(env.privileged[:, :3] * 50.0, expected_body, rtol=1e-5, atol=1e-4)


def test_privileged_imbalance_follows_each_randomised_draw(make_env):
    """Randomised: each env's imbalance is its drawn buoyancy offset (the ratio kept under a mass draw)."""
    cfg = dataclasses.replace(_cfg(randomisation=PlantRandomisation(enabled=True)), privileged_buoyancy_imbalance=True)
    env = make_env(16, cfg)
    np.testing.assert_allclose(env.plant_buoyancy_imbalance_n, env.plant_buoyancy_offset_n, atol=1e-6)
    assert np.ptp(env.plant_buoyancy_imbalance_n) > 20.0  # +-10 % of ~500 N drawn across 16 envs


# --------------------------------------------------------------------------------------------
# The thrust gain in the privileged health (EnvConfig.privileged_thrust_gain)
@pytest.mark.parametrize("carry_gain", [False, True])
def test_privileged_health_carries_the_thrust_gain_when_asked(make_env, carry_gain):
    """On: each thruster's privileged health is its fault's health times its plant gain; off (the
    default): the fault's health alone, whatever the gain."""
    gain = (0.8, 1.0, 0.7, 1.1)
    cfg = dataclasses.replace(_cfg(PlantVariation(thrust_gain=gain)), privileged_thrust_gain=carry_gain)
    env = make_env(2, cfg)
    env.thrusters.set_health(1, 2, 0.0)  # env 1's thruster RL failed
    env.step(zeros_action(env))
    health = np.array([[1.0, 1.0, 1.0, 1.0], [1.0, 1.0, 0.0, 1.0]])
    expected = health * np.array(gain) if carry_gain else health
    np.testing.assert_allclose(env.privileged[:, 3:], expected, atol=1e-6)


def test_privileged_health_follows_each_randomised_gain(make_env):
    """Randomised: the privileged health is each env's own drawn gain (every thruster healthy)."""
    cfg = dataclasses.replace(_cfg(randomisation=PlantRandomisation(enabled=True)), privileged_thrust_gain=True)
    env = make_env(16, cfg)
    env.step(zeros_action(env))
    np.testing.assert_allclose(env.privileged[:, 3:], env.thrusters.health * env.thrusters.gain, atol=1e-6)
    assert env.privileged[:, 3:].min() < 0.8 and env.privileged[:, 3:].max() > 1.0  # the 0.7-1.1 draw


def test_robust_configs_randomise_both_stages():
    """apc32_robust / ppo_robust: the shipped recipes, at their length, with the plant randomised in stage
    1 and 2; APC's teacher also sees the buoyancy imbalance and the thrust gains; the smoke variants keep
    the randomisation."""
    from apc_controller.learning.config import make_config, make_env_config

    apc, ppo, smoke = make_config("apc32_robust"), make_config("ppo_robust"), make_config("apc32_robust_smoke")
    for cfg in (apc, smoke):
        for overrides in (cfg.stage1.env_overrides, cfg.stage2.env_overrides):
            env_cfg = make_env_config(overrides)
            env_cfg.validate()
            assert env_cfg.plant_randomisation == PlantRandomisation(enabled=True)
            assert env_cfg.privileged_buoyancy_imbalance and env_cfg.privileged_thrust_gain
    ppo_env = make_env_config(ppo.stage1.env_overrides)
    assert ppo_env.plant_randomisation.enabled
    assert not (ppo_env.privileged_buoyancy_imbalance or ppo_env.privileged_thrust_gain)
    base = make_config("apc32")
    assert apc.stage1.runner == base.stage1.runner and apc.stage2.student_channels == base.stage2.student_channels
    assert apc.stage2.env_overrides["fault_probability"] == base.stage2.env_overrides["fault_probability"]
    # apc32's schedule: its iterations, its two phases, its student's length
    for stage in ("max_iterations", "final_phase_from_iteration"):
        assert getattr(apc.stage1, stage) == getattr(base.stage1, stage)
    assert apc.stage2.max_iterations == base.stage2.max_iterations
    assert apc.stage1.final_phase_env_overrides == base.stage1.final_phase_env_overrides
