"""The one place where the plant's data becomes ROS messages and back.

Shared by all nodes of the graph for what is common to them (stamps, diagnostics, the state
and command layouts), so that no node builds or parses these messages on its own.
"""
import math
import struct

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from platform_sim import contract
from platform_sim.cdr import CDR_LITTLE_ENDIAN, CdrError, cdr_frame_and_names, parse_joint_state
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
    """A sensor_msgs/JointState with known joints as CDR bytes, both ways, without rclpy.

    Encoding: the graph's per-step messages differ only in their stamp and their numbers, so the
    bytes around them are computed once; encoding is a copy of floats into a template. Building
    and converting a Python message object per step costs several times more than the DDS write
    itself. ``fields`` are the filled arrays (one value per joint), the other float arrays are
    empty. Padding bytes are zero, so equal numbers give equal bytes: runs can be compared by
    hashing payloads.

    Decoding takes any valid JointState, as a user's own node sends it: any ``frame_id``, the
    joints in any order and among others, other arrays filled or empty. A message in our own
    layout is read as a view at fixed offsets; any other is parsed in full. Only what is wrong
    is refused: a joint of ``required`` missing from a field, an array whose length is neither
    0 nor the number of names, a repeated joint, a non-finite value taken, bytes that are not a
    JointState. Joints not in ``required`` read as 0 when absent.
    """

    FIELDS = ("position", "velocity", "effort")

    def __init__(self, names: tuple[str, ...], fields: tuple[str, ...], frame_id: str,
                 required: dict[str, tuple[str, ...]]) -> None:
        self.names, self.fields, self.required = names, fields, required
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
        self._layouts: dict[tuple[str, ...], list] = {}

    def _fixed_ranges(self):
        """Byte ranges of the template that every message in our layout shares."""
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
        """(stamp in ns, one array per field ordered as ``names``); BadMessage if wrong."""
        if len(cdr) != self._size or cdr[:4] != CDR_LITTLE_ENDIAN or any(
                cdr[a:b] != fixed for a, b, fixed in self._fixed):
            return self._decode_any(cdr)
        sec, nanosec = struct.unpack_from("<iI", cdr, 4)
        n = len(self.names)
        arrays = [np.frombuffer(cdr, "<f8", n, offset + 4) for offset in self._offsets]
        if not math.isfinite(sum(map(math.fsum, arrays))):  # one pass; inf - inf is nan too
            self._check_finite(arrays)
        return sec * _NS + nanosec, arrays

    def _decode_any(self, cdr: bytes) -> tuple[int, list[np.ndarray]]:
        """The full decode of a JointState in any layout, by joint name."""
        try:
            time_ns, _frame_id, names, *arrays = parse_joint_state(cdr)
        except CdrError as exc:
            raise BadMessage(f"not a valid JointState ({exc})") from None
        layout = self._layouts.get(tuple(names)) or self._layout(names)
        given = dict(zip(self.FIELDS, arrays, strict=True))
        columns = []
        for field, (source, target) in zip(self.fields, layout, strict=True):
            values = given[field]
            if len(values) == 0:
                values = None
            elif len(values) != len(names):
                raise BadMessage(f"{field} has {len(values)} entries for {len(names)} joints")
            missing = [j for j in self.required.get(field, ()) if values is None
                       or j not in names]
            if missing:
                raise BadMessage(f"no {field} for {', '.join(missing)} (joints: {names})")
            if values is not None and len(target) == len(self.names):
                columns.append(values[source])  # every joint there: one gather
                continue
            column = np.zeros(len(self.names))
            if values is not None:
                column[target] = values[source]
            columns.append(column)
        if not math.isfinite(sum(map(math.fsum, columns))):
            self._check_finite(columns)
        return time_ns, columns

    def _layout(self, names: list[str]) -> list[tuple[list[int], list[int]]]:
        """Per field: where our joints are in the message, and where they go in ours. Kept for
        the next message with the same names (a node sends the same names every time)."""
        index: dict[str, int] = {}
        for i, name in enumerate(names):
            if name in index and name in self.names:
                raise BadMessage(f"joint {name!r} appears twice in {names}")
            index[name] = i
        ours = [k for k, j in enumerate(self.names) if j in index]
        layout = [([index[self.names[k]] for k in ours], ours)] * len(self.fields)
        if len(self._layouts) < 16:
            self._layouts[tuple(names)] = layout
        return layout

    def _check_finite(self, arrays: list[np.ndarray]) -> None:
        for field, values in zip(self.fields, arrays, strict=True):
            if not np.all(np.isfinite(values)):
                raise BadMessage(f"{field} has a non-finite value: {values.tolist()}")


# What a state must carry for a controller: the travel, the yaw and the two scales, with their
# rates (feedback from the true state or from the scales). A plant of the user's own that has
# no lateral, vertical, roll or pitch motion, or publishes no forces, may leave them out.
_STATE_MEASURED = (contract.STATE_JOINTS[contract.Y], contract.STATE_JOINTS[contract.YAW],
                   contract.STATE_JOINTS[contract.SCALE_1],
                   contract.STATE_JOINTS[contract.SCALE_2])
STATE_CODEC = JointStateCodec(contract.STATE_JOINTS, JointStateCodec.FIELDS, contract.STATE_FRAME,
                              {"position": _STATE_MEASURED, "velocity": _STATE_MEASURED})
COMMAND_CODEC = JointStateCodec(contract.MOTOR_JOINTS, ("effort",), contract.STATE_FRAME,
                                {"effort": contract.MOTOR_JOINTS})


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
