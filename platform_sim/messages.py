"""The one place where the plant's data becomes ROS messages and back.

Shared by all nodes of the graph for what is common to them (stamps, diagnostics, the state
and command layouts), so that no node builds or parses these messages on its own.
"""
import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from platform_sim import contract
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


def _doubles(values: np.ndarray) -> array.array:
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def clock_message(time_ns: int) -> Clock:
    return Clock(clock=to_stamp(time_ns))


def state_message(m: PlatformMeasurement) -> JointState:
    msg = JointState()
    msg.header.stamp = to_stamp(m.time_ns)
    msg.header.frame_id = contract.STATE_FRAME
    msg.name = list(contract.STATE_JOINTS)
    msg.position = _doubles(m.position)
    msg.velocity = _doubles(m.velocity)
    effort = np.zeros(len(contract.STATE_JOINTS))
    effort[[contract.SCALE_1, contract.SCALE_2]] = m.applied_force_n
    msg.effort = _doubles(effort)
    return msg


def _checked(msg: JointState, names: tuple[str, ...], fields: tuple[str, ...]) -> None:
    if tuple(msg.name) != names:
        raise BadMessage(f"joint names {list(msg.name)} != {list(names)}")
    for f in fields:
        values = getattr(msg, f)
        if len(values) != len(names):
            raise BadMessage(f"{f} has {len(values)} entries, expected {len(names)}")
        if not all(map(math.isfinite, values)):
            raise BadMessage(f"{f} has a non-finite value: {list(values)}")


def parse_state(msg: JointState) -> PlatformMeasurement:
    """The measurement in a state message; BadMessage if it is malformed or not finite."""
    _checked(msg, contract.STATE_JOINTS, ("position", "velocity", "effort"))
    effort = np.frombuffer(msg.effort, dtype=np.float64)
    return PlatformMeasurement(
        time_ns=to_ns(msg.header.stamp),
        position=np.frombuffer(msg.position, dtype=np.float64).copy(),
        velocity=np.frombuffer(msg.velocity, dtype=np.float64).copy(),
        applied_force_n=effort[[contract.SCALE_1, contract.SCALE_2]].copy())


def command_message(time_ns: int, forces_n: np.ndarray) -> JointState:
    if not np.all(np.isfinite(forces_n)):
        raise BadMessage(f"refusing to publish a non-finite force {forces_n}")
    msg = JointState()
    msg.header.stamp = to_stamp(time_ns)
    msg.header.frame_id = contract.STATE_FRAME
    msg.name = list(contract.MOTOR_JOINTS)
    msg.effort = _doubles(forces_n)
    return msg


def parse_command(msg: JointState) -> tuple[int, np.ndarray]:
    """(stamp in ns, the two motor forces in N); BadMessage if malformed or not finite."""
    _checked(msg, contract.MOTOR_JOINTS, ("effort",))
    return to_ns(msg.header.stamp), np.frombuffer(msg.effort, dtype=np.float64).copy()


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
