"""Parameter sets: the defaults reproduce the notes' checked set, bad values are rejected."""
import dataclasses
import math

import numpy as np
import pytest

from platform_sim.machine import EmulatedMachine
from platform_sim.model.disturbances import Disturbances
from platform_sim.model.parameters import DriveParameters, PlatformParameters


def test_defaults_reproduce_the_notes_parameter_set():
    p = PlatformParameters()
    assert p.mass_kg == pytest.approx(7.0, rel=2e-3)
    assert p.weight_n == pytest.approx(68.7, rel=2e-3)
    assert p.yaw_inertia_kg_m2 == pytest.approx(0.05, rel=2e-3)
    # Blocks at (xc +- 0.06, yc +- 0.04), xc = 4 mm, yc = 3 mm (notes section 3).
    ys = [0.003 - 0.04, 0.003 + 0.04] * 2
    xs = [0.004 - 0.06] * 2 + [0.004 + 0.06] * 2
    blocks = sorted(zip(xs, ys, strict=True))
    np.testing.assert_allclose(sorted(map(tuple, p.block_positions_m)), blocks)
    k_t = 1.2e7
    assert p.k_e == pytest.approx(-k_t * sum(y * y for y in ys))
    assert p.k_e == pytest.approx(-77200.0, rel=1e-3)  # the notes' 77 200 N m/rad
    assert p.k_r == pytest.approx(-k_t * 0.003 * sum(abs(y) for y in ys))
    assert p.k_m == pytest.approx(-k_t * 0.003 * sum(x * abs(y) for x, y in blocks))
    # The notes' yaw mode: about 200 Hz with the effective k_t.
    assert math.sqrt(-p.k_e / p.yaw_inertia_kg_m2) / (2 * math.pi) == pytest.approx(198, abs=2)


def test_payload_adds_mass_and_inertia_as_a_sheet_over_the_footprint():
    empty, loaded = PlatformParameters(), PlatformParameters(payload_mass_kg=3.0)
    a, b = empty.plate_length_x_m, empty.plate_length_y_m
    assert loaded.mass_kg - empty.mass_kg == pytest.approx(3.0)
    assert loaded.yaw_inertia_kg_m2 - empty.yaw_inertia_kg_m2 == pytest.approx(
        3.0 * (a * a + b * b) / 12)
    assert loaded.inertia_kg_m2[0] - empty.inertia_kg_m2[0] == pytest.approx(3.0 * b * b / 12)


@pytest.mark.parametrize("changes, field_name", [
    ({"plate_density_kg_m3": 0.0}, "plate_density_kg_m3"),  # non-positive mass
    ({"plate_thickness_m": -0.01}, "plate_thickness_m"),
    ({"payload_mass_kg": -1.0}, "payload_mass_kg"),
    ({"lateral_stiffness_n_m": 0.0}, "lateral_stiffness_n_m"),
    ({"vertical_stiffness_n_m": -5.0}, "vertical_stiffness_n_m"),
    ({"d1_m": -0.054}, "d1_m"),  # d1 + d2 = 0
    ({"block_centre_offset_x_m": 0.07}, "block_centre_offset_x_m"),  # centroid off the rails
    ({"block_centre_offset_y_m": -0.04}, "block_centre_offset_y_m"),
    ({"mu_s": float("nan")}, "mu_s"),
    ({"air_damping_n_s_m": float("inf")}, "air_damping_n_s_m"),
    ({"resonance_modal_mass_kg": 6.0}, "resonance_modal_mass_kg"),
    ({"resonance_axis": "w"}, "resonance_axis"),
])
def test_bad_platform_parameters_are_rejected_naming_the_field(changes, field_name):
    with pytest.raises(ValueError, match=f"^{field_name}"):
        PlatformParameters(**changes)


@pytest.mark.parametrize("changes, field_name", [
    ({"force_limit_n": 0.0}, "force_limit_n"),
    ({"current_loop_bandwidth_hz": float("nan")}, "current_loop_bandwidth_hz"),
    ({"scale_resolution_m": -1e-7}, "scale_resolution_m"),
    ({"computation_delay_s": -1e-4}, "computation_delay_s"),
])
def test_bad_drive_parameters_are_rejected_naming_the_field(changes, field_name):
    with pytest.raises(ValueError, match=f"^{field_name}"):
        DriveParameters(**changes)


@pytest.mark.parametrize("periods", [0.0, 0.3, 1.0, 1.5, 2.0])
def test_a_delay_splits_into_whole_periods_and_a_switch_within_the_period(periods):
    """D = m T + r exactly; up to one period m = 0 (one period: the previous command for the
    whole period, as ever), beyond it m = 1 and 0 < r <= T (two periods: r = T)."""
    period = 1e-3
    delay = periods * period
    whole, switch = DriveParameters(computation_delay_s=delay).split_delay(period)
    assert whole * period + switch == delay
    assert whole == (0 if delay <= period else 1)
    assert 0.0 <= switch <= period and (whole == 0 or switch > 0.0)


def test_a_delay_up_to_two_periods_builds_and_a_longer_one_is_refused_naming_the_limit():
    period = 1e-3
    for delay in (period, 1.5 * period, 2 * period):
        EmulatedMachine("analytical", PlatformParameters(),
                        DriveParameters(computation_delay_s=delay), period)
    with pytest.raises(ValueError, match=r"^computation_delay_s: 0\.0025 s is longer than 2"
                                         r" control periods \(2 x 0\.001 s\)"):
        EmulatedMachine("analytical", PlatformParameters(),
                        DriveParameters(computation_delay_s=2.5e-3), period)


def test_bad_disturbances_are_rejected_naming_the_field():
    with pytest.raises(ValueError, match="^base_sine_amplitudes_m_s2"):
        Disturbances(base_sine_frequencies_hz=(50.0,), base_sine_amplitudes_m_s2=())
    with pytest.raises(ValueError, match="^base_random_high_hz"):
        Disturbances(base_random_low_hz=100.0, base_random_high_hz=50.0)


def test_every_field_is_a_plain_value_with_a_description():
    for cls in (PlatformParameters, DriveParameters):
        for f in dataclasses.fields(cls):
            assert f.metadata["description"], f.name
            assert isinstance(f.default, (float, int, str)), f.name
    assert np.all(np.isfinite(PlatformParameters().inertia_kg_m2))
