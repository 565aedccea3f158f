"""Floods of invalid (NaN) commands at ~15 k msg/s: both nodes reject them cheaply, report them, and
keep the loop going.

Real processes over Fast DDS: sim_node in lockstep, apc_node with the trained policy, the test probe
publishing a valid /cmd_vel, and scripts/benchmarks/flood.py flooding one node's command topic.
Asserted: the rejections are counted, logged once per second at most (unfixed, every rejection went
through a throttled logger call of ~0.7 ms and the simulator fell from ~130 to ~5 ticks/s), and raise
the node's /diagnostics to WARN; the loop keeps at least 8 % of its speed through the flood and
is back at speed right after it; the valid /cmd_vel is not lost. How fast the loop runs during the
flood depends on the machine's load (the flooder itself takes a core):
scripts/benchmarks/benchmark_floods.py measures it against the 50 % bar.
"""

from __future__ import annotations

from ros._util import REPO_ROOT, require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import re
import sys
import time

import pytest
from diagnostic_msgs.msg import DiagnosticStatus

FLOOD_RATE_HZ = 15000
FLOOD_S = 6.0
MEASURE_S = 3.0  # inside the flood, after its start-up


def _rate(probe, seconds: float) -> float:
    """Sim seconds per wall second over ``seconds`` of wall time."""
    t0_wall, t0_sim = time.monotonic(), probe.sim_time()
    time.sleep(seconds)
    return (probe.sim_time() - t0_sim) / (time.monotonic() - t0_wall)


def _diagnostics(probe, node: str) -> list[dict[str, str]]:
    """The key/values of ``node``'s /diagnostics so far, with its level under "level"."""
    return [
        {"level": m.status[0].level, **{kv.key: kv.value for kv in m.status[0].values}}
        for m in probe.messages("/diagnostics")
        if m.status[0].name.startswith(node)
    ]


@pytest.mark.probe_topics("/clock", "/diagnostics")
@pytest.mark.parametrize("topic", ["/apc/actuator_cmd", "/cmd_vel"])
def test_nan_flood_is_rejected_cheaply_and_the_controller_stays_in_control(
    topic, stack, probe, start_node, trained_bundle
):
    probe.set_cmd_vel(vx=0.3)
    stack.apc(trained_bundle, cmd_vel_timeout_s=2.0)
    wait_for(lambda: probe.cmd_vel_pub.get_subscription_count() > 0, timeout=60, what="apc_node on /cmd_vel")
    sim = stack.sim()
    probe.wait_sim_time(2.0, timeout=120)
    clean = _rate(probe, MEASURE_S)

    flooder = start_node(
        [
            sys.executable,
            str(REPO_ROOT / "scripts" / "benchmarks" / "flood.py"),
            "--topic",
            topic,
            "--rate",
            str(FLOOD_RATE_HZ),
            "--seconds",
            str(FLOOD_S),
        ]
    )
    flooder.wait_for_line(r"\[flood\] flooding", timeout=60)
    time.sleep(1.0)
    flooded = _rate(probe, MEASURE_S)
    assert flooder.wait(timeout=60) == 0, flooder.output
    sent = int(re.search(r"(\d+) NaN messages", flooder.output).group(1))
    time.sleep(1.0)
    after = _rate(probe, MEASURE_S)
    print(
        f"{topic}: clean {clean:.2f}x real time, flooded {flooded:.2f}x ({100 * flooded / clean:.0f} %), "
        f"after {after:.2f}x; {sent} messages sent"
    )

    assert sent >= 0.5 * FLOOD_RATE_HZ * FLOOD_S, f"the flooder sent only {sent} messages: not a flood"
    # A loose bound (the benchmark measures the 50 % bar): unfixed, the loop fell to 1-4 % of its rate;
    # fixed, it keeps 20-26 % here idle on 2 cores (the flooder takes one) and 12 % in a loaded run.
    assert flooded >= 0.08 * clean, f"the loop slowed from {clean:.2f}x to {flooded:.2f}x real time in the flood"
    assert after >= 0.5 * clean, f"the loop did not recover after the flood: {after:.2f}x against {clean:.2f}x"
    node, process = ("sim_node", sim) if topic == "/apc/actuator_cmd" else ("apc_node", None)
    key = "commands_rejected_in_window" if node == "sim_node" else "cmd_vel_rejected_in_window"
    reports = _diagnostics(probe, node)
    peak = max(int(d.get(key, 0)) for d in reports)
    assert peak >= 500, f"{node} counted at most {peak} rejections in a second of a {FLOOD_RATE_HZ} msg/s flood"
    assert any(d["level"] == DiagnosticStatus.WARN and int(d.get(key, 0)) >= 500 for d in reports), (
        f"{node} /diagnostics never WARN"
    )
    if process is not None:  # rejections are logged by the second, not per message
        lines = re.findall(r"rejected \d+ /apc/actuator_cmd messages in the last second", process.output)
        assert 1 <= len(lines) <= FLOOD_S + 3, f"{len(lines)} rejection log lines for a {FLOOD_S} s flood"
    apc_reports = _diagnostics(probe, "apc_node")
    assert apc_reports[-1]["cmd_vel_timeouts_total"] == "0", "the valid /cmd_vel was lost in the flood"
