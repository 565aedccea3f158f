"""Buoyancy: at rest the robot stays put; tilted 30 degrees it rights itself (no thrust, no noise)."""

import math

import numpy as np
import pytest

from apc_common import observation
from apc_common import robot_spec as spec

from ._simutil import quat_pitch, quat_roll, quiet_cfg, set_quat, zeros_action

STEPS_PER_S = int(round(1.0 / spec.POLICY_DT_S))


def _run(env, seconds):
    """Step with zero actions; return positions (T, N, 3) and roll, pitch (T, N) [deg]."""
    pos, roll, pitch = [], [], []
    action = zeros_action(env)
    for _ in range(int(seconds * STEPS_PER_S)):
        _, _, terminated, truncated, _ = env.step(action)
        assert not (terminated.any() or truncated.any())
        qpos = env.state[:, env._qpos]
        r, p = observation.roll_pitch(qpos[:, 3:7])
        pos.append(qpos[:, :3].copy())
        roll.append(np.degrees(r))
        pitch.append(np.degrees(p))
    return np.array(pos), np.array(roll), np.array(pitch)


@pytest.fixture(scope="module")
def tilt_runs():
    """Three robots for 12 s: level, rolled 30 deg, pitched 30 deg (termination disabled)."""
    from ._simutil import new_env

    env = new_env(3, quiet_cfg(termination_angle_rad=3.0))
    set_quat(env, 1, quat_roll(math.radians(30)))
    set_quat(env, 2, quat_pitch(math.radians(30)))
    start = env.state[:, env._qpos][:, :3].copy()
    np.testing.assert_allclose(env.buoyancy_n, env.model.body_subtreemass[env._trunk_id] * 9.81, rtol=1e-9)
    try:
        pos, roll, pitch = _run(env, 12.0)
    finally:
        env.close()
    return start, pos, roll, pitch


def test_at_rest_drift_under_5cm_in_10s(tilt_runs):
    start, pos, roll, _ = tilt_runs
    drift = np.linalg.norm(pos[: 10 * STEPS_PER_S, 0] - start[0], axis=-1)
    assert drift.max() < 0.05, f"drifted {drift.max():.4f} m"
    assert np.abs(roll[:, 0]).max() < 0.5  # left-right symmetric: no roll appears


def _window(series, t0, t1):
    return series[int(t0 * STEPS_PER_S) : int(t1 * STEPS_PER_S)]


def test_rights_itself_from_30deg_roll(tilt_runs):
    _, _, roll, _ = tilt_runs
    r = np.abs(roll[:, 1])
    assert r[0] > 25.0
    early, late = _window(r, 0.5, 2.0).max(), _window(r, 6.0, 8.0).max()
    assert late < 5.0, f"|roll| still {late:.2f} deg after 6 s"
    assert late < 0.5 * early  # the oscillation decays
    assert _window(r, 10.0, 12.0).max() < 3.0


def test_rights_itself_from_30deg_pitch(tilt_runs):
    """Pitch settles to the level robot's trim (the legs hang in the water, so the trim is a few
    degrees nose-down, not exactly 0): the deviation from it falls below 5 deg."""
    _, _, _, pitch = tilt_runs
    trim = _window(pitch[:, 0], 2.0, 12.0).mean()
    assert abs(trim) < 5.0
    dev = np.abs(pitch[:, 2] - trim)
    assert dev[0] > 20.0
    early, late = _window(dev, 0.5, 2.0).max(), _window(dev, 10.0, 12.0).max()
    assert late < 5.0, f"pitch still {late:.2f} deg off trim after 10 s"
    assert late < 0.5 * early
    assert np.abs(_window(pitch[:, 2], 10.0, 12.0)).max() < 8.0
