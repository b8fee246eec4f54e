"""The FANUC-style I-P servo: the paper's C(s), poles, settling, notch, sync, anti-windup."""
import copy
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg
from controllers_sim import (
    constant_reference,
    era_poles,
    frictionless,
    ideal_drive,
    measurement,
    run_closed_loop,
    settling_time,
)
from scipy import optimize, signal

from platform_sim.model.parameters import PlatformParameters
from servo_controller.laws.pdf import (
    PdfParameters,
    PdfServo,
    linear_closed_loop,
    linear_closed_loop_poles,
)
from servo_controller.reference import ReferenceSample
from servo_controller.registry import CONTROLLERS

FANUC_PERIOD_S = 125e-6
HIGH_GAINS = {"pk1v": 13800.0, "pk2v": -1290.0}


def pdf(period_s: float = FANUC_PERIOD_S, **kw) -> PdfParameters:
    return PdfParameters(velocity_loop_period_s=period_s, position_loop_period_s=period_s, **kw)


def forces_for_velocity(servo: PdfServo, velocity: np.ndarray, period_s: float) -> np.ndarray:
    """The law's force on motor 1 for a travel velocity sequence (no yaw, reference at 0)."""
    rest = ReferenceSample.at_rest()
    position = np.concatenate([[0.0], np.cumsum(velocity[1:]) * period_s])
    return np.array([servo.compute(measurement(round(k * period_s * 1e9), y=y, v=v), rest)[0]
                     for k, (y, v) in enumerate(zip(position, velocity, strict=True))])


def test_zero_position_gain_is_the_papers_c_of_s_on_velocity():
    """C(s) = g (PK2V s - PK1V)/s, discretised by backward differences (the velocity loop's
    rectangular integration), equals the law sample for sample."""
    period = 1e-3
    params = pdf(period, load_inertia_ratio=0.25, velocity_feedforward=0.0)
    g = 1.25
    velocity = np.random.default_rng(7).normal(scale=0.01, size=400)
    velocity[0] = 0.0
    law = forces_for_velocity(PdfServo(params, PlatformParameters(), period), velocity, period)
    num, den, _ = signal.cont2discrete(([g * params.pk2v, -g * params.pk1v], [1.0, 0.0]),
                                       period, method="backward_diff")
    expected = signal.lfilter(np.ravel(num), den, velocity)
    np.testing.assert_allclose(law, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_velocity_step_response_follows_the_continuous_c_of_s():
    """Unit velocity step: C's response PK2V - PK1V t, to within one period of integration."""
    period = 1e-3
    params = pdf(period, force_limit_n=1e4, integrator_limit_n=1e4)  # linear throughout
    velocity = np.ones(300)
    velocity[0] = 0.0
    law = forces_for_velocity(PdfServo(params, PlatformParameters(), period), velocity, period)
    t = np.arange(1, 300) * period
    continuous = params.pk2v - params.pk1v * (t - period)  # the step starts at sample 1
    assert np.max(np.abs(law[1:] - continuous)) <= params.pk1v * period * (1 + 1e-9)


def test_velocity_loop_feedforward_moves_the_p_term_onto_the_move_command():
    """kvlff adds -g PK2V kvlff dr_i / T to each motor's force, sample for sample, dr_i the
    motor's move command over the period (from the platform's own position at the first)."""
    period, share, g = 1e-3, 0.7, 1.25
    rng = np.random.default_rng(3)
    velocity = rng.normal(scale=0.01, size=(200, 2))  # measured travel and yaw velocity
    reference = np.cumsum(rng.normal(scale=1e-5, size=(200, 2)), axis=0)  # r_y, r_xi
    platform = PlatformParameters()
    forces = {}
    for kvlff in (0.0, share):
        servo = PdfServo(pdf(period, load_inertia_ratio=g - 1.0, velocity_loop_feedforward=kvlff),
                         platform, period)
        forces[kvlff] = np.array([
            servo.compute(measurement(round(k * period * 1e9), v=v, w=w),
                          ReferenceSample(position, np.zeros(2), np.zeros(2)))
            for k, ((v, w), position) in enumerate(zip(velocity, reference, strict=True))])
    per_motor = reference @ np.array([[1.0, 1.0], [-platform.d1_m, platform.d2_m]])
    move = np.diff(per_motor, axis=0, prepend=0.0) / period  # the platform starts at 0
    expected = -g * PdfParameters().pk2v * share * move
    np.testing.assert_allclose(forces[share] - forces[0.0], expected, rtol=0,
                               atol=1e-12 * np.abs(expected).max())


@pytest.mark.parametrize("kvlff", [0.0, 0.5, 1.0])
def test_a_ramp_lags_by_the_closed_form_and_not_at_all_with_full_feedforward(kvlff):
    """On the linear plant (no friction, no air damping) measuring its scales, a steady ramp
    at v needs no force, so the integral term holds -g PK2V (1 - kvlff) v and the travel lags
    by (1 - kvlff) |PK2V| v / PK1V exactly (the differenced scales sum to the travel, the
    move command is v): the paper's I-P lag with kvlff = 0, none with 1."""
    period, speed = 1e-3, 0.01
    platform = replace(frictionless(), air_damping_n_s_m=0.0)
    params = pdf(period, velocity_loop_feedforward=kvlff, feedback_source="scales")
    drive = replace(ideal_drive(), scale_resolution_m=1e-12)

    def ramp(t):
        return ReferenceSample(np.array([speed * t, 0.0]), np.array([speed, 0.0]), np.zeros(2))

    run = run_closed_loop(PdfServo(params, platform, period), platform, period, 2.0, ramp,
                          drive=drive)
    expected = (1.0 - kvlff) * abs(params.pk2v) * speed / params.pk1v
    lag = -run.travel_error[-1]
    assert lag == pytest.approx(expected, abs=1e-11)
    assert expected == 0.0 or lag == pytest.approx(expected, rel=1e-7)


def assign(identified: np.ndarray, analytic: np.ndarray) -> np.ndarray:
    """The analytic poles matched one-to-one to the identified ones (nearest overall)."""
    cost = np.abs(identified[:, None] - analytic[None, :])
    _, columns = optimize.linear_sum_assignment(cost)
    return analytic[columns]


@pytest.mark.parametrize("gains, period_s, duration_s", [
    ({}, FANUC_PERIOD_S, 0.6),
    ({"position_gain_per_s": 2.0}, FANUC_PERIOD_S, 3.0),
    (HIGH_GAINS, 25e-6, 0.3),
])
def test_travel_poles_of_the_sampled_loop_are_the_analytic_ones(gains, period_s, duration_s):
    """ERA on the simulated step response; the sampled loop's poles differ from the continuous
    ones at first order in |p| T, so the characteristic polynomials must agree to |p|max T."""
    platform = frictionless()
    params = pdf(period_s, **gains)
    run = run_closed_loop(PdfServo(params, platform, period_s), platform, period_s, duration_s,
                          constant_reference(1e-3))
    order = 3 if gains.get("position_gain_per_s") else 2
    decimation = max(1, round(2e-3 / period_s))
    identified = era_poles(np.diff(run.position[:, 0])[::decimation][:400], order,
                           decimation * period_s)
    analytic = assign(identified, linear_closed_loop_poles(params, platform))
    tolerance = np.abs(analytic).max() * period_s
    expected, measured = np.poly(analytic).real, np.poly(identified).real
    np.testing.assert_allclose(measured, expected, rtol=tolerance)


@pytest.mark.parametrize("gains", [{}, HIGH_GAINS])
def test_yaw_poles_of_the_sampled_loop_are_the_analytic_ones(gains):
    """The bearing yaw mode (~1243 rad/s) damped by the loops. The half-period hold of the
    damping torque c w adds a stiffness c T w^2 / 2, which raises the frequency by
    zeta w T / 2 = |Re p| T / 2 (relative): allowed |Re p| T. The damping is allowed 2 %
    (its first change is of order (w T / 2)^2 = 0.6 %)."""
    platform = frictionless()
    params = pdf(**gains)
    run = run_closed_loop(PdfServo(params, platform, FANUC_PERIOD_S), platform, FANUC_PERIOD_S,
                          0.05, constant_reference(0.0, 1e-5))
    identified = era_poles(np.diff(run.position[:, 1])[:400], 2, FANUC_PERIOD_S)
    analytic = assign(identified, linear_closed_loop_poles(params, platform))
    frequency_tolerance = np.abs(analytic.real).max() * FANUC_PERIOD_S
    np.testing.assert_allclose(np.abs(identified.imag), np.abs(analytic.imag),
                               rtol=frequency_tolerance)
    np.testing.assert_allclose(identified.real, analytic.real, rtol=0.02)


def continuous_step(params: PdfParameters, platform: PlatformParameters, time_s: np.ndarray,
                    reference: np.ndarray) -> np.ndarray:
    """Travel y(t) of the analytic linear closed loop for a reference step at t = 0."""
    loop = linear_closed_loop(params, platform)
    n = loop.a.shape[0]
    augmented = np.zeros((n + 2, n + 2))
    augmented[:n, :n], augmented[:n, n:] = loop.a, loop.b
    transition = scipy.linalg.expm(augmented * (time_s[1] - time_s[0]))
    state, travel = np.concatenate([np.zeros(n), reference]), []
    for _ in time_s:
        travel.append(state[0])
        state = transition @ state
    return np.array(travel)


def test_step_settles_as_the_linear_loop_predicts():
    platform = frictionless()
    params = pdf()
    step = 1e-3
    run = run_closed_loop(PdfServo(params, platform, FANUC_PERIOD_S), platform, FANUC_PERIOD_S,
                          0.6, constant_reference(step))
    predicted = continuous_step(params, platform, run.time_s, np.array([step, 0.0]))
    simulated_settling = settling_time(run.time_s, run.position[:, 0], step)
    predicted_settling = settling_time(run.time_s, predicted, step)
    assert simulated_settling == pytest.approx(predicted_settling, rel=0.01)
    assert np.max(np.abs(run.position[:, 0] - predicted)) < 1e-3 * step
    # the reduced gains settle in 0.2-0.28 s (notes 3; paper: about 0.2 s)
    assert 0.2 <= predicted_settling <= 0.28


def sine_amplitude(signal_values: np.ndarray, time_s: np.ndarray, frequency_hz: float) -> float:
    w = 2 * np.pi * frequency_hz
    basis = np.column_stack([np.sin(w * time_s), np.cos(w * time_s), np.ones_like(time_s)])
    coefficients = np.linalg.lstsq(basis, signal_values, rcond=None)[0]
    return float(np.hypot(coefficients[0], coefficients[1]))


def test_notch_removes_a_sine_at_its_centre_from_the_force_path():
    centre, depth = 1000.0, 20.0
    velocity_amplitude = 1e-3
    time_s = np.arange(2000) * FANUC_PERIOD_S
    velocity = velocity_amplitude * np.sin(2 * np.pi * centre * time_s)
    settled = time_s > 0.05
    amplitudes = []
    for notch in (0.0, centre):
        params = pdf(notch_frequency_hz=notch, notch_q=2.0, notch_depth_db=depth)
        force = forces_for_velocity(PdfServo(params, PlatformParameters(), FANUC_PERIOD_S),
                                    velocity, FANUC_PERIOD_S)
        amplitudes.append(sine_amplitude(force[settled], time_s[settled], centre))
    attenuation_db = 20 * np.log10(amplitudes[0] / amplitudes[1])
    assert attenuation_db >= depth - 1e-3  # 1e-3 dB: the amplitude fit on a finite window


def soft_yaw_platform() -> PlatformParameters:
    """Bearings 1e4 times softer than the default: the loops, not the bearings, hold the yaw
    (as on a gantry, where synchronous control is used)."""
    return replace(frictionless(), lateral_stiffness_n_m=1e3)


def differential_force_step(t: float) -> np.ndarray:
    return np.array([2.0, -2.0]) if t >= 0.1 else np.zeros(2)


def sync_error_at_end(params: PdfParameters, platform: PlatformParameters) -> float:
    run = run_closed_loop(PdfServo(params, platform, 1e-3), platform, 1e-3, 3.0,
                          constant_reference(), force_disturbance_n=differential_force_step)
    return float(np.abs(run.scale_difference[run.time_s > 2.5]).max())


def test_synchronous_control_holds_the_scales_together_under_a_yaw_disturbance():
    platform = soft_yaw_platform()
    without = sync_error_at_end(pdf(1e-3), platform)
    with_sync = sync_error_at_end(pdf(1e-3, tandem_sync_gain=5.0), platform)
    assert without > 1e-3  # a 2 N differential force skews the soft platform by over 1 mm
    assert with_sync < 0.01 * without


def test_on_stiff_bearings_the_yaw_is_the_bearings_business():
    """Default bearings: y1 - y2 = D^2 dF / (|k_e| + (d1^2 + d2^2) PK1V), sync or not."""
    platform = frictionless()
    span2 = (platform.d1_m + platform.d2_m) ** 2
    params = pdf(1e-3)
    static = span2 * 2.0 / (-platform.k_e + (platform.d1_m**2 + platform.d2_m**2) * params.pk1v)
    for gain in (0.0, 5.0):
        measured = sync_error_at_end(pdf(1e-3, tandem_sync_gain=gain), platform)
        assert measured == pytest.approx(static, rel=0.01)


def test_sync_alarm_is_raised_while_the_error_exceeds_its_limit():
    platform = soft_yaw_platform()
    servo = PdfServo(pdf(1e-3, sync_error_limit_m=1e-4), platform, 1e-3)
    run_closed_loop(servo, platform, 1e-3, 0.5, constant_reference(),
                    force_disturbance_n=differential_force_step)
    assert servo.alarms == {"sync_error"} and abs(servo.sync_error_m) > 1e-4
    servo.reset()
    assert servo.alarms == set()


def test_anti_windup_clamp_bounds_the_integrator_under_saturation():
    platform = frictionless()
    peaks, overshoots = [], []
    for limit in (20.0, 1e7):
        servo = PdfServo(pdf(1e-3, position_gain_per_s=2.0, force_limit_n=10.0,
                             integrator_limit_n=limit), platform, 1e-3)
        run = run_closed_loop(servo, platform, 1e-3, 5.0, constant_reference(0.03),
                              record=lambda law: law.integrator_force_n)
        assert np.any(np.abs(run.force) >= 10.0)  # the drive saturates
        peaks.append(np.abs(run.recorded).max())
        overshoots.append(run.position[:, 0].max() - 0.03)
    assert peaks[0] <= 20.0 + 1e-9 < peaks[1]
    assert overshoots[0] < 0.1 * overshoots[1]


def test_set_parameters_keeps_the_integrators_and_rescales_the_output():
    platform = PlatformParameters()
    servo = PdfServo(pdf(1e-3, position_gain_per_s=2.0), platform, 1e-3)
    reference = ReferenceSample.at_rest((1e-4, 0.0))
    for k in range(50):
        servo.compute(measurement(k * 10**6, y=1e-6 * k, v=1e-3), reference)
    unchanged = copy.deepcopy(servo)
    new = replace(servo.parameters, pk1v=3200.0)
    servo.set_parameters(new)
    np.testing.assert_array_equal(servo.integrator_m, unchanged.integrator_m)
    m = measurement(50 * 10**6, y=5e-5, v=1e-3)
    change = servo.compute(m, reference) - unchanged.compute(m, reference)
    np.testing.assert_array_equal(servo.integrator_m, unchanged.integrator_m)
    np.testing.assert_allclose(change, (3200.0 - 1600.0) * servo.integrator_m, rtol=1e-12)


def test_position_loop_runs_every_nth_velocity_period():
    params = PdfParameters(velocity_loop_period_s=2.5e-4, position_loop_period_s=1e-3,
                           position_gain_per_s=2.0)
    servo = PdfServo(params, PlatformParameters(), 2.5e-4)
    reference = ReferenceSample.at_rest((1e-3, 0.0))
    commands = []
    for k in range(8):
        servo.compute(measurement(k * 250_000, y=1e-5 * k), reference)
        commands.append(servo.velocity_command[0])
    changes = np.nonzero(np.diff(commands))[0] + 1
    np.testing.assert_array_equal(changes, [4])  # updated at ticks 0 and 4 only


def test_invalid_and_unstable_designs_are_refused():
    platform = PlatformParameters()
    with pytest.raises(ValueError, match="velocity_loop_period_s"):
        PdfServo(pdf(1e-3), platform, 125e-6)
    with pytest.raises(ValueError, match="integer multiple"):
        PdfParameters(velocity_loop_period_s=3e-4, position_loop_period_s=1e-3)
    with pytest.raises(ValueError, match="unstable"):
        PdfServo(pdf(pk2v=200.0), platform, FANUC_PERIOD_S)
    servo = PdfServo(pdf(pk2v=200.0, allow_unstable_design=True), platform, FANUC_PERIOD_S)
    assert len(servo.warnings) == 1 and "unstable" in servo.warnings[0]
    stable = PdfServo(pdf(), platform, FANUC_PERIOD_S)
    with pytest.raises(ValueError, match="unstable"):
        stable.set_parameters(pdf(pk2v=200.0))
    assert stable.parameters == pdf()  # the refused parameters did not take effect


def test_non_finite_inputs_and_results_raise_instead_of_returning_nan():
    servo = PdfServo(pdf(), PlatformParameters(), FANUC_PERIOD_S)
    bad = measurement()
    bad.velocity[0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        servo.compute(bad, ReferenceSample.at_rest())
    reference = ReferenceSample.at_rest()
    reference.acceleration[0] = np.inf  # arrays are mutable: the law checks again
    with pytest.raises(ValueError, match="finite"):
        servo.compute(measurement(), reference)
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(ValueError, match="finite"):
        servo.compute(measurement(v=1.7e308), ReferenceSample.at_rest())


def test_a_live_design_model_is_the_one_the_nominal_stability_check_uses():
    params = PdfParameters()
    servo = CONTROLLERS["pdf"].build(params, 1e-3)  # the nodes' law: checked on its own model
    heavier = replace(params, design_model=replace(params.design_model, payload_mass_kg=5.0))
    servo.set_parameters(heavier)
    assert servo.platform is heavier.design_model
    mismatch = PdfServo(params, PlatformParameters(payload_mass_kg=1.0), 1e-3)
    mismatch.set_parameters(heavier)  # checked on a given plant: that plant stays
    assert mismatch.platform == PlatformParameters(payload_mass_kg=1.0)
