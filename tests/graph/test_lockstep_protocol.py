"""The plant's lockstep protocol, without ROS: repeats, re-sends and the start-up handshake."""
from platform_sim.lockstep import LockstepProtocol

PERIOD = 1_000_000


def test_step_zero_is_resent_until_the_plant_has_its_command():
    p = LockstepProtocol(PERIOD)
    p.mark_published()
    assert p.in_handshake and p.awaiting_command and not p.may_publish()
    assert p.classify_command(0) == "current"
    p.advanced()
    assert not p.in_handshake and p.may_publish()


def test_each_step_goes_out_once_unless_an_alarm_swallowed_its_answer():
    p = LockstepProtocol(PERIOD)
    p.mark_published()
    assert not p.may_publish()
    p.resend_current()
    assert p.may_publish() and not p.awaiting_command
    assert p.classify_command(0) == "duplicate_stamp"  # not awaited until it is out again


def test_commands_are_classified_by_their_stamp():
    p = LockstepProtocol(PERIOD)
    p.mark_published()
    p.advanced()
    p.mark_published()
    assert p.classify_command(0) == "duplicate_stamp"
    assert p.classify_command(2 * PERIOD) == "future_stamp"
    assert p.classify_command(PERIOD + 1) == "unaligned_stamp"
    assert p.classify_command(PERIOD) == "current"


def test_the_run_finishes_after_max_steps():
    p = LockstepProtocol(PERIOD, max_steps=2)
    for _ in range(2):
        p.mark_published()
        p.advanced()
    assert p.finished and not p.may_publish() and not p.awaiting_command
