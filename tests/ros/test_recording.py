"""recorder_node writes a real MCAP bag of the running stack, and the report reads it back.

Three real processes over Fast DDS (sim_node in lockstep, apc_node, recorder_node); the bag is read
with rosbags (apc_controller.bags) and turned into the ROS report, cropped at a start time as
scripts/run_mission.py does after its reset.
"""

from __future__ import annotations

import json
import signal
import time

import numpy as np
import pytest

from apc_common import robot_spec as spec

from ._util import require_sourced_env

require_sourced_env()

TOPICS = (
    "/odom",
    "/joint_states",
    "/imu",
    "/thrust_feedback",
    "/sim/ground_truth",
    "/apc/actuator_cmd",
    "/apc/disturbance_estimate",
)


def test_recorder_bag_holds_the_stack_and_the_report_reads_it(stack, bundle_path, tmp_path):
    from apc_controller.bags import read_bag
    from apc_controller.evaluation.report import load_run, write_report

    bag = tmp_path / "bag"
    recorder = stack.recorder(bag)
    stack.apc(bundle_path)
    stack.sim(mode="lockstep")
    for topic in TOPICS:  # the recorder announces each topic's first message
        recorder.wait_for_line(rf"first message on {topic}\b", timeout=60)
    recorder.wait_for_line(r"first message on /diagnostics", timeout=30)
    time.sleep(3.0)  # lockstep runs faster than real time: several seconds of sim time
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=15) == 0, f"recorder_node did not exit cleanly; its output:\n{recorder.output}"
    assert recorder.wait_for_line(r"wrote \d+ messages", timeout=5)

    assert (bag / "metadata.yaml").is_file() and list(bag.glob("*.mcap")), "not a rosbag2 MCAP bag"
    counts: dict[str, int] = {}
    odom_stamps, log_times = [], []
    for topic, log_ns, msg in read_bag(bag):
        counts[topic] = counts.get(topic, 0) + 1
        if topic == "/odom":
            odom_stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            log_times.append(log_ns * 1e-9)
        elif topic == "/joint_states" and counts[topic] == 1:
            assert tuple(msg.name) == spec.JOINT_NAMES
        elif topic == "/apc/actuator_cmd" and counts[topic] == 1:
            assert len(msg.thrusts_n) == spec.NUM_THRUSTERS
    for topic in TOPICS:
        assert counts.get(topic, 0) >= 20, f"{topic}: {counts.get(topic, 0)} messages in the bag"
    # lockstep republishes tick 0 until the controller's first command: equal stamps only there
    stamps = np.array(odom_stamps)
    assert np.all(np.diff(stamps) >= 0), "odometry stamps went back"
    assert np.all(np.diff(stamps[stamps > 0]) > 0), "an odometry tick recorded twice after the start"
    # receive times are on the recorder's sim clock: close to the stamps, not wall time
    assert abs(np.median(np.array(log_times) - np.array(odom_stamps))) < 1.0

    full = load_run(bag)
    start_s = float(np.median(full["time_s"]))
    cropped = load_run(bag, start_time_s=start_s)
    assert cropped["time_s"][0] >= start_s and 0 < cropped["time_s"].size < full["time_s"].size
    with pytest.raises(ValueError, match="no /odom messages after"):
        load_run(bag, start_time_s=full["time_s"][-1] + 10.0)

    result = write_report(bag, tmp_path / "report", start_time_s=start_s)
    assert json.loads((tmp_path / "report" / "metrics.json").read_text())["start_time_s"] == start_s
    assert result["samples"] == cropped["time_s"].size
    assert 0.0 <= result["tracking"] <= 1.0 and np.isfinite(result["disturbance_mae_settled_n"])
    assert "mission start" in (tmp_path / "report" / "report.md").read_text()
