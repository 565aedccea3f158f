"""sim_node + apc_node over Fast DDS: message exchange, lockstep and realtime timing, services,
bad inputs and the watchdog (any APC bundle: the trained one if present, else a smoke one)."""

from __future__ import annotations

from ._util import require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import Twist, Vector3
from std_srvs.srv import Trigger

from apc_common import robot_spec as spec
from apc_msgs.msg import ActuatorCommand
from apc_msgs.srv import InjectFault, SetDisturbance

from ._probe import stamp_s

TICK = spec.POLICY_DT_S


def _running(probe, after_s=1.0, timeout=120.0):
    """Wait until the lockstep loop has advanced past ``after_s`` of sim time."""
    return probe.wait_sim_time(after_s, timeout=timeout)


@pytest.mark.probe_topics(
    "/clock",
    "/joint_states",
    "/imu",
    "/odom",
    "/thrust_feedback",
    "/sim/ground_truth",
    "/apc/actuator_cmd",
    "/apc/disturbance_estimate",
    "/diagnostics",
)
def test_nodes_exchange_messages_and_lockstep_advances_clock(stack, probe, bundle_path):
    sim = stack.sim()
    # Alone, a lockstep sim holds tick 0 (republished) until the first command.
    wait_for(lambda: probe.count("/joint_states") >= 1, timeout=30, what="tick 0 from the waiting sim")
    time.sleep(1.0)
    assert probe.sim_time() == 0.0
    apc = stack.apc(bundle_path)
    _running(probe, 2.0)
    # (the probe may discover apc_node a little after the sim did)
    wait_for(lambda: probe.count("/apc/actuator_cmd") >= 100, timeout=60, what="100 commands seen by the probe")

    # /clock advances one tick at a time: consecutive stamps k * 0.02 s.
    clocks = [stamp_s(m) for m in probe.messages("/clock")]
    ticks = np.round(np.array(clocks) / TICK).astype(int)
    assert np.allclose(np.array(clocks), ticks * TICK, atol=1e-9)
    steps = np.diff(ticks)
    assert set(steps.tolist()) <= {0, 1}, f"clock jumped: {sorted(set(steps.tolist()))}"
    assert ticks[-1] >= 100

    js = probe.latest("/joint_states")
    assert list(js.name) == list(spec.JOINT_NAMES)
    assert len(js.position) == len(js.velocity) == len(js.effort) == 12
    assert js.header.frame_id == spec.BASE_FRAME
    imu = probe.latest("/imu")
    assert imu.header.frame_id == spec.IMU_FRAME
    q = imu.orientation
    assert math.isclose(q.w**2 + q.x**2 + q.y**2 + q.z**2, 1.0, rel_tol=1e-6)
    assert imu.angular_velocity_covariance[0] > 0
    odom = probe.latest("/odom")
    assert (odom.header.frame_id, odom.child_frame_id) == (spec.ODOM_FRAME, spec.BASE_FRAME)
    assert len(probe.latest("/thrust_feedback").thrusts_n) == 4
    truth = probe.latest("/sim/ground_truth")
    assert truth.header.frame_id == spec.ODOM_FRAME and list(truth.thruster_health) == [1.0] * 4

    # Every command answers a sensor tick: its stamp is one of the published /joint_states stamps.
    cmds = probe.messages("/apc/actuator_cmd")
    assert len(cmds) >= 50
    assert all(len(c.joint_position_targets_rad) == 12 and len(c.thrusts_n) == 4 for c in cmds)
    js_stamps = {round(stamp_s(m) / TICK) for m in probe.messages("/joint_states")}
    cmd_stamps = [round(stamp_s(c) / TICK) for c in cmds]
    answered = sum(s in js_stamps for s in cmd_stamps)
    assert answered >= 0.95 * len(cmd_stamps)  # (the probe may miss a best-effort sensor message)
    assert len(set(cmd_stamps)) >= 0.9 * len(cmd_stamps)  # about one command per tick

    est = probe.latest("/apc/disturbance_estimate")
    assert est is not None and est.header.frame_id == spec.ODOM_FRAME
    assert len(est.thruster_health) == 4 and all(0.0 <= h <= 1.0 for h in est.thruster_health)
    assert len(est.latent) > 0

    def diagnostics():
        m = probe.latest("/diagnostics")
        values = {kv.key: kv.value for kv in m.status[0].values} if m else {}
        return values if int(values.get("steps_in_window", 0)) > 0 else None

    values = wait_for(diagnostics, timeout=30, what="/diagnostics of a window with control steps")
    assert 0 < float(values["compute_p50_ms"]) <= float(values["compute_p99_ms"])
    assert int(values["missed_ticks_total"]) == 0 and int(values["stale_events_total"]) == 0
    assert values["cmd_vel_timed_out"] in ("true", "false") and len(values["cmd_vel_in_use"].split()) == 4
    assert sim.proc.poll() is None and apc.proc.poll() is None


def test_realtime_mode_runs_at_real_time(stack, probe, bundle_path):
    stack.sim(mode="realtime", real_time_factor=1.0)
    stack.apc(bundle_path)
    wait_for(lambda: probe.count("/apc/actuator_cmd") >= 10, timeout=60, what="commands seen by the probe")
    t_sim0, t_wall0, n0 = probe.sim_time(), time.monotonic(), probe.count("/apc/actuator_cmd")
    time.sleep(3.0)
    t_sim1, t_wall1, n1 = probe.sim_time(), time.monotonic(), probe.count("/apc/actuator_cmd")
    rtf = (t_sim1 - t_sim0) / (t_wall1 - t_wall0)
    assert 0.8 <= rtf <= 1.1, f"realtime mode ran at {rtf:.2f} x real time"
    rate = (n1 - n0) / (t_wall1 - t_wall0)
    assert rate > 0.8 * 50, f"the controller answered at {rate:.1f} Hz"  # one command per 50 Hz tick


def test_services(stack, probe):
    stack.sim()  # no controller: services work while the lockstep sim waits at tick 0
    bad = probe.call(InjectFault, "/sim/inject_fault", InjectFault.Request(thruster_index=7, health=0.0))
    assert not bad.success and "thruster_index" in bad.message
    bad = probe.call(InjectFault, "/sim/inject_fault", InjectFault.Request(thruster_index=1, health=1.5))
    assert not bad.success and "health" in bad.message
    bad = probe.call(InjectFault, "/sim/inject_fault", InjectFault.Request(thruster_index=1, health=float("nan")))
    assert not bad.success
    ok = probe.call(InjectFault, "/sim/inject_fault", InjectFault.Request(thruster_index=2, health=0.25))
    assert ok.success, ok.message

    nan = SetDisturbance.Request(use_random_process=False, force_n=Vector3(x=float("nan"), y=0.0, z=0.0))
    bad = probe.call(SetDisturbance, "/sim/set_disturbance", nan)
    assert not bad.success and "finite" in bad.message
    force = SetDisturbance.Request(use_random_process=False, force_n=Vector3(x=10.0, y=-20.0, z=5.0))
    assert probe.call(SetDisturbance, "/sim/set_disturbance", force).success

    def truth_shows():
        m = probe.latest("/sim/ground_truth")
        return (
            m is not None
            and list(m.thruster_health) == [1.0, 1.0, 0.25, 1.0]
            and (m.disturbance_force_n.x, m.disturbance_force_n.y, m.disturbance_force_n.z) == (10.0, -20.0, 5.0)
        )

    wait_for(truth_shows, timeout=10, what="ground truth with the fault and the force")
    m = probe.latest("/sim/ground_truth")
    body = np.array([m.disturbance_force_body_n.x, m.disturbance_force_body_n.y, m.disturbance_force_body_n.z])
    assert np.linalg.norm(body) == pytest.approx(np.linalg.norm([10.0, -20.0, 5.0]), rel=1e-9)

    random = SetDisturbance.Request(use_random_process=True)
    assert probe.call(SetDisturbance, "/sim/set_disturbance", random).success  # disturbance_max_n 0: none
    reset = probe.call(Trigger, "/sim/reset", Trigger.Request())
    assert reset.success, reset.message

    def reset_shows():
        m = probe.latest("/sim/ground_truth")
        return (
            m is not None
            and list(m.thruster_health) == [1.0] * 4
            and (m.disturbance_force_n.x, m.disturbance_force_n.y, m.disturbance_force_n.z) == (0.0, 0.0, 0.0)
        )

    wait_for(reset_shows, timeout=10, what="ground truth after the reset")


def test_bad_inputs_are_ignored(stack, probe, bundle_path):
    sim = stack.sim()
    apc = stack.apc(bundle_path)
    _running(probe, 1.0)
    nan_twist = Twist()
    nan_twist.linear.x = float("nan")
    wrong = ActuatorCommand(joint_position_targets_rad=[0.0] * 11, thrusts_n=[0.0] * 5)
    inf = ActuatorCommand(
        joint_position_targets_rad=list(spec.NOMINAL_JOINT_POS_RAD), thrusts_n=[0.0, float("inf"), 0.0, 0.0]
    )
    # One kind after the other for 1.5 s each: the nodes log their rejections once a second, with the last reason.
    for msg, pub in ((wrong, probe.actuator_pub), (inf, probe.actuator_pub), (nan_twist, probe.cmd_vel_pub)):
        for _ in range(30):
            pub.publish(msg)
            time.sleep(0.05)
    sim.wait_for_line(r"rejected \d+ /apc/actuator_cmd messages .*12 joint targets and 4 thrusts", timeout=20)
    sim.wait_for_line(r"rejected \d+ /apc/actuator_cmd messages .*non-finite", timeout=20)
    apc.wait_for_line(r"ignored \d+ invalid messages .*/cmd_vel: non-finite", timeout=20)
    # A /cmd_vel that stops arriving times out (0.5 s of sim time) to a zero velocity command.
    probe.set_cmd_vel(vx=0.3)
    wait_for(lambda: probe.count("/apc/actuator_cmd") > 0, timeout=30, what="commands")
    time.sleep(1.0)
    probe.stop_cmd_vel()
    apc.wait_for_line(r"/cmd_vel timed out: zero velocity command", timeout=30)
    # Neither died and the loop keeps going.
    t = probe.sim_time()
    probe.wait_sim_time(t + 1.0, timeout=60)
    assert sim.proc.poll() is None and apc.proc.poll() is None
    assert "Traceback" not in sim.output + apc.output


# One rerun: in one full-suite run the restarted controller's commands never reached the simulator in
# 90 s after the SIGKILL (the killed participant's Fast DDS shared-memory buffers: the open defect of
# docs/ros_interface.md, as in tests/reliability/test_recorder.py). It passes alone and in other runs.
@pytest.mark.flaky(reruns=1)
def test_watchdog_zeroes_thrust_when_controller_dies_and_control_resumes(stack, probe, bundle_path):
    sim = stack.sim()
    apc = stack.apc(bundle_path)
    probe.set_cmd_vel(vx=0.5)
    _running(probe, 2.0)

    def thrust_active():
        m = probe.latest("/thrust_feedback")
        return m is not None and max(abs(x) for x in m.thrusts_n) > 0.5

    wait_for(thrust_active, timeout=60, what="the controller's thrust")

    apc.kill()  # SIGKILL: no goodbye
    t_kill = probe.sim_time()
    sim.wait_for_line(r"watchdog: no valid /apc/actuator_cmd", timeout=60)

    def thrust_zero():
        m = probe.latest("/thrust_feedback")
        return stamp_s(m) > t_kill and max(abs(x) for x in m.thrusts_n) < 0.05

    wait_for(thrust_zero, timeout=60, what="thrust feedback to decay to zero")
    # The lockstep sim did not deadlock: it keeps advancing (one tick per lockstep_timeout_s).
    t = probe.sim_time()
    probe.wait_sim_time(t + 0.1, timeout=20)
    assert sim.proc.poll() is None

    stack.apc(bundle_path)  # restart
    sim.wait_for_line(r"actuator commands resumed", timeout=90)
    t_restart = probe.sim_time()
    probe.wait_sim_time(t_restart + 1.0, timeout=120)
    wait_for(thrust_active, timeout=60, what="thrust again after the restart")
