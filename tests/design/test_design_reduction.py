"""The SMC's reduction to PDF gains and the gain-lowering study on the sampled loop."""
import dataclasses

import numpy as np
import pytest

from experiment_runner.analysis.claims import matches_paper_reduction
from experiment_runner.design.reduction import (
    assess,
    closed_form_gains,
    critical_damping_factor,
    gain_margin,
    reduce_smc_to_pdf,
    rigid_critical_factor,
    rigid_damping,
    sampled_loop,
    sampled_plant,
    scaled_gains,
)
from experiment_runner.paper import at_paper_mass
from platform_sim import contract
from platform_sim.config import LoopConfig, PlantConfig
from platform_sim.machine import EmulatedMachine
from platform_sim.model.parameters import DriveParameters, PlatformParameters
from servo_controller.laws.pdf import PdfParameters, PdfServo
from servo_controller.laws.smc import SmcParameters
from servo_controller.reference import ReferenceSample

HIGH = PdfParameters(pk1v=13800.0, pk2v=-1290.0, feedback_source="scales")
ONE_SAMPLE_DELAY = DriveParameters(computation_delay_s=1e-3)


def test_reduction_equals_the_closed_form_and_gives_the_papers_gains_at_their_mass():
    """The algebra, by the reduction claim's own rule (claims.matches_paper_reduction): on the
    mass the paper's PK1V implies, PK2V (which the mass does not fix) is the paper's too."""
    smc = SmcParameters()
    reduction = reduce_smc_to_pdf(smc)
    pk1v, pk2v = closed_form_gains(smc)
    np.testing.assert_allclose(reduction.pk1v, pk1v, rtol=1e-10)
    np.testing.assert_allclose(reduction.pk2v, pk2v, rtol=1e-10)
    at_paper = reduce_smc_to_pdf(at_paper_mass(smc))
    assert at_paper.pk1v_mean == pytest.approx(13800.0, rel=1e-12)
    assert matches_paper_reduction(at_paper.pk1v_mean, at_paper.pk2v_mean)
    assert reduction.pk1v[0] / reduction.pk1v[1] == pytest.approx(0.054 / 0.046)  # d2 : d1
    numerator, denominator = reduction.controller_polynomials()
    np.testing.assert_allclose(numerator, [reduction.pk2v_mean, -reduction.pk1v_mean])
    np.testing.assert_array_equal(denominator, [1.0, 0.0])
    assert reduction.dropped_yaw_stiffness < -0.9 * -PlatformParameters().k_e


@pytest.mark.parametrize("delay_s", [1e-3, 1.5e-3, 2e-3])
@pytest.mark.parametrize("options", [
    {}, {"position_gain_per_s": 2.0, "torque_filter_hz": 400.0, "notch_frequency_hz": 200.0}])
def test_sampled_loop_matches_the_emulated_machine_without_friction(options, delay_s):
    """The linear sampled loop against EmulatedMachine + PdfServo, friction off, a 1e-12 m
    scale, a delay of one to two samples, from a 0.1 mm offset: the same scales, sample for
    sample (with the integral action and the force filters too)."""
    platform = dataclasses.replace(PlatformParameters(), mu_s=0.0)
    drive = DriveParameters(computation_delay_s=delay_s, scale_resolution_m=1e-12)
    plant = PlantConfig(platform=platform, drive=drive)
    pdf = dataclasses.replace(scaled_gains(HIGH, 4.0), **options)
    machine = EmulatedMachine("high_fidelity", platform, drive, 1e-3)
    measurement = machine.reset({"platform_y": 1e-4})
    servo = PdfServo(pdf, platform, 1e-3)
    loop = sampled_loop(pdf, plant)
    state = np.zeros(loop.closed.shape[0])
    n_plant = loop.plant.phi.shape[0]
    state[1] = 1e-4  # the high-fidelity model's travel coordinate
    previous = n_plant + (2 if pdf.position_gain_per_s > 0.0 else 0)
    state[previous:previous + 2] = loop.plant.c @ state[:n_plant]  # no previous sample: v = 0
    for _ in range(300):
        scales = measurement.position[[contract.SCALE_1, contract.SCALE_2]]
        np.testing.assert_allclose(scales, loop.plant.c @ state[:n_plant], rtol=0, atol=1e-11)
        measurement = machine.advance(servo.compute(measurement, ReferenceSample.at_rest()))
        state = loop.closed @ state


def test_a_whole_period_more_delay_lags_the_sampled_plants_response_by_one_sample():
    """P(e^(jwT)) at D = T + r is P at D = r times e^(-jwT); two periods is zero's twice."""
    frequency_hz = np.array([3.0, 40.0, 200.0, 450.0])
    lag = np.exp(-2j * np.pi * frequency_hz * 1e-3)[:, None, None]
    for delay_s in (3e-4, 1e-3):
        plant = PlantConfig(drive=DriveParameters(computation_delay_s=delay_s))
        np.testing.assert_allclose(sampled_plant(plant, delay_s + 1e-3).response(frequency_hz),
                                   sampled_plant(plant).response(frequency_hz) * lag,
                                   rtol=1e-9)
    np.testing.assert_allclose(sampled_plant(PlantConfig(), 2e-3).response(frequency_hz),
                               sampled_plant(PlantConfig(), 0.0).response(frequency_hz)
                               * lag ** 2, rtol=1e-9)


@pytest.mark.parametrize("damping,unstable", [(400.0, True), (600.0, True), (900.0, False)])
def test_high_gains_vibrate_at_the_yaw_mode_unless_the_bearings_damp_it(damping, unstable):
    """Notes section 3: spectral radius about 1.02 at 400 N s/m, 1.008 at 600, below 1 at
    800 (here 1.0236, 1.0117, and 0.99997 at 800: the edge; 900 is stable)."""
    plant = PlantConfig(platform=PlatformParameters(lateral_damping_n_s_m=damping),
                        drive=ONE_SAMPLE_DELAY)
    high = assess(HIGH, plant)
    assert (high.spectral_radius > 1.0) == unstable
    if unstable:
        assert 190.0 < high.weakest_frequency_hz < 210.0 and high.weakest_damping < 0.0
        assert high.gain_margin < 1.0
    reduced = assess(HIGH, plant, 13800.0 / 1600.0)
    assert reduced.stable and reduced.gain_margin > 4.0 and reduced.phase_margin_deg > 45.0


def test_the_gain_margin_is_where_the_spectral_radius_reaches_one():
    plant = PlantConfig(drive=ONE_SAMPLE_DELAY)
    pdf = scaled_gains(HIGH, 8.0)
    margin = gain_margin(pdf, plant)
    assert sampled_loop(pdf, plant, margin * 0.999).spectral_radius < 1.0
    assert sampled_loop(pdf, plant, margin * 1.001).spectral_radius > 1.0


def test_the_papers_reduction_factor_is_the_rigid_loops_critical_damping():
    """8.625 = 13800/1600 against zeta^2 of the high gains on the 7 kg rigid mass."""
    platform = PlatformParameters()
    factor = rigid_critical_factor(HIGH, platform)
    assert rigid_damping(scaled_gains(HIGH, factor), platform) == pytest.approx(1.0)
    assert factor == pytest.approx(rigid_damping(HIGH, platform) ** 2, rel=0.01)
    assert factor == pytest.approx(13800.0 / 1600.0, rel=0.01)


def test_the_sampled_loops_critical_factor_is_near_the_rigid_one():
    plant = PlantConfig(drive=ONE_SAMPLE_DELAY)
    sampled = critical_damping_factor(HIGH, plant)
    assert assess(HIGH, plant, sampled).travel_damping == pytest.approx(1.0, abs=1e-6)
    assert sampled == pytest.approx(rigid_critical_factor(HIGH, plant.platform), rel=0.1)


def test_the_sampled_loop_refuses_what_it_does_not_model():
    plant = PlantConfig(loop=LoopConfig(period_s=1e-3))
    with pytest.raises(ValueError, match="feedback_source"):
        sampled_loop(dataclasses.replace(HIGH, feedback_source="true_state"), plant)
    with pytest.raises(ValueError, match="tandem"):
        sampled_loop(dataclasses.replace(HIGH, tandem_sync_gain=10.0), plant)
