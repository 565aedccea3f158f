"""rosbag2 (MCAP) writing and reading, ROS-free: rosbags for writing, mcap-ros2-support for reading.

PyPI has no rosbag2, so the recorder node writes real rosbag2 bags (metadata.yaml + .mcap) with
``rosbags``; the project's own message types are registered from their .msg files, so the RIHS01
type hashes equal rosidl's and any ROS 2 tool can read the bags.
"""

from __future__ import annotations

from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

APC_MSG_PACKAGE = "apc_msgs"


def _apc_msg_dir() -> Path:
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(APC_MSG_PACKAGE)) / "msg"
    except Exception:  # not installed: fall back to the source tree
        return Path(__file__).resolve().parents[2] / APC_MSG_PACKAGE / "msg"


def make_typestore():
    """The Jazzy typestore plus apc_msgs' messages, read from their .msg definitions."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for msg_file in sorted(_apc_msg_dir().glob("*.msg")):
        types.update(get_types_from_msg(msg_file.read_text(), f"{APC_MSG_PACKAGE}/msg/{msg_file.stem}"))
    typestore.register(types)
    return typestore


class BagWriter:
    """A rosbag2 MCAP bag being written; ``write(topic, msgtype, cdr_bytes, stamp_ns)``."""

    def __init__(self, path: Path) -> None:
        if Path(path).exists():
            raise FileExistsError(f"bag {path} already exists; choose a new output path")
        self.typestore = make_typestore()
        self._writer = Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.count = 0

    def write(self, topic: str, msgtype: str, data: bytes, stamp_ns: int) -> None:
        """Append one CDR-serialised message on ``topic`` at ``stamp_ns`` [ns], adding its connection once."""
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
        self._writer.write(self._connections[topic], int(stamp_ns), bytes(data))
        self.count += 1

    def close(self) -> None:
        """Finish the bag (writes the MCAP summary and metadata.yaml)."""
        self._writer.close()


def read_bag(path: Path, topics: list[str] | None = None):
    """Yield (topic, log_time_ns, decoded message) from a bag directory or .mcap file (mcap-ros2-support)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = Path(path)
    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
    if not files:
        raise FileNotFoundError(f"no .mcap file in {path}")
    for mcap_file in files:
        with open(mcap_file, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages(topics=topics):
                yield channel.topic, message.log_time, decoded
