"""CDR (XCDR1, little endian) primitives for building and parsing messages at fixed offsets.

No rclpy: the bag reader and the analysis use them too.
"""
import struct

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
