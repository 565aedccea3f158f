"""The guidance laws on hand-made cases: path geometry and signs, and convergence of a kinematic robot.

The kinematic robot is a perfect velocity follower: the commanded body velocities (vx, vy, vz, yaw
rate) are integrated at 50 Hz, optionally with a world-frame current added and with sway ignored (a
robot like apc32, whose vy gain is 0.06).
"""

import math

import numpy as np
import pytest

from apc_common import robot_spec as spec
from apc_controller.guidance import (
    Circle,
    FigureEight,
    Line,
    LosConfig,
    LosState,
    Polyline,
    StationKeepingConfig,
    StationKeepingState,
    clip_command,
    los_command,
    station_keeping_command,
    wrap_angle,
)

DT = spec.POLICY_DT_S
LOW, HIGH = np.asarray(spec.COMMAND_LOW), np.asarray(spec.COMMAND_HIGH)


def kinematic_step(position, yaw, command, sway=True, current=(0.0, 0.0, 0.0)):
    """One 50 Hz step of a level robot that follows its velocity command exactly."""
    vx, vy, vz, yaw_rate = command
    vy = vy if sway else 0.0
    c, s = math.cos(yaw), math.sin(yaw)
    velocity = np.array([c * vx - s * vy, s * vx + c * vy, vz]) + np.asarray(current)
    return position + DT * velocity[: len(position)], yaw + DT * yaw_rate


def follow(path, position, yaw, seconds, speed=0.3, config=LosConfig(), **robot):
    """Run the LOS law on the kinematic robot; returns the cross-track errors, the heights, the outputs."""
    state, errors, heights, outputs = LosState(), [], [], []
    position = np.asarray(position, float)
    for _ in range(int(round(seconds / DT))):
        out = los_command(path, position, yaw, speed, config, state)
        state = out.state
        errors.append(out.point.cross_track_m)
        heights.append(position[2] if position.size == 3 else 0.0)
        outputs.append(out)
        position, yaw = kinematic_step(position, yaw, out.command, **robot)
    return np.array(errors), np.array(heights), outputs


# ----------------------------------------------------------------------------------------------
# Geometry and signs


def test_line_cross_track_sign_closest_point_and_progress():
    line = Line((0.0, 0.0), (10.0, 0.0))
    left = line.project((3.0, 2.0))
    right = line.project((3.0, -1.0))
    assert left.cross_track_m == pytest.approx(2.0) and right.cross_track_m == pytest.approx(-1.0)
    np.testing.assert_allclose(left.closest_m, [3.0, 0.0, 0.0])
    assert left.along_track_m == pytest.approx(3.0) and left.tangent_rad == pytest.approx(0.0)
    assert not left.finished and line.project((10.5, 0.0)).finished
    assert line.project((-2.0, 0.5)).along_track_m == pytest.approx(-2.0)
    # The sign follows the direction: the same point is on the right of the reversed line.
    assert Line((10.0, 0.0), (0.0, 0.0)).project((3.0, 2.0)).cross_track_m == pytest.approx(-2.0)


def test_diagonal_line_and_its_height():
    line = Line((1.0, 1.0, -1.0), (3.0, 3.0, -3.0))
    point = line.project((1.0, 3.0, 0.0))  # left of the +45 degree direction
    assert point.cross_track_m == pytest.approx(math.sqrt(2.0))
    assert point.tangent_rad == pytest.approx(math.pi / 4.0)
    np.testing.assert_allclose(point.closest_m, [2.0, 2.0, -2.0])


def test_circle_cross_track_sign_inside_and_outside():
    ccw = Circle((0.0, 0.0), 3.0, direction=1)
    cw = Circle((0.0, 0.0), 3.0, direction=-1)
    assert ccw.project((1.0, 0.0)).cross_track_m == pytest.approx(2.0)  # inside = left of a CCW circle
    assert ccw.project((5.0, 0.0)).cross_track_m == pytest.approx(-2.0)
    assert cw.project((1.0, 0.0)).cross_track_m == pytest.approx(-2.0)  # inside = right of a CW circle
    assert cw.project((5.0, 0.0)).cross_track_m == pytest.approx(2.0)
    point = ccw.project((5.0, 0.0))
    np.testing.assert_allclose(point.closest_m, [3.0, 0.0, 0.0], atol=1e-12)
    assert point.tangent_rad == pytest.approx(math.pi / 2.0)
    assert cw.project((5.0, 0.0)).tangent_rad == pytest.approx(-math.pi / 2.0)
    assert point.curvature_1pm == pytest.approx(1.0 / 3.0)
    assert cw.project((5.0, 0.0)).curvature_1pm == pytest.approx(-1.0 / 3.0)
    # Along-track: the arc from the start angle, in the direction of travel.
    assert ccw.project((0.0, 4.0)).along_track_m == pytest.approx(3.0 * math.pi / 2.0)
    assert cw.project((0.0, 4.0)).along_track_m == pytest.approx(3.0 * 3.0 * math.pi / 2.0)


def test_polyline_switches_segments_forward_only():
    path = Polyline([(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)])
    first = path.project((5.0, 1.0), 0)
    assert first.segment == 0 and first.cross_track_m == pytest.approx(1.0)
    # Past the first segment's end: the second segment (heading +y) is active; x = 10.5 is on its right.
    second = path.project((10.5, 2.0), 0)
    assert second.segment == 1 and second.cross_track_m == pytest.approx(-0.5)
    assert second.tangent_rad == pytest.approx(math.pi / 2.0)
    assert second.along_track_m == pytest.approx(12.0)
    # Never back: from segment 1 a point beside segment 0 is measured on segment 1's line.
    back = path.project((5.0, 0.0), 1)
    assert back.segment == 1 and back.cross_track_m == pytest.approx(5.0)
    assert path.project((10.0, 11.0), 1).finished
    # The switch distance turns the corner early.
    early = Polyline([(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)], switch_distance_m=1.0)
    assert early.project((9.2, 0.0), 0).segment == 1
    # Without a hint, the globally closest point.
    assert path.closest((9.0, 6.0)).segment == 1 and path.closest((6.0, -1.0)).segment == 0


@pytest.mark.parametrize(
    "make",
    [
        lambda: Line((0.0, 0.0), (0.0, 0.0)),
        lambda: Line((0.0, math.nan), (1.0, 0.0)),
        lambda: Circle((0.0, 0.0), 0.0),
        lambda: Circle((0.0, 0.0), 1.0, direction=0),
        lambda: Polyline([(0.0, 0.0)]),
        lambda: Polyline([(0.0, 0.0), (0.0, 0.0)]),
        lambda: FigureEight((0.0, 0.0), -1.0),
    ],
)
def test_bad_paths_are_rejected(make):
    with pytest.raises(ValueError):
        make()


# ----------------------------------------------------------------------------------------------
# Convergence of a kinematic robot


@pytest.mark.parametrize("sway", [True, False], ids=["sways", "no_sway"])
def test_converges_to_a_line_from_an_offset(sway):
    line = Line((0.0, 0.0, -1.0), (1000.0, 0.0, -1.0))
    errors, heights, _ = follow(line, (0.0, 2.0, 0.0), 0.8, 30.0, sway=sway)
    assert errors[0] == pytest.approx(2.0)
    settled = errors[int(20.0 / DT) :]
    assert np.abs(settled).max() < 0.05, "within 5 cm of the line 20 s after a 2 m offset"
    assert np.abs(errors).min() < 0.01
    assert np.abs(heights[int(20.0 / DT) :] + 1.0).max() < 0.02, "holds the path's height"


@pytest.mark.parametrize("start", [(1.0, 0.0), (5.0, 0.0)], ids=["inside", "outside"])
@pytest.mark.parametrize("sway", [True, False], ids=["sways", "no_sway"])
def test_converges_to_a_circle(start, sway):
    circle = Circle((0.0, 0.0), 3.0, direction=1)
    errors, _, outputs = follow(circle, start, math.pi / 2.0, 40.0, sway=sway)
    assert abs(errors[0]) == pytest.approx(2.0)
    assert np.abs(errors[int(25.0 / DT) :]).max() < 0.05, "within 5 cm of the circle after 25 s"
    progress = [o.point.along_track_m for o in outputs[int(25.0 / DT) :: 50]]
    assert np.all(np.diff(np.unwrap(np.array(progress) / 3.0)) > 0), "it goes round the right way"


def test_integral_term_removes_the_offset_a_current_leaves():
    line = Line((0.0, 0.0), (1000.0, 0.0))
    current = (0.0, 0.08, 0.0)  # across the line, to its left
    plain, _, _ = follow(line, (0.0, 0.0), 0.0, 60.0, config=LosConfig(integral_gain=0.0), current=current, sway=False)
    ilos, _, _ = follow(line, (0.0, 0.0), 0.0, 60.0, current=current, sway=False)
    assert plain[-1] > 0.1, "plain LOS holds a steady offset downstream"
    assert abs(ilos[-1]) < 0.01 and np.abs(ilos[int(45.0 / DT) :]).max() < 0.02


def test_follows_a_figure_eight_through_its_crossing():
    path = FigureEight((0.0, 0.0), 1.5, heading_rad=0.3)
    errors, _, outputs = follow(path, (0.0, 0.0), 0.3, 2.1 * 2.0 * math.pi * 1.5 / 0.5, speed=0.5)
    along = np.array([o.point.along_track_m for o in outputs])
    assert np.all(np.diff(along) > -1e-9), "progress never goes back, at the crossing either"
    assert outputs[-1].state.segment // 2 == 2, "two laps, one per lobe, done"
    assert np.abs(errors[int(5.0 / DT) :]).max() < 0.1


def test_polyline_is_followed_segment_after_segment():
    path = Polyline([(0.0, 0.0), (5.0, 0.0), (5.0, 5.0), (0.0, 5.0)], switch_distance_m=0.5)
    errors, _, outputs = follow(path, (0.0, -1.0), 0.0, 35.0, speed=0.5)
    segments = [o.point.segment for o in outputs]
    assert segments[-1] == 2 and np.all(np.diff(segments) >= 0)
    assert outputs[-1].point.finished
    before = [abs(e) for e, o in zip(errors, outputs) if o.point.segment == 0][-1]
    assert before < 0.1, "on the first line before its corner"


# ----------------------------------------------------------------------------------------------
# Station keeping


def hold(target, target_yaw, position, yaw, seconds, config=StationKeepingConfig(), **robot):
    state, distances, yaws = StationKeepingState(), [], []
    position = np.asarray(position, float)
    for _ in range(int(round(seconds / DT))):
        out = station_keeping_command(target, target_yaw, position, yaw, config, state)
        state = out.state
        distances.append(out.distance_m)
        yaws.append(yaw)
        position, yaw = kinematic_step(position, yaw, out.command, **robot)
    return np.array(distances), np.array(yaws), position, state


def test_station_keeping_converges_to_and_holds_a_pose():
    target = (2.0, -1.0, -0.5)
    distances, yaws, position, _ = hold(target, 1.0, (1.0, -0.5, 0.0), 0.3, 25.0)
    assert distances[0] > 1.0
    assert distances[int(15.0 / DT) :].max() < 0.05
    assert abs(position[2] + 0.5) < 0.02
    assert abs(wrap_angle(yaws[-1] - 1.0)) < 0.02, "the yaw returns to the target once there"


def test_station_keeping_integral_holds_against_a_current_without_sway():
    # A world current 0.1 m/s along y, a robot that does not sway, the target yaw across the current:
    # the integral learns the current and the heading turns surge against it.
    distances, yaws, _, state = hold((0.0, 0.0), 0.0, (0.0, 0.0), 0.0, 40.0, sway=False, current=(0.0, 0.1, 0.0))
    assert distances[int(25.0 / DT) :].max() < 0.05
    assert abs(state.integral_m_s[1]) > 0.0


def test_station_keeping_is_exact_with_sway_and_no_heading_offset():
    config = StationKeepingConfig(max_heading_offset_rad=0.0)
    distances, yaws, _, _ = hold((0.0, 0.0), 0.5, (0.0, 1.0), 0.5, 30.0, config=config, current=(0.05, 0.0, 0.0))
    assert np.abs(yaws - 0.5).max() < 1e-9, "the heading is held: sway does the work"
    assert distances[int(20.0 / DT) :].max() < 0.02


def test_station_keeping_integral_does_not_wind_up():
    config = StationKeepingConfig()
    state = StationKeepingState()
    for _ in range(1000):  # 20 s, 100 m away: the output is saturated throughout
        state = station_keeping_command((100.0, 0.0, 0.0), 0.0, (0.0, 0.0, 0.0), 0.0, config, state).state
    share = np.abs(np.asarray(state.integral_m_s) * config.integral_gain_per_s2)
    assert share.max() <= config.integral_limit_mps + 1e-12
    # Arrived: overshoot stays small, since the integral did not grow while saturated.
    distances, _, position, _ = hold((0.0, 0.0), 0.0, (-3.0, 0.0), 0.0, 25.0)
    assert position[0] < 0.2


# ----------------------------------------------------------------------------------------------
# The envelope and bad inputs


def test_outputs_stay_within_the_command_envelope():
    rng = np.random.default_rng(0)
    aggressive = LosConfig(heading_gain_per_s=50.0, max_yaw_rate_radps=10.0, depth_gain_per_s=10.0, max_vz_mps=5.0)
    paths = [Line((0, 0, 0), (5, 1, 0)), Circle((1, 1, -2), 0.5, -1), FigureEight((0, 0, 0), 1.0)]
    for _ in range(100):
        position = rng.uniform(-50, 50, 3)
        yaw = rng.uniform(-10, 10)
        speed = rng.uniform(0.0, HIGH[0])
        state = LosState(integral_m=rng.uniform(-5, 5), segment=int(rng.integers(0, 4)))
        for path in paths:
            for config in (LosConfig(), aggressive):
                command = los_command(path, position, yaw, speed, config, state).command
                assert np.all(command >= LOW) and np.all(command <= HIGH)
        sk = StationKeepingConfig(position_gain_per_s=20.0, max_speed_mps=5.0, max_vz_mps=5.0, max_yaw_rate_radps=9.0)
        command = station_keeping_command(rng.uniform(-50, 50, 3), 2.0, position, yaw, sk).command
        assert np.all(command >= LOW) and np.all(command <= HIGH)
    np.testing.assert_array_equal(clip_command([9.0, -9.0, 9.0, -9.0]), [HIGH[0], LOW[1], HIGH[2], LOW[3]])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_are_rejected(bad):
    line = Line((0.0, 0.0), (1.0, 0.0))
    with pytest.raises(ValueError, match="position"):
        los_command(line, (0.0, bad, 0.0), 0.0, 0.3)
    with pytest.raises(ValueError, match="yaw"):
        los_command(line, (0.0, 0.0, 0.0), bad, 0.3)
    with pytest.raises(ValueError, match="speed"):
        los_command(line, (0.0, 0.0, 0.0), 0.0, bad)
    with pytest.raises(ValueError, match="state"):
        los_command(line, (0.0, 0.0, 0.0), 0.0, 0.3, state=LosState(integral_m=bad))
    with pytest.raises(ValueError, match="position"):
        station_keeping_command((bad, 0.0), 0.0, (0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="yaw"):
        station_keeping_command((0.0, 0.0), bad, (0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="position"):
        station_keeping_command((0.0, 0.0), 0.0, (0.0, 0.0, bad), 0.0)
    with pytest.raises(ValueError, match="state"):
        station_keeping_command((0.0, 0.0), 0.0, (0.0, 0.0), 0.0, state=StationKeepingState((0.0, bad, 0.0)))
    with pytest.raises(ValueError):
        los_command(line, (0.0, 0.0), 0.0, 0.3, LosConfig(lookahead_m=bad))


def test_speed_outside_the_envelope_is_rejected():
    with pytest.raises(ValueError, match="speed"):
        los_command(Line((0.0, 0.0), (1.0, 0.0)), (0.0, 0.0), 0.0, HIGH[0] + 0.1)
    with pytest.raises(ValueError, match="speed"):
        los_command(Line((0.0, 0.0), (1.0, 0.0)), (0.0, 0.0), 0.0, -0.1)


def test_on_the_path_the_command_is_the_speed_along_it():
    command = los_command(Line((0.0, 0.0, -1.0), (10.0, 0.0, -1.0)), (2.0, 0.0, -1.0), 0.0, 0.3).command
    np.testing.assert_allclose(command, [0.3, 0.0, 0.0, 0.0], atol=1e-12)
    # On a circle, the yaw rate is the tangent's turn rate U kappa (feed-forward).
    command = los_command(Circle((0.0, 0.0), 3.0), (3.0, 0.0), math.pi / 2.0, 0.3).command
    np.testing.assert_allclose(command, [0.3, 0.0, 0.0, 0.1], atol=1e-12)


def test_heading_hold_turns_the_short_way_and_saturates():
    from apc_controller.guidance import heading_hold_yaw_rate

    assert float(heading_hold_yaw_rate(0.0, 0.2, gain_per_s=1.0, limit_radps=0.5)) == pytest.approx(0.2)
    assert float(heading_hold_yaw_rate(0.0, -0.2)) == pytest.approx(-0.2)
    # 170 deg to 190 deg: 20 deg to the left, not 340 to the right
    left = heading_hold_yaw_rate(math.radians(170.0), math.radians(-170.0), gain_per_s=1.0, limit_radps=1.0)
    assert float(left) == pytest.approx(math.radians(20.0))
    assert float(heading_hold_yaw_rate(0.0, 3.0)) == pytest.approx(0.5)  # clipped
    both = heading_hold_yaw_rate(np.array([0.0, 1.0]), 1.0, gain_per_s=2.0, limit_radps=5.0)
    assert both.tolist() == pytest.approx([2.0, 0.0])
