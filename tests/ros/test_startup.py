"""apc_node on its own terms: refuses bad policy bundles (non-zero exit, clear message), runs the PPO
baseline (no estimate), holds the robot safe on stale sensors."""

from __future__ import annotations

from ._util import require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import shutil

from ._probe import stamp_s


def _refusal(stack, policy_path):
    p = stack.apc(policy_path, wait=False)
    rc = p.wait(timeout=120)
    return rc, p.output


def test_refuses_missing_bundle(stack, tmp_path):
    rc, out = _refusal(stack, tmp_path / "no_such_bundle")
    assert rc != 0, out
    assert "cannot start" in out and "missing manifest.json or weights.safetensors" in out, out
    assert "apc_node started" not in out
    assert "Traceback" not in out


def test_refuses_tampered_bundle(stack, bundle_path, tmp_path):
    copy = tmp_path / "tampered"
    shutil.copytree(bundle_path, copy)
    weights = copy / "weights.safetensors"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0x01  # one flipped bit in the tensor data
    weights.write_bytes(bytes(data))
    rc, out = _refusal(stack, copy)
    assert rc != 0, out
    assert "cannot start" in out and "SHA-256" in out and "tampered" in out, out
    assert "apc_node started" not in out


def test_ppo_bundle_runs_without_estimate(stack, probe, ppo_bundle):
    stack.sim()
    apc = stack.apc(ppo_bundle)
    assert "estimate off" in apc.output
    # (the probe discovers apc_node a moment after the sim does: wait for what it sees)
    wait_for(lambda: probe.count("/apc/actuator_cmd") >= 50, timeout=60, what="50 commands seen by the probe")
    assert probe.count("/apc/disturbance_estimate") == 0
    wait_for(lambda: probe.latest("/diagnostics"), timeout=30, what="/diagnostics")
    cmd = probe.latest("/apc/actuator_cmd")
    assert stamp_s(cmd) > 0.5 and len(cmd.thrusts_n) == 4


def test_stale_sensors_give_safe_output(stack, probe, bundle_path):
    """No simulator: the test publishes /joint_states, /imu, /odom (wall-clock stamps) but no
    /thrust_feedback, then adds it: apc_node holds the robot safe, then controls."""
    import threading

    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu, JointState

    from apc_common import robot_spec as spec
    from apc_msgs.msg import ThrustFeedback

    node = probe.node
    pubs = {
        "js": node.create_publisher(JointState, "/joint_states", 10),
        "imu": node.create_publisher(Imu, "/imu", 10),
        "odom": node.create_publisher(Odometry, "/odom", 10),
        "thrust": node.create_publisher(ThrustFeedback, "/thrust_feedback", 10),
    }
    with_thrust = threading.Event()
    stop = threading.Event()

    def publish_sensors():
        while not stop.is_set():
            stamp = node.get_clock().now().to_msg()
            imu = Imu()
            imu.header.stamp, imu.orientation.w = stamp, 1.0
            odom = Odometry()
            odom.header.stamp, odom.pose.pose.orientation.w = stamp, 1.0
            js = JointState(
                name=list(spec.JOINT_NAMES), position=spec.NOMINAL_JOINT_POS_RAD.tolist(), velocity=[0.0] * 12
            )
            js.header.stamp = stamp
            pubs["imu"].publish(imu)
            pubs["odom"].publish(odom)
            if with_thrust.is_set():
                thrust = ThrustFeedback(thrusts_n=[0.0] * 4)
                thrust.header.stamp = stamp
                pubs["thrust"].publish(thrust)
            pubs["js"].publish(js)
            stop.wait(0.02)

    publisher = threading.Thread(target=publish_sensors, daemon=True)
    publisher.start()
    try:
        apc = stack.apc(bundle_path, use_sim_time=False)
        apc.wait_for_line(r"sensors stale", timeout=60)
        wait_for(lambda: probe.count("/apc/actuator_cmd") >= 10, timeout=60, what="safe commands")
        for cmd in probe.messages("/apc/actuator_cmd"):
            assert list(cmd.thrusts_n) == [0.0] * 4
            assert list(cmd.joint_position_targets_rad) == spec.NOMINAL_JOINT_POS_RAD.tolist()
        with_thrust.set()
        apc.wait_for_line(r"sensors back: control resumed", timeout=60)
        assert apc.proc.poll() is None
    finally:
        stop.set()
        publisher.join(2.0)
