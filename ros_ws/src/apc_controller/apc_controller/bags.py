"""rosbag2 (MCAP) writing, reading and recovery, ROS-free: the ``mcap`` package's writer, rosbags' typestore.

PyPI has no rosbag2, so the recorder node writes real rosbag2 bags (metadata.yaml + one .mcap file)
in rosbag2's MCAP layout ("ros2" profile, ``ros2msg`` schemas named by type, ``cdr`` channels with
``offered_qos_profiles`` metadata, a ``rosbag2`` metadata record); the project's own message types
are registered from their .msg files, so the RIHS01 type hashes equal rosidl's and any ROS 2 tool
(``ros2 bag``, rosbags, the mcap readers) can read the bags. A schema is the concatenated .msg text
of the type and its dependencies, comments included, as rosbag2 writes it (:func:`message_definition`;
the comment-free definition rosbags generates where a .msg file cannot be found).

Chunks are compressed with zstd by default (``compression="none"`` turns it off), as rosbag2's MCAP
storage can do (a storage-level compression: metadata.yaml's ``compression_format`` and
``compression_mode`` stay empty, as rosbag2 and rosbags leave them). The stack's bags come out 2.8
times smaller (1.40 MB against 3.95 MB for a 30 s run, ``scripts/benchmarks/recorder_stall.py``
prints the size) for no measurable CPU on the recording path.

Durability against a killed recorder: messages collect in an in-memory MCAP chunk, and the chunk is
compressed, written out and the file flushed to the OS every ``flush_period_s`` (and whenever it
grows past ``chunk_size_bytes``). A SIGKILL therefore loses at most the last ``flush_period_s`` of
messages (plus what the middleware had not yet handed over); the file it leaves has no summary and no
metadata.yaml, and :func:`recover_bag` rebuilds a complete bag from its intact chunks, compressed or
not. The price of a short period is more, smaller chunks: each adds a chunk record, a message-index
record per topic, a chunk-index entry in the summary and one write system call (message indexes
themselves cost 16 bytes a message whatever the chunking), and compression works per chunk, so short
chunks compress worse. Against 1 MiB chunks, which a kill would lose ~5 s of, that is +3 % in size at
0.5 s and +11 % at 0.1 s with zstd (+0.3 % and +1.6 % uncompressed); the write cost per message does
not change measurably. Flushing hands the data to the OS, it does not fsync: a killed process loses
nothing flushed, a power cut may.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from importlib.metadata import version
from io import BytesIO, StringIO
from pathlib import Path

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype
from ruamel.yaml import YAML

APC_MSG_PACKAGE = "apc_msgs"
BAG_VERSION = 9  # rosbag2 metadata version of Jazzy
#: How often the open chunk is written out and the file flushed [s]: what a SIGKILL can lose at most.
DEFAULT_FLUSH_PERIOD_S = 0.5
#: A chunk is also written out when it grows past this (bursts faster than the flush period).
DEFAULT_CHUNK_SIZE_BYTES = 1024 * 1024
IDL_PREFIX = "=" * 80 + "\nIDL: "
MSG_SEPARATOR = "=" * 80 + "\nMSG: "
#: Chunk compression by name (the recorder's ``compression`` parameter).
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}
DEFAULT_COMPRESSION = "zstd"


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


def _msg_file(msgtype: str) -> Path | None:
    """The installed .msg file of 'pkg/msg/Type' (apc_msgs: also the source tree), or None."""
    package, _, name = normalize_msgtype(msgtype).split("/")
    if package == APC_MSG_PACKAGE:
        folder = _apc_msg_dir()
    else:
        try:
            from ament_index_python.packages import get_package_share_directory

            folder = Path(get_package_share_directory(package)) / "msg"
        except Exception:  # no ament index, or a package it does not know
            return None
    path = folder / f"{name}.msg"
    return path if path.is_file() else None


def message_definition(typestore, msgtype: str) -> str:
    """The ``ros2msg`` schema of ``msgtype``: its .msg file and those of its dependencies, comments kept.

    The dependencies and their order are those of the definition rosbags generates (which has no
    comments); each follows a separator line and ``MSG: pkg/Type``, as rosbag2 concatenates them. That
    generated definition is returned instead when a .msg file is not installed, when the type is not a
    .msg type, or when the commented text does not parse to the same types (so a schema never
    disagrees with the type hash).
    """
    generated, _ = typestore.generate_msgdef(msgtype, ros_version=2)
    if generated.startswith(IDL_PREFIX):
        return generated
    names = [msgtype, *re.findall(r"^MSG: (\S+)$", generated, re.M)]
    texts = []
    for name in names:
        path = _msg_file(name)
        if path is None:
            return generated
        text = path.read_text("utf8")
        texts.append(text if text.endswith("\n") else text + "\n")
    commented = texts[0] + "".join(f"{MSG_SEPARATOR}{name}\n{text}" for name, text in zip(names[1:], texts[1:]))
    try:
        same = get_types_from_msg(commented, msgtype) == get_types_from_msg(generated, msgtype)
    except Exception:  # rosbags cannot parse it: a reader might not either
        same = False
    return commented if same else generated


def _yaml_text(data: object) -> str:
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    stream = StringIO()
    yaml.dump(data, stream)
    return stream.getvalue()


@dataclass
class _Topic:
    name: str
    msgtype: str
    rihs01: str
    offered_qos: list[Qos]
    channel_id: int
    count: int = 0


class BagWriter:
    """A rosbag2 MCAP bag being written; ``write(topic, msgtype, cdr_bytes, stamp_ns)``.

    The directory ``path`` is created (it must not exist) and holds ``<name>.mcap``; ``close()``
    writes the MCAP summary and metadata.yaml. ``compression`` is the chunks': ``"zstd"`` or
    ``"none"``. See the module docstring for the flush period.
    """

    def __init__(
        self,
        path: Path,
        flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
        chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
        typestore=None,
        compression: str = DEFAULT_COMPRESSION,
    ) -> None:
        self.path = Path(path)
        if compression not in COMPRESSIONS:
            raise ValueError(f"chunk compression must be one of {sorted(COMPRESSIONS)}, not {compression!r}")
        if self.path.exists():
            raise FileExistsError(f"bag {self.path} already exists; choose a new output path")
        self.compression = compression
        self.typestore = typestore if typestore is not None else make_typestore()
        self.flush_period_s = float(flush_period_s)
        self.path.mkdir(mode=0o755, parents=True)
        self.mcap_path = self.path / f"{self.path.name}.mcap"
        self._stream = self.mcap_path.open("xb")
        self._mcap = McapWriter(self._stream, chunk_size=int(chunk_size_bytes), compression=COMPRESSIONS[compression])
        self._mcap.start(profile="ros2", library=f"apc_controller (mcap {version('mcap')})")
        self._stream.flush()  # a file killed before its first chunk is still an MCAP file (with nothing in it)
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._last_flush_s = time.monotonic()
        self._unflushed = 0
        self.count = 0
        self.closed = False

    # -- writing ---------------------------------------------------------------------------------
    def add_connection(
        self,
        topic: str,
        msgtype: str,
        *,
        msgdef: str | None = None,
        rihs01: str | None = None,
        offered_qos: Sequence[Qos] = (),
    ) -> None:
        """Register ``topic`` of ``msgtype`` once, with the publishers' ``offered_qos`` (one profile each);
        the definition (:func:`message_definition`) and the hash come from the typestore when not given."""
        if topic in self._topics:
            return
        if msgdef is None:
            msgdef = message_definition(self.typestore, msgtype)
        if rihs01 is None:
            rihs01 = self.typestore.hash_rihs01(msgtype)
        if msgtype not in self._schemas:
            encoding = "ros2idl" if msgdef.startswith(IDL_PREFIX) else "ros2msg"
            self._schemas[msgtype] = self._mcap.register_schema(msgtype, encoding, msgdef.encode())
        qos = list(offered_qos)
        channel_id = self._mcap.register_channel(
            topic,
            "cdr",
            self._schemas[msgtype],
            # rosbag2's channel metadata; the type hash too, so that a recovered bag keeps it
            {"offered_qos_profiles": _yaml_text(dump_qos_v9(qos)).strip() if qos else "", "topic_type_hash": rihs01},
        )
        self._topics[topic] = _Topic(topic, msgtype, rihs01, qos, channel_id)

    def write(self, topic: str, msgtype: str, data: bytes, stamp_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one CDR-serialised message on ``topic`` logged at ``stamp_ns`` [ns] (published at
        ``publish_time_ns``, default the same), adding its connection once."""
        entry = self._topics.get(topic)
        if entry is None:
            self.add_connection(topic, msgtype)
            entry = self._topics[topic]
        stamp_ns = int(stamp_ns)
        publish_ns = stamp_ns if publish_time_ns is None else int(publish_time_ns)
        self._mcap.add_message(entry.channel_id, log_time=stamp_ns, data=bytes(data), publish_time=publish_ns)
        entry.count += 1
        self.count += 1
        self._unflushed += 1
        self._start_ns = stamp_ns if self._start_ns is None else min(self._start_ns, stamp_ns)
        self._end_ns = max(self._end_ns, stamp_ns)
        self.flush_if_due()

    def flush_if_due(self) -> bool:
        """Flush when messages are waiting and ``flush_period_s`` has passed since the last flush."""
        if self._unflushed and time.monotonic() - self._last_flush_s >= self.flush_period_s:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Write the open chunk out and flush the file to the OS (what a kill can no longer lose)."""
        self._mcap.flush()
        self._last_flush_s = time.monotonic()
        self._unflushed = 0

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return {t.name: t.count for t in self._topics.values()}

    def metadata(self) -> dict:
        """The ``rosbag2_bagfile_information`` of metadata.yaml (rosbag2 version 9)."""
        start = self._start_ns if self._start_ns is not None else 0
        duration = max(0, self._end_ns - start)
        return {
            "version": BAG_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [self.mcap_path.name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self.count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": dump_qos_v9(t.offered_qos),
                        "type_description_hash": t.rihs01,
                    },
                    "message_count": t.count,
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": self.mcap_path.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": self.count,
                }
            ],
            "custom_data": None,
            "ros_distro": "jazzy",
        }

    def close(self) -> None:
        """Finish the bag: the MCAP summary and footer, then metadata.yaml (written atomically)."""
        if self.closed:
            return
        self.closed = True
        info = self.metadata()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": _yaml_text(info).strip()})
        self._mcap.finish()
        self._stream.close()
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(_yaml_text({"rosbag2_bagfile_information": info}), "utf8")
        tmp.replace(self.path / "metadata.yaml")


# -- reading ---------------------------------------------------------------------------------------
def header_stamp_s(msg) -> float:
    """A stamped message's header time [s] (sim time in this project's bags)."""
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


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


# -- recovery --------------------------------------------------------------------------------------
MCAP_MAGIC = b"\x89MCAP0\r\n"


class NotABagError(ValueError):
    """The path is not a rosbag2 MCAP bag (directory or file)."""


@dataclass
class ScanResult:
    """What a linear scan of an MCAP file found intact (filled in while :func:`scan_mcap` runs)."""

    complete: bool = False  # the data section ended with its DataEnd record (a closed file)
    intact_bytes: int = 0  # where the last intact record ends
    file_bytes: int = 0
    messages: int = 0
    chunks: int = 0  # intact chunks
    compressions: set[str] = field(default_factory=set)  # of the intact chunks ("" = uncompressed)


def _records(stream, start: int, size: int) -> Iterator[tuple[int, int, bytes]]:
    """(opcode, end offset, body) of each whole record of ``stream`` from ``start``; stops at the first
    one cut off by the end of the file (``size`` bytes). One record is in memory at a time."""
    pos = start
    stream.seek(pos)
    while pos + 9 <= size:
        head = stream.read(9)
        opcode, length = head[0], int.from_bytes(head[1:9], "little")
        end = pos + 9 + length
        if end > size:
            return
        yield opcode, end, stream.read(length)
        pos = end


def scan_mcap(mcap_file: Path, result: ScanResult | None = None) -> Iterator:
    """Yield the mcap Schema, Channel and Message records of an MCAP file, read linearly as far as it
    is intact: whole, CRC-checked chunks and top-level records; the first record cut off by the end
    of the file (or damaged) ends it. ``result`` says how far it got. NotABagError for a non-MCAP file.
    """
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.stream_reader import breakup_chunk

    mcap_file = Path(mcap_file)
    result = result if result is not None else ScanResult()
    result.file_bytes = mcap_file.stat().st_size
    with mcap_file.open("rb") as file:
        if file.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise NotABagError(f"{mcap_file} is not an MCAP file (bad magic)")
        result.intact_bytes = len(MCAP_MAGIC)
        for opcode, end, body in _records(file, len(MCAP_MAGIC), result.file_bytes):
            stream = ReadDataStream(BytesIO(body))
            try:
                if opcode == Opcode.DATA_END:  # the summary that follows repeats schemas and channels
                    result.complete = True
                    result.intact_bytes = end
                    return
                if opcode == Opcode.SCHEMA:
                    records = [Schema.read(stream)]
                elif opcode == Opcode.CHANNEL:
                    records = [Channel.read(stream)]
                elif opcode == Opcode.MESSAGE:
                    records = [Message.read(stream, len(body))]
                elif opcode == Opcode.CHUNK:
                    # decompressed and CRC-checked: a damaged chunk (not just a cut-off one) ends the intact part too
                    chunk = Chunk.read(stream)
                    records = breakup_chunk(chunk, validate_crc=True)
                    result.chunks += 1
                    result.compressions.add(chunk.compression)
                else:
                    records = []  # header, message indexes, metadata: rebuilt by the writer
            except Exception:  # a record that does not parse or check ends the intact part
                return
            result.intact_bytes = end
            for record in records:
                if isinstance(record, Message):
                    result.messages += 1
                yield record


def find_mcap(bag: Path) -> Path:
    """The .mcap file of a bag directory (or the file itself); NotABagError when there is none."""
    bag = Path(bag)
    if bag.is_file() and bag.suffix == ".mcap":
        return bag
    if not bag.is_dir():
        raise NotABagError(f"{bag} is not a bag: no such directory")
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise NotABagError(f"{bag} is not a bag: no .mcap file in it")
    if len(files) > 1:
        raise NotABagError(f"{bag} holds {len(files)} .mcap files; recover one of them by its path")
    return files[0]


def recover_bag(bag: Path, output: Path, compression: str = DEFAULT_COMPRESSION) -> tuple[ScanResult, dict[str, int]]:
    """Write a new, complete bag at ``output`` from what is intact in ``bag``'s MCAP file (its chunks
    compressed or not; the new bag's are ``compression``'s).

    Returns the scan and the messages recovered per topic. Channels keep their type definition
    (comments included), type hash and offered QoS; messages keep their log and publish times and
    their order.
    """
    from mcap.records import Channel, Message, Schema

    scan = ScanResult()
    records = scan_mcap(find_mcap(bag), scan)
    first = next(records, None)  # a non-MCAP file raises here, before the output exists
    writer = BagWriter(output, compression=compression)
    try:
        schemas: dict[int, Schema] = {}
        topic_of: dict[int, tuple[str, str]] = {}
        for record in _chain(first, records):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                schema = schemas.get(record.schema_id)
                if schema is None or record.topic in writer.counts:  # no type: nobody could decode it
                    continue
                rihs01 = record.metadata.get("topic_type_hash") or _hash_or_empty(writer.typestore, schema.name)
                qos_text = record.metadata.get("offered_qos_profiles", "")
                writer.add_connection(
                    record.topic,
                    schema.name,
                    msgdef=schema.data.decode(),
                    rihs01=rihs01,
                    offered_qos=parse_qos(qos_text) if qos_text else (),
                )
                topic_of[record.id] = (record.topic, schema.name)
            elif isinstance(record, Message) and record.channel_id in topic_of:
                topic, msgtype = topic_of[record.channel_id]
                writer.write(topic, msgtype, record.data, record.log_time, record.publish_time)
    finally:
        writer.close()
    return scan, writer.counts


def _chain(first, rest: Iterator) -> Iterator:
    if first is not None:
        yield first
    yield from rest


def _hash_or_empty(typestore, msgtype: str) -> str:
    try:
        return typestore.hash_rihs01(msgtype)
    except Exception:  # a type this typestore does not know: metadata.yaml leaves the hash empty
        return ""
