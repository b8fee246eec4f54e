"""The discrete force-command filters: gains where prewarping pins them, retuning, limits."""
import numpy as np
import pytest
from scipy import signal

from servo_controller.laws.filters import DiscreteFilter, discrete_low_pass, discrete_notch

PERIOD_S = 125e-6


def gain_db(b, a, frequency_hz, period_s=PERIOD_S):
    _, h = signal.freqz(b, a, worN=[frequency_hz], fs=1.0 / period_s)
    return 20.0 * np.log10(abs(h[0]))


def test_low_pass_is_3db_down_at_its_cutoff_and_unity_at_dc():
    b, a = discrete_low_pass(800.0, PERIOD_S)
    assert gain_db(b, a, 800.0) == pytest.approx(-10 * np.log10(2.0), abs=1e-9)
    assert gain_db(b, a, 0.0) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("depth_db", [6.0, 20.0, 40.0])
def test_notch_gain_at_its_centre_is_the_depth(depth_db):
    b, a = discrete_notch(1200.0, 2.0, depth_db, PERIOD_S)
    assert gain_db(b, a, 1200.0) == pytest.approx(-depth_db, abs=1e-9)
    assert gain_db(b, a, 0.0) == pytest.approx(0.0, abs=1e-12)
    assert abs(gain_db(b, a, 12.0)) < 0.01  # a decade below the notch: untouched


def test_filter_matches_scipy_lfilter_on_both_channels():
    b, a = discrete_notch(300.0, 1.5, 30.0, PERIOD_S)
    x = np.random.default_rng(1).normal(size=(200, 2))
    filt = DiscreteFilter(b, a)
    y = np.array([filt.step(sample) for sample in x])
    np.testing.assert_allclose(y, signal.lfilter(b, a, x, axis=0), rtol=1e-12, atol=1e-12)


def test_retune_continues_from_the_last_output():
    filt = DiscreteFilter(*discrete_low_pass(100.0, PERIOD_S))
    for _ in range(3000):
        last = filt.step(np.array([2.0, -1.0]))
    filt.set_coefficients(*discrete_notch(400.0, 2.0, 20.0, PERIOD_S))
    # the new filter starts in the steady state of the last output: a constant input equal to
    # it gives the same output, no jump
    np.testing.assert_allclose(filt.step(last), last, rtol=1e-12)


def test_filters_reject_frequencies_at_or_above_nyquist():
    with pytest.raises(ValueError, match="Nyquist"):
        discrete_low_pass(4000.0, PERIOD_S)
    with pytest.raises(ValueError, match="Nyquist"):
        discrete_notch(5000.0, 2.0, 20.0, PERIOD_S)
