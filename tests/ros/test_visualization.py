"""What RViz and Foxglove need, recorded from real processes: robot_description, /tf, /tf_static, markers.

sim_node (lockstep), apc_node (the APC bundle) and recorder_node run over Fast DDS; the MCAP bag is
read back with the mcap-ros2 decoder and with rosbags, as a viewer would: every URDF link must be
reachable from odom through the recorded transforms, the description must parse as the simulator's
URDF, and the arrows must be there, finite, in frames of the URDF.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import defaultdict

import numpy as np
import pytest

from apc_common import markers, names
from apc_common import robot_spec as spec

from ._runs import start_recorded_stack, stop_recorder
from ._util import require_sourced_env

require_sourced_env()

#: The topics the viewers need, as the recorder logs them without a namespace.
VISUAL_TOPICS = ("/tf", "/tf_static", "/robot_description", "/sim/markers", "/apc/markers")


def _urdf_tree(text: str) -> tuple[list[str], list[tuple[str, str, str, str]]]:
    """(link names, [(joint name, type, parent, child)]) of a URDF."""
    root = ET.fromstring(text)
    assert root.tag == "robot"
    links = [link.get("name") for link in root.iter("link")]
    joints = [
        (j.get("name"), j.get("type"), j.find("parent").get("link"), j.find("child").get("link"))
        for j in root.iter("joint")
    ]
    return links, joints


def _reachable(edges: set[tuple[str, str]], root: str) -> set[str]:
    children = defaultdict(set)
    for parent, child in edges:
        children[parent].add(child)
    seen, todo = {root}, [root]
    while todo:
        for child in children[todo.pop()] - seen:
            seen.add(child)
            todo.append(child)
    return seen


def _stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def _schemas(bag) -> dict[str, str]:
    from mcap.reader import make_reader

    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as stream:
        return {s.name: s.data.decode() for s in make_reader(stream).get_summary().schemas.values()}


@pytest.mark.probe_topics(names.CLOCK)
def test_a_recorded_mission_shows_the_robot_its_frames_and_its_arrows(stack, probe, bundle_path, tmp_path):
    from geometry_msgs.msg import Vector3
    from rosbags.interfaces import QosDurability
    from rosbags.rosbag2 import Reader

    from apc_controller import bags
    from apc_msgs.srv import SetDisturbance
    from apc_sim import model_builder
    from apc_sim.robot_description import build_urdf

    bag = tmp_path / "bag"
    recorder = start_recorded_stack(stack, bundle_path, bag, VISUAL_TOPICS)
    probe.set_cmd_vel(vx=0.5)
    push = SetDisturbance.Request(use_random_process=False, force_n=Vector3(x=30.0, y=-20.0, z=0.0))
    assert probe.call(SetDisturbance, names.SIM_SET_DISTURBANCE, push).success
    probe.wait_sim_time(probe.sim_time() + 3.0, timeout=180)
    stop_recorder(recorder)

    messages = defaultdict(list)
    for topic, _, msg in bags.read_bag(bag):
        messages[topic].append(msg)

    # The description: one latched message, the simulator's URDF (same links and joints, in order).
    assert len(messages["/robot_description"]) == 1
    links, joints = _urdf_tree(messages["/robot_description"][0].data)
    expected_links, expected_joints = _urdf_tree(build_urdf(model_builder.build_model()))
    assert (links, joints) == (expected_links, expected_joints)
    assert [name for name, kind, _, _ in joints if kind == "revolute"] == list(spec.JOINT_NAMES)

    # The frame tree: every link reachable from odom through what was recorded; each joint where it belongs.
    static = {(t.header.frame_id, t.child_frame_id) for m in messages["/tf_static"] for t in m.transforms}
    dynamic = {(t.header.frame_id, t.child_frame_id) for m in messages["/tf"] for t in m.transforms}
    assert static == {(parent, child) for _, kind, parent, child in joints if kind == "fixed"}
    assert dynamic == {(spec.ODOM_FRAME, spec.BASE_FRAME)} | {
        (parent, child) for _, kind, parent, child in joints if kind == "revolute"
    }
    assert set(links) <= _reachable(static | dynamic, spec.ODOM_FRAME)
    assert len(messages["/tf"]) >= 50, f"{len(messages['/tf'])} /tf messages in ~3 s of sim time"
    for message in messages["/tf"]:
        assert len(message.transforms) == 1 + spec.NUM_JOINTS
        stamps = {_stamp_ns(t.header) for t in message.transforms}
        assert len(stamps) == 1  # one tick per message
        for t in message.transforms:
            q = t.transform.rotation
            assert math.isclose(math.hypot(q.x, q.y, q.z, q.w), 1.0, abs_tol=1e-9)

    # odom -> base_link is the simulated base pose: the /odom pose of the same tick, and it moves.
    odom = {_stamp_ns(m.header): m.pose.pose for m in messages["/odom"]}
    base = {
        _stamp_ns(t.header): t.transform
        for m in messages["/tf"]
        for t in m.transforms
        if t.child_frame_id == spec.BASE_FRAME
    }
    common = sorted(set(odom) & set(base))
    assert len(common) >= 50
    for stamp in common:
        pose, transform = odom[stamp], base[stamp]
        np.testing.assert_allclose(
            [transform.translation.x, transform.translation.y, transform.translation.z],
            [pose.position.x, pose.position.y, pose.position.z],
            atol=1e-9,
        )
    first, last = base[common[0]].translation, base[common[-1]].translation
    assert math.dist((first.x, first.y, first.z), (last.x, last.y, last.z)) > 0.05, "the base did not move"

    # Markers: the namespaces, ids and frames expected, ARROWs with finite points.
    def arrows(topic):
        found = defaultdict(list)
        for message in messages[topic]:
            for marker in message.markers:
                assert marker.type == 0 and marker.action == 0  # ARROW, ADD
                points = [(p.x, p.y, p.z) for p in marker.points]
                assert len(points) == 2 and np.all(np.isfinite(points)), (topic, marker.ns, points)
                assert marker.header.frame_id in links
                found[(marker.ns, marker.id, marker.header.frame_id)].append((_stamp_ns(marker.header), points))
        return found

    sim_arrows = arrows("/sim/markers")
    thruster_arrows = {
        (ns, k, frame)
        for ns in (markers.NS_THRUST_COMMANDED, markers.NS_THRUST_DELIVERED)
        for k, frame in enumerate(spec.THRUSTER_NAMES)
    }
    assert set(sim_arrows) == thruster_arrows | {(markers.NS_DISTURBANCE_TRUE, 0, spec.BASE_FRAME)}
    assert set(arrows("/apc/markers")) == {(markers.NS_DISTURBANCE_ESTIMATE, 0, spec.BASE_FRAME)}
    for key in thruster_arrows:  # along the thrust axis (x of the thruster frame), at most the thrust limits
        ends = np.array([points[1] for _, points in sim_arrows[key]])
        assert np.all(ends[:, 1:] == 0.0)
        assert np.all(ends[:, 0] >= spec.THRUST_MIN_N * markers.FORCE_ARROW_M_PER_N - 1e-9)
        assert np.all(ends[:, 0] <= spec.THRUST_MAX_N * markers.FORCE_ARROW_M_PER_N + 1e-9)
    delivered = np.array(
        [p[1][0] for k in range(4) for _, p in sim_arrows[(markers.NS_THRUST_DELIVERED, k, spec.THRUSTER_NAMES[k])]]
    )
    assert np.abs(delivered).max() > 0.01, "no thruster delivered 1 N in the whole run"
    # each commanded arrow is a command apc_node sent (or zero before the first), at 1 cm per newton
    sent = {tuple(np.round(m.thrusts_n, 9)) for m in messages["/apc/actuator_cmd"]} | {(0.0,) * 4}
    commanded = defaultdict(dict)
    for k, frame in enumerate(spec.THRUSTER_NAMES):
        for stamp, points in sim_arrows[(markers.NS_THRUST_COMMANDED, k, frame)]:
            commanded[stamp][k] = points[1][0] / markers.FORCE_ARROW_M_PER_N
    assert all(tuple(np.round([c[k] for k in range(4)], 9)) in sent for c in commanded.values())
    # the true disturbance arrow is sim/ground_truth's body-frame force of the same tick
    truth = {_stamp_ns(m.header): m.disturbance_force_body_n for m in messages["/sim/ground_truth"]}
    pushed = 0
    for stamp, points in sim_arrows[(markers.NS_DISTURBANCE_TRUE, 0, spec.BASE_FRAME)]:
        if stamp in truth:
            force = truth[stamp]
            np.testing.assert_allclose(
                points[1], np.array([force.x, force.y, force.z]) * markers.FORCE_ARROW_M_PER_N, atol=1e-9
            )
            pushed += math.hypot(force.x, force.y, force.z) > 1.0
    assert pushed >= 20, "the 36 N push does not show in the true disturbance arrows"

    # The schemas a viewer decodes them with, and a second reader (rosbags) that reads them too.
    schemas = _schemas(bag)
    assert schemas["tf2_msgs/msg/TFMessage"].startswith("# ")
    assert "\ngeometry_msgs/TransformStamped[] transforms\n" in schemas["tf2_msgs/msg/TFMessage"]
    assert schemas["visualization_msgs/msg/MarkerArray"].startswith("Marker[] markers\n")
    assert "MSG: visualization_msgs/Marker" in schemas["visualization_msgs/msg/MarkerArray"]
    assert "string data" in schemas["std_msgs/msg/String"]
    typestore = bags.make_typestore()
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types["/tf"] == types["/tf_static"] == "tf2_msgs/msg/TFMessage"
        static_qos = next(c for c in reader.connections if c.topic == "/tf_static").ext.offered_qos_profiles
        # transient local, so that ros2 bag play latches it again
        assert [q.durability for q in static_qos] == [QosDurability.TRANSIENT_LOCAL]
        tf_connections = [c for c in reader.connections if c.topic == "/tf"]
        decoded = [typestore.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages(tf_connections)]
    assert len(decoded) == len(messages["/tf"]) and decoded[0].transforms[0].child_frame_id == spec.BASE_FRAME


def test_frame_prefix_keeps_two_robots_frames_apart(stack, tmp_path):
    """In /robot1 with frame_prefix robot1/: every published frame id is prefixed, the names are the
    namespace's (but /tf and /tf_static), and the URDF keeps its plain link names."""
    from apc_controller import bags

    bag = tmp_path / "bag"
    recorder = stack.recorder(bag, namespace="/robot1", use_sim_time=False)
    stack.sim(mode="lockstep", namespace="/robot1", remap={"/clock": "/robot1/clock"}, frame_prefix="robot1/")
    # no controller: lockstep republishes tick 0, and with it /tf, /odom and the markers
    for topic in ("/tf", "/tf_static", "/robot1/robot_description", "/robot1/sim/markers", "/robot1/odom"):
        recorder.wait_for_line(rf"first message on {topic}$", timeout=90)
    stop_recorder(recorder)

    frames, topics = set(), set()
    for topic, _, msg in bags.read_bag(bag):
        topics.add(topic)
        if topic in ("/tf", "/tf_static"):
            frames |= {f for t in msg.transforms for f in (t.header.frame_id, t.child_frame_id)}
        elif topic == "/robot1/sim/markers":
            frames |= {m.header.frame_id for m in msg.markers}
        elif topic == "/robot1/odom":
            frames |= {msg.header.frame_id, msg.child_frame_id}
        elif topic == "/robot1/robot_description":
            links, _ = _urdf_tree(msg.data)
    assert "/robot_description" not in topics and "/sim/markers" not in topics
    assert spec.BASE_FRAME in links and not any(link.startswith("robot1/") for link in links)
    assert frames == {f"robot1/{link}" for link in links} | {"robot1/odom"}


@pytest.mark.parametrize("prefix", ["/robot1/", "robot 1/", "robot1//"])
def test_an_invalid_frame_prefix_stops_sim_node(stack, prefix):
    node = stack.sim(wait=False, frame_prefix=prefix)
    assert node.wait(timeout=60) == 1
    assert "frame_prefix" in node.output and "cannot start" in node.output


def test_force_arrows_are_one_centimetre_per_newton_and_always_finite():
    np.testing.assert_allclose(markers.force_arrow_points([10.0, -20.0, 5.0]), [[0, 0, 0], [0.1, -0.2, 0.05]])
    for bad in ([math.nan, 1.0, 0.0], [0.0, math.inf, 0.0]):
        np.testing.assert_array_equal(markers.force_arrow_points(bad), np.zeros((2, 3)))
    thrusts = markers.thrust_arrow_points([50.0, -40.0, 0.0, 1.0])
    assert thrusts.shape == (4, 2, 3)
    np.testing.assert_allclose(thrusts[:, 1, 0], [0.5, -0.4, 0.0, 0.01])
    assert np.all(thrusts[:, 0] == 0.0) and np.all(thrusts[:, 1, 1:] == 0.0)


def test_arrow_markers_number_each_namespace_and_write_each_tick_into_their_bytes():
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray

    arrows = markers.ArrowMarkers(
        [(markers.NS_THRUST_COMMANDED, "FL_thruster"), (markers.NS_THRUST_COMMANDED, "FR_thruster")]
        + [(markers.NS_DISTURBANCE_TRUE, "base_link")]
    )
    for tick, points in enumerate((np.arange(18.0).reshape(3, 2, 3), -np.pi * np.ones((3, 2, 3)))):
        data = arrows.update(Time(sec=3 + tick, nanosec=20_000_000), points)
        message = deserialize_message(data, MarkerArray)
        assert [(m.ns, m.id, m.header.frame_id) for m in message.markers] == [
            (markers.NS_THRUST_COMMANDED, 0, "FL_thruster"),
            (markers.NS_THRUST_COMMANDED, 1, "FR_thruster"),
            (markers.NS_DISTURBANCE_TRUE, 0, "base_link"),
        ]
        assert [[[p.x, p.y, p.z] for p in m.points] for m in message.markers] == points.tolist()
        assert all((m.header.stamp.sec, m.header.stamp.nanosec) == (3 + tick, 20_000_000) for m in message.markers)
        style = markers.STYLES[markers.NS_DISTURBANCE_TRUE]
        assert message.markers[2].lifetime.sec == 1 and message.markers[2].scale.x == style.shaft_diameter_m
        assert message.markers[2].type == message.markers[2].ARROW


def test_cdr_template_bytes_are_rclpys_serialisation():
    from geometry_msgs.msg import TransformStamped
    from rclpy.serialization import serialize_message
    from tf2_msgs.msg import TFMessage

    from apc_common.cdr_template import CdrTemplate

    def message(values, sec, nanosec):
        tf = TFMessage(transforms=[TransformStamped(child_frame_id=f"link_{k}" * (k + 1)) for k in range(3)])
        fields = []
        for t in tf.transforms:
            t.header.frame_id, t.header.stamp.sec, t.header.stamp.nanosec = "odom", sec, nanosec
            fields += [(t.transform.translation, a) for a in "xyz"] + [(t.transform.rotation, a) for a in "wxyz"]
        for (owner, name), value in zip(fields, values):
            setattr(owner, name, float(value))
        return tf, fields

    template_message, fields = message(np.zeros(21), 0, 0)
    template = CdrTemplate(template_message, fields, [t.header.stamp for t in template_message.transforms])
    rng = np.random.default_rng(0)
    for sec, nanosec in ((0, 0), (12, 340_000_000), (-5, 999_999_999)):
        values = rng.normal(size=21) * 10.0 ** rng.integers(-300, 300, 21)
        expected, _ = message(values, sec, nanosec)
        assert template.render(values, expected.transforms[0].header.stamp) == serialize_message(expected)


def test_frame_prefixes_tf2_accepts_and_refuses():
    from apc_common.frames import check_frame_prefix

    for good in ("", "robot1/", "fleet/robot_2/", "robot1_"):
        assert check_frame_prefix(good) == good
    for bad in ("/robot1/", "robot 1/", "robot1//", "robøt/", "robot-1/"):
        with pytest.raises(ValueError, match="frame_prefix"):
            check_frame_prefix(bad)
