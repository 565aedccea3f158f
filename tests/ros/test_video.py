"""Videos of recorded runs: sim/ground_truth carries the true base pose, and scripts/render_bag.py turns
a bag into an MP4 (or says in one line why it cannot), as scripts/run_mission.py does after a mission.

A run of sim_node (lockstep), apc_node and recorder_node over Fast DDS gives a real bag; the bags of
the other cases (joints out of order, a SimGroundTruth without the base pose, no ground truth) are
written with the recorder's own writer (apc_controller.bags.BagWriter) and the message definitions
they declare, so they are read exactly as recorded ones are.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from apc_common import names
from apc_common import robot_spec as spec
from apc_sim import offscreen_gl

from ._runs import run_short_mission, start_recorded_stack, stop_recorder
from ._util import REPO_ROOT, node_env, require_sourced_env

require_sourced_env()

RENDER_BAG = REPO_ROOT / "scripts" / "render_bag.py"
EXIT_BAD_BAG, EXIT_NO_RENDERING = 1, 3
#: SimGroundTruth as it was defined without the base pose: what a bag recorded then declares.
GROUND_TRUTH_WITHOUT_POSE = """std_msgs/Header header
geometry_msgs/Vector3 disturbance_force_n
float64[] thruster_health
geometry_msgs/Vector3 disturbance_force_body_n
"""


def _rendering_or_skip() -> str:
    try:
        return offscreen_gl.select_backend()
    except offscreen_gl.RenderingUnavailable as error:
        pytest.skip(str(error))


def _failing_backend_env() -> dict[str, str]:
    """Environment variables under which offscreen rendering fails on this machine: OSMesa where its
    library is missing, else EGL told to use a device that does not exist."""
    if offscreen_gl.probe_backend("osmesa") is not None:
        return {"MUJOCO_GL": "osmesa"}
    return {"MUJOCO_GL": "egl", "MUJOCO_EGL_DEVICE_ID": "999"}


def _rendering_breaking_env() -> dict[str, str]:
    """Environment variables under which rendering fails while mujoco still imports, so the simulator
    runs (MUJOCO_GL=osmesa without libOSMesa makes ``import mujoco`` itself fail): EGL told to use a
    device that does not exist where EGL works, nothing where neither EGL nor OSMesa works."""
    if offscreen_gl.probe_backend("egl") is None:
        return {"MUJOCO_GL": "egl", "MUJOCO_EGL_DEVICE_ID": "999"}
    if offscreen_gl.probe_backend("osmesa") is None:
        pytest.skip("only OSMesa renders here: no backend fails while mujoco still imports")
    return {}


def test_a_backend_that_does_not_work_is_one_clear_line(monkeypatch):
    failing = _failing_backend_env()
    for name, value in failing.items():
        monkeypatch.setenv(name, value)
    monkeypatch.setattr(offscreen_gl, "_selected", None)
    with pytest.raises(offscreen_gl.RenderingUnavailable) as raised:
        offscreen_gl.select_backend()
    message = str(raised.value)
    assert "\n" not in message and message.startswith("offscreen rendering unavailable: ")
    backend = failing["MUJOCO_GL"]
    assert f"MUJOCO_GL={backend}" in message and offscreen_gl.BACKEND_PACKAGES[backend] in message
    assert set(raised.value.details) == {backend} and raised.value.details[backend]


def _render_bag(*args, **env) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(RENDER_BAG), *map(str, args)],
        env=node_env(**env),
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )


def _frames(path) -> tuple[dict, list[np.ndarray]]:
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    return meta, [np.frombuffer(frame, np.uint8).reshape(height, width, 3) for frame in reader]


def _stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


@pytest.mark.probe_topics(names.CLOCK)
def test_ground_truth_has_the_base_pose_and_a_recorded_run_renders(stack, probe, bundle_path, tmp_path):
    from apc_controller import bags
    from apc_controller.evaluation.video import states_from_bag

    bag = tmp_path / "bag"
    recorder = start_recorded_stack(stack, bundle_path, bag, ("/sim/ground_truth", "/joint_states", "/odom"))
    probe.set_cmd_vel(vx=0.5, yaw_rate=0.3)
    probe.wait_sim_time(probe.sim_time() + 2.0, timeout=180)
    stop_recorder(recorder)

    truth, odom = {}, {}
    for topic, _, msg in bags.read_bag(bag, ["/sim/ground_truth", "/odom"]):
        (truth if topic == "/sim/ground_truth" else odom)[_stamp_ns(msg.header)] = msg
    common = sorted(set(truth) & set(odom))
    assert len(common) >= 50, f"{len(common)} ticks with both ground truth and odom"
    for stamp in common:
        t, pose = truth[stamp], odom[stamp].pose.pose
        position = [t.base_position_m.x, t.base_position_m.y, t.base_position_m.z]
        q = t.base_orientation
        # odom's pose is simulated without noise (its covariance says so): the same tick's values
        np.testing.assert_allclose(position, [pose.position.x, pose.position.y, pose.position.z], atol=1e-9)
        np.testing.assert_allclose(
            [q.w, q.x, q.y, q.z], [pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z]
        )
        assert math.isclose(math.hypot(q.w, q.x, q.y, q.z), 1.0, abs_tol=1e-9)
    first, last = truth[common[0]].base_position_m, truth[common[-1]].base_position_m
    assert 1.0 < first.z < 3.0, f"base starts at z = {first.z:.2f} m, not near the spawn height of 2 m"
    assert math.dist((first.x, first.y, first.z), (last.x, last.y, last.z)) > 0.05, "the base pose did not move"

    states = states_from_bag(bag)
    _rendering_or_skip()
    video = tmp_path / "run.mp4"
    done = _render_bag(bag, "-o", video, "--width", 96, "--height", 72, "--fps", 25)
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"wrote {video}" in done.stdout
    meta, frames = _frames(video)
    expected = states.frame_times_s(25).size
    assert len(frames) == expected and expected >= int(2.0 * 25), (len(frames), expected)
    assert tuple(meta["size"]) == (96, 72)
    assert min(frame.std() for frame in frames) > 5, "a blank frame"


def _bag_typestore(ground_truth_definition: str | None = None):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from apc_controller import bags

    if ground_truth_definition is None:
        return bags.make_typestore()
    typestore = get_typestore(Stores.ROS2_JAZZY)
    typestore.register(get_types_from_msg(ground_truth_definition, "apc_msgs/msg/SimGroundTruth"))
    return typestore


def _write_bag(path, typestore, ticks: int, joint_order=spec.JOINT_NAMES, with_truth=True, truth_from_tick=0):
    """A bag of ``ticks`` 50 Hz ticks: the robot moving along x at 1 m/s, joint j at 0.01 j + tick / 1000
    rad; joint_states in ``joint_order``; ground truth (from ``truth_from_tick`` on) with the base pose
    where its type has one."""
    from apc_controller.bags import BagWriter

    T = typestore.types
    truth_type = "apc_msgs/msg/SimGroundTruth"
    truth_fields = [name for name, _ in typestore.fielddefs[truth_type][1]]
    has_pose = "base_position_m" in truth_fields
    writer = BagWriter(path, typestore=typestore)
    try:
        for tick in range(ticks):
            stamp_ns = tick * 20_000_000
            header = T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
                frame_id="base_link",
            )
            angles = {name: 0.01 * k + tick / 1000 for k, name in enumerate(spec.JOINT_NAMES)}
            joints = T["sensor_msgs/msg/JointState"](
                header=header,
                name=list(joint_order),
                position=np.array([angles[name] for name in joint_order]),
                velocity=np.zeros(spec.NUM_JOINTS),
                effort=np.zeros(spec.NUM_JOINTS),
            )
            writer.write(
                "/joint_states",
                "sensor_msgs/msg/JointState",
                typestore.serialize_cdr(joints, joints.__msgtype__),
                stamp_ns,
            )
            if not with_truth or tick < truth_from_tick:
                continue
            vector = T["geometry_msgs/msg/Vector3"]
            fields = dict(
                header=header,
                disturbance_force_n=vector(x=0.0, y=0.0, z=0.0),
                thruster_health=np.ones(spec.NUM_THRUSTERS),
                disturbance_force_body_n=vector(x=0.0, y=0.0, z=0.0),
            )
            if has_pose:
                fields["base_position_m"] = T["geometry_msgs/msg/Point"](x=tick * 0.02, y=0.0, z=2.0)
                fields["base_orientation"] = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
            if "submerged_fraction" in truth_fields:
                fields["submerged_fraction"] = 1.0
            truth = T[truth_type](**fields)
            writer.write("/sim/ground_truth", truth_type, typestore.serialize_cdr(truth, truth_type), stamp_ns)
    finally:
        writer.close()
    return path


def test_states_from_a_bag_match_joints_by_name_and_stamp(tmp_path):
    from apc_controller.evaluation.video import states_from_bag

    reversed_order = tuple(reversed(spec.JOINT_NAMES))
    bag = _write_bag(tmp_path / "bag", _bag_typestore(), ticks=60, joint_order=reversed_order, truth_from_tick=10)
    states = states_from_bag(bag)
    ticks = np.arange(10, 60)
    np.testing.assert_allclose(states.time_s, ticks * 0.02)
    np.testing.assert_allclose(states.base_position_m[:, 0], ticks * 0.02)
    np.testing.assert_allclose(states.base_quat_wxyz, np.tile([1.0, 0, 0, 0], (ticks.size, 1)))
    expected = 0.01 * np.arange(spec.NUM_JOINTS)[None, :] + ticks[:, None] / 1000  # JOINT_NAMES order again
    np.testing.assert_allclose(states.joint_pos_rad, expected)


def test_render_bag_writes_the_frames_of_the_bag(tmp_path):
    _rendering_or_skip()
    bag = _write_bag(tmp_path / "bag", _bag_typestore(), ticks=101)  # 2.0 s of sim time
    done = _render_bag(bag, "--width", 64, "--height", 48, "--fps", 10, "--start-time-s", 1.0)
    assert done.returncode == 0, done.stdout + done.stderr
    video = tmp_path / "bag.mp4"  # the default: next to the bag directory
    meta, frames = _frames(video)
    assert len(frames) == 11 and tuple(meta["size"]) == (64, 48)  # 1.0, 1.1, ..., 2.0 s


def test_render_bag_says_in_one_line_when_rendering_is_unavailable(tmp_path):
    bag = _write_bag(tmp_path / "bag", _bag_typestore(), ticks=20)
    failing = _failing_backend_env()
    done = _render_bag(bag, "-o", tmp_path / "video.mp4", **failing)
    assert done.returncode == EXIT_NO_RENDERING, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("[render_bag] ERROR: offscreen rendering unavailable: ")
    assert f"MUJOCO_GL={failing['MUJOCO_GL']}" in lines[0]
    assert not list(tmp_path.glob("*.mp4"))


@pytest.mark.parametrize("case", ["no base pose", "no ground truth"])
def test_render_bag_refuses_a_bag_without_the_base_pose(tmp_path, case):
    if case == "no base pose":
        bag = _write_bag(tmp_path / "bag", _bag_typestore(GROUND_TRUTH_WITHOUT_POSE), ticks=20)
        expected = "has no base pose (its SimGroundTruth has no base_position_m)"
    else:
        bag = _write_bag(tmp_path / "bag", _bag_typestore(), ticks=20, with_truth=False)
        expected = "has no /sim/ground_truth messages"
    done = _render_bag(bag, "-o", tmp_path / "video.mp4")
    assert done.returncode == EXIT_BAD_BAG, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("[render_bag] ERROR: ") and expected in lines[0], done.stderr
    assert not list(tmp_path.glob("*.mp4"))


@pytest.mark.parametrize("rendering", ["available", "unavailable"])
def test_a_mission_gets_its_video_or_one_line_why_not(bundle_path, tmp_path, rendering):
    """scripts/run_mission.py renders video.mp4 from its bag, from the mission's start; without
    rendering the mission still succeeds and says why there is no video."""
    env = {}
    if rendering == "available":
        _rendering_or_skip()
    else:
        env = _rendering_breaking_env()
    done, out = run_short_mission(tmp_path, bundle_path, env=env)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert (out / "report.md").is_file()
    video = out / "video.mp4"
    if rendering == "unavailable":
        assert not video.exists()
        (line,) = [line for line in done.stdout.splitlines() if line.startswith("[mission] no video.mp4: ")]
        assert "offscreen rendering unavailable" in line, line
        return
    assert f"video: {video}" in done.stdout, done.stdout[-3000:]
    start_s = json.loads((out / "metrics.json").read_text())["start_time_s"]
    from apc_controller.evaluation.video import states_from_bag

    expected = states_from_bag(out / "bag").since(start_s).frame_times_s(25).size
    meta, frames = _frames(video)
    assert tuple(meta["size"]) == (320, 240) and len(frames) == expected
    assert 2.0 * 25 <= expected <= 5.0 * 25, f"{expected} frames for a 2 s mission"
