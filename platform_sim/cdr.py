"""CDR (XCDR1, little endian) primitives for building and parsing messages at fixed offsets.

No rclpy: the bag reader and the analysis use them too.
"""
import struct

import numpy as np

CDR_LITTLE_ENDIAN = b"\x00\x01\x00\x00"  # the encapsulation header


def _string(text: str) -> bytes:
    """A CDR string (at a 4-aligned offset): its length with the NUL, the bytes, the NUL."""
    data = text.encode() + b"\0"
    return struct.pack("<I", len(data)) + data


def cdr_frame_and_names(frame_id: str, names: tuple[str, ...]) -> bytes:
    """What follows the stamp in a message that starts with a Header and a string sequence
    (JointState, JointTrajectory): frame_id, then the names, each 4-aligned in the body."""
    body = bytearray(_string(frame_id))
    body += b"\0" * (-len(body) % 4) + struct.pack("<I", len(names))
    for name in names:
        body += b"\0" * (-len(body) % 4) + _string(name)
    return bytes(body)


_NO_DOUBLES = np.zeros(0)


class CdrError(ValueError):
    """Bytes that are not a well-formed CDR message of the expected type."""


class CdrReader:
    """Reads XCDR1 primitives in order, aligned as the encoding requires (either endianness).

    Alignment is relative to the body, after the 4-byte encapsulation header. Every read
    checks that the bytes are there, so truncated or garbage input raises CdrError instead of
    returning values from beyond the message.
    """

    def __init__(self, cdr: bytes) -> None:
        if len(cdr) < 4 or cdr[0] != 0 or cdr[1] not in (0, 1):
            raise CdrError("no CDR encapsulation header")
        self._data, self._at = memoryview(cdr), 4
        self._order = "<" if cdr[1] == 1 else ">"

    def _take(self, size: int, align: int) -> int:
        start = self._at + (-(self._at - 4) % align)
        if start + size > len(self._data):
            raise CdrError(f"truncated: {start + size} bytes needed, {len(self._data)} there")
        self._at = start + size
        return start

    def uint32(self) -> int:
        return struct.unpack_from(self._order + "I", self._data, self._take(4, 4))[0]

    def int32(self) -> int:
        return struct.unpack_from(self._order + "i", self._data, self._take(4, 4))[0]

    def string(self) -> str:
        size = self.uint32()
        if size == 0:
            raise CdrError("a string without its terminating NUL")
        start = self._take(size, 1)
        raw = bytes(self._data[start:start + size])
        if raw[-1] != 0:
            raise CdrError("a string without its terminating NUL")
        try:
            return raw[:-1].decode()
        except UnicodeDecodeError as exc:
            raise CdrError(f"a string that is not UTF-8 ({exc})") from None

    def strings(self) -> list[str]:
        return [self.string() for _ in range(self._count(4))]

    def doubles(self) -> np.ndarray:
        """A float64 sequence, as a read-only view of the message's bytes."""
        n = self._count(8)
        if n == 0:  # nothing to align: an empty sequence is its length alone
            return _NO_DOUBLES
        return np.frombuffer(self._data, self._order + "f8", n, self._take(8 * n, 8))

    def _count(self, item_size: int) -> int:
        """A sequence's length, refused if its items could not fit in what is left."""
        n = self.uint32()
        if n * item_size > len(self._data) - self._at:
            raise CdrError(f"a sequence of {n} items longer than the message")
        return n


def parse_joint_state(cdr: bytes):
    """Any sensor_msgs/JointState: (stamp ns, frame_id, names, position, velocity, effort)."""
    reader = CdrReader(cdr)
    sec, nanosec = reader.int32(), reader.uint32()
    frame_id, names = reader.string(), reader.strings()
    position, velocity, effort = reader.doubles(), reader.doubles(), reader.doubles()
    return sec * 1_000_000_000 + nanosec, frame_id, names, position, velocity, effort
