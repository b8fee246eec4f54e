"""The recorder's ledger, without ROS: every step once per data topic, in order, or an error."""
import pytest

from experiment_runner.recorder import GapError, StepLedger

PERIOD = 1_000_000


def test_a_step_is_complete_once_every_topic_has_it():
    ledger = StepLedger(PERIOD, ("/a", "/b"))
    assert ledger.offer("/a", 0) and ledger.offer("/a", PERIOD)
    assert ledger.complete_steps == 0
    assert ledger.offer("/b", 0)
    assert ledger.complete_steps == 1


def test_repeats_are_dropped_and_counted():
    ledger = StepLedger(PERIOD, ("/a",))
    assert ledger.offer("/a", 0) and ledger.offer("/a", PERIOD)
    assert not ledger.offer("/a", PERIOD) and not ledger.offer("/a", 0)
    assert ledger.repeats == 2 and ledger.complete_steps == 2


@pytest.mark.parametrize("stamp_ns", [2 * PERIOD, PERIOD + 1])
def test_a_skipped_or_unaligned_step_is_a_gap(stamp_ns):
    ledger = StepLedger(PERIOD, ("/a",))
    ledger.offer("/a", 0)
    with pytest.raises(GapError, match="expected step 1"):
        ledger.offer("/a", stamp_ns)
