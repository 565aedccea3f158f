"""Offscreen rendering (apc_sim.rendering, apc_sim.offscreen_gl): the robot is drawn where its pose
says, its joints show, MP4s hold the frames they should, and a missing backend is one clear line.

The rendering tests need a working EGL or OSMesa and skip with the one-line reason without one.
A backend that does not work: tests/ros/test_video.py (with scripts/render_bag.py and a mission).
"""

import math

import numpy as np
import pytest

from apc_common import robot_spec as spec
from apc_sim import offscreen_gl
from apc_sim.robot_states import RobotStates

NOMINAL = np.array(spec.NOMINAL_JOINT_POS_RAD)
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
WIDTH, HEIGHT = 160, 120
#: A pixel belongs to the robot when it differs from the empty scene by more than this (sum of RGB).
CHANGED = 40


@pytest.fixture(scope="module")
def rendering():
    try:
        offscreen_gl.select_backend()
    except offscreen_gl.RenderingUnavailable as error:
        pytest.skip(str(error))
    from apc_sim import rendering

    return rendering


@pytest.fixture(scope="module")
def side_view(rendering):
    """A camera fixed on (0, 0, 2) looking along +y: world +x is to the right, +z up in the image."""
    camera = rendering.TrackingCamera(distance_m=4.0, azimuth_deg=90.0, elevation_deg=-10.0, fixed_lookat_m=(0, 0, 2))
    with rendering.RobotRenderer(WIDTH, HEIGHT, camera) as renderer:
        yield renderer


def _robot_pixels(frame: np.ndarray, empty: np.ndarray) -> np.ndarray:
    return np.abs(frame.astype(int) - empty.astype(int)).sum(axis=2) > CHANGED


def _centroid(mask: np.ndarray) -> tuple[float, float]:
    rows, cols = np.nonzero(mask)
    return float(rows.mean()), float(cols.mean())


def test_the_robot_is_drawn_where_its_base_pose_says(side_view):
    empty = side_view.render([0.0, -50.0, 2.0], LEVEL, NOMINAL)  # behind the camera: the scene alone
    assert empty.shape == (HEIGHT, WIDTH, 3) and empty.dtype == np.uint8
    assert empty.std() > 5, "the empty scene is one flat colour: no floor, no background drawn"
    pixels = {}
    for name, position in {"centre": (0, 0, 2), "left": (-1.2, 0, 2), "right": (1.2, 0, 2), "up": (0, 0, 2.8)}.items():
        mask = _robot_pixels(side_view.render(position, LEVEL, NOMINAL), empty)
        assert mask.mean() > 0.01, f"robot at {position}: only {mask.mean():.2%} of the frame changed"
        pixels[name] = _centroid(mask)
    (row_c, col_c), (_, col_l), (_, col_r), (row_u, _) = (pixels[k] for k in ("centre", "left", "right", "up"))
    assert abs(col_c - WIDTH / 2) < WIDTH / 8, f"robot at the look-at point drawn at column {col_c:.0f}"
    assert col_l < col_c - WIDTH / 8 and col_r > col_c + WIDTH / 8, (col_l, col_c, col_r)
    assert row_u < row_c - HEIGHT / 16, f"robot moved up but drawn at row {row_u:.0f} (was {row_c:.0f})"


def test_joints_and_orientation_change_the_frame(rendering):
    with rendering.RobotRenderer(WIDTH, HEIGHT) as renderer:  # the default camera, following the base
        base = renderer.render([3.0, 1.0, 2.0], LEVEL, NOMINAL)
        legs = NOMINAL.copy()
        legs[1::3] = spec.JOINT_UPPER_RAD[1::3]  # every thigh to its upper limit
        swung = renderer.render([3.0, 1.0, 2.0], LEVEL, legs)
        yaw = math.pi / 2
        turned = renderer.render([3.0, 1.0, 2.0], [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)], NOMINAL)
        again = renderer.render([3.0, 1.0, 2.0], LEVEL, NOMINAL)
    assert base.std() > 5
    np.testing.assert_array_equal(again, base)  # the same configuration draws the same frame
    for name, frame in (("thighs swung", swung), ("yawed 90 deg", turned)):
        changed = _robot_pixels(frame, base).mean()
        assert changed > 0.005, f"{name}: only {changed:.2%} of the frame changed"


def _moving_states(duration_s: float = 2.0) -> RobotStates:
    """The robot moving at 0.7 m/s along x at 50 Hz, its thighs swinging with a period of 3 s (so that no
    two times of a 2 s run look alike: the floor's squares are 1 m)."""
    t = np.arange(int(round(duration_s / spec.POLICY_DT_S)) + 1) * spec.POLICY_DT_S
    position = np.stack([0.7 * t, np.zeros_like(t), np.full_like(t, 2.0)], axis=1)
    joints = np.tile(NOMINAL, (t.size, 1))
    joints[:, 1::3] += 0.5 * np.sin(2 * math.pi * t / 3.0)[:, None]
    return RobotStates(t, position, np.tile(LEVEL, (t.size, 1)), joints)


def test_an_mp4_holds_one_frame_per_frame_time(rendering, tmp_path):
    import imageio_ffmpeg

    states = _moving_states(2.0)
    path = tmp_path / "episode.mp4"
    result = rendering.render_video(states, path, fps=25, width_px=64, height_px=48)
    assert result.frames == 51 == states.frame_times_s(25).size  # 0, 0.04, ..., 2.0 s
    assert path.is_file() and result.size_bytes == path.stat().st_size > 0
    assert not list(tmp_path.glob("*.partial*")), "the partial file was left behind"
    frames_read, seconds = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert frames_read == 51 and seconds == pytest.approx(51 / 25, abs=0.05)
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert tuple(meta["size"]) == (64, 48) and meta["fps"] == pytest.approx(25)
    decoded = [np.frombuffer(frame, np.uint8).reshape(48, 64, 3) for frame in reader]
    assert len(decoded) == 51
    assert np.abs(decoded[0].astype(int) - decoded[-1].astype(int)).mean() > 2, "the video does not show the motion"


def test_write_mp4_refuses_odd_sizes_and_mixed_frames(rendering, tmp_path):
    path = tmp_path / "bad.mp4"
    with pytest.raises(ValueError, match="even"):
        rendering.write_mp4([np.zeros((49, 64, 3), np.uint8)], path)
    with pytest.raises(ValueError, match="frame 1 has shape"):
        rendering.write_mp4([np.zeros((48, 64, 3), np.uint8), np.zeros((48, 62, 3), np.uint8)], path)
    with pytest.raises(ValueError, match="no frames"):
        rendering.write_mp4([], path)
    assert not list(tmp_path.iterdir()), "a failed write left a file"


def test_snapshot_strip_puts_the_frames_side_by_side(rendering):
    states = _moving_states(2.0)
    strip = rendering.snapshot_strip(states, [0.0, 1.0, 2.0], width_px=64, height_px=48, gap_px=4)
    assert strip.shape == (48, 3 * 64 + 2 * 4, 3) and strip.dtype == np.uint8
    assert np.all(strip[:, 64:68] == 255), "no white gap between the first two frames"
    with rendering.RobotRenderer(64, 48) as renderer:
        np.testing.assert_array_equal(strip[:, 136:], renderer.render_state(states, states.index_at(2.0)))
        np.testing.assert_array_equal(strip[:, :64], renderer.render_state(states, 0))
    assert np.abs(strip[:, :64].astype(int) - strip[:, 136:].astype(int)).mean() > 2


def test_robot_states_pick_the_last_sample_at_or_before_a_time():
    states = _moving_states(1.0)
    np.testing.assert_array_equal(states.index_at([-1.0, 0.0, 0.019, 0.02, 0.5, 7.0]), [0, 0, 0, 1, 25, 50])
    assert states.frame_times_s(25).size == 26 and states.frame_times_s(10).size == 11
    later = states.since(0.5)
    assert later.time_s[0] == pytest.approx(0.5) and later.time_s.size == 26
    quat = np.tile([2.0, 0.0, 0.0, 0.0], (states.time_s.size, 1))
    assert np.allclose(
        RobotStates(states.time_s, states.base_position_m, quat, states.joint_pos_rad).base_quat_wxyz, LEVEL
    )
    with pytest.raises(ValueError, match="no states at or after"):
        states.since(5.0)
    with pytest.raises(ValueError, match="joint_pos_rad must have shape"):
        RobotStates(states.time_s, states.base_position_m, states.base_quat_wxyz, states.joint_pos_rad[:, :11])
    with pytest.raises(ValueError, match="non-decreasing"):
        RobotStates(states.time_s[::-1], states.base_position_m, states.base_quat_wxyz, states.joint_pos_rad)
    bad = states.base_position_m.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        RobotStates(states.time_s, bad, states.base_quat_wxyz, states.joint_pos_rad)


def test_mujoco_gl_off_is_refused(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "off")
    monkeypatch.setattr(offscreen_gl, "_selected", None)
    with pytest.raises(offscreen_gl.RenderingUnavailable, match="MUJOCO_GL=off turns it off"):
        offscreen_gl.select_backend()
