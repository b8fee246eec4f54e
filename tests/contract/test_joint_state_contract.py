"""The command and state contract as the JointState standard has it, not as our nodes lay it out.

Every message here is built with rclpy's own serializer, as a user's node would send it; the
decoder must read the same numbers as rclpy's deserializer, by joint name, and refuse only what
is wrong, always as BadMessage (never another exception).
"""
import random

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from platform_sim import contract, messages
from platform_sim.cdr import parse_joint_state
from platform_sim.contract import PlatformMeasurement


def joint_state(names, *, effort=(), position=(), velocity=(), stamp_ns=3_000_000,
                frame_id="") -> bytes:
    msg = JointState(name=list(names), effort=list(effort), position=list(position),
                     velocity=list(velocity))
    msg.header.stamp = messages.to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    return serialize_message(msg)


def test_the_parser_reads_what_rclpy_reads_for_any_joint_state():
    rng = random.Random(7)
    for _ in range(300):
        n = rng.randrange(0, 12)
        names = ["".join(rng.choices("abcé_xyz", k=rng.randrange(0, 9))) for _ in range(n)]
        arrays = [[rng.uniform(-1e6, 1e6) for _ in range(n)] if rng.random() < 0.6 else []
                  for _ in range(3)]
        frame = "".join(rng.choices("frame_/", k=rng.randrange(0, 20)))
        stamp = rng.randrange(0, 2**40)
        cdr = joint_state(names, position=arrays[0], velocity=arrays[1], effort=arrays[2],
                          stamp_ns=stamp, frame_id=frame)
        expected = deserialize_message(cdr, JointState)
        time_ns, frame_id, got_names, *got = parse_joint_state(cdr)
        assert time_ns == messages.to_ns(expected.header.stamp) == stamp
        assert frame_id == expected.header.frame_id and got_names == list(expected.name)
        for field, values in zip(("position", "velocity", "effort"), got, strict=True):
            assert list(values) == list(getattr(expected, field))


@pytest.mark.parametrize("variant", [
    dict(frame_id=""),
    dict(frame_id="base_link"),
    dict(names=("motor_2", "motor_1"), effort=(-7.5, 12.25)),
    dict(position=(0.1, 0.2), velocity=(1.0, 2.0)),
    dict(names=("gripper", "motor_2", "spindle", "motor_1"), effort=(9.0, -7.5, 3.0, 12.25)),
    dict(position=(float("nan"), 0.0)),  # a value the plant does not take is not judged
])
def test_any_valid_command_with_both_motor_efforts_is_accepted(variant):
    names = variant.pop("names", contract.MOTOR_JOINTS)
    effort = variant.pop("effort", (12.25, -7.5))
    stamp, forces = messages.decode_command(joint_state(names, effort=effort, **variant))
    assert stamp == 3_000_000 and forces.tolist() == [12.25, -7.5]


@pytest.mark.parametrize(("names", "fields", "reason"), [
    (("motor_1",), dict(effort=(1.0,)), "no effort for motor_2"),
    (("left", "right"), dict(effort=(1.0, 2.0)), "no effort for motor_1, motor_2"),
    (contract.MOTOR_JOINTS, dict(), "no effort for motor_1, motor_2"),
    (contract.MOTOR_JOINTS, dict(effort=(1.0, 2.0, 3.0)), "effort has 3 entries for 2"),
    (contract.MOTOR_JOINTS, dict(effort=(1.0,), position=(0.0, 0.0)), "effort has 1 entries"),
    (("motor_1", "motor_2", "motor_1"), dict(effort=(1.0, 2.0, 3.0)), "appears twice"),
    (contract.MOTOR_JOINTS, dict(effort=(float("nan"), 1.0)), "non-finite"),
    (contract.MOTOR_JOINTS, dict(effort=(1.0, float("-inf"))), "non-finite"),
])
def test_a_wrong_command_is_refused_with_its_reason(names, fields, reason):
    with pytest.raises(messages.BadMessage, match=reason):
        messages.decode_command(joint_state(names, **fields))


def test_our_own_layout_takes_the_fast_path_and_reads_the_same(monkeypatch):
    def no_full_decode(cdr):
        raise AssertionError("our own layout went through the full decode")

    forces = np.array([1.5, -2.5])
    ours = messages.encode_command(4_000_000, forces)
    msg = deserialize_message(ours, JointState)  # a valid JointState for rclpy too
    assert (list(msg.name), list(msg.effort)) == (list(contract.MOTOR_JOINTS), forces.tolist())
    assert msg.header.frame_id == contract.STATE_FRAME and not msg.position
    monkeypatch.setattr(messages.COMMAND_CODEC, "_decode_any", no_full_decode)
    stamp, got = messages.decode_command(ours)
    assert stamp == 4_000_000 and got.tolist() == forces.tolist()


def test_a_state_from_a_plant_of_the_users_own_is_read_by_name():
    n = len(contract.STATE_JOINTS)
    position, velocity = np.arange(n) * 0.1, np.arange(n) * -0.5
    measured = [contract.Y, contract.YAW, contract.SCALE_1, contract.SCALE_2]
    order = measured[::-1]  # the four measured joints only, reversed, no efforts
    cdr = joint_state([contract.STATE_JOINTS[i] for i in order],
                      position=position[order], velocity=velocity[order], frame_id="world")
    m = messages.decode_state(cdr)
    expected_position = np.zeros(n)
    expected_position[measured] = position[measured]
    assert m.position.tolist() == expected_position.tolist()
    assert m.velocity[measured].tolist() == velocity[measured].tolist()
    assert m.applied_force_n.tolist() == [0.0, 0.0]
    ours = messages.encode_state(PlatformMeasurement(5, position, velocity, np.array([1., 2.])))
    assert messages.decode_state(ours).applied_force_n.tolist() == [1.0, 2.0]


def test_a_state_without_the_velocity_of_a_measured_joint_is_refused():
    names = [contract.STATE_JOINTS[i] for i in (contract.Y, contract.YAW, contract.SCALE_1,
                                                 contract.SCALE_2)]
    with pytest.raises(messages.BadMessage, match="no velocity for platform_y"):
        messages.decode_state(joint_state(names, position=[0.0] * 4))


def test_damaged_bytes_are_refused_as_bad_messages_never_other_exceptions():
    rng = random.Random(3)
    good = joint_state(("spindle", "motor_2", "motor_1"), effort=(1.0, 2.0, 3.0),
                       position=(0.0, 0.1, 0.2), frame_id="base")
    for _ in range(2000):
        cdr = bytearray(good)
        if rng.random() < 0.3:
            cdr = cdr[:rng.randrange(len(cdr))]
        for _ in range(rng.randrange(1, 4)):
            if cdr:
                cdr[rng.randrange(len(cdr))] = rng.randrange(256)
        try:
            messages.decode_command(bytes(cdr))
        except messages.BadMessage:
            pass
