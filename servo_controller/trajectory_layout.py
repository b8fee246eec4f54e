"""The CDR layout of the reference as a trajectory_msgs/JointTrajectory, both ways, without rclpy.

A 60 s reference at 1 ms has 60 001 points: rclpy (or mcap_ros2) needs seconds and tens of MB
to build it as Python objects, which would block a node's executor and swell the analysis of a
bag; here it is array copies. The runner publishes these bytes, the controllers and the bag
reader parse them.
"""
import struct

import numpy as np

from platform_sim import contract
from platform_sim.cdr import CDR_LITTLE_ENDIAN, cdr_frame_and_names
from servo_controller.reference import SampledTrajectory

_NS = 1_000_000_000


def _point_dtype(body_offset: int, joints: int) -> np.dtype:
    """Layout of one JointTrajectoryPoint (positions, velocities, accelerations filled with
    ``joints`` values, effort empty) starting at ``body_offset``: CDR aligns each double array
    to 8 and each count to 4, counted from the start of the body."""
    names, formats, offsets = [], [], []
    o = body_offset
    for field in ("positions", "velocities", "accelerations"):
        names.append(f"{field}_count"), formats.append("<u4"), offsets.append(o - body_offset)
        o += 4
        o += -o % 8
        names.append(field), formats.append(("<f8", (joints,))), offsets.append(o - body_offset)
        o += 8 * joints
    names += ["effort_count", "sec", "nanosec"]
    formats += ["<u4", "<i4", "<u4"]
    offsets += [o - body_offset, o + 4 - body_offset, o + 8 - body_offset]
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": o + 12 - body_offset})


def _head(start_ns: int) -> bytes:
    body = struct.pack("<iI", start_ns // _NS, start_ns % _NS) + cdr_frame_and_names(
        contract.STATE_FRAME, contract.REFERENCE_JOINTS)
    return body + b"\0" * (-len(body) % 4)


def trajectory_cdr(trajectory: SampledTrajectory, start_ns: int = 0) -> bytes:
    """The reference as the CDR bytes of a JointTrajectory (every point a sample)."""
    head = _head(start_ns) + struct.pack("<I", len(trajectory.time_ns))
    joints = len(contract.REFERENCE_JOINTS)
    first = _point_dtype(len(head), joints)
    rest = _point_dtype(len(head) + first.itemsize, joints)
    out = [np.zeros(1, first), np.zeros(len(trajectory.time_ns) - 1, rest)]
    offset_ns = trajectory.time_ns - start_ns
    for array, index in ((out[0], slice(0, 1)), (out[1], slice(1, None))):
        for field, values in (("positions", trajectory.position),
                              ("velocities", trajectory.velocity),
                              ("accelerations", trajectory.acceleration)):
            array[f"{field}_count"] = joints
            array[field] = values[index]
        array["sec"] = offset_ns[index] // _NS
        array["nanosec"] = offset_ns[index] % _NS
    return CDR_LITTLE_ENDIAN + head + out[0].tobytes() + out[1].tobytes()


def plain_layout_arrays(cdr: bytes) -> tuple[np.ndarray, ...] | None:
    """(time_ns, position, velocity, acceleration) from bytes of the layout ``trajectory_cdr``
    writes (the reference joints, one value each per point, no effort); None for any other."""
    if len(cdr) < 12:
        return None
    sec, nanosec = struct.unpack_from("<iI", cdr, 4)
    head = _head(sec * _NS + nanosec)
    body = cdr[4:]
    count = struct.unpack_from("<I", body, len(head))[0] if len(body) >= len(head) + 4 else 0
    joints = len(contract.REFERENCE_JOINTS)
    if count and cdr[:4] == CDR_LITTLE_ENDIAN and body.startswith(head):
        first = _point_dtype(len(head) + 4, joints)
        rest = _point_dtype(len(head) + 4 + first.itemsize, joints)
        if len(body) == len(head) + 4 + first.itemsize + (count - 1) * rest.itemsize:
            points = [np.frombuffer(body, first, 1, len(head) + 4),
                      np.frombuffer(body, rest, count - 1, len(head) + 4 + first.itemsize)]
            if all(np.all(p[f"{f}_count"] == joints) and np.all(p["effort_count"] == 0)
                   for p in points for f in ("positions", "velocities", "accelerations")):
                def column(name):
                    return np.concatenate([p[name] for p in points])
                return (sec * _NS + nanosec
                        + column("sec").astype(np.int64) * _NS + column("nanosec"),
                        column("positions"), column("velocities"), column("accelerations"))
    return None


def trajectory_in_plain_layout(cdr: bytes) -> SampledTrajectory | None:
    """The reference in bytes of the plain layout (see plain_layout_arrays), None for any
    other; ValueError (from SampledTrajectory) if its samples are not a reference."""
    arrays = plain_layout_arrays(cdr)
    return None if arrays is None else SampledTrajectory(*arrays)
