"""Disturbances and thruster faults happen when and as often as configured (Sec. IV-B)."""

import math

import numpy as np
import pytest

from apc_common import robot_spec as spec

from ._simutil import quiet_cfg, zeros_action

F_MAX = 50.0


def _ks_uniform(samples, low, high):
    """Kolmogorov-Smirnov statistic of ``samples`` against U(low, high)."""
    x = np.sort((np.asarray(samples) - low) / (high - low))
    n = x.size
    ecdf_hi = np.arange(1, n + 1) / n
    ecdf_lo = np.arange(0, n) / n
    return max((ecdf_hi - x).max(), (x - ecdf_lo).max())


def test_new_disturbance_and_fault_draw_exactly_every_4s(make_env):
    """Default period (4 s = 200 policy steps): the disturbance force and the thruster healths of an
    env change only on the steps where its episode clock is a multiple of 200 (resets included), and
    every env that was not reset gets a new force at exactly 4 s and 8 s."""
    cfg = quiet_cfg(fault_probability=0.3, termination_angle_rad=3.0)
    assert cfg.world_period_steps == 200 and cfg.world_period_s == 4.0
    n = 16
    env = make_env(n, cfg, seed=5, scenario=None)  # scenario None: all processes random
    force = env.disturbance_force_world_n.copy()
    health = env.thrusters.health.copy()
    assert np.all(force != 0.0)  # drawn at reset (t = 0)
    change_steps = [[] for _ in range(n)]
    fault_steps = [[] for _ in range(n)]
    resets = np.zeros(n, dtype=bool)
    for step in range(1, 401):
        env.step(zeros_action(env))
        resets |= env.episode_step == 0
        changed = np.any(env.disturbance_force_world_n != force, axis=1)
        failed = np.any(env.thrusters.health != health, axis=1)
        boundary = env.episode_step % 200 == 0
        assert not np.any(changed & ~boundary), f"disturbance changed off-period at step {step}"
        assert not np.any(failed & ~boundary), f"fault drawn off-period at step {step}"
        assert np.all(changed[boundary]), "a period started without a new disturbance"
        for i in np.flatnonzero(changed):
            change_steps[i].append(step)
        for i in np.flatnonzero(failed):
            fault_steps[i].append(step)
        force = env.disturbance_force_world_n.copy()
        health = env.thrusters.health.copy()
    unreset = np.flatnonzero(~resets)
    assert unreset.size >= n // 2
    for i in unreset:
        assert change_steps[i] == [200, 400]
        assert set(fault_steps[i]) <= {200, 400}
    assert sum(len(fault_steps[i]) for i in unreset) > 0  # p = 0.3: some faults did happen
    assert np.all(np.isin(env.thrusters.health, (0.0, 1.0)))  # failed_health = 0


def test_disturbance_period_set_apart_from_the_fault_clock(make_env):
    """disturbance_period_s = 1 s with the 4 s world period: a new force every 50 steps, faults still
    drawn only on the 200-step period."""
    cfg = quiet_cfg(fault_probability=0.3, termination_angle_rad=3.0, disturbance_period_s=1.0)
    assert cfg.disturbance_period_steps == 50 and cfg.world_period_steps == 200
    n = 16
    env = make_env(n, cfg, seed=6, scenario=None)
    force = env.disturbance_force_world_n.copy()
    health = env.thrusters.health.copy()
    new_force_steps, fault_steps = 0, 0
    for step in range(1, 401):
        env.step(zeros_action(env))
        changed = np.any(env.disturbance_force_world_n != force, axis=1)
        failed = np.any(env.thrusters.health != health, axis=1)
        assert not np.any(changed & (env.episode_step % 50 != 0)), f"force changed off its period at step {step}"
        assert np.all(changed[env.episode_step % 50 == 0]), f"no new force at step {step}"
        assert not np.any(failed & (env.episode_step % 200 != 0)), f"fault drawn off the world period at step {step}"
        new_force_steps += int(changed.any())
        fault_steps += int(failed.any())
        force, health = env.disturbance_force_world_n.copy(), env.thrusters.health.copy()
    assert new_force_steps >= 8 and fault_steps > 0


def test_disturbance_period_is_validated():
    with pytest.raises(ValueError, match="disturbance_period_s"):
        quiet_cfg(disturbance_period_s=0.0).validate()
    with pytest.raises(ValueError, match="disturbance_onset"):
        quiet_cfg(disturbance_onset="sometimes").validate()


def test_disturbance_onset_any_step_gives_random_holds_of_the_period_mean(make_env):
    """disturbance_onset="any_step": new forces at random steps, on average one per period (0.5 s here)."""
    cfg = quiet_cfg(termination_angle_rad=3.0, disturbance_period_s=0.5, disturbance_onset="any_step")
    n, steps = 32, 400
    env = make_env(n, cfg, seed=7, scenario=None)
    force = env.disturbance_force_world_n.copy()
    changes, off_grid = 0, 0
    for _ in range(steps):
        env.step(zeros_action(env))
        changed = np.any(env.disturbance_force_world_n != force, axis=1) & (env.episode_step > 0)
        changes += int(changed.sum())
        off_grid += int((changed & (env.episode_step % 25 != 0)).sum())
        force = env.disturbance_force_world_n.copy()
    expected = n * steps / 25  # 512 new forces
    assert abs(changes - expected) < 4 * np.sqrt(expected)
    assert off_grid > 0.8 * changes  # not tied to the 25-step grid


@pytest.fixture(scope="module")
def per_step_world():
    """Period shortened to one policy step, 256 envs: a fresh draw per env per step."""
    from ._simutil import new_env

    def run(fault_probability, steps, seed, application="random_point"):
        cfg = quiet_cfg(
            world_period_s=spec.POLICY_DT_S, fault_probability=fault_probability, disturbance_application=application
        )
        assert cfg.world_period_steps == 1
        env = new_env(256, cfg, seed=seed, scenario=None)
        try:
            forces, points = [env.disturbance_force_world_n.copy()], [env.disturbance_point_body_m.copy()]
            trials = successes = 0
            health = env.thrusters.health.copy()
            trials += 4 * env.num_envs  # the reset draw (all healthy before it)
            successes += int((health == 0.0).sum())
            for _ in range(steps):
                before = health
                env.step(zeros_action(env))
                health = env.thrusters.health.copy()
                reset = env.episode_step == 0
                healthy_before = np.where(reset[:, None], True, before == 1.0)
                trials += int(healthy_before.sum())
                successes += int((healthy_before & (health == 0.0)).sum())
                # failures persist until the episode ends
                assert np.all(health[~reset][before[~reset] == 0.0] == 0.0)
                forces.append(env.disturbance_force_world_n.copy())
                points.append(env.disturbance_point_body_m.copy())
            return np.concatenate(forces), np.concatenate(points), trials, successes
        finally:
            env.close()

    return run


def test_disturbance_is_uniform_per_axis(per_step_world):
    forces, points, _, _ = per_step_world(0.0, 15, seed=11)
    n = forces.shape[0]
    assert n == 256 * 16
    assert forces.min() >= -F_MAX and forces.max() <= F_MAX
    assert forces.min() < -0.99 * F_MAX and forces.max() > 0.99 * F_MAX  # fills the range
    sd_mean = F_MAX / math.sqrt(3) / math.sqrt(n)
    for axis in range(3):
        f = forces[:, axis]
        assert abs(f.mean()) < 4 * sd_mean
        assert f.var() == pytest.approx(F_MAX**2 / 3, rel=0.06)
        assert _ks_uniform(f, -F_MAX, F_MAX) < 1.95 / math.sqrt(n)  # alpha = 0.001
    # the axes are drawn independently
    assert abs(np.corrcoef(forces.T)[np.triu_indices(3, 1)]).max() < 0.06
    # application points: uniform over the trunk box
    half = np.asarray(spec.TRUNK_SIZE_M) / 2
    assert np.all(np.abs(points) <= half)
    for axis in range(3):
        assert _ks_uniform(points[:, axis], -half[axis], half[axis]) < 1.95 / math.sqrt(n)


def test_centre_application_has_no_lever(per_step_world):
    _, points, _, _ = per_step_world(0.0, 2, seed=1, application="centre")
    assert np.all(points == 0.0)


@pytest.mark.parametrize("p, steps", [(0.01, 40), (0.2, 6)])
def test_fault_rate_per_thruster_per_period(per_step_world, p, steps):
    """Observed failures / healthy thruster-periods lies in the binomial 4-sigma band around p."""
    _, _, trials, successes = per_step_world(p, steps, seed=21)
    assert trials > 3000
    mean, sd = p * trials, math.sqrt(trials * p * (1 - p))
    assert abs(successes - mean) < 4 * sd, f"{successes} faults in {trials} trials, expected {mean:.0f}"


def test_no_random_processes_with_empty_scenario(make_env):
    env = make_env(4, quiet_cfg(fault_probability=1.0))  # Scenario(): nothing random
    for _ in range(3):
        env.step(zeros_action(env))
    assert np.all(env.disturbance_force_world_n == 0.0)
    assert np.all(env.thrusters.health == 1.0)
    assert np.all(env.commands == 0.0)


def test_any_step_fault_onset_keeps_the_rate_and_leaves_the_disturbance_clock(make_env):
    """fault_onset="any_step": faults begin on any policy step with hazard p / 200 (same mean rate per
    4 s period), most of them off the period boundary, while the disturbance still changes only there."""
    p = 0.5
    cfg = quiet_cfg(fault_probability=p, fault_onset="any_step", termination_angle_rad=3.0)
    n = 64
    env = make_env(n, cfg, seed=9, scenario=None)
    health = env.thrusters.health.copy()
    force = env.disturbance_force_world_n.copy()
    trials = onsets = off_period_onsets = 0
    for _ in range(150):
        env.step(zeros_action(env))
        reset = env.episode_step == 0
        boundary = env.episode_step % cfg.world_period_steps == 0
        changed = np.any(env.disturbance_force_world_n != force, axis=1)
        assert not np.any(changed & ~boundary), "the disturbance left its 4 s clock"
        healthy_before = np.where(reset[:, None], True, health == 1.0)
        new_faults = healthy_before & (env.thrusters.health == 0.0)
        trials += int(healthy_before.sum())
        onsets += int(new_faults.sum())
        off_period_onsets += int(new_faults[~boundary].sum())
        health, force = env.thrusters.health.copy(), env.disturbance_force_world_n.copy()
    hazard = p / cfg.world_period_steps
    mean, sd = hazard * trials, math.sqrt(trials * hazard * (1 - hazard))
    assert abs(onsets - mean) < 4 * sd, f"{onsets} onsets in {trials} thruster-steps, expected {mean:.0f}"
    assert off_period_onsets > 0.9 * onsets


def test_recovering_faults_come_back_at_the_configured_rate(make_env):
    """fault_recovery_probability q: a failed thruster returns to health 1 with hazard q / 200 per step
    ("any_step"); with the default q = 0 no failed thruster ever comes back within the episode."""
    p, q = 0.5, 0.5
    cfg = quiet_cfg(
        fault_probability=p, fault_recovery_probability=q, fault_onset="any_step", termination_angle_rad=3.0
    )
    env = make_env(64, cfg, seed=11, scenario=None)
    permanent = make_env(
        64, quiet_cfg(fault_probability=p, fault_onset="any_step", termination_angle_rad=3.0), seed=11, scenario=None
    )
    health, permanent_health = env.thrusters.health.copy(), permanent.thrusters.health.copy()
    failed_steps = recoveries = permanent_recoveries = 0
    for _ in range(150):
        env.step(zeros_action(env))
        permanent.step(zeros_action(permanent))
        kept = (env.episode_step != 0)[:, None]
        failed_before = kept & (health == 0.0)
        failed_steps += int(failed_before.sum())
        recoveries += int((failed_before & (env.thrusters.health == 1.0)).sum())
        permanent_kept = (permanent.episode_step != 0)[:, None]
        permanent_recoveries += int(
            (permanent_kept & (permanent_health == 0.0) & (permanent.thrusters.health == 1.0)).sum()
        )
        health, permanent_health = env.thrusters.health.copy(), permanent.thrusters.health.copy()
    hazard = q / cfg.world_period_steps
    mean, sd = hazard * failed_steps, math.sqrt(failed_steps * hazard * (1 - hazard))
    assert failed_steps > 1000
    assert abs(recoveries - mean) < 4 * sd, (
        f"{recoveries} recoveries in {failed_steps} failed steps, expected {mean:.0f}"
    )
    assert permanent_recoveries == 0


def test_invalid_fault_recovery_probability_is_refused():
    with pytest.raises(ValueError, match="fault_recovery_probability"):
        quiet_cfg(fault_recovery_probability=1.5).validate()


def test_unknown_fault_onset_is_refused():
    with pytest.raises(ValueError, match="fault_onset"):
        quiet_cfg(fault_onset="sometimes").validate()


def test_lateral_command_mix_replaces_the_configured_fraction_with_pure_sideways_commands():
    from apc_sim import world_processes as world
    from apc_sim.env_config import EnvConfig

    uniform_cfg = EnvConfig()
    mixed_cfg = EnvConfig(lateral_command_probability=0.3)
    count = 20000
    uniform = world.sample_commands(np.random.default_rng(5), uniform_cfg, count)
    mixed = world.sample_commands(np.random.default_rng(5), mixed_cfg, count)
    # the default draw is Table I's uniform one, untouched by the option's existence
    low, high = uniform_cfg.commands.as_bounds()
    np.testing.assert_array_equal(uniform, np.random.default_rng(5).uniform(low, high, size=(count, 4)))
    sideways = (mixed[:, [0, 2, 3]] == 0.0).all(axis=1)
    assert abs(sideways.mean() - 0.3) < 0.015
    vy = mixed[sideways, 1]
    assert np.all((np.abs(vy) >= 0.25) & (np.abs(vy) <= 0.5))
    assert abs((vy > 0).mean() - 0.5) < 0.03  # both directions
    # the others are the uniform draw
    np.testing.assert_array_equal(mixed[~sideways], uniform[~sideways])
    with pytest.raises(ValueError, match="lateral_command_probability"):
        EnvConfig(lateral_command_probability=1.5).validate()


def test_zero_command_mix_replaces_the_configured_fraction_with_hold_station_commands():
    from apc_sim import world_processes as world
    from apc_sim.env_config import EnvConfig

    count = 20000
    uniform = world.sample_commands(np.random.default_rng(7), EnvConfig(), count)
    mixed = world.sample_commands(np.random.default_rng(7), EnvConfig(zero_command_probability=0.2), count)
    still = (mixed == 0.0).all(axis=1)
    assert abs(still.mean() - 0.2) < 0.015
    np.testing.assert_array_equal(mixed[~still], uniform[~still])  # the others are the uniform draw
    # after the sideways mix: a command can be drawn sideways and then zeroed, never the reverse
    both = world.sample_commands(
        np.random.default_rng(7), EnvConfig(lateral_command_probability=0.3, zero_command_probability=0.2), count
    )
    sideways = (both[:, [0, 2, 3]] == 0.0).all(axis=1) & (both[:, 1] != 0.0)
    assert abs((both == 0.0).all(axis=1).mean() - 0.2) < 0.015
    assert abs(sideways.mean() - 0.3 * 0.8) < 0.015
    with pytest.raises(ValueError, match="zero_command_probability"):
        EnvConfig(zero_command_probability=-0.1).validate()


def test_set_task_config_changes_the_draws_from_then_on_and_refuses_a_rebuild(make_env):
    """A curriculum's next phase: commands resampled after set_task_config follow the new config (here
    all zero); the running episodes keep their state; a field the env was built from is refused."""
    import dataclasses

    env = make_env(8, quiet_cfg(), scenario=None)
    before = env.commands.copy()
    assert not (before == 0.0).all()
    state = env.state.copy()
    env.set_task_config(dataclasses.replace(env.cfg, zero_command_probability=1.0))
    np.testing.assert_array_equal(env.state, state)
    np.testing.assert_array_equal(env.commands, before)  # nothing redrawn yet
    env.reset(np.arange(8))
    assert (env.commands == 0.0).all()
    kept = env.cfg
    for change in ({"episode_length_s": 5.0}, {"spawn_height_m": 1.0}, {"thruster_time_constant_s": 0.2}):
        with pytest.raises(ValueError, match="cannot change " + next(iter(change))):
            env.set_task_config(dataclasses.replace(kept, **change))
        assert env.cfg is kept
    with pytest.raises(ValueError, match="zero_command_probability"):
        env.set_task_config(dataclasses.replace(kept, zero_command_probability=2.0))
