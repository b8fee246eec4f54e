"""The plant's lockstep protocol, without ROS: flow control, repeats and the start-up handshake."""
from platform_sim.lockstep import LockstepProtocol

PERIOD = 1_000_000


def test_step_zero_is_resent_until_the_plant_itself_has_its_command():
    p = LockstepProtocol(PERIOD, window_steps=4)
    p.mark_published()
    p.acknowledge(1)  # the recorder saw command 0 before the plant did
    assert p.in_handshake and p.awaiting_command
    assert p.classify_command(0) == "current"
    p.advanced()
    assert not p.in_handshake


def test_with_a_recorder_no_later_step_goes_out_before_step_zero_is_confirmed():
    p = LockstepProtocol(PERIOD, window_steps=4)
    p.mark_published()
    p.advanced()
    assert p.in_handshake and not p.may_publish()
    p.acknowledge(1)
    assert p.may_publish()


def test_window_bounds_how_far_the_plant_runs_ahead_of_the_recorder():
    p = LockstepProtocol(PERIOD, window_steps=3)
    p.acknowledge(1)
    published = []
    for _ in range(10):
        if not p.may_publish():
            break
        p.mark_published()
        published.append(p.step)
        p.advanced()
    assert published == [0, 1, 2, 3]  # steps 1..3 are in flight beyond the acked one
    p.acknowledge(3)
    assert p.may_publish()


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
