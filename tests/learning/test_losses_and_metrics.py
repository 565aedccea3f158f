"""Losses (4)-(5) and the metrics against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from apc_controller.evaluation import metrics
from apc_controller.learning.history import ObservationHistory
from apc_controller.learning.losses import predictor_loss, student_loss


def test_predictor_loss_equals_hand_computed_value():
    p = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    p_hat = torch.tensor([[0.5, 0.0], [0.0, 1.0]])  # |p - p_hat| mean = (0.5 + 0 + 0 + 1) / 4 = 0.375
    p_hat_s = torch.tensor([[1.0, 1.0], [0.0, 2.0]])  # |p - p_hat'| mean = (0 + 1 + 0 + 0) / 4 = 0.25
    # |p_hat - p_hat'| mean = (0.5 + 1 + 0 + 1) / 4 = 0.625
    expected = 0.375 + 0.2 * 0.25 + 0.2 * 0.625
    assert predictor_loss(p, p_hat, p_hat_s, alpha=0.2, beta=0.2).item() == pytest.approx(expected)
    assert predictor_loss(p, p_hat, p_hat_s, alpha=0.0, beta=1.0).item() == pytest.approx(0.375 + 0.625)


def test_student_loss_equals_hand_computed_value():
    z = torch.tensor([[1.0, -1.0, 0.0]])
    z_s = torch.tensor([[0.0, -1.0, 3.0]])  # mean |z - z'| = (1 + 0 + 3) / 3
    p_hat = torch.tensor([[0.0, 0.0]])
    p_hat_s = torch.tensor([[1.0, 3.0]])  # mean = 2
    assert student_loss(z, z_s, p_hat, p_hat_s, gamma=0.2).item() == pytest.approx(4 / 3 + 0.2 * 2)
    assert student_loss(z, z_s, p_hat, p_hat_s, gamma=0.0).item() == pytest.approx(4 / 3)  # w/o Re


def test_history_window_is_oldest_first_and_restarts_on_reset():
    history = ObservationHistory(2, length=3, obs_dim=1)
    window = history.push(torch.tensor([[1.0], [10.0]]))
    assert window[:, :, 0].tolist() == [[1, 1, 1], [10, 10, 10]]  # first push fills the window
    history.push(torch.tensor([[2.0], [20.0]]))
    window = history.push(torch.tensor([[3.0], [30.0]]), reset=torch.tensor([False, True]))
    assert window[:, :, 0].tolist() == [[1, 2, 3], [30, 30, 30]]


def test_student_aggregation_buffer_keeps_the_last_n_batches():
    """Stage 2's DAgger-style buffer: the last ``replay_iterations`` batches, oldest dropped first."""
    from apc_controller.learning.replay import BatchRing

    ring = BatchRing(2)
    batches = [tuple(torch.full((3, 1), float(i)) for _ in range(3)) for i in range(3)]
    assert ring.add(*batches[0])[0][:, 0].tolist() == [0, 0, 0]  # one batch so far
    for batch in batches[1:]:
        merged = ring.add(*batch)
    assert len(merged[0]) == 6  # two batches kept
    assert sorted(merged[0][:, 0].tolist()) == [1, 1, 1, 2, 2, 2]  # batch 0 dropped (order: slots)
    assert all(sorted(part[:, 0].tolist()) == [1, 1, 1, 2, 2, 2] for part in merged)
    assert BatchRing(1).add(*batches[0])[1][:, 0].tolist() == [0, 0, 0]


def test_normalised_tracking_is_one_when_perfect_and_floor_when_far():
    assert metrics.normalised_tracking(np.array(3.0), np.array(1.0)) == pytest.approx(1.0)
    assert metrics.normalised_tracking(np.array(0.0), np.array(0.0)) == 0.0


def test_velocity_rmse_and_steady_state_mask_on_a_hand_made_trajectory():
    dt = 0.5
    commands = np.zeros((8, 1, 4))
    commands[4:, 0, 0] = 1.0  # command changes at t = 2 s
    disturbance = np.zeros((8, 1, 3))
    disturbance[6:, 0, 1] = 5.0  # and the disturbance at t = 3 s
    assert metrics.steps_since_change(commands, disturbance)[:, 0].tolist() == [0, 1, 2, 3, 0, 1, 0, 1]
    disturbance[6:, 0, 1] = 0.0
    mask = metrics.steady_state_mask(commands, disturbance, dt, settle_s=1.0)
    # steps since change: 0 1 2 3 0 1 2 3 -> >= 1 s means >= 2 steps
    assert mask[:, 0].tolist() == [False, False, True, True, False, False, True, True]
    velocity = np.zeros((8, 1, 3))
    velocity[:, 0, 0] = [0, 0, 0.1, -0.1, 0, 0.5, 1.2, 0.8]
    rmse = metrics.velocity_rmse(velocity[:, 0], commands[:, 0, :3], mask[:, 0])
    # masked x errors: 0.1, -0.1, 0.2, -0.2; y, z errors 0 -> mean sq = (0.01 + 0.01 + 0.04 + 0.04) / 12
    assert rmse == pytest.approx(math.sqrt(0.10 / 12))


def test_command_following_gain_and_rmse_per_axis():
    commanded = np.array([[0.5, 0.4, -0.2], [-0.5, -0.4, 0.2], [1.0, 0.2, 0.0]])
    achieved = commanded * np.array([1.0, 0.0, 0.5])  # x followed, y ignored, z at half
    result = metrics.command_following(achieved, commanded)
    np.testing.assert_allclose(result["gain"][:2], [1.0, 0.0])
    assert result["gain"][2] == pytest.approx(0.5)
    assert result["rmse_mps"][1] == pytest.approx(math.sqrt((0.16 + 0.16 + 0.04) / 3))
    masked = metrics.command_following(achieved, commanded, mask=np.array([True, False, False]))
    assert masked["rmse_mps"][2] == pytest.approx(0.1)


def test_tracking_deficit_splits_the_lost_reward_by_term_and_termination():
    # one episode, 2 steps: vx commanded 0.5 and not followed, the rest perfect; dead at the second step
    lin_vel = np.zeros((2, 1, 3))
    commands = np.array([[[0.5, 0.0, 0.0, 0.0]]] * 2)
    r_ang = np.ones((2, 1))
    alive = np.array([[1.0], [0.0]])
    shares = metrics.tracking_deficit(lin_vel, commands, r_ang, alive)
    assert shares["vx"] == pytest.approx((1 - math.exp(-0.5)) / 4 / 2)
    assert shares["vy"] == shares["vz"] == shares["yaw_rate"] == 0.0
    assert shares["terminated"] == 0.5
    r_vel = math.exp(-0.5) + 2.0
    tracking = float(np.mean(metrics.normalised_tracking(np.full((2, 1), r_vel), r_ang) * alive))
    assert sum(shares.values()) == pytest.approx(1.0 - tracking)


def test_disturbance_mae():
    est = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    true = np.array([[2.0, 2.0, 1.0], [0.0, 0.0, 6.0]])
    assert metrics.disturbance_mae(est, true) == pytest.approx((1 + 0 + 2 + 0 + 0 + 6) / 6)
    assert metrics.disturbance_mae(est, true, mask=np.array([True, False])) == pytest.approx(1.0)


def test_fault_detection_delay_and_false_alarms():
    dt = 0.1
    true = np.ones((30, 4))
    true[10:, 2] = 0.0  # thruster 2 fails at step 10
    est = np.full((30, 4), 0.9)
    est[14:, 2] = 0.2  # detected 0.4 s later
    est[25:27, 0] = 0.3  # a false alarm on thruster 0 for 2 steps
    result = metrics.fault_detection(est, true, dt, window_s=1.0)
    assert result["failures"] == 1 and result["identified"] == 1
    assert result["delays_s"][0] == pytest.approx(0.4)
    healthy_time = 30 * 4 - 20
    assert result["false_alarm_rate"] == pytest.approx(2 / healthy_time)
    late = est.copy()
    late[14:22, 2] = 0.9  # estimate only falls at step 22: 1.2 s, too late
    late[22:, 2] = 0.2
    assert metrics.fault_detection(late, true, dt, window_s=1.0)["identified"] == 0
    summary = metrics.summarise_fault_runs([result, metrics.fault_detection(late, true, dt)])
    assert summary["failures"] == 2 and summary["identified_fraction"] == 0.5
    low, high = summary["identified_fraction_ci95"]
    assert low < 0.5 < high and 0.0 < low and high < 1.0


def test_wilson_interval_matches_a_hand_computed_value():
    # 40 of 100: p = 0.4, z = 1.96 -> (p + z^2/2n) / (1 + z^2/n) = 0.4037, half-width 0.0943
    low, high = metrics.wilson_ci95(40, 100)
    assert low == pytest.approx(0.3094, abs=2e-4) and high == pytest.approx(0.4980, abs=2e-4)
    assert metrics.wilson_ci95(0, 10)[0] == pytest.approx(0.0, abs=1e-12)
    assert all(math.isnan(x) for x in metrics.wilson_ci95(0, 0))


def test_t_quantile_matches_published_values():
    # two-sided 95 % (0.975 quantile) of Student's t, from the standard tables: no normal fallback
    # beyond 29 degrees of freedom (49 dof: 2.0096, not 1.96)
    for dof, expected in ((1, 12.7062), (7, 2.3646), (29, 2.0452), (30, 2.0423), (49, 2.0096), (199, 1.9720)):
        assert metrics.t_quantile(0.975, dof) == pytest.approx(expected, abs=1e-4), dof
    assert metrics.t_quantile(0.975, 10**7) == pytest.approx(1.959964, abs=1e-5)  # the normal's, in the limit
    assert metrics.t_quantile(0.5, 5) == pytest.approx(0.0, abs=1e-12)


def test_mean_ci95():
    values = np.array([1.0, 2.0, 3.0, 4.0] * 10)  # 40 values: 39 dof, t = 2.0227
    mean, half = metrics.mean_ci95(values)
    assert mean == pytest.approx(2.5)
    assert half == pytest.approx(2.0227 * np.std(values, ddof=1) / math.sqrt(40), rel=1e-4)
    # 50 values (the evaluation's episodes per level): t_0.975 with 49 dof = 2.0096
    fifty = np.arange(50.0)
    assert metrics.mean_ci95(fifty)[1] == pytest.approx(2.0096 * np.std(fifty, ddof=1) / math.sqrt(50), rel=1e-4)
    # small samples: 8 values, 7 degrees of freedom, 2.3646
    eight = np.arange(8.0)
    assert metrics.mean_ci95(eight)[1] == pytest.approx(2.3646 * np.std(eight, ddof=1) / math.sqrt(8), rel=1e-4)
    assert metrics.mean_ci95(np.array([3.0])) == (3.0, math.inf)
    assert all(math.isnan(x) for x in metrics.mean_ci95(np.array([])))


def test_compare_pairs_the_same_seeded_episodes_and_falls_back_to_welch():
    from apc_controller.evaluation.evaluate import compare

    # per-episode values that vary a lot between episodes but differ by a constant 0.01 (tracking) and
    # -0.02 m/s (RMSE; episode 3's PPO RMSE is NaN, so that pair is left out)
    base = np.array([0.80, 0.90, 0.70, 0.95, 0.85])
    rmse = np.array([0.30, 0.10, 0.40, 0.20, 0.25])
    apc = {
        "seed": 7,
        "disturbance_n": 50.0,
        "per_episode_tracking": list(base + 0.01),
        "per_episode_rmse": list(rmse - 0.02),
    }
    ppo = {
        "seed": 7,
        "disturbance_n": 50.0,
        "per_episode_tracking": list(base),
        "per_episode_rmse": [0.30, 0.10, 0.40, math.nan, 0.25],
    }
    paired = compare(apc, ppo)
    assert paired["method"] == "paired"
    assert paired["tracking_diff"][0] == pytest.approx(0.01)
    assert paired["tracking_diff"][1] == pytest.approx(0.0, abs=1e-12)  # a constant difference: no spread
    assert paired["rmse_diff"][0] == pytest.approx(-0.02)
    assert paired["apc_better_tracking"] and paired["apc_better_rmse"]
    # other seeds: the episodes are not matched, so Welch's interval, which the spread swamps
    welch = compare(apc, {**ppo, "seed": 8})
    assert welch["method"] == "welch"
    assert welch["tracking_diff"][0] == pytest.approx(0.01)
    # equal variances and sizes: Welch-Satterthwaite gives 2 (n - 1) = 8 degrees of freedom, t = 2.306
    expected_half = 2.306004 * math.sqrt(2 * np.var(base, ddof=1) / 5)
    assert welch["tracking_diff"][1] == pytest.approx(expected_half)
    assert not welch["apc_better_tracking"]
    # forces applied elsewhere (a diagnostic run) are other episodes too
    assert compare(apc, {**ppo, "disturbance_application": "centre"})["method"] == "welch"


def test_config_overrides_set_fields_and_refuse_unknown_names():
    from apc_controller.learning.config import apply_override, make_config

    cfg = make_config("apc32")
    apply_override(cfg, "stage2.mini_batches=6")
    apply_override(cfg, "stage2.env.fault_onset=period")
    apply_override(cfg, "stage1.env.disturbance_max_n=80")
    assert cfg.stage2.mini_batches == 6
    assert cfg.stage2.env_overrides["fault_onset"] == "period"
    assert cfg.stage1.env_overrides == {"disturbance_max_n": 80}
    apply_override(cfg, "stage1.runner.actor.hidden_dims=[128, 128]")
    assert cfg.stage1.runner["actor"]["hidden_dims"] == [128, 128]
    assert make_config("apc32").stage1.runner["actor"]["hidden_dims"] == [32, 32]  # not shared
    default = make_config("apc32").stage2.env_overrides
    assert cfg.stage2.env_overrides["fault_probability"] == default["fault_probability"]  # the others stay
    for bad, message in [
        ("stage2.minibatches=6", "no field"),
        ("stage2.env.fault_onst=period", "fault_onst"),
        ("stage2.env.fault_onset=sometimes", "fault_onset"),
        ("stage3.epochs=2", "override must"),
        ("stage2.epochs", "override must"),
        ("stage2.env.noise={}", "nested group"),
        ("stage1.runner.actor.hiden_dims=[8]", "no key 'actor.hiden_dims'"),
        ("stage2.runner.actor.hidden_dims=[8]", "override must"),
    ]:
        with pytest.raises(ValueError, match=message):
            apply_override(cfg, bad)
    with pytest.raises(ValueError, match="has no stage2"):
        apply_override(make_config("ppo"), "stage2.epochs=3")


def test_stage2_learning_rate_is_constant_or_a_cosine_to_the_final_value():
    from apc_controller.learning.config import Stage2Config
    from apc_controller.learning.runners import stage2_learning_rate

    constant = Stage2Config(learning_rate=1e-3, learning_rate_final=None, max_iterations=100)
    assert stage2_learning_rate(constant, 0) == stage2_learning_rate(constant, 100) == 1e-3
    decay = Stage2Config(learning_rate=1e-3, learning_rate_final=1e-5, max_iterations=100)
    assert stage2_learning_rate(decay, 0) == pytest.approx(1e-3)
    assert stage2_learning_rate(decay, 50) == pytest.approx((1e-3 + 1e-5) / 2)
    assert stage2_learning_rate(decay, 100) == pytest.approx(1e-5)
    assert stage2_learning_rate(decay, 150) == pytest.approx(1e-5)  # held after max_iterations
    rates = [stage2_learning_rate(decay, i) for i in range(101)]
    assert all(a >= b for a, b in zip(rates, rates[1:]))
