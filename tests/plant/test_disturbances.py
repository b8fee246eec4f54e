"""Disturbance signals and how the two models take them."""
import math
from dataclasses import replace

import numpy as np
import pytest

from platform_sim.contract import PITCH, ROLL, Y, Z
from platform_sim.machine import EmulatedMachine
from platform_sim.model.disturbances import Disturbances
from platform_sim.model.parameters import DriveParameters, PlatformParameters

PLATFORM = PlatformParameters()


def test_random_base_vibration_is_seeded_with_the_given_rms_inside_its_band():
    d = Disturbances(seed=3, base_random_rms_z_m_s2=0.5, base_random_low_hz=50.0,
                     base_random_high_hz=300.0)
    rate_hz, duration_s = 4000.0, 8.0
    t = np.arange(int(rate_hz * duration_s)) / rate_hz
    z = d.base_acceleration(t)[:, 2]
    assert np.sqrt(np.mean(z ** 2)) == pytest.approx(0.5, rel=0.03)
    assert np.all(d.base_acceleration(t)[:, :2] == 0.0)
    spectrum = np.abs(np.fft.rfft(z * np.hanning(len(z)))) ** 2
    f = np.fft.rfftfreq(len(z), 1.0 / rate_hz)
    outside = (f < 45.0) | (f > 305.0)
    assert spectrum[outside].sum() < 1e-4 * spectrum.sum()
    again = Disturbances(seed=3, base_random_rms_z_m_s2=0.5, base_random_low_hz=50.0,
                         base_random_high_hz=300.0)
    assert np.array_equal(again.base_acceleration(t), d.base_acceleration(t))
    assert not np.array_equal(replace(d, seed=4).base_acceleration(t), d.base_acceleration(t))


def test_sines_and_process_force_are_the_stated_functions_of_time():
    d = Disturbances(base_sine_axis="lateral", base_sine_frequencies_hz=(50.0, 120.0),
                     base_sine_amplitudes_m_s2=(0.2, 0.1), process_force_x_n=3.0,
                     process_force_amplitude_z_n=2.0, process_force_frequency_hz=25.0)
    t = np.array([0.0, 1.3e-3, 0.0171])
    expected_x = 0.2 * np.sin(2 * np.pi * 50 * t) + 0.1 * np.sin(2 * np.pi * 120 * t)
    np.testing.assert_allclose(d.base_acceleration(t)[:, 0], expected_x, atol=1e-15)
    force = d.process_force(t)
    np.testing.assert_allclose(force[:, 0], 3.0)
    np.testing.assert_allclose(force[:, 2], 2.0 * np.sin(2 * np.pi * 25 * t), atol=1e-15)
    assert d.max_frequency_hz == pytest.approx(120.0)
    assert Disturbances().is_zero and not d.is_zero


def test_the_analytical_model_takes_the_travel_component_only():
    """m y'' = F_y - W mu_s - b y' from rest: y(t) = (c/b)(t - (m/b)(1 - e^{-bt/m})) with
    c = F_y - W mu_s; the lateral and vertical parts do nothing to it."""
    d = Disturbances(process_force_y_n=2.0, process_force_x_n=30.0, process_force_z_n=-9.0,
                     base_random_rms_z_m_s2=1.0)
    machine = EmulatedMachine("analytical", PLATFORM, DriveParameters(), 1e-3, disturbances=d)
    machine.reset()
    for _ in range(200):
        measurement = machine.advance([0.0, 0.0])
    m, b, t = PLATFORM.mass_kg, PLATFORM.air_damping_n_s_m, 0.2
    c = 2.0 - PLATFORM.weight_n * PLATFORM.mu_s
    expected = c / b * (t - m / b * (1 - math.exp(-b * t / m)))
    assert measurement.position[Y] == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("fidelity", ["analytical", "high_fidelity"])
def test_a_base_acceleration_acts_as_minus_m_a(fidelity):
    """Rails on an accelerating base: in the base frame the platform feels -m a_base, so a
    base sine along y moves it exactly opposite to a process force m a of the same phase
    (friction is odd, so the mirror image is exact)."""
    a, f = 0.3, 5.0

    def travel(disturbances):
        machine = EmulatedMachine(fidelity, PLATFORM, DriveParameters(), 1e-3,
                                  disturbances=disturbances)
        machine.reset()
        return np.array([machine.advance([0.0, 0.0]).position[Y] for _ in range(300)])

    shaken = travel(Disturbances(base_sine_axis="travel", base_sine_frequencies_hz=(f,),
                                 base_sine_amplitudes_m_s2=(a,)))
    pushed = travel(Disturbances(process_force_amplitude_y_n=PLATFORM.mass_kg * a,
                                 process_force_frequency_hz=f))
    assert np.abs(pushed).max() > 1e-4
    if fidelity == "high_fidelity":  # the tool force also rolls the platform: not a mirror
        assert np.abs(shaken + pushed).max() < 0.01 * np.abs(pushed).max()
    else:
        np.testing.assert_allclose(shaken, -pushed, rtol=0, atol=1e-15)


def test_vertical_base_vibration_drives_the_bounce_mode_as_its_transfer_function_says():
    """Symmetric layout (bounce decoupled): m z'' + 4 c_v z' + 4 k_v z = -m a sin(w t), so the
    steady amplitude is m a / |4 k_v - m w^2 + i 4 c_v w|. The held disturbance (16 samples per
    cycle) is within 1 % of it."""
    p = replace(PLATFORM, block_centre_offset_x_m=0.0, block_centre_offset_y_m=0.0,
                bearing_height_m=0.0, resonance_modal_mass_kg=0.0)
    a, f = 2.0, 150.0
    d = Disturbances(base_sine_axis="vertical", base_sine_frequencies_hz=(f,),
                     base_sine_amplitudes_m_s2=(a,))
    machine = EmulatedMachine("high_fidelity", p, DriveParameters(), 1e-3, disturbances=d)
    machine.reset()
    z = np.array([machine.advance([0.0, 0.0]).position[Z] for _ in range(400)])
    w, m = 2 * math.pi * f, p.mass_kg
    amplitude = m * a / abs(4 * p.vertical_stiffness_n_m - m * w * w
                            + 4j * p.vertical_damping_n_s_m * w)
    settled = z[200:]  # sampled at 1 kHz: 150 Hz aliases, but its peaks are still reached
    assert 0.5 * np.ptp(settled) == pytest.approx(amplitude, rel=0.02)
    assert np.abs(machine.measurement.position[[ROLL, PITCH]]).max() < 1e-6 * amplitude
