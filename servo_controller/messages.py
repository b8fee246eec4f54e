"""Reference trajectories as trajectory_msgs/JointTrajectory, both ways (the only such place)."""
import struct

import numpy as np
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from platform_sim import contract
from platform_sim.messages import CDR_LITTLE_ENDIAN, BadMessage, cdr_frame_and_names, to_ns
from servo_controller.reference import SampledTrajectory

_NS = 1_000_000_000


def trajectory_from_message(msg: JointTrajectory) -> SampledTrajectory:
    """The sampled reference in a trajectory message; BadMessage if it is unusable."""
    if tuple(msg.joint_names) != contract.REFERENCE_JOINTS:
        raise BadMessage(f"trajectory joints {list(msg.joint_names)} != "
                         f"{list(contract.REFERENCE_JOINTS)}")
    if not msg.points:
        raise BadMessage("trajectory has no points")
    start = to_ns(msg.header.stamp)
    n = len(contract.REFERENCE_JOINTS)
    for i, p in enumerate(msg.points):
        if not (len(p.positions) == len(p.velocities) == len(p.accelerations) == n):
            raise BadMessage(f"trajectory point {i}: needs {n} positions, velocities and "
                             "accelerations")
    try:
        return SampledTrajectory(
            time_ns=np.array([start + p.time_from_start.sec * _NS + p.time_from_start.nanosec
                              for p in msg.points], dtype=np.int64),
            position=np.array([p.positions for p in msg.points], dtype=float),
            velocity=np.array([p.velocities for p in msg.points], dtype=float),
            acceleration=np.array([p.accelerations for p in msg.points], dtype=float))
    except ValueError as exc:
        raise BadMessage(f"trajectory rejected: {exc}") from None


# -- the same message as CDR bytes, for long references ------------------------------------
# A 60 s reference at 1 ms has 60 001 points: rclpy needs about 5 s to build, convert and
# parse it as Python objects, which would block a node's executor; here it is array copies.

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


def trajectory_from_cdr(cdr: bytes) -> SampledTrajectory:
    """The reference in a JointTrajectory's CDR bytes; BadMessage if it is unusable.

    Fast path for the layout ``trajectory_cdr`` writes (every point with one value per
    reference joint, no effort); anything else goes through rclpy, with its error messages.
    """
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
                try:
                    return SampledTrajectory(
                        time_ns=(sec * _NS + nanosec
                                 + column("sec").astype(np.int64) * _NS + column("nanosec")),
                        position=column("positions"), velocity=column("velocities"),
                        acceleration=column("accelerations"))
                except ValueError as exc:
                    raise BadMessage(f"trajectory rejected: {exc}") from None
    try:
        msg = deserialize_message(cdr, JointTrajectory)
    except Exception as exc:  # noqa: BLE001 - any failure means: not a JointTrajectory
        raise BadMessage(f"not a valid JointTrajectory ({exc})") from None
    return trajectory_from_message(msg)
