"""Every metric on a synthetic signal whose answer is known in closed form."""
import json
from types import SimpleNamespace

import numpy as np
import pytest
from analysis_synthetic_runs import ORIGIN_NS, make_run, second_order_step
from scipy import optimize, signal

from experiment_runner.analysis import metrics

DT = 1e-4
T = np.arange(0.0, 2.0, DT)


# ------------------------------------------------------------------ step responses


def test_settling_time_of_a_first_order_step_is_tau_ln_50():
    tau = 0.05
    y = 1 - np.exp(-T / tau)
    assert metrics.settling_time(T, y, 1.0) == pytest.approx(tau * np.log(50), rel=1e-4)


def test_settling_time_of_a_critically_damped_step_solves_the_closed_form():
    wn = 30.0
    y = 1 - (1 + wn * T) * np.exp(-wn * T)
    expected = optimize.brentq(lambda t: (1 + wn * t) * np.exp(-wn * t) - 0.02, 0.01, 2.0)
    assert metrics.settling_time(T, y, 1.0) == pytest.approx(expected, rel=1e-4)


def test_settling_time_of_an_underdamped_step_is_its_last_exit_from_the_band():
    zeta, wn = 0.3, 20.0
    y = second_order_step(T, 0.0, 1.0, wn, zeta)
    settling = metrics.settling_time(T, y, 1.0)
    envelope_bound = -np.log(0.02 * np.sqrt(1 - zeta ** 2)) / (zeta * wn)
    assert settling <= envelope_bound
    dense = np.linspace(settling, 2.0, 200_001)
    error_after = np.abs(second_order_step(dense, 0.0, 1.0, wn, zeta) - 1)
    assert error_after[0] == pytest.approx(0.02, abs=1e-5)
    assert error_after[1:].max() <= 0.02 + 1e-6


def test_settling_time_is_measured_from_start_s_and_in_an_absolute_band():
    tau, start, amplitude = 0.05, 0.5, 2e-3
    y = np.where(T >= start, amplitude * (1 - np.exp(-(T - start) / tau)), 0.0)
    assert metrics.settling_time(T, y, amplitude, start_s=start) == pytest.approx(
        tau * np.log(50), rel=1e-4)
    band = 1e-6
    assert metrics.settling_time(T, y, amplitude, start_s=start, band_abs=band) == pytest.approx(
        tau * np.log(amplitude / band), rel=1e-4)


def test_settling_time_is_inf_when_never_settled_and_zero_when_never_out():
    ends_outside = 1 + 0.1 * np.cos(2 * np.pi * 5 * T)
    assert abs(ends_outside[-1] - 1) > 0.01
    assert metrics.settling_time(T, ends_outside, 1.0, band_abs=0.01) == np.inf
    assert metrics.settling_time(T, np.full_like(T, 1.0), 1.0, band_abs=0.01) == 0.0


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_overshoot_of_an_underdamped_step_is_the_closed_form(zeta):
    y = second_order_step(T, 0.0, 3.0, 20.0, zeta)
    expected = np.exp(-zeta * np.pi / np.sqrt(1 - zeta ** 2))
    assert metrics.overshoot(T, y, 3.0) == pytest.approx(expected, rel=1e-4)


def test_overshoot_of_a_negative_first_order_step_is_zero():
    assert metrics.overshoot(T, -(1 - np.exp(-T / 0.1)), -1.0) == 0.0


def test_rise_time_of_a_first_order_step_is_tau_ln_9():
    tau = 0.05
    assert metrics.rise_time(T, 1 - np.exp(-T / tau), 1.0) == pytest.approx(tau * np.log(9),
                                                                           rel=1e-4)


# ------------------------------------------------------------------ vibration


def test_damped_sine_gives_its_frequency_and_envelope_decay_rate():
    frequency, decay = 200.0, 3.0
    x = 2e-6 * np.exp(-decay * T) * np.sin(2 * np.pi * frequency * T)
    vibration = metrics.vibration_amplitude(T, x)
    assert vibration.dominant_frequency_hz == pytest.approx(frequency, abs=0.5)
    assert vibration.decay_rate_per_s == pytest.approx(decay, rel=0.03)
    window = (1.0, 1.0 + 5 / frequency)  # five periods: the envelope barely moves in them
    amplitude_there = metrics.vibration_amplitude(T, x, window=window, detrend=None)
    assert amplitude_there.half_peak_to_peak == pytest.approx(2e-6 * np.exp(-decay * 1.0),
                                                              rel=0.02)


def test_vibration_of_a_sine_on_a_drift_with_out_of_band_noise():
    amplitude, frequency = 1.5e-6, 200.0
    rng = np.random.default_rng(1)
    sos = signal.butter(6, 2000.0, "highpass", fs=1 / DT, output="sos")
    noise = signal.sosfilt(sos, 2e-6 * rng.standard_normal(T.size))
    x = (amplitude * np.sin(2 * np.pi * frequency * T) + 1e-4 * T + 1e-3
         + 3e-6 * np.sin(2 * np.pi * 4.0 * T) + noise)
    vibration = metrics.vibration_amplitude(T, x, window=(0.5, 1.5), band_hz=(100.0, 400.0))
    assert vibration.half_peak_to_peak == pytest.approx(amplitude, rel=0.02)
    assert vibration.rms == pytest.approx(amplitude / np.sqrt(2), rel=0.02)
    assert vibration.dominant_frequency_hz == pytest.approx(frequency, abs=0.5)
    assert abs(vibration.decay_rate_per_s) < 0.1  # sustained


def test_linear_detrend_removes_a_drift_entirely():
    drift = 1e-3 + 2e-4 * T
    assert metrics.vibration_amplitude(T, drift).half_peak_to_peak < 1e-15


def test_vibration_refuses_a_window_too_short_to_say_anything():
    with pytest.raises(ValueError):
        metrics.vibration_amplitude(T, np.sin(T), window=(0.0, 10 * DT))


# ------------------------------------------------------------------ tracking, sync, phase


def test_tracking_error_of_a_known_offset_on_a_coarser_reference():
    ref_t = np.linspace(0.0, 2.0, 201)
    ref_y = 0.03 * ref_t  # a ramp: linear interpolation is exact on it
    y = 0.03 * T + 5e-6
    error = metrics.tracking_error(T, y, ref_t, ref_y)
    assert error.rms == pytest.approx(5e-6, rel=1e-9)
    assert error.max_abs == pytest.approx(5e-6, rel=1e-9)
    assert error.mean == pytest.approx(5e-6, rel=1e-9)


def test_tracking_error_window_and_hold_after_the_last_reference_point():
    ref_t, ref_y = np.array([0.0, 1.0]), np.array([0.0, 1.0])
    y = np.where(T < 1.0, T, 1.0) + np.where(T >= 1.5, 2e-6, 0.0)
    assert metrics.tracking_error(T, y, ref_t, ref_y, window=(0.0, 1.4)).max_abs < 1e-12
    assert metrics.tracking_error(T, y, ref_t, ref_y, window=(1.5, 2.0)).rms == pytest.approx(
        2e-6)


def test_sync_error_of_known_offsets_and_of_a_commanded_difference():
    scale_2 = 0.01 * np.sin(T)
    scale_1 = scale_2 + 3e-6
    assert metrics.sync_error(scale_1, scale_2) == pytest.approx((3e-6, 3e-6))
    assert metrics.sync_error(scale_1, scale_2, commanded_difference=3e-6).max_abs < 1e-18
    square = scale_2 + np.where(T < 1.0, 4e-6, -2e-6)
    assert metrics.sync_error(square, scale_2) == pytest.approx((np.sqrt(10) * 1e-6, 4e-6),
                                                               rel=1e-3)


def test_phase_portrait_of_a_sine_is_its_error_and_derivative():
    omega = 2 * np.pi * 2
    y = 1e-3 * np.sin(omega * T)
    error, rate = metrics.phase_portrait(T, y, 0.0)
    np.testing.assert_allclose(error, y)
    np.testing.assert_allclose(rate[1:-1], 1e-3 * omega * np.cos(omega * T[1:-1]), atol=1e-6)
    _, rate_from_velocity = metrics.phase_portrait(T, y, y, velocity=np.ones_like(T))
    np.testing.assert_allclose(rate_from_velocity[1:-1], 1 - 1e-3 * omega * np.cos(
        omega * T[1:-1]), atol=1e-6)


# ------------------------------------------------------------------ chattering


def test_chattering_tells_a_square_dither_from_a_smooth_force():
    t = np.arange(0.0, 4.0, 1e-3)
    smooth = 5.0 + 10.0 * np.sin(2 * np.pi * 2 * t)
    dither = np.where((np.arange(t.size) // 2) % 2 == 0, 1.0, -1.0)  # +-1 N at 250 Hz
    calm = metrics.chattering(t, smooth, cutoff_hz=50.0)
    busy = metrics.chattering(t, smooth + dither, cutoff_hz=50.0)
    # the dither has variance 1, the sine 50: all of the dither lies above 50 Hz
    assert busy.high_frequency_energy_fraction == pytest.approx(1 / 51, rel=0.05)
    assert calm.high_frequency_energy_fraction < 1e-3
    assert busy.high_pass_rms == pytest.approx(1.0, rel=0.02)
    assert calm.high_pass_rms < 0.01
    # a 2 Hz sine reverses 4 times a second; the dither twice every 4 samples
    assert calm.reversals_per_s == pytest.approx(4.0, abs=0.5)
    assert busy.reversals_per_s == pytest.approx(500.0, rel=0.01)


def test_reversal_count_skips_samples_that_do_not_move():
    assert metrics.reversal_count([0, 1, 1, 1, 2, 2, 1, 0, 0, 1]) == 2


# ------------------------------------------------------------------ streaming


def test_running_stats_over_chunks_equal_the_array_numbers():
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.standard_normal(5000))
    x[100:110] = x[99]  # a flat stretch across which the direction must carry
    stats = metrics.RunningStats()
    for chunk in np.split(x, [7, 100, 105, 2000, 2001, 4999]):
        stats.update(chunk)
    assert stats.count == x.size
    assert stats.rms == pytest.approx(np.sqrt(np.mean(x ** 2)), rel=1e-12)
    assert stats.mean == pytest.approx(np.mean(x), rel=1e-12)
    assert stats.max_abs == np.max(np.abs(x))
    assert stats.reversals == metrics.reversal_count(x)


def _slices(run, edges):
    for start, stop in zip(edges[:-1], edges[1:], strict=True):
        yield SimpleNamespace(state_time_ns=run.state_time_ns[start:stop],
                              position=run.position[start:stop],
                              command_time_ns=run.command_time_ns[start:stop],
                              command_force_n=run.command_force_n[start:stop])


def test_analyse_stream_equals_summarise_run():
    run = make_run(dither_n=0.5)
    run.reference.position[:, 1] = 1e-6 * np.linspace(0.0, 1.0, len(run.reference.time_ns))
    summary = metrics.summarise_run(run, motor_span_m=0.1)
    streamed = metrics.analyse_stream(_slices(run, [0, 1, 333, 334, 1500, 2000]),
                                      run.reference, motor_span_m=0.1)
    for section, entries in streamed.items():
        for key, value in entries.items():
            if isinstance(value, dict):
                for field, number in value.items():
                    assert number == pytest.approx(summary[section][key][field], rel=1e-9), (
                        section, key, field)
            else:
                assert value == pytest.approx(summary[section][key], rel=1e-9), (section, key)


# ------------------------------------------------------------------ one run


def test_summarise_run_on_a_known_step_response():
    zeta, wn = 0.7, 20.0
    run = make_run(damping=zeta, natural_rad_s=wn)
    summary = metrics.summarise_run(run, motor_span_m=0.1)
    json.dumps(summary, allow_nan=False)
    dense = np.linspace(0.0, 1.0, 1_000_001)
    outside = np.abs(second_order_step(dense, 0.0, 1.0, wn, zeta) - 1) > 0.02
    expected_settling = dense[np.flatnonzero(outside)[-1]]
    travel = summary["travel"]
    assert travel["start_s"] == pytest.approx(0.05)
    assert travel["step_m"] == pytest.approx(1e-3)
    assert travel["settled"]
    assert travel["settling_time_s"] == pytest.approx(expected_settling, abs=2e-4)
    assert travel["overshoot_fraction"] == pytest.approx(
        np.exp(-zeta * np.pi / np.sqrt(1 - zeta ** 2)), rel=0.01)
    assert summary["vibration_window_basis"] == "after settling"
    assert summary["vibration"]["x"]["half_peak_to_peak"] == pytest.approx(1e-6, rel=0.01)
    assert summary["vibration"]["x"]["dominant_frequency_hz"] == pytest.approx(250.0, abs=1.0)
    assert summary["vibration"]["roll"]["half_peak_to_peak"] == pytest.approx(1e-7, rel=0.01)
    # the scales differ by -(d1 + d2) yaw, and the yaw reference is zero
    expected_sync = np.max(np.abs(run.position[:, 6] - run.position[:, 7]))
    assert summary["sync"]["max_abs_m"] == pytest.approx(expected_sync)
    assert summary["command_force"]["motor_1"]["max_abs_n"] == pytest.approx(
        np.max(np.abs(run.command_force_n[:, 0])))


def test_the_default_vibration_band_does_not_count_the_approach_to_the_target():
    run = make_run(damping=1.0 - 1e-9, vibration_m=0.0)  # a critically damped approach
    vibration = metrics.summarise_run(run)["vibration"]["y"]
    assert vibration["half_peak_to_peak_unfiltered"] > 1e-6  # the tail after the 2 % band
    assert vibration["half_peak_to_peak"] < 1e-3 * vibration["half_peak_to_peak_unfiltered"]


def test_summarise_run_with_an_absolute_band_that_is_never_reached():
    run = make_run(vibration_m=1e-6)
    run.position[:, 0] += 5e-6 * np.sin(2 * np.pi * 250 * (run.state_time_ns - ORIGIN_NS) * 1e-9)
    summary = metrics.summarise_run(run, settle_band_abs_m=1e-6)
    assert summary["travel"]["settled"] is False
    assert summary["travel"]["settling_time_s"] is None
    assert summary["vibration_window_basis"].startswith("final quarter")
    assert summary["vibration"]["y"]["half_peak_to_peak"] == pytest.approx(5e-6, rel=0.02)
    json.dumps(summary, allow_nan=False)


def test_summarise_run_without_a_reference_and_against_a_baseline():
    run, baseline = make_run(with_reference=False), make_run(with_reference=False)
    run.position[:, 0] += 2e-6
    summary = metrics.summarise_run(run, baselines={"analytical": baseline})
    assert summary["travel"] is None and summary["tracking"] is None
    difference = summary["difference_from"]["analytical"]
    assert difference["travel_rms_m"] == pytest.approx(2e-6)
    assert difference["travel_relative_rms"] == pytest.approx(2e-6 / np.ptp(
        baseline.position[:, 0]))
    assert difference["yaw_max_abs_rad"] == 0.0
    json.dumps(summary, allow_nan=False)


def test_summarise_run_accepts_the_bag_readers_run_record():
    reader = pytest.importorskip("experiment_runner.bag.reader")
    run = make_run()
    reference = reader.ReferenceTrajectory(
        time_ns=run.reference.time_ns, position=run.reference.position,
        velocity=np.full_like(run.reference.velocity, np.nan),  # velocities not sent
        acceleration=run.reference.acceleration)
    fields = {name: getattr(run, name) for name in (
        "state_time_ns", "position", "velocity", "applied_force_n", "command_time_ns",
        "command_force_n", "clock_time_ns", "diagnostics", "configuration")}
    record = reader.RunRecord(reference=reference, **fields)
    assert metrics.summarise_run(record) == metrics.summarise_run(run)
    assert np.isfinite(metrics.RunArrays.from_record(record).reference.velocity).all()
