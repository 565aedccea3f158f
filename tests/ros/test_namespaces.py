"""The stack in ROS namespaces: two complete stacks in one graph without cross-talk, and the recorder
recording its own namespace's topics (real processes over Fast DDS).

Every topic and service name of the stack is relative (apc_common.names), so ``-r __ns:=/robot1``
moves a node's topics, services and helper nodes under ``/robot1``. ``/clock`` is global by ROS
convention: two simulators in one graph each get their own by remapping (``-r /clock:=/robot1/clock``
on the simulator and on the nodes that run on its time).
"""

from __future__ import annotations

from ._util import require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import threading

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.node import Node
from std_srvs.srv import Trigger

from apc_common import names

from ._probe import Probe
from ._runs import stop_recorder

NAMESPACES = ("/robot1", "/robot2")
#: As in test_behaviour: the probe's wall-clock cmd_vel must not time out while a loaded machine starves it.
APC_PARAMS = {"cmd_vel_timeout_s": 5.0}
STACK_TOPICS = (names.CLOCK, names.ODOM, names.ACTUATOR_CMD, names.DIAGNOSTICS)


def _clock(namespace: str) -> dict[str, str]:
    """The remapping that gives the stack in ``namespace`` its own sim time."""
    return {names.CLOCK: names.qualify("clock", namespace)}


def _status(probe: Probe, namespace: str, node: str, component: str):
    """The latest DiagnosticStatus of ``node`` in ``namespace`` (None before the first)."""
    wanted = names.diagnostic_name(names.qualify(node, namespace), component)
    for msg in reversed(probe.messages(names.DIAGNOSTICS)):
        for status in msg.status:
            if status.name == wanted:
                return status
    return None


def _mean_vx(probe: Probe, t0: float, t1: float) -> float:
    odom = probe.window(names.ODOM, t0, t1)
    assert len(odom) >= 5, f"only {len(odom)} odom messages in [{t0:.2f}, {t1:.2f}] s"
    return float(np.mean([m.twist.twist.linear.x for m in odom]))


UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def _endpoints(node, topic: str) -> list[tuple[str, str]]:
    """(namespace, node name) of every publisher and subscription on ``topic``."""
    infos = node.get_publishers_info_by_topic(topic) + node.get_subscriptions_info_by_topic(topic)
    return [(info.node_namespace, info.node_name) for info in infos]


def _named_endpoints(node, topic: str) -> list[tuple[str, str]] | None:
    """The endpoints of ``topic`` once at least two nodes hold it and every owner is known.

    Fast DDS discovers an endpoint before the graph message that names its node; until that arrives
    the endpoint reads ``_NODE_NAME_UNKNOWN_``, which is discovery lag, not a node outside the stack.
    """
    endpoints = _endpoints(node, topic)
    if any(name == UNKNOWN_NODE for _, name in endpoints) or len({name for _, name in endpoints}) < 2:
        return None
    return endpoints


def test_names_resolve_in_a_namespace():
    from apc_controller.recorder_node import stack_topic_type

    assert names.qualify(names.ODOM) == "/odom" and names.qualify(names.SIM_RESET) == "/sim/reset"
    assert names.qualify(names.ODOM, "robot1/") == "/robot1/odom"
    assert names.qualify(names.CLOCK, "/robot1") == "/clock" == names.qualify(names.CLOCK)
    assert names.qualify(names.DIAGNOSTICS, "/a/b") == "/diagnostics"
    assert names.diagnostic_name("/robot1/apc_node", names.CONTROL_COMPONENT) == "robot1/apc_node: control loop"
    assert names.diagnostic_name("/sim_node", names.SIM_COMPONENT) == "sim_node: simulation"
    for bad in ("/1robot", "/robot-1", "/a//b"):
        with pytest.raises(ValueError):
            names.normalize_namespace(bad)
    assert stack_topic_type("/robot2/sim/ground_truth") == "apc_msgs/msg/SimGroundTruth"
    assert stack_topic_type("/odom") == "nav_msgs/msg/Odometry"
    assert stack_topic_type("/robot1/diagnostics") is None and stack_topic_type("/robot1/chatter") is None


def test_two_stacks_in_one_graph_do_not_cross_talk(stack, trained_bundle):
    probes = {
        ns: Probe(name="apc_test_probe", topics=STACK_TOPICS, namespace=ns, remap=_clock(ns)) for ns in NAMESPACES
    }
    one, two = probes.values()
    try:
        sims = {ns: stack.sim(namespace=ns, remap=_clock(ns), hardware_id=f"sim_{ns[1:]}") for ns in NAMESPACES}
        for probe in probes.values():
            wait_for(lambda p=probe: p.count(names.CLOCK) >= 1, timeout=60, what="tick 0 of each waiting simulator")

        # Only robot1's controller: robot2's lockstep simulator must stay at tick 0 (any command
        # stamped for it would advance it) while robot1's runs.
        one.set_cmd_vel(vx=0.5)
        two.set_cmd_vel()  # all zero: hold station
        apcs = {"/robot1": stack.apc(trained_bundle, namespace="/robot1", remap=_clock("/robot1"), **APC_PARAMS)}
        one.wait_sim_time(2.0, timeout=180)
        assert two.sim_time() == 0.0, f"robot2's simulator advanced to {two.sim_time()} s without its controller"
        assert two.count(names.ACTUATOR_CMD) == 0, "robot1's controller commanded robot2"
        apcs["/robot2"] = stack.apc(trained_bundle, namespace="/robot2", remap=_clock("/robot2"), **APC_PARAMS)

        # The graph: every endpoint of a stack's topic is a node of that stack's namespace, and no
        # stack node uses the global names.
        for ns, probe in probes.items():
            for name in (names.ODOM, names.JOINT_STATES, names.ACTUATOR_CMD, names.CMD_VEL):
                topic = names.qualify(name, ns)
                endpoints = wait_for(
                    lambda t=topic: _named_endpoints(probe.node, t),
                    timeout=60,
                    what=f"the endpoints of {topic}",
                )
                assert {namespace for namespace, _ in endpoints} == {ns}, f"{topic}: {endpoints}"
            readers = [n for _, n in _endpoints(probe.node, names.qualify(names.ACTUATOR_CMD, ns))]
            assert "sim_node_apc_actuator_cmd_reader" in readers, readers
            for name in (names.ODOM, names.ACTUATOR_CMD, names.CMD_VEL):
                assert not _endpoints(probe.node, names.qualify(name)), f"a node on {names.qualify(name)}"
        services = {name for name, _ in one.node.get_service_names_and_types()}
        assert {
            "/robot1/sim/reset",
            "/robot2/sim/reset",
            "/robot1/apc_node/reset",
            "/robot2/apc_node/reset",
        } <= services
        assert not {"/sim/reset", "/apc_node/reset"} & services

        # Each controller follows its own cmd_vel on its own simulator: reset both, then compare.
        starts = {}
        for ns, probe in probes.items():
            wait_for(
                lambda p=probe, n=ns: (
                    (s := _status(p, n, "apc_node", names.CONTROL_COMPONENT))
                    and {kv.key: kv.value for kv in s.values}.get("cmd_vel_timed_out") == "false"
                ),
                timeout=90,
                what=f"{ns}/apc_node following its probe's cmd_vel (its diagnostics)",
            )
            assert probe.call(Trigger, names.SIM_RESET, Trigger.Request()).success
            starts[ns] = probe.sim_time()
            assert probe.call(Trigger, names.APC_RESET, Trigger.Request()).success
        for ns, probe in probes.items():
            probe.wait_sim_time(starts[ns] + 3.6, timeout=240)
        vx1 = _mean_vx(one, starts["/robot1"] + 3.0, starts["/robot1"] + 3.5)
        vx2 = _mean_vx(two, starts["/robot2"] + 3.0, starts["/robot2"] + 3.5)
        print(f"vx after 3 s: robot1 {vx1:.3f} m/s (command 0.5), robot2 {vx2:.3f} m/s (command 0)")
        assert vx1 > 0.35, f"robot1 does not follow its 0.5 m/s command: {vx1:.3f} m/s"
        assert abs(vx2) < 0.3, f"robot2 follows robot1's command: {vx2:.3f} m/s"

        # Each node reports under its own name and hardware id.
        for ns, probe in probes.items():
            status = wait_for(lambda p=probe, n=ns: _status(p, n, "sim_node", names.SIM_COMPONENT), timeout=30)
            assert status.hardware_id == f"sim_{ns[1:]}"
        for process in (*sims.values(), *apcs.values()):
            assert process.proc.poll() is None and "Traceback" not in process.output
    finally:
        for probe in probes.values():
            probe.close()


def test_recorder_in_a_namespace_records_that_namespace(stack, tmp_path):
    from apc_controller.bags import read_bag

    sim = stack.sim(namespace="/robot1")  # lockstep without controller: tick 0 republished
    # Decoys: the same topic names in the root namespace and in /robot2.
    decoy = Probe(name="apc_test_decoy", topics=(names.CLOCK,))
    publishers = [decoy.node.create_publisher(Odometry, topic, 10) for topic in ("/odom", "/robot2/odom")]
    # A stamped cmd_vel (apc_node's cmd_vel_stamped) in /robot1, from a participant of its own (one
    # participant cannot have a topic of two types): recorded with the type its publisher offers.
    context = Context()
    rclpy.init(context=context)
    teleop = Node("apc_test_teleop", namespace="/robot1", context=context)
    stamped = teleop.create_publisher(TwistStamped, names.CMD_VEL, 10)
    stop = threading.Event()

    def publish() -> None:
        command = TwistStamped()
        command.twist.linear.x = 0.25
        while not stop.is_set():
            for pub in publishers:
                pub.publish(Odometry())
            stamped.publish(command)
            stop.wait(0.05)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    bag = tmp_path / "bag"
    try:
        recorder = stack.recorder(bag, namespace="/robot1", flush_period_s=0.1)
        for name in (names.ODOM, names.JOINT_STATES, names.IMU, names.THRUST_FEEDBACK, names.GROUND_TRUTH):
            recorder.wait_for_line(rf"first message on {names.qualify(name, '/robot1')}$", timeout=90)
        recorder.wait_for_line(r"first message on /diagnostics$", timeout=30)
        recorder.wait_for_line(r"first message on /robot1/cmd_vel$", timeout=30)
        stop_recorder(recorder)
    finally:
        stop.set()
        thread.join(2.0)
        decoy.close()
        teleop.destroy_node()
        rclpy.try_shutdown(context=context)
    counts: dict[str, int] = {}
    for topic, _, msg in read_bag(bag):
        counts[topic] = counts.get(topic, 0) + 1
        if topic == "/robot1/cmd_vel":
            assert msg.twist.linear.x == 0.25  # decoded as the TwistStamped it is
    assert counts.get("/robot1/odom", 0) >= 2, counts
    assert set(counts) <= {names.qualify(t, "/robot1") for t in names.RECORDED_TOPICS}, counts
    assert "/odom" not in counts and "/robot2/odom" not in counts
    assert "subscribed to /odom " not in recorder.output
    assert sim.proc.poll() is None


def test_run_mission_in_a_namespace(trained_bundle, tmp_path):
    """scripts/run_mission.py --namespace /robot1: the whole stack and the driver in /robot1, the bag
    holds /robot1's topics, and the report reads them."""
    import json

    from apc_controller.bags import read_bag

    from ._runs import run_short_mission

    result, out = run_short_mission(tmp_path, trained_bundle, "--namespace", "/robot1", timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    topics = {topic for topic, _, _ in read_bag(out / "bag")}
    assert {"/robot1/odom", "/robot1/cmd_vel", "/robot1/apc/actuator_cmd"} <= topics, topics
    assert not {"/odom", "/cmd_vel", "/apc/actuator_cmd"} & topics, topics
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["samples"] > 0 and "in /robot1" in (out / "report.md").read_text()
