"""recorder_node loses nothing to a stalled process, and a killed one leaves a recoverable bag.

Real processes over Fast DDS (sim_node in lockstep, apc_node, recorder_node, all with ``ros2 run``)
and the test probe. The simulator holds tick 0 until /odom has its subscriptions
(``lockstep_wait_for_subscribers``), the last of them made once the recorder has subscribed to every
per-tick topic, so the recorder can have every tick from the start.

- A 1 s SIGSTOP/SIGCONT of the recorder in the middle of a run, then a clean stop (publishers first,
  then SIGINT): the bag holds every tick of every per-tick topic. A recorder subscribing best effort
  with a shallow queue loses the ticks published during the stall.
- SIGINT while the recorder is stopped: it records its backlog (the drain) before it closes the bag.
- SIGKILL after ~10 s of recording: scripts/recover_bag.py rebuilds a bag that rosbags, the mcap
  reader and apc_controller.bags.read_bag open, with >= 99 % of what was published until 1 s
  before the kill; so do copies of the file taken at other moments of the recording (a recorder
  that keeps ~5 s in memory passes at one moment in five, not at all of them).
- The bags' metadata: each topic's offered QoS (the publishers', read back by rosbags and from the
  MCAP channels: reliable / volatile for the stack's topics, best effort / transient local for a
  publisher that offers that), zstd chunks by default and uncompressed ones with
  ``compression:=none`` (the mcap reader's chunk indexes), an unknown compression refused at start.
- ROS-free: recovery of a file cut at any byte (zstd and uncompressed chunks), the error for a path
  that is not a bag, the chunk compression and QoS read back, and schemas that keep the .msg comments.
"""

from __future__ import annotations

from ros._util import REPO_ROOT, node_env, require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

TICK_S = 0.02
SIM_TOPICS = ("/imu", "/odom", "/thrust_feedback", "/joint_states", "/sim/ground_truth")
APC_TOPICS = ("/apc/actuator_cmd", "/apc/disturbance_estimate")
RECOVER = REPO_ROOT / "scripts" / "recover_bag.py"
RESEND_WAIT_S = 5.0  # wall time the publishers keep running after a stall
SNAPSHOTS_S = (4.0, 6.0, 8.0)  # wall times into the recording at which the killed bag's file is copied


def _tick(stamp) -> int:
    return round((stamp.sec + stamp.nanosec * 1e-9) / TICK_S)


def _bag_ticks(bag: Path) -> dict[str, list[int]]:
    """Per topic, the header stamps in the bag as tick numbers (in file order)."""
    from apc_controller.bags import read_bag

    ticks: dict[str, list[int]] = {}
    for topic, _, msg in read_bag(bag, topics=[*SIM_TOPICS, *APC_TOPICS]):
        ticks.setdefault(topic, []).append(_tick(msg.header.stamp))
    return ticks


def _wait_recorder_subscribed(probe, recorder, topics, timeout: float = 60.0) -> None:
    """Until the ROS graph shows recorder_node subscribed to each of ``topics``."""

    def subscribed():
        return all(
            any(info.node_name == "recorder_node" for info in probe.node.get_subscriptions_info_by_topic(topic))
            for topic in topics
        )

    try:
        wait_for(subscribed, timeout=timeout, what=f"recorder_node subscribed to {topics}")
    except AssertionError as error:
        raise AssertionError(f"{error}; recorder_node's output:\n{recorder.output}") from None


class _OdomGate:
    """A participant of its own with one /odom subscription (never taken): the simulator's third, which
    ends its hold of tick 0 (``lockstep_wait_for_subscribers=3``: apc_node, the recorder, this)."""

    def __init__(self) -> None:
        import rclpy
        from nav_msgs.msg import Odometry
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, QoSReliabilityPolicy

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("apc_test_odom_gate", context=self.ctx)
        qos = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Odometry, "/odom", lambda msg: None, qos)

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def odom_gate():
    """``odom_gate()`` lets the held simulator start; closed at teardown."""
    gates = []
    yield lambda: gates.append(_OdomGate())
    for gate in gates:
        gate.close()


def _start_stack(stack, probe, odom_gate, bundle_path, bag: Path):
    """recorder, apc_node and the simulator, which holds tick 0 until the recorder has subscribed to
    every per-tick topic (the hold itself counts /odom subscriptions only: the gate's comes last)."""
    recorder = stack.recorder(bag)
    apc = stack.apc(bundle_path)
    sim = stack.sim(mode="lockstep", lockstep_wait_for_subscribers=3)
    _wait_recorder_subscribed(probe, recorder, (*SIM_TOPICS, *APC_TOPICS))
    time.sleep(0.5)  # and matched with the publishers (discovery runs on both sides)
    odom_gate()
    probe.wait_sim_time(TICK_S, timeout=90)  # tick 1: the run has begun
    return recorder, apc, sim


def _chunk_compressions(mcap_file: Path) -> list[str]:
    """The compression of each chunk of a closed MCAP file, from its summary (the mcap reader)."""
    from mcap.reader import make_reader

    with open(mcap_file, "rb") as stream:
        return [chunk.compression for chunk in make_reader(stream).get_summary().chunk_indexes]


def _offered_qos(bag: Path) -> dict[str, list]:
    """topic -> the offered QoS profiles in metadata.yaml (rosbags), checked against the MCAP channels'."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.metadata import parse_qos

    with Reader(bag) as reader:
        qos = {c.topic: list(c.ext.offered_qos_profiles) for c in reader.connections}
    with open(next(bag.glob("*.mcap")), "rb") as stream:
        channels = make_reader(stream).get_summary().channels.values()
        in_mcap = {c.topic: parse_qos(c.metadata["offered_qos_profiles"]) for c in channels}
    assert in_mcap == qos, "the MCAP channels and metadata.yaml disagree on the offered QoS"
    return qos


def _assert_stream_qos(bag: Path, topics) -> None:
    """Every one of ``topics`` has offered QoS profiles in the bag, reliable and volatile (STREAM_QOS,
    and /diagnostics' reliable depth 10)."""
    from rosbags.interfaces import QosDurability, QosReliability

    qos = _offered_qos(bag)
    for topic in topics:
        assert qos.get(topic), f"{topic}: no offered_qos_profiles in {bag}/metadata.yaml: {qos.get(topic)}"
        for profile in qos[topic]:
            assert (profile.reliability, profile.durability) == (QosReliability.RELIABLE, QosDurability.VOLATILE), (
                topic,
                profile,
            )


def _stop(process, what: str) -> None:
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=30) == 0, f"{what} did not exit cleanly; its output:\n{process.output}"


# One rerun: with two test suites running side by side, the simulator once advanced a single tick in
# the second the recorder was stopped (its shared-memory buffers, held by the stopped reader, may
# block the simulator's other sends: an open defect, see docs/ros_interface.md). Alone it passes.
@pytest.mark.flaky(reruns=1)
@pytest.mark.probe_topics("/clock", *APC_TOPICS)
def test_a_stalled_recorder_loses_no_tick(stack, probe, odom_gate, bundle_path, tmp_path):
    bag = tmp_path / "bag"
    recorder, apc, sim = _start_stack(stack, probe, odom_gate, bundle_path, bag)
    probe.wait_sim_time(6.0, timeout=90)

    os.killpg(recorder.proc.pid, signal.SIGSTOP)  # the whole group: `ros2 run` and the node
    stall_from = probe.sim_time()
    time.sleep(1.0)
    stall_to = probe.sim_time()
    os.killpg(recorder.proc.pid, signal.SIGCONT)
    assert (stall_to - stall_from) / TICK_S >= 20, "the simulator hardly advanced during the stall"

    resumed = time.monotonic()
    probe.wait_sim_time(stall_to + 6.0, timeout=90)
    # What the stall made the middleware drop is resent after the publishers' next heartbeat (Fast
    # DDS: every 3 s): the publishers must live that long after the stall.
    time.sleep(max(0.0, resumed + RESEND_WAIT_S - time.monotonic()))
    _stop(sim, "sim_node")
    _stop(apc, "apc_node")
    time.sleep(0.3)
    _stop(recorder, "recorder_node")
    assert recorder.wait_for_line(r"wrote \d+ messages", timeout=5)

    ticks = _bag_ticks(bag)
    stall_ticks = set(range(round(stall_from / TICK_S), round(stall_to / TICK_S) + 1))
    for topic in SIM_TOPICS:
        got = set(ticks.get(topic, []))
        assert got, f"{topic}: nothing recorded"
        first, last = min(got), max(got)
        missing = sorted(set(range(first, last + 1)) - got)
        assert not missing, f"{topic}: {len(missing)} ticks missing: {missing[:10]} (stall: ticks {min(stall_ticks)}-)"
        assert first <= 1 and stall_ticks <= got and last * TICK_S >= stall_to + 5.0, (
            topic,
            first,
            last,
        )
        # one message a tick (tick 0 aside, republished while the simulator held it)
        doubled = [k for k, n in Counter(ticks[topic]).items() if n > 1 and k > 0]
        assert not doubled, f"{topic}: ticks recorded twice: {doubled[:10]}"
    for topic in APC_TOPICS:  # whatever apc_node published (the probe's copy) is in the bag too
        published = {_tick(m.header.stamp) for m in probe.messages(topic)} - {0}
        got = set(ticks.get(topic, []))
        assert len(published) >= 0.9 * max(got), f"{topic}: the probe got too little to compare with"
        lost = sorted(published - got)
        assert not lost, f"{topic}: {len(lost)} of {len(published)} messages missing from the bag: {lost[:10]}"


# One rerun, as test_a_stalled_recorder_loses_no_tick: in a full suite on the loaded 2-core machine the
# stall's ticks once never reached the stopped recorder's queue (the open shared-memory defect of
# docs/ros_interface.md), so the drain had nothing to record before it closed. Alone it passes.
@pytest.mark.flaky(reruns=1)
@pytest.mark.probe_topics("/clock")
def test_a_recorder_stopped_while_stalled_records_its_backlog_first(stack, probe, odom_gate, bundle_path, tmp_path):
    # SIGINT arrives while the recorder is stopped: on SIGCONT its spin loop ends at once, with the
    # ticks of the stall queued; the drain must record them before closing. The stall lasts 20 ticks,
    # few enough to stay queued whatever the simulator's speed (more would be dropped on the way and
    # resent only after the publishers' next heartbeat: not "already received").
    bag = tmp_path / "bag"
    recorder, apc, sim = _start_stack(stack, probe, odom_gate, bundle_path, bag)
    probe.wait_sim_time(3.0, timeout=90)
    os.killpg(recorder.proc.pid, signal.SIGSTOP)
    stall_from = probe.sim_time()
    probe.wait_sim_time(stall_from + 20 * TICK_S, timeout=30)
    recorder.send_signal(signal.SIGINT)
    stall_to = probe.sim_time()
    os.killpg(recorder.proc.pid, signal.SIGCONT)
    assert recorder.wait(timeout=30) == 0, f"recorder_node did not exit cleanly; its output:\n{recorder.output}"
    _stop(sim, "sim_node")
    _stop(apc, "apc_node")

    ticks = _bag_ticks(bag)
    for topic in SIM_TOPICS:
        got = set(ticks.get(topic, []))
        missing = sorted(set(range(min(got), max(got) + 1)) - got)
        assert not missing, f"{topic}: {len(missing)} ticks missing: {missing[:10]}"
        assert max(got) * TICK_S >= stall_to - 3 * TICK_S, (
            f"{topic}: recorded up to {max(got) * TICK_S:.2f} s only; the stall was {stall_from:.2f}-{stall_to:.2f} s;"
            f" recorder_node's output:\n{recorder.output}"
        )
    assert re.search(r"drained \d+ messages", recorder.output), recorder.output
    # the default bag: zstd chunks, and each topic's offered QoS (rosbag2's metadata for `ros2 bag play`)
    chunks = _chunk_compressions(next(bag.glob("*.mcap")))
    assert chunks and set(chunks) == {"zstd"}, chunks
    _assert_stream_qos(bag, (*SIM_TOPICS, *APC_TOPICS, "/diagnostics"))


@pytest.mark.probe_topics("/clock", *APC_TOPICS)
def test_a_killed_recorder_leaves_a_recoverable_bag(stack, probe, odom_gate, bundle_path, tmp_path):
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    from apc_controller.bags import ScanResult, read_bag, recover_bag, scan_mcap

    bag = tmp_path / "bag"
    recorder, apc, sim = _start_stack(stack, probe, odom_gate, bundle_path, bag)
    # Copies of the file as it grows: what a kill at that moment would leave (flushed data is in the
    # OS's page cache), so that more than one moment against the flush cycle is checked.
    started, snapshots = time.monotonic(), []
    for k, at_s in enumerate(SNAPSHOTS_S):
        time.sleep(max(0.0, started + at_s - time.monotonic()))
        snapshot = tmp_path / f"snapshot{k}"
        snapshot.mkdir()
        shutil.copyfile(next(bag.glob("*.mcap")), snapshot / f"snapshot{k}.mcap")
        snapshots.append((snapshot, time.monotonic()))
    time.sleep(max(0.0, started + 10.0 - time.monotonic()))
    killed_at = time.monotonic()
    os.killpg(recorder.proc.pid, signal.SIGKILL)
    recorder.wait(timeout=10)
    # published until 1 s before the kill: the ticks the probe's /clock showed by then
    last_tick = max(_tick(m.clock) for t, m in probe.timed("/clock") if t <= killed_at - 1.0)
    published_apc = {
        topic: {_tick(m.header.stamp) for t, m in probe.timed(topic) if t <= killed_at - 1.0} for topic in APC_TOPICS
    }
    _stop(sim, "sim_node")
    _stop(apc, "apc_node")
    assert last_tick * TICK_S > 5.0, f"only {last_tick} ticks before the kill"
    assert not (bag / "metadata.yaml").exists(), "a killed recorder cannot have closed its bag"
    scan = ScanResult()
    assert sum(1 for _ in scan_mcap(next(bag.glob("*.mcap")), scan)) and not scan.complete
    assert scan.chunks >= 10 and scan.compressions == {"zstd"}, (scan.chunks, scan.compressions)  # the default

    result = subprocess.run(
        [sys.executable, str(RECOVER), str(bag)], env=node_env(), capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stdout + result.stderr
    recovered = Path(f"{bag}_recovered")
    assert (recovered / "metadata.yaml").is_file()
    printed = {m.group(1): int(m.group(2)) for m in re.finditer(r"^\s+(/\S+)\s+(\d+)$", result.stdout, re.M)}

    with Reader(recovered) as reader:  # rosbags: metadata.yaml, summary, every message
        counts = Counter(connection.topic for connection, _, _ in reader.messages())
        assert reader.message_count == sum(counts.values())
    with open(next(recovered.glob("*.mcap")), "rb") as stream:  # mcap: the indexed reader
        assert Counter(channel.topic for _, channel, _ in make_reader(stream).iter_messages()) == counts
    assert {t: n for t, n in printed.items() if n} == dict(counts), result.stdout  # it lists empty topics too
    ticks = _bag_ticks(recovered)
    assert Counter(topic for topic, _, _ in read_bag(recovered)) == counts
    assert set(_chunk_compressions(next(recovered.glob("*.mcap")))) == {"zstd"}
    _assert_stream_qos(recovered, (*SIM_TOPICS, *APC_TOPICS))  # kept from the killed file's channels

    shares = {}
    for topic in SIM_TOPICS:
        got = {k for k in ticks.get(topic, []) if k <= last_tick}
        shares[topic] = len(got) / (last_tick + 1)
        assert shares[topic] >= 0.99, f"{topic}: recovered {len(got)} of the {last_tick + 1} ticks before kill - 1 s"
    for topic in APC_TOPICS:
        published = published_apc[topic]
        shares[topic] = len(published & set(ticks.get(topic, []))) / len(published)
        assert shares[topic] >= 0.99, f"{topic}: recovered {shares[topic]:.1%} of {len(published)} before kill - 1 s"
    for snapshot, taken_at in snapshots:
        before = max(_tick(m.clock) for t, m in probe.timed("/clock") if t <= taken_at - 1.0)
        recover_bag(snapshot, Path(f"{snapshot}_recovered"))
        snapshot_ticks = _bag_ticks(Path(f"{snapshot}_recovered"))
        for topic in SIM_TOPICS:
            got = {k for k in snapshot_ticks.get(topic, []) if k <= before}
            assert len(got) >= 0.99 * (before + 1), f"{snapshot.name}, {topic}: {len(got)} of {before + 1} ticks"
    after = max(max(ticks[t]) for t in SIM_TOPICS) - last_tick
    print(f"recovered share of what was published until 1 s before the kill (tick {last_tick}): {shares}")
    print(f"recovered ticks after it: {after} ({after * TICK_S:.2f} s of sim time)")


class _Publishers:
    """A participant of its own publishing /cmd_vel best effort and transient local (what the recorder
    must then subscribe and record) and /diagnostics reliable and volatile, each at ~50 Hz."""

    def __init__(self) -> None:
        import threading

        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Twist
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("apc_test_qos_publishers", context=self.ctx)
        latched = QoSProfile(
            depth=5, reliability=QoSReliabilityPolicy.BEST_EFFORT, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL
        )
        self.cmd_vel = self.node.create_publisher(Twist, "/cmd_vel", latched)
        self.diagnostics = self.node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.msgs = (Twist(), DiagnosticArray())
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            self.cmd_vel.publish(self.msgs[0])
            self.diagnostics.publish(self.msgs[1])
            self.sent += 1

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self._thread.join(timeout=5)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def test_compression_none_writes_plain_chunks_and_the_offered_qos_of_each_topic(stack, tmp_path):
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2 import Reader

    bag = tmp_path / "bag"
    publishers = _Publishers()
    try:
        recorder = stack.recorder(bag, topics=["/cmd_vel", "/diagnostics"], compression="none", flush_period_s=0.1)
        for topic in ("/cmd_vel", "/diagnostics"):
            assert recorder.wait_for_line(rf"first message on {topic}\b", timeout=60), recorder.output
        sent = publishers.sent
        deadline = time.monotonic() + 30
        while publishers.sent < sent + 50 and time.monotonic() < deadline:
            time.sleep(0.05)  # about a second more, so that there are several 0.1 s chunks
    finally:
        publishers.close()
    _stop(recorder, "recorder_node")
    assert "(none chunks)" in recorder.output, recorder.output
    assert "subscribed to /cmd_vel (best effort" in recorder.output, recorder.output

    chunks = _chunk_compressions(next(bag.glob("*.mcap")))
    assert len(chunks) >= 2 and set(chunks) == {""}, chunks  # uncompressed
    with Reader(bag) as reader:
        counts = Counter(connection.topic for connection, _, _ in reader.messages())
    assert counts["/cmd_vel"] >= 20 and counts["/diagnostics"] >= 20, counts
    qos = _offered_qos(bag)
    expected = {
        "/cmd_vel": (QosReliability.BEST_EFFORT, QosDurability.TRANSIENT_LOCAL),
        "/diagnostics": (QosReliability.RELIABLE, QosDurability.VOLATILE),
    }
    for topic, policies in expected.items():
        assert [(q.reliability, q.durability) for q in qos[topic]] == [policies], (topic, qos[topic])


def test_an_unknown_compression_stops_the_recorder_at_start(stack, tmp_path):
    recorder = stack.recorder(tmp_path / "bag", wait=False, compression="lz5")
    assert recorder.wait(timeout=60) == 1, recorder.output
    assert re.search(r"ERROR: cannot start: .*compression.*'lz5'", recorder.output), recorder.output
    assert not (tmp_path / "bag").exists()


# -- ROS-free --------------------------------------------------------------------------------------
def _odometry_bag(path: Path, ticks: int, flush_every: int, **writer_args):
    """A closed bag of ``ticks`` /odom messages flushed every ``flush_every``, plus the file's size after
    each flush (the places a kill can leave it)."""
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    from apc_controller.bags import BagWriter

    writer = BagWriter(path, flush_period_s=3600.0, **writer_args)
    sizes = []
    for k in range(ticks):
        msg = Odometry()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 20_000_000, 1_000_000_000)
        msg.pose.pose.position.x = 0.01 * k  # not all zeros
        writer.write("/odom", "nav_msgs/msg/Odometry", serialize_message(msg), k * 20_000_000)
        if (k + 1) % flush_every == 0:
            writer.flush()
            sizes.append((writer.mcap_path.stat().st_size, k + 1))
    writer.close()
    return writer.mcap_path, sizes


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_recovery_of_a_file_cut_at_any_byte(tmp_path, compression):
    from rosbags.rosbag2 import Reader

    from apc_controller.bags import ScanResult, recover_bag, scan_mcap

    mcap_file, flushes = _odometry_bag(tmp_path / "bag", ticks=60, flush_every=10, compression=compression)
    data = mcap_file.read_bytes()
    cut_dir = tmp_path / "cut"
    cut_dir.mkdir()
    cut = cut_dir / "cut.mcap"
    previous = 0
    for size in range(0, len(data) + 1, 97):
        cut.write_bytes(data[:size])
        if size < 8:
            continue  # not even the magic: not an MCAP file
        scan = ScanResult()
        stamps = [m.log_time for m in scan_mcap(cut, scan) if hasattr(m, "log_time")]
        whole = max((n for end, n in flushes if end <= size), default=0)
        assert len(stamps) >= whole, f"cut at {size}: {len(stamps)} messages, {whole} were flushed before it"
        assert stamps == [k * 20_000_000 for k in range(len(stamps))], "not a prefix of what was written"
        assert len(stamps) >= previous
        previous = len(stamps)
    assert previous == 60 and scan.complete
    assert scan.chunks == 6 and scan.compressions == {"zstd" if compression == "zstd" else ""}

    cut.write_bytes(data[: flushes[2][0] + 50])  # three flushes, then part of the next chunk
    scan, counts = recover_bag(cut_dir, tmp_path / "recovered")
    assert counts == {"/odom": 30} and scan.chunks == 3
    with Reader(tmp_path / "recovered") as reader:
        assert [t for _, t, _ in reader.messages()] == [k * 20_000_000 for k in range(30)]
    assert set(_chunk_compressions(tmp_path / "recovered" / "recovered.mcap")) == {"zstd"}  # recover_bag's default


def test_bag_chunks_are_zstd_by_default_and_uncompressed_when_off(tmp_path):
    from rosbags.rosbag2 import Reader

    from apc_controller.bags import BagWriter, make_typestore

    typestore = make_typestore()
    sizes, messages = {}, {}
    for compression in ("zstd", "none"):
        args = {} if compression == "zstd" else {"compression": "none"}
        mcap_file, _ = _odometry_bag(tmp_path / compression, ticks=200, flush_every=25, **args)
        chunks = _chunk_compressions(mcap_file)
        assert chunks == ["zstd" if compression == "zstd" else ""] * 8, chunks
        sizes[compression] = mcap_file.stat().st_size
        with Reader(tmp_path / compression) as reader:  # rosbags reads either
            messages[compression] = [  # CDR padding bytes are not initialised: compare the values
                (t, typestore.deserialize_cdr(data, "nav_msgs/msg/Odometry").pose.pose.position.x)
                for _, t, data in reader.messages()
            ]
            assert not reader.compression_format and not reader.compression_mode  # storage-level
    assert messages["zstd"] == messages["none"] == [(k * 20_000_000, 0.01 * k) for k in range(200)]
    assert sizes["zstd"] < 0.5 * sizes["none"], sizes
    with pytest.raises(ValueError, match="compression"):
        BagWriter(tmp_path / "lz5", compression="lz5")
    assert not (tmp_path / "lz5").exists()


def test_bag_offered_qos_is_read_back_by_rosbags(tmp_path):
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from rosbags.interfaces import QosDurability, QosHistory, QosReliability

    from apc_common.node_runtime import STREAM_QOS
    from apc_controller.bags import BagWriter, recover_bag
    from apc_controller.recorder_node import to_bag_qos

    best_effort, transient_local = ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.TRANSIENT_LOCAL
    latched = QoSProfile(depth=1, reliability=best_effort, durability=transient_local)
    writer = BagWriter(tmp_path / "bag")
    writer.add_connection("/odom", "nav_msgs/msg/Odometry", offered_qos=[to_bag_qos(STREAM_QOS)] * 2)
    writer.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", offered_qos=[to_bag_qos(latched)])
    writer.write("/odom", "nav_msgs/msg/Odometry", serialize_message(Odometry()), 1)
    writer.write("/cmd_vel", "geometry_msgs/msg/Twist", serialize_message(Twist()), 2)
    writer.close()
    for bag in (tmp_path / "bag", tmp_path / "recovered"):
        if bag.name == "recovered":
            recover_bag(tmp_path / "bag", bag)  # the QoS comes back from the MCAP channels
        qos = _offered_qos(bag)
        assert [(q.reliability, q.durability, q.history, q.depth) for q in qos["/odom"]] == [
            (QosReliability.RELIABLE, QosDurability.VOLATILE, QosHistory.KEEP_LAST, 500)
        ] * 2
        assert [(q.reliability, q.durability) for q in qos["/cmd_vel"]] == [
            (QosReliability.BEST_EFFORT, QosDurability.TRANSIENT_LOCAL)
        ]
    text = (tmp_path / "bag" / "metadata.yaml").read_text()
    for key in ("history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness"):
        assert f" {key}:" in text, key  # rosbag2 Jazzy's (version 9) profile fields
    assert "liveliness_lease_duration:" in text and "avoid_ros_namespace_conventions:" in text


def test_schemas_keep_the_comments_of_the_msg_files(tmp_path, monkeypatch):
    from rclpy.serialization import serialize_message
    from rosbags.typesys import get_types_from_msg

    from apc_controller import bags
    from apc_controller.recorder_node import DEFAULT_TOPICS, get_message

    typestore = bags.make_typestore()
    writer = bags.BagWriter(tmp_path / "bag", typestore=typestore)
    for k, (topic, msgtype) in enumerate(DEFAULT_TOPICS.items()):
        writer.write(topic, msgtype, serialize_message(get_message(msgtype)()), k)
    writer.close()
    with open(writer.mcap_path, "rb") as stream:
        from mcap.reader import make_reader

        schemas = {s.name: s.data.decode() for s in make_reader(stream).get_summary().schemas.values()}
    assert set(schemas) == set(DEFAULT_TOPICS.values())
    for msgtype, text in schemas.items():
        generated, _ = typestore.generate_msgdef(msgtype, ros_version=2)
        own = bags._msg_file(msgtype).read_text()
        # the type's own .msg text, comments and all, comes first (MarkerArray's has no comment)
        assert text.startswith(own.rstrip("\n") + "\n"), f"{msgtype}: its .msg text does not open the schema"
        assert "#" in text, f"{msgtype}: no comment of its .msg files is in the schema"
        assert text.count("\nMSG: ") == generated.count("\nMSG: ")  # every dependency, once
        assert get_types_from_msg(text, msgtype) == get_types_from_msg(generated, msgtype), msgtype
    assert "# This is a message to hold data from an IMU" in schemas["sensor_msgs/msg/Imu"]
    # the mcap-ros2 decoder (read_bag) and rosbags both read the commented schemas
    assert sorted(topic for topic, _, _ in bags.read_bag(tmp_path / "bag")) == sorted(DEFAULT_TOPICS)
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "bag") as reader:
        assert {c.topic: c.msgdef.data for c in reader.connections} == {
            t: schemas[m] for t, m in DEFAULT_TOPICS.items()
        }
    # a .msg file that cannot be found: the generated (comment-free) definition
    monkeypatch.setattr(bags, "_msg_file", lambda msgtype: None)
    generated, _ = typestore.generate_msgdef("sensor_msgs/msg/Imu", ros_version=2)
    assert bags.message_definition(typestore, "sensor_msgs/msg/Imu") == generated


@pytest.mark.parametrize("kind", ["missing", "empty directory", "not mcap"])
def test_recover_bag_refuses_a_path_that_is_not_a_bag(tmp_path, kind):
    path = tmp_path / "bag"
    if kind != "missing":
        path.mkdir()
    if kind == "not mcap":
        (path / "bag.mcap").write_text("not a bag\n")
    result = subprocess.run(
        [sys.executable, str(RECOVER), str(path)], env=node_env(), capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("recover_bag: error:") and str(path) in lines[0], result.stderr
    assert not Path(f"{path}_recovered").exists()


def test_the_subscription_qos_matches_every_publisher():
    from types import SimpleNamespace

    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from apc_common.node_runtime import STREAM_QOS
    from apc_controller.recorder_node import adapted_qos, hears

    def publisher(reliability, durability=DurabilityPolicy.VOLATILE):
        return SimpleNamespace(qos_profile=QoSProfile(depth=10, reliability=reliability, durability=durability))

    reliable, best_effort = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
    assert adapted_qos([], 2000) is None  # no publisher yet: subscribed when one appears
    qos = adapted_qos([SimpleNamespace(qos_profile=STREAM_QOS)] * 2, 2000)
    assert (qos.reliability, qos.durability, qos.depth) == (reliable, DurabilityPolicy.VOLATILE, 2000)
    assert adapted_qos([publisher(reliable), publisher(best_effort)], 2000).reliability == best_effort
    latched = publisher(reliable, DurabilityPolicy.TRANSIENT_LOCAL)
    assert adapted_qos([latched], 5).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert adapted_qos([latched, publisher(reliable)], 5).durability == DurabilityPolicy.VOLATILE
    for publishers in ([publisher(reliable)], [latched, publisher(best_effort)]):
        qos = adapted_qos(publishers, 5)
        assert all(hears(qos, p.qos_profile) for p in publishers)
    assert not hears(adapted_qos([publisher(reliable)], 5), publisher(best_effort).qos_profile)
