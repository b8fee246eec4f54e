"""The injected test signals: bounded, deterministic, where the laws add them; the checks."""
import dataclasses

import numpy as np
import pytest

from experiment_runner.design.excitation import (
    DEFAULT_EXCITATION,
    check_excitation,
    excitation_experiment,
)
from platform_sim import contract
from platform_sim.config import LoopConfig, PlantConfig
from platform_sim.contract import PlatformMeasurement
from servo_controller.laws.excitation import Excitation, ExcitationSignal, multisine_lines_hz
from servo_controller.laws.pdf import PdfParameters, PdfServo
from servo_controller.laws.smc import SlidingModeController, SmcParameters
from servo_controller.reference import ReferenceSample

TIMES = np.arange(0.0, 4.5, 1e-4)


@pytest.mark.parametrize("kind", ["chirp", "multisine"])
@pytest.mark.parametrize("mode", ["common", "differential", "both", "sequential"])
def test_signal_is_bounded_by_its_amplitude_and_zero_outside_its_window(kind, mode):
    params = Excitation(kind=kind, mode=mode, amplitude=10.0, f0_hz=2.0, f1_hz=300.0,
                        start_s=0.2, duration_s=4.0, ramp_s=0.05, multisine_period_s=0.5)
    signal = ExcitationSignal(params)
    per_motor = np.array([signal.per_motor(round(t * 1e9)) for t in TIMES[::7]])
    assert np.max(np.abs(per_motor)) <= 10.0 * 1.02  # the multisine's grid peak, 2 %
    assert np.max(np.abs(per_motor)) > 5.0
    outside = (TIMES[::7] < 0.2) | (TIMES[::7] > 4.2)
    assert np.all(per_motor[outside] == 0.0)
    rebuilt = ExcitationSignal(params)
    again = np.array([rebuilt.per_motor(round(t * 1e9)) for t in TIMES[::7]])
    np.testing.assert_array_equal(per_motor, again)  # deterministic from the parameters


def test_common_is_equal_and_differential_opposite_on_the_motors():
    for mode, sign in (("common", 1.0), ("differential", -1.0)):
        signal = ExcitationSignal(Excitation(kind="chirp", mode=mode, amplitude=3.0))
        motors = np.array([signal.per_motor(round(t * 1e9)) for t in TIMES[:5000:13]])
        np.testing.assert_allclose(motors[:, 0], sign * motors[:, 1])


def test_sequential_excites_travel_then_yaw():
    params = dataclasses.replace(DEFAULT_EXCITATION)
    parts = ExcitationSignal(params).components(TIMES)
    first, second = params.part_window_s(0), params.part_window_s(1)
    assert np.all(parts[(TIMES < first[0]) | (TIMES > first[1]), 0] == 0.0)
    assert np.all(parts[(TIMES < second[0]) | (TIMES > second[1]), 1] == 0.0)
    assert first[1] == pytest.approx(second[0])


def test_multisine_lines_are_multiples_of_the_period_and_both_parts_are_orthogonal():
    params = Excitation(kind="multisine", mode="both", amplitude=1.0, f0_hz=2.0, f1_hz=100.0,
                        multisine_period_s=0.5, multisine_lines=400, duration_s=2.0)
    lines = multisine_lines_hz(params)
    np.testing.assert_allclose(lines * 0.5, np.round(lines * 0.5), atol=1e-12)
    assert lines[0] == 2.0 and lines[-1] == 100.0
    signal = ExcitationSignal(params)
    common, differential = signal.part_lines_hz(0), signal.part_lines_hz(1)
    assert not set(common) & set(differential)
    t = np.arange(0.0, 0.5, 1e-4)
    parts = signal.components(t + 0.5)
    assert abs(np.mean(parts[:, 0] * parts[:, 1])) < 1e-6  # orthogonal over a period


def test_chirp_sweeps_logarithmically_from_f0_to_f1():
    """f = f0 (f1/f0)^(t/D): (f1 - f0) D / ln(f1/f0) cycles in all, f1 at the end."""
    params = Excitation(kind="chirp", amplitude=1.0, f0_hz=1.0, f1_hz=64.0, duration_s=6.0)
    t = np.arange(0.0, 6.0, 1e-5)
    wave = ExcitationSignal(params).components(t)[:, 0]
    crossings = t[1:][np.diff(np.sign(wave)) > 0][1:]  # the first is sin(0) = 0 rising
    assert crossings.size == int(63.0 * 6.0 / np.log(64.0))
    assert 1.0 / np.diff(crossings)[-1] == pytest.approx(64.0, rel=0.02)


def _measurement(time_ns: int) -> PlatformMeasurement:
    return PlatformMeasurement(time_ns, np.zeros(8), np.zeros(8), np.zeros(2))


def test_both_laws_add_the_force_excitation_to_their_command():
    excitation = Excitation(kind="chirp", mode="differential", amplitude=7.0, f0_hz=5.0,
                            f1_hz=50.0, duration_s=1.0)
    signal = ExcitationSignal(excitation)
    rest = ReferenceSample.at_rest()
    for law_off, law_on in (
            (PdfServo(PdfParameters(), PdfParameters().design_model, 1e-3),
             PdfServo(PdfParameters(excitation=excitation), PdfParameters().design_model,
                      1e-3)),
            (SlidingModeController(SmcParameters(), 1e-3),
             SlidingModeController(SmcParameters(excitation=excitation), 1e-3))):
        for k in range(1, 200, 17):
            m = _measurement(k * 1_000_000)
            np.testing.assert_allclose(law_on.compute(m, rest) - law_off.compute(m, rest),
                                       signal.per_motor(m.time_ns), atol=1e-12)


def test_velocity_command_injection_drives_the_pdf_integrator():
    """Injected into Vcmd at rest: F = PK1V T sum(e), the integrator's force."""
    excitation = Excitation(kind="chirp", injection="velocity_command", amplitude=0.01,
                            f0_hz=5.0, f1_hz=20.0, duration_s=1.0)
    servo = PdfServo(PdfParameters(excitation=excitation), PdfParameters().design_model, 1e-3)
    signal = ExcitationSignal(excitation)
    total = np.zeros(2)
    for k in range(100):
        m = _measurement(k * 1_000_000)
        total += signal.per_motor(m.time_ns)
        np.testing.assert_allclose(servo.compute(m, ReferenceSample.at_rest()),
                                   1600.0 * 1e-3 * total, atol=1e-9)


def test_the_smc_refuses_a_command_injection():
    with pytest.raises(ValueError, match="excitation.injection"):
        SmcParameters(excitation=Excitation(injection="velocity_command"))


def test_the_default_experiment_passes_its_checks_and_bad_ones_do_not():
    plant = PlantConfig()
    assert check_excitation(excitation_experiment("ok", plant)) == []
    weak = dataclasses.replace(DEFAULT_EXCITATION, amplitude=1.0)
    assert "friction" in " ".join(check_excitation(excitation_experiment("weak", plant, weak)))
    slow = PlantConfig(loop=LoopConfig(period_s=2e-3))
    assert "sampling" in " ".join(check_excitation(excitation_experiment("slow", slow)))
    wide = dataclasses.replace(DEFAULT_EXCITATION, kind="chirp", amplitude=290.0, f0_hz=0.5)
    assert "travel" in " ".join(check_excitation(excitation_experiment("wide", plant, wide)))


def test_the_experiment_is_a_pdf_hold_on_the_scales_with_the_excitation():
    experiment = excitation_experiment("ident", PlantConfig())
    controller = experiment.controller_config()
    assert controller.feedback_source == "scales"
    assert controller.excitation == DEFAULT_EXCITATION
    reference = experiment.reference()
    assert np.all(reference.position == 0.0)
    assert experiment.trajectory.total_duration_s > DEFAULT_EXCITATION.duration_s
    assert contract.SCALE_1 == 6  # the identification reads the scale columns
