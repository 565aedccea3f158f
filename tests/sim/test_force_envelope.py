"""The attainable-force envelope on cases whose answer is known by hand."""

import numpy as np
import pytest

from apc_common import robot_spec as spec
from apc_sim import force_envelope as fe


def test_cube_directions_are_the_26_unit_directions():
    directions = fe.cube_directions()
    assert directions.shape == (26, 3)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
    assert len({tuple(np.round(d, 6)) for d in directions}) == 26


@pytest.mark.parametrize(
    ("direction", "health", "expected_n"),
    [
        # Every live thruster at its limit along the trunk's x, the moments balanced by the pose:
        # the bound sum(|limit|) is reached.
        ((1, 0, 0), (1, 1, 1, 1), 4 * spec.THRUST_MAX_N),
        ((-1, 0, 0), (1, 1, 1, 1), 4 * -spec.THRUST_MIN_N),
        ((1, 0, 0), (1, 0, 1, 1), 3 * spec.THRUST_MAX_N),
    ],
)
def test_force_along_x_reaches_the_sum_of_the_live_thrust_limits(direction, health, expected_n):
    point = fe.attainable_force(np.array(direction, float), np.array(health, float), starts=3)
    assert point.force_n == pytest.approx(expected_n, abs=0.5)
    assert point.model_residual < 1e-4
    failed = np.array(health) == 0
    assert np.all(point.thrusts_n[failed] == 0.0)


def test_no_direction_exceeds_the_thrust_bound_and_mujoco_agrees_at_the_optimum():
    check = fe.MujocoWrench()
    for direction in ((0, 1, 0), (0, 0, -1), (1, 1, 1)):
        point = fe.attainable_force(np.array(direction, float), np.ones(4), starts=3)
        assert 0.0 < point.force_n <= 4 * spec.THRUST_MAX_N + 1e-6
        target = np.concatenate([point.force_n * point.direction, np.zeros(3)])
        np.testing.assert_allclose(check(point.joint_pos_rad, point.thrusts_n, np.ones(4)), target, atol=1e-2)
        lower, upper = spec.JOINT_LOWER_RAD - 1e-9, spec.JOINT_UPPER_RAD + 1e-9
        assert np.all((point.joint_pos_rad >= lower) & (point.joint_pos_rad <= upper))
