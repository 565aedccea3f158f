"""The amphibious controller (apc_controller.amphibious): the medium estimate on land and afloat, the
switch's hysteresis, the swimming policy unchanged in open water, and the shore mission's file."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from apc_common import robot_spec as spec
from apc_controller.amphibious import AmphibiousPolicy, AmphibiousStep, MediumConfig, MediumEstimator, MediumSwitch
from apc_controller.controller_step import ControllerStep
from apc_controller.evaluation.evaluate import policy_step
from apc_controller.evaluation.shore_mission import ShoreMission, mission_env_config, scheduled, summarise
from apc_controller.learning.bundle import PolicyBundle
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.simulator import make_sim_env_config

REPO = Path(__file__).resolve().parents[2]
SHORE_MISSION = REPO / "scripts" / "missions" / "shore.json"


@pytest.fixture(scope="module")
def bundles() -> tuple[PolicyBundle, PolicyBundle]:
    return PolicyBundle(REPO / "policies" / "walk_slope"), PolicyBundle(REPO / "policies" / "apc32")


def test_config_needs_a_hysteresis_band():
    with pytest.raises(ValueError, match="hysteresis"):
        MediumConfig(swim_above=0.5, walk_below=0.5)
    with pytest.raises(ValueError, match="window_s"):
        MediumConfig(window_s=0.0)
    assert MediumConfig(window_s=0.5).window_steps == 25


def test_switch_waits_for_the_hold_time_and_keeps_its_mode_inside_the_band():
    config = MediumConfig(swim_above=0.8, walk_below=0.4, hold_s=0.1)  # 5 steps
    switch = MediumSwitch(2, config, swimming=False)
    wading = [0.9, 0.9, 0.9, 0.9, 0.5, 0.9, 0.9, 0.9, 0.9, 0.9]  # a dip at step 4 restarts the count
    modes = [switch.update(np.array([f, 0.6]))[0] for f in wading]
    assert modes == [False] * 9 + [True]
    assert not switch.swimming[1]  # 0.6 is inside the band: the initial mode stays
    for _ in range(20):
        switch.update(np.array([0.6, 0.6]))
    assert switch.swimming.tolist() == [True, False]  # inside the band each keeps what it has
    for _ in range(5):
        switch.update(np.array([0.3, 0.3]))
    assert switch.swimming.tolist() == [False, False]
    switch.reset()
    assert switch.swimming.tolist() == [False, False]


def test_auto_start_takes_the_mode_of_the_first_window():
    config = MediumConfig(swim_above=0.8, walk_below=0.4)
    switch = MediumSwitch(2, config)  # auto
    assert switch.update(np.array([1.0, 0.0])).tolist() == [True, False]  # from the first estimate
    switch.update(np.array([0.2, 0.9]))  # still finding: follows the band's middle (0.6)
    assert switch.swimming.tolist() == [False, True]
    for _ in range(config.window_steps):
        switch.update(np.array([0.7, 0.5]))  # inside the band once the window is full: kept
    assert switch.swimming.tolist() == [True, False]
    switch.reset()
    assert switch.update(np.array([0.0, 1.0])).tolist() == [False, True]


def test_free_fall_reads_dry_and_rest_without_support_reads_afloat():
    """No support and no lift: at rest (the accelerometer reads g up) buoyancy carries everything; in
    free fall (it reads 0) nothing is carried, so the estimate is dry, not afloat."""
    level = np.array([1.0, 0.0, 0.0, 0.0])
    afloat, falling = MediumEstimator(1), MediumEstimator(1)
    for _ in range(3):
        wet = afloat.update(spec.NOMINAL_JOINT_POS_RAD, np.zeros(12), level, np.zeros(4), np.array([0, 0, 9.81]))
        dry = falling.update(spec.NOMINAL_JOINT_POS_RAD, np.zeros(12), level, np.zeros(4), np.zeros(3))
    assert wet[0] > 0.95 and dry[0] < 0.05


def _estimate_after(cfg, policy, seconds: float) -> np.ndarray:
    """The medium estimate of 2 robots run by ``policy`` on a zero command for ``seconds``."""
    env = BatchedAmphibiousEnv(2, cfg, seed=5)
    env.set_commands(np.zeros(4))
    controller = ControllerStep(policy, 2)
    estimator = MediumEstimator(2, MediumConfig())
    try:
        for _ in range(round(seconds / spec.POLICY_DT_S)):
            env.step(controller.act(env.obs).action)
            r = env.readings  # what the controller gets (Table I noise)
            fraction = estimator.update(
                r.joint_pos_rad, r.joint_torque_nm, r.quat_wxyz, r.thrust_feedback_n, r.linear_accel_mps2
            )
    finally:
        env.close()
    return fraction


def test_estimate_is_dry_on_land_and_wet_afloat(bundles):
    walk, swim = bundles
    on_land = _estimate_after(make_sim_env_config(water_enabled=False), walk, 1.5)
    afloat = _estimate_after(make_sim_env_config(), swim, 1.5)
    print(f"on land {on_land.round(3)}, afloat {afloat.round(3)}")
    assert np.all(on_land < 0.15) and np.all(afloat > 0.85)


def test_estimator_rejects_non_finite_torques():
    estimator = MediumEstimator(1)
    torques = np.full(spec.NUM_JOINTS, np.nan)
    with pytest.raises(ValueError, match="non-finite"):
        estimator.update(spec.NOMINAL_JOINT_POS_RAD, torques, np.array([1.0, 0, 0, 0]), np.zeros(4), np.zeros(3))


def test_swimming_policy_acts_unchanged_in_open_water(bundles):
    """Switched on in open water the estimate is wet from the first step, so the actions are the
    swimming policy's alone, bit for bit (both runs see the same seeded env)."""
    walk, swim = bundles
    cfg = dataclasses.replace(make_sim_env_config(disturbance_max_n=50.0), episode_length_s=3.0)
    actions = []
    for policy in (swim, AmphibiousPolicy(walk, swim)):  # the automatic start
        env = BatchedAmphibiousEnv(2, cfg, seed=9)
        env.set_commands(np.array([0.3, 0.1, 0.0, 0.2]))
        controller = AmphibiousStep(policy, 2) if isinstance(policy, AmphibiousPolicy) else ControllerStep(policy, 2)
        run = []
        for _ in range(100):
            out = policy_step(controller, env.obs, env)
            run.append(out.action)
            env.step(out.action)
        env.close()
        actions.append(np.array(run))
    assert np.array_equal(actions[0], actions[1])
    assert controller.swimming.all() and np.all(controller.submerged_fraction > 0.85)


def test_walking_start_in_open_water_switches_to_swimming(bundles):
    """Forced to start walking afloat, the switch hands over to the swimmer after the hold time. With
    policies/walk: policies/walk_slope pitches one of these two robots by 1 rad within 1.2 s, and so
    tilted the estimate reads dry (docs/amphibious.md, limits)."""
    walk, swim = PolicyBundle(REPO / "policies" / "walk"), bundles[1]
    config = MediumConfig()
    env = BatchedAmphibiousEnv(2, make_sim_env_config(), seed=3)
    controller = AmphibiousStep(AmphibiousPolicy(walk, swim, config, start_swimming=False), 2)
    modes = []
    for _ in range(config.window_steps + config.hold_steps + 25):
        out = policy_step(controller, env.obs, env)
        modes.append(controller.swimming.copy())
        env.step(out.action)
    env.close()
    modes = np.array(modes)
    assert not modes[0].any() and modes[-1].all()
    first = np.argmax(modes, 0)
    assert np.all(first >= config.hold_steps - 1)  # never before hold_steps wet readings


def test_shore_mission_file(tmp_path):
    mission = ShoreMission.from_file(SHORE_MISSION)
    assert mission.goal_past_waterline_m == 10.0 and mission.goal_within_s == 60.0
    assert scheduled(mission.commands, 0.5, None) == (0.0, 0.0, 0.0, 0.0)
    assert scheduled(mission.commands, 1.0, None) == (0.5, 0.0, 0.0, 0.0)
    cfg = mission_env_config(mission)
    assert cfg.shore.spawn_x_m == mission.spawn_x_m < cfg.shore.slope_start_x_m  # starts on dry land
    assert cfg.spawn_yaw_rad == 0.0  # facing the water
    broken = json.loads(SHORE_MISSION.read_text())
    broken["sim_parameters"]["world"] = "open_water"
    (tmp_path / "m.json").write_text(json.dumps(broken))
    with pytest.raises(ValueError, match="not a shore mission"):
        ShoreMission.from_file(tmp_path / "m.json")


def test_mission_summary_counts_what_happened():
    """summarise on hand-made records: one robot reaches the goal at 20 s and switches to swimming at
    5 s, the other never gets there and tips over at 10 s."""
    mission = ShoreMission.from_file(SHORE_MISSION)
    steps, dt = round(mission.duration_s / spec.POLICY_DT_S), spec.POLICY_DT_S
    t = np.arange(steps) * dt
    waterline = 1.33
    goal = waterline + mission.goal_past_waterline_m
    rec = {
        "position_m": np.zeros((steps, 2, 3)),
        "roll_pitch_rad": np.zeros((steps, 2, 2)),
        "fraction_true": np.zeros((steps, 2)),
        "fraction_estimate": np.zeros((steps, 2)),
        "swimming": np.zeros((steps, 2)),
        "waterline_x_m": waterline,
    }
    rec["position_m"][:, 0, 0] = goal * t / 20.0
    rec["position_m"][:, 1, 0] = 0.1 * t
    rec["roll_pitch_rad"][round(10.0 / dt) :, 1, 0] = 0.5
    rec["swimming"][round(5.0 / dt) :, 0] = 1
    rec["fraction_true"][:, 0] = np.clip(t / 5.0, 0, 1)
    rec["fraction_estimate"][:, 0] = np.clip(t / 5.0, 0, 1) + 0.1
    summary = summarise(rec, mission, window_s=0.5)
    assert summary["reached_in_time"] == 1 and abs(summary["reached_s"][0] - 20.0) < 2 * dt
    assert summary["tipped_over"] == 1 and summary["tipped_over_going_out"] == 1
    assert abs(summary["first_swim_s"][0] - 5.0) < 2 * dt and np.isnan(summary["first_swim_s"][1])
    assert summary["walking_again"] == 0
    assert abs(summary["estimate_error_while_wading"]["mean"] - 0.1) < 1e-6


def test_run_report_medium_metrics():
    """report.medium_metrics on a hand-made run: one switch to swimming at 5 s, the estimate 0.1 off
    while wading, the swimming steps left out of the wading error."""
    from apc_controller.evaluation.report import medium_metrics

    t = np.arange(500) * spec.POLICY_DT_S
    fraction = np.clip(t / 5.0, 0.0, 0.9)
    swimming = t >= 5.0
    run = {
        "time_s": t + 100.0,
        "swimming": swimming,
        "fraction_true": fraction,
        "fraction_estimate": np.where(swimming, 1.0, fraction + 0.1),
        "quat": np.tile([1.0, 0.0, 0.0, 0.0], (t.size, 1)),
        "position_true_m": np.stack([t, 0 * t, 0 * t], -1),
    }
    medium = medium_metrics(run)
    assert [s["to"] for s in medium["switches"]] == ["swim"]
    assert abs(medium["switches"][0]["time_s"] - 5.0) < 1e-6
    assert abs(medium["wading_error_max"] - 0.1) < 1e-9 and medium["wading_within_0_15"] == 1.0
    assert medium["max_tilt_rad"] == 0.0 and medium["furthest_x_m"] == pytest.approx(t[-1])
