"""A message serialised once whose float64 fields and stamps are rewritten in place: cheap per-tick CDR.

rclpy converts every field of a Python message to C on each publish: for a MarkerArray (each Marker
has some twenty fields) or a 13-transform TFMessage that costs more than the simulator's sensors
together. Where only some numbers change from tick to tick and every string stays the same, the CDR
layout stays the same too: :class:`CdrTemplate` serialises the message once with a unique sentinel in
each changing field, finds the sentinels' byte offsets, and afterwards writes new values straight into
a copy of those bytes, which ``Publisher.publish`` sends as they are (``publish_raw``).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
from rclpy.serialization import serialize_message

#: CDR's encapsulation header: alignment counts from its end.
_HEADER_BYTES = 4
_DOUBLE_SENTINEL = 1.2345678901234567e200  # k-th field: this x (1 + k 2^-20), an exact and unique double
_STAMP_SENTINEL_SEC = 2_000_000_000  # k-th stamp: (this - k, _STAMP_SENTINEL_NANOSEC - k)
_STAMP_SENTINEL_NANOSEC = 987_654_321


def _offset_of(data: bytes, pattern: bytes, what: str) -> int:
    offset = data.find(pattern)
    if offset < 0 or data.find(pattern, offset + 1) >= 0:
        raise ValueError(f"{what}: its sentinel is not found exactly once in the serialised message")
    return offset


class CdrTemplate:
    """``message`` serialised once; :meth:`render` rewrites ``doubles`` and ``stamps`` in a copy of its bytes.

    ``doubles``: (sub-message, float64 field name) pairs, in the order :meth:`render`'s values fill them;
    ``stamps``: the builtin_interfaces/Time fields that :meth:`render` sets, all to the same time. The
    message is left holding sentinels; every other field must not change afterwards (its bytes would not).
    """

    def __init__(self, message, doubles: Sequence[tuple[object, str]], stamps: Sequence[object] = ()) -> None:
        sentinels = [_DOUBLE_SENTINEL * (1.0 + k * 2.0**-20) for k in range(len(doubles))]
        for (owner, field), value in zip(doubles, sentinels):
            setattr(owner, field, value)
        for k, stamp in enumerate(stamps):
            stamp.sec, stamp.nanosec = _STAMP_SENTINEL_SEC - k, _STAMP_SENTINEL_NANOSEC - k
        data = serialize_message(message)
        if data[:2] != b"\x00\x01":  # CDR little-endian, the only encapsulation rclpy writes on x86
            raise ValueError(f"unexpected CDR encapsulation {data[:4].hex()}")
        double_offsets = [
            _offset_of(data, struct.pack("<d", value), f"double field {k}") for k, value in enumerate(sentinels)
        ]
        stamp_offsets = [
            _offset_of(data, struct.pack("<iI", _STAMP_SENTINEL_SEC - k, _STAMP_SENTINEL_NANOSEC - k), f"stamp {k}")
            for k in range(len(stamps))
        ]
        # CDR aligns a float64 to 8 bytes and a Time to 4 from the header's end: whole-array views fit.
        if any((offset - _HEADER_BYTES) % 8 for offset in double_offsets) or any(o % 4 for o in stamp_offsets):
            raise ValueError("a field is not aligned as CDR aligns it")
        self._bytes = bytearray(data)
        self._double_index = (np.array(double_offsets, dtype=np.intp) - _HEADER_BYTES) // 8
        self._sec_index = np.array(stamp_offsets, dtype=np.intp) // 4
        self.size = len(data)

    def render(self, values, stamp=None) -> bytes:
        """The message's CDR with ``values`` (one per double field, in order) and every stamp set to ``stamp``."""
        buffer = self._bytes
        doubles = np.frombuffer(buffer, dtype="<f8", offset=_HEADER_BYTES, count=(self.size - _HEADER_BYTES) // 8)
        doubles[self._double_index] = np.asarray(values, dtype=float).reshape(-1)
        if stamp is not None and self._sec_index.size:
            words = np.frombuffer(buffer, dtype="<u4", count=self.size // 4)
            words[self._sec_index] = np.uint32(stamp.sec & 0xFFFFFFFF)  # int32 sec: two's complement
            words[self._sec_index + 1] = stamp.nanosec
        return bytes(buffer)
