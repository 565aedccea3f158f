"""sim_node's actuation latency over Fast DDS: a thrust step sent in lockstep shows in /thrust_feedback
the configured number of ticks later (and, with a sub-step part, with that many fewer lag steps), and
invalid plant parameters stop the node at start with one line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ._util import require_sourced_env, wait_for

require_sourced_env()

from apc_common import robot_spec as spec  # noqa: E402
from apc_common import ros_conversions as conv  # noqa: E402

from ._probe import TickAnswerer  # noqa: E402

STEP_TICK = 10  # the commands stamped with this tick and later ask 30 N per thruster
THRUST_N = 30.0


@pytest.mark.probe_topics("/clock", "/joint_states", "/thrust_feedback")
@pytest.mark.parametrize("steps, substeps", [(0, 0), (3, 0), (2, 2)])
def test_latency_delays_the_thrust_step_by_its_ticks(stack, probe, steps, substeps):
    """The command of tick 10 is applied in the step 10 -> 11: with no latency the feedback stamped 11 is
    the first to rise; with k ticks of latency it is the one stamped 11 + k, and with m substeps more
    it has had 4 - m physics steps of rotor lag (30 N x (1 - (1 - b)^(4 - m)))."""
    last_tick = STEP_TICK + steps + 6
    answerer = TickAnswerer(probe, last_tick + 1, lambda tick: THRUST_N if tick >= STEP_TICK else 0.0)
    # A generous lockstep timeout: the simulator waits for every tick's answer even on a loaded machine.
    stack.sim(
        lockstep_timeout_s=1.0,
        noise_enabled=False,
        actuation_latency_steps=steps,
        actuation_latency_substeps=substeps,
    )
    try:
        wait_for(lambda: len(answerer.answered) > last_tick, timeout=120, what=f"{last_tick + 1} answered ticks")
        probe.wait_sim_time(last_tick * spec.POLICY_DT_S, timeout=60)
        wait_for(
            lambda: probe.count("/thrust_feedback") >= last_tick, timeout=30, what=f"{last_tick} feedback messages"
        )
    finally:
        answerer.close()
    missed = sorted(set(range(last_tick)) - set(answerer.answered))
    assert not missed, f"the test's controller never saw ticks {missed} (so the held command ran there)"
    feedback = {
        round(conv.time_to_ns(m.header.stamp) / conv.NANOSECONDS_PER_TICK): np.array(m.thrusts_n)
        for m in probe.messages("/thrust_feedback")
    }
    first = STEP_TICK + 1 + steps
    for tick in range(1, first):
        np.testing.assert_array_equal(feedback[tick], 0.0, err_msg=f"thrust at tick {tick}, before {first}")
    decay = math.exp(-spec.PHYSICS_DT_S / spec.THRUSTER_TIME_CONSTANT_S)
    expected = THRUST_N * (1 - decay ** (spec.POLICY_SUBSTEPS - substeps))
    np.testing.assert_allclose(feedback[first], expected, rtol=1e-9, err_msg=f"feedback at tick {first}")
    assert np.all(feedback[first + 1] > feedback[first])


@pytest.mark.parametrize(
    "name, value, expected",
    [
        ("actuation_latency_substeps", 4, "parameter actuation_latency_substeps must be an integer in 0..3"),
        ("actuation_latency_steps", -1, "parameter actuation_latency_steps must be an integer in 0..10"),
        ("mass_scale", -1.0, "parameter mass_scale must be a finite number > 0"),
        ("thrust_gain", [1.0, 1.0, 1.0], "parameter thrust_gain must be 4 finite numbers >= 0"),
    ],
)
def test_invalid_plant_parameter_stops_the_node_in_one_line(stack, name, value, expected):
    sim = stack.sim(wait=False, **{name: value})
    rc = sim.wait(timeout=60)
    lines = [line for line in sim.output.splitlines() if line.strip()]
    assert rc == 1, sim.output
    assert len(lines) == 1 and "Traceback" not in sim.output, sim.output
    assert lines[0].startswith("[sim_node] ERROR: cannot start: ") and expected in lines[0], sim.output
