"""The one place where the plant's data becomes ROS messages and back.

Shared by all nodes of the graph for what is common to them (stamps, diagnostics, the state
and command layouts), so that no node builds or parses these messages on its own.
"""
import math
import struct

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from platform_sim import contract
from platform_sim.cdr import CDR_LITTLE_ENDIAN, cdr_frame_and_names
from platform_sim.contract import PlatformMeasurement

_NS = 1_000_000_000
LEVELS = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN,
          "ERROR": DiagnosticStatus.ERROR, "STALE": DiagnosticStatus.STALE}


class BadMessage(ValueError):
    """A message that must not be integrated or passed on; the text says why."""


def to_stamp(time_ns: int) -> Time:
    return Time(sec=time_ns // _NS, nanosec=time_ns % _NS)


def to_ns(stamp: Time) -> int:
    return stamp.sec * _NS + stamp.nanosec


class JointStateCodec:
    """CDR bytes of a sensor_msgs/JointState with fixed joint names, both ways, without rclpy.

    The graph's per-step messages differ only in their stamp and their numbers, so the bytes
    around them are computed once; encoding is a copy of floats into a template and decoding a
    view at fixed offsets. Building and converting a Python message object per step costs
    several times more than the DDS write itself. ``fields`` are the filled arrays (one value
    per joint), the other float arrays are empty. Padding bytes are zero, so equal numbers give
    equal bytes: runs can be compared by hashing payloads.
    """

    FIELDS = ("position", "velocity", "effort")

    def __init__(self, names: tuple[str, ...], fields: tuple[str, ...], frame_id: str) -> None:
        self.names, self.fields = names, fields
        body = bytearray(cdr_frame_and_names(frame_id, names))  # after the 8 stamp bytes
        self._offsets = []
        for f in self.FIELDS:
            body += b"\0" * (-len(body) % 4)
            if f in fields:
                body += struct.pack("<I", len(names))
                body += b"\0" * (-(len(body) + 8) % 8)  # doubles align to 8 in the body
                self._offsets.append(len(body) + 8)
                body += bytes(8 * len(names))
            else:
                body += struct.pack("<I", 0)
        self._template = bytearray(CDR_LITTLE_ENDIAN + bytes(8) + body)
        self._fixed = [(a, b, bytes(self._template[a:b])) for a, b in self._fixed_ranges()]
        self._size = len(self._template)

    def _fixed_ranges(self):
        """Byte ranges of the template that every valid message shares (all but the values)."""
        start = 12
        for offset in self._offsets:
            yield start, offset + 4
            start = offset + 4 + 8 * len(self.names)
        yield start, len(self._template)

    def encode(self, time_ns: int, *arrays: np.ndarray) -> bytes:
        out = self._template
        struct.pack_into("<iI", out, 4, time_ns // _NS, time_ns % _NS)
        for offset, values in zip(self._offsets, arrays, strict=True):
            out[offset + 4:offset + 4 + 8 * len(self.names)] = np.asarray(
                values, dtype="<f8").tobytes()
        return bytes(out)

    def decode(self, cdr: bytes) -> tuple[int, list[np.ndarray]]:
        """(stamp in ns, the filled arrays); BadMessage if the layout or a value is wrong."""
        if len(cdr) != self._size or cdr[:4] != CDR_LITTLE_ENDIAN or any(
                cdr[a:b] != fixed for a, b, fixed in self._fixed):
            raise BadMessage(self._describe(cdr))
        sec, nanosec = struct.unpack_from("<iI", cdr, 4)
        n = len(self.names)
        arrays = [np.frombuffer(cdr, "<f8", n, offset + 4) for offset in self._offsets]
        if not math.isfinite(sum(map(math.fsum, arrays))):  # one pass; inf - inf is nan too
            for field, values in zip(self.fields, arrays, strict=True):
                if not np.all(np.isfinite(values)):
                    raise BadMessage(f"{field} has a non-finite value: {values.tolist()}")
        return sec * _NS + nanosec, arrays

    def _describe(self, cdr: bytes) -> str:
        """What is wrong with a message that does not fit the layout, in the message's terms."""
        try:
            msg = deserialize_message(cdr, JointState)
        except Exception as exc:  # noqa: BLE001 - any failure means: not a JointState
            return f"not a valid JointState ({exc})"
        if tuple(msg.name) != self.names:
            return f"joint names {list(msg.name)} != {list(self.names)}"
        for f in self.FIELDS:
            expected = len(self.names) if f in self.fields else 0
            if len(getattr(msg, f)) != expected:
                return f"{f} has {len(getattr(msg, f))} entries, expected {expected}"
        return f"unexpected frame_id {msg.header.frame_id!r} or encoding"


STATE_CODEC = JointStateCodec(contract.STATE_JOINTS, JointStateCodec.FIELDS, contract.STATE_FRAME)
COMMAND_CODEC = JointStateCodec(contract.MOTOR_JOINTS, ("effort",), contract.STATE_FRAME)


def clock_cdr(time_ns: int) -> bytes:
    return CDR_LITTLE_ENDIAN + struct.pack("<iI", time_ns // _NS, time_ns % _NS)


def encode_state(m: PlatformMeasurement) -> bytes:
    effort = np.zeros(len(contract.STATE_JOINTS))
    effort[[contract.SCALE_1, contract.SCALE_2]] = m.applied_force_n
    return STATE_CODEC.encode(m.time_ns, m.position, m.velocity, effort)


def decode_state(cdr: bytes) -> PlatformMeasurement:
    """The measurement in a state message; BadMessage if it is malformed or not finite."""
    time_ns, (position, velocity, effort) = STATE_CODEC.decode(cdr)
    return PlatformMeasurement(time_ns=time_ns, position=position, velocity=velocity,
                               applied_force_n=effort[[contract.SCALE_1, contract.SCALE_2]])


def encode_command(time_ns: int, forces_n: np.ndarray) -> bytes:
    if not np.all(np.isfinite(forces_n)):
        raise BadMessage(f"refusing to publish a non-finite force {forces_n}")
    return COMMAND_CODEC.encode(time_ns, forces_n)


def decode_command(cdr: bytes) -> tuple[int, np.ndarray]:
    """(stamp in ns, the two motor forces in N); BadMessage if malformed or not finite."""
    time_ns, (forces,) = COMMAND_CODEC.decode(cdr)
    return time_ns, forces.copy()


def diagnostics_message(time_ns: int, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = to_stamp(time_ns)
    msg.status = statuses
    return msg


def status(name: str, hardware_id: str, level: str, message: str,
           values: dict[str, object]) -> DiagnosticStatus:
    return DiagnosticStatus(level=LEVELS[level], name=name, hardware_id=hardware_id,
                            message=message,
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
