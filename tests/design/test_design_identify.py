"""Identification from excitation runs: it recovers the parameters the plant ran with."""
import dataclasses

import numpy as np
import pytest
from design_runs import excitation_record, excitation_run, geometry

from experiment_runner.design.identify import (
    Estimate,
    drive_forces,
    effective_yaw_stiffness,
    identify_plant,
    model_frequency_response,
    plant_frequency_responses,
    resonance_frequencies_hz,
    true_parameters,
)
from platform_sim.machine import EmulatedMachine
from platform_sim.model.high_fidelity import HighFidelityPlatform
from platform_sim.model.parameters import DriveParameters, PlatformParameters


def identified(fidelity: str, noise_m: float = 0.0, resolution_m: float = 0.0, **run):
    experiment, data = excitation_run(fidelity, **run)
    if noise_m or resolution_m:
        data = data.with_noise(noise_m, resolution_m, seed=3)
    bands = (50.0, 300.0) if run else None
    truth = true_parameters(experiment.plant.platform, fidelity)
    return identify_plant(data, geometry(experiment), bands), truth


def error(identification, truth, name: str) -> float:
    return (identification[name].value - truth[name]) / truth[name]


def test_the_drive_model_reproduces_the_applied_forces():
    experiment, record = excitation_record("high_fidelity")
    at_samples, _ = drive_forces(record.command_force_n, experiment.plant.drive,
                                 experiment.period_s)
    np.testing.assert_allclose(at_samples, record.applied_force_n, rtol=0, atol=1e-9)


@pytest.mark.parametrize("delay_s", [3e-4, 1e-3, 1.5e-3, 2e-3])
def test_the_drive_model_gives_the_machines_forces_for_any_delay(delay_s):
    """drive_forces from the commands against the applied forces the machine reports."""
    drive = DriveParameters(computation_delay_s=delay_s)
    machine = EmulatedMachine("analytical", PlatformParameters(travel_limit_m=1.0), drive, 1e-3)
    machine.reset()
    command = np.random.default_rng(2).normal(scale=50.0, size=(40, 2))
    applied = [machine.measurement.applied_force_n]
    applied += [machine.advance(u).applied_force_n for u in command[:-1]]
    at_samples, _ = drive_forces(command, drive, 1e-3)
    np.testing.assert_allclose(at_samples, applied, rtol=0, atol=1e-9)


@pytest.mark.parametrize("delay_s", [3e-4, 1.5e-3])
def test_the_mean_force_is_the_triangle_weighted_mean_of_the_lagged_staircase(delay_s):
    """Against a fine Euler integration of tau F' = u - F (10^4 steps per period)."""
    drive = DriveParameters(computation_delay_s=delay_s)
    period, fine = 1e-3, 10_000
    command = np.random.default_rng(1).normal(scale=50.0, size=(12, 2))
    _, mean = drive_forces(command, drive, period)
    t = (np.arange(12 * fine) + 0.5) / fine * period
    acting = np.searchsorted(np.arange(12) * period + drive.computation_delay_s, t) - 1
    held = np.where(acting[:, None] >= 0, command[np.clip(acting, 0, None)], 0.0)
    force = np.zeros_like(held)
    step = period / fine
    for k in range(1, held.shape[0]):
        force[k] = force[k - 1] + step / drive.current_loop_time_constant_s * (
            held[k - 1] - force[k - 1])
    for k in (3, 7, 10):
        weight = np.clip(1.0 - np.abs(t - k * period) / period, 0.0, None) / fine
        np.testing.assert_allclose(mean[k], weight @ force, rtol=2e-3)


def test_analytical_plant_recovers_its_parameters_within_half_a_percent():
    identification, truth = identified("analytical")
    for name in ("mass_kg", "yaw_inertia_kg_m2", "k_e"):
        assert abs(error(identification, truth, name)) < 0.005, name
    assert abs(error(identification, truth, "mu_s")) < 0.02
    assert abs(error(identification, truth, "k_r")) < 0.05
    assert abs(error(identification, truth, "air_damping_n_s_m")) < 0.1
    assert all(e.sigma > 0.0 for e in identification.estimates.values())


def test_high_fidelity_plant_recovers_mass_and_effective_yaw_stiffness_within_2_percent():
    identification, truth = identified("high_fidelity")
    for name in ("mass_kg", "yaw_inertia_kg_m2", "k_e"):
        assert abs(error(identification, truth, name)) < 0.02, name
    assert abs(error(identification, truth, "mu_s")) < 0.1


def test_effective_yaw_stiffness_is_the_bearings_with_the_lateral_coupling_relaxed():
    platform = PlatformParameters()
    effective = effective_yaw_stiffness(HighFidelityPlatform(platform))
    assert platform.k_e < effective < 0.99 * platform.k_e  # k_e < 0: a little softer


@pytest.mark.parametrize("noise_m,resolution_m", [(2e-7, 0.0), (0.0, 1e-6), (1e-6, 1e-6)])
def test_noise_and_quantisation_degrade_gracefully_with_wider_uncertainties(noise_m,
                                                                           resolution_m):
    clean, truth = identified("analytical")
    noisy, _ = identified("analytical", noise_m, resolution_m)
    for name in ("mass_kg", "yaw_inertia_kg_m2", "k_e"):
        assert abs(error(noisy, truth, name)) < 0.02, name
        assert noisy[name].sigma > 2.0 * clean[name].sigma, name
        assert abs(noisy[name].value - truth[name]) < 4.0 * noisy[name].sigma, name
    if noise_m >= 1e-6:
        assert not noisy["k_m"].identifiable


def test_an_estimate_is_unidentifiable_when_its_uncertainty_exceeds_it():
    assert Estimate(2.0, 1.0, "").identifiable
    assert not Estimate(-1.0, 1.5, "").identifiable


def test_the_design_model_carries_the_estimates_and_keeps_the_geometry():
    identification, _ = identified("high_fidelity")
    model = identification.design_model()
    assert model.mass_kg == pytest.approx(identification["mass_kg"].value, rel=1e-12)
    assert model.yaw_inertia_kg_m2 == pytest.approx(
        identification["yaw_inertia_kg_m2"].value, rel=1e-12)
    assert model.k_e == pytest.approx(identification["k_e"].value, rel=1e-12)
    assert model.mu_s == pytest.approx(identification["mu_s"].value, rel=1e-12)
    nominal = PlatformParameters()
    assert (model.d1_m, model.d2_m) == (nominal.d1_m, nominal.d2_m)
    np.testing.assert_array_equal(model.block_positions_m, nominal.block_positions_m)


def test_the_yaw_resonance_is_found_within_2_percent_of_the_models():
    experiment, data = excitation_run("high_fidelity")
    response = plant_frequency_responses(data, geometry(experiment))["yaw"]
    found = resonance_frequencies_hz(response.frequency_hz, response.magnitude, "yaw")
    dense = np.geomspace(10.0, 499.0, 6000)
    model = resonance_frequencies_hz(
        dense, np.abs(model_frequency_response(experiment.plant, dense, "yaw")), "yaw")
    assert found.size == 1 and model.size == 1
    assert found[0] == pytest.approx(model[0], rel=0.02)
    below = response.frequency_hz < 150.0
    np.testing.assert_allclose(
        response.magnitude[below],
        np.abs(model_frequency_response(experiment.plant, response.frequency_hz[below],
                                        "yaw")), rtol=0.05)  # friction, quantisation
    assert np.min(response.coherence) > 0.99


def test_the_structural_mode_in_the_travel_is_found_at_a_quarter_millisecond():
    """600 Hz mode (accelerance peak near 650 Hz with the platform free): 4 kHz sampling,
    the excitation to 1 kHz."""
    experiment, data = excitation_run("high_fidelity", period_s=2.5e-4, f1_hz=1000.0)
    response = plant_frequency_responses(data, geometry(experiment))["travel"]
    found = resonance_frequencies_hz(response.frequency_hz, response.magnitude, "travel")
    dense = np.geomspace(100.0, 1500.0, 6000)
    model = resonance_frequencies_hz(
        dense, np.abs(model_frequency_response(experiment.plant, dense, "travel")), "travel")
    structural = model[np.argmin(np.abs(model - 650.0))]
    assert np.min(np.abs(found - structural)) < 0.02 * structural
    identification, truth = identified("high_fidelity", period_s=2.5e-4, f1_hz=1000.0)
    assert abs(error(identification, truth, "mass_kg")) < 0.02


def test_identification_refuses_a_run_without_both_parts():
    experiment, data = excitation_run("analytical")
    common = dataclasses.replace(data, excitation=dataclasses.replace(data.excitation,
                                                                      mode="common"))
    with pytest.raises(ValueError, match="sequential"):
        identify_plant(common, geometry(experiment))
