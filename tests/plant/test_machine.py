"""The emulated machine: drives, scales, time, validation, faults, determinism."""
import dataclasses
import math

import numpy as np
import pytest
from drive_lag import lagged_forces

from platform_sim.contract import (
    PITCH,
    ROLL,
    SCALE_1,
    SCALE_2,
    STATE_JOINTS,
    YAW,
    PlatformMeasurement,
    X,
    Y,
    Z,
)
from platform_sim.machine import EmulatedMachine, PlantFault
from platform_sim.model.disturbances import Disturbances
from platform_sim.model.parameters import DriveParameters, PlatformParameters

FIDELITIES = ["analytical", "high_fidelity"]
PLATFORM = PlatformParameters()


def machine(fidelity="high_fidelity", drive=None, period_s=1e-3, **kw) -> EmulatedMachine:
    return EmulatedMachine(fidelity, kw.pop("platform", PLATFORM), drive or DriveParameters(),
                           period_s, **kw)


@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_time_is_an_exact_integer_step_count(fidelity):
    m = machine(fidelity, period_s=1e-4 / 3)
    assert m.period_ns == 33333
    first = m.reset()
    assert isinstance(first, PlatformMeasurement) and first.time_ns == 0 and m.step_index == 0
    for _ in range(7):
        measurement = m.advance([0.0, 0.0])
    assert m.step_index == 7 and measurement.time_ns == 7 * 33333 and m.measurement is measurement
    assert measurement.position.shape == measurement.velocity.shape == (len(STATE_JOINTS),)
    assert m.reset().time_ns == 0


@pytest.mark.parametrize("fidelity", FIDELITIES)
@pytest.mark.parametrize("bad", [[float("nan"), 0.0], [0.0, float("inf")], [1.0, 2.0, 3.0], [1.0],
                                 5.0, "ab", None, [[1.0, 2.0]]])
def test_a_bad_command_is_rejected_without_changing_state(fidelity, bad):
    m = machine(fidelity)
    m.reset({"platform_y": 0.001})
    m.advance([3.0, 2.0])
    state, step, measurement = m.integrator.state.copy(), m.step_index, m.measurement
    with pytest.raises(ValueError, match="^force_command_n"):
        m.advance(bad)
    assert np.array_equal(m.integrator.state, state) and m.step_index == step
    assert m.measurement is measurement
    after_bad = m.advance([3.0, 2.0])
    reference = machine(fidelity)
    reference.reset({"platform_y": 0.001})
    reference.advance([3.0, 2.0])
    assert np.array_equal(reference.advance([3.0, 2.0]).position, after_bad.position)


@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_beyond_the_travel_limit_the_machine_faults_until_reset(fidelity):
    m = machine(fidelity)
    m.reset({"platform_y": PLATFORM.travel_limit_m - 1e-4})
    with pytest.raises(PlantFault, match="travel"):
        for _ in range(100):
            m.advance([300.0, 300.0])
    with pytest.raises(PlantFault, match="reset"):
        m.advance([0.0, 0.0])
    assert m.reset().position[Y] == 0.0
    m.advance([0.0, 0.0])


def test_a_non_finite_state_faults():
    m = machine()
    m.integrator.state[4] = np.nan  # the public API cannot produce one: simulate a corruption
    with pytest.raises(PlantFault, match="non-finite"):
        m.advance([0.0, 0.0])
    with pytest.raises(PlantFault):
        m.advance([0.0, 0.0])


@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_a_vibration_bounded_by_the_force_limits_is_not_a_fault(fidelity):
    m = machine(fidelity)
    m.reset()
    for k in range(400):
        m.advance([1e4, -1e4] if k % 4 < 2 else [-1e4, 1e4])  # clipped to +-300 N
    assert abs(m.measurement.position[Y]) < PLATFORM.travel_limit_m
    assert np.abs(m.measurement.applied_force_n).max() <= 300.0


COMMANDS = np.array([[100.0, -50.0], [1000.0, 20.0], [-1000.0, -1000.0], [0.0, 0.0],
                     [250.0, 120.0], [-80.0, 300.0], [0.0, 0.0], [0.0, 0.0]])


@pytest.mark.parametrize("fidelity", FIDELITIES)
@pytest.mark.parametrize("delay_periods", [0.0, 0.3, 1.0, 1.5, 2.0])
def test_commands_are_held_delayed_lagged_and_clipped(fidelity, delay_periods):
    """Each command acts from the delay after its period's start until the next one starts
    (up to two periods later), through the first-order lag tau = 1 / (2 pi f_c), clipped to
    the force limit."""
    period = 1e-3
    drive = DriveParameters(computation_delay_s=delay_periods * period, force_limit_n=300.0)
    m = machine(fidelity, drive)
    m.reset()
    measured = [m.advance(command).applied_force_n for command in COMMANDS]
    expected = lagged_forces(np.clip(COMMANDS, -300.0, 300.0), [delay_periods] * len(COMMANDS),
                             drive.current_loop_time_constant_s / period)
    np.testing.assert_allclose(measured, expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_a_live_delay_change_acts_from_the_next_period_on_the_commands_sent(fidelity):
    """0.3 T to 1.7 T between periods 4 and 5: period 5 switches at 0.7 T from command 3 to
    command 4 (the commands sent; command 4 has acted already), and periods 0 to 4 are as if
    nothing had changed."""
    period = 1e-3
    drive = DriveParameters(computation_delay_s=0.3 * period, force_limit_n=300.0)
    changed, steady = machine(fidelity, drive), machine(fidelity, drive)
    changed.reset()
    steady.reset()
    measured = []
    for k, command in enumerate(COMMANDS):
        if k == 5:
            changed.reconfigure(PLATFORM, dataclasses.replace(drive, computation_delay_s=1.7e-3))
        measured.append(changed.advance(command).applied_force_n)
        if k < 5:
            assert np.array_equal(steady.advance(command).position, changed.measurement.position)
    expected = lagged_forces(np.clip(COMMANDS, -300.0, 300.0), [0.3] * 5 + [1.7] * 3,
                             drive.current_loop_time_constant_s / period)
    np.testing.assert_allclose(measured, expected, rtol=1e-9, atol=1e-9)


def frictionless_step_response(fidelity: str, delay_s: float, period_s: float = 1e-3,
                               step_at: int = 5, steps: int = 80) -> np.ndarray:
    """Positions and velocities (steps + 1, 16) from rest for a force step commanded at
    ``step_at``, on the frictionless plant (an exact linear system)."""
    platform = dataclasses.replace(PLATFORM, mu_s=0.0)
    m = machine(fidelity, DriveParameters(computation_delay_s=delay_s, scale_resolution_m=1e-12),
                period_s, platform=platform)
    assert not m.integrator.friction_active
    first = m.reset()
    out = [np.r_[first.position, first.velocity]]
    for k in range(steps):
        measurement = m.advance([3.0, 1.0] if k >= step_at else [0.0, 0.0])
        out.append(np.r_[measurement.position, measurement.velocity])
    return np.array(out)


@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_a_step_beyond_one_period_of_delay_is_the_undelayed_response_shifted(fidelity):
    """A step commanded at t_5: at rest until t_5 + D, then the D = 0 response shifted by D.
    Two periods: that of D = 0 two samples later, bit for bit; 1.5 periods: that of 0.5 one
    sample later, bit for bit, and to rounding that of D = 0 on a machine at half the period
    stepped at t_5 + D (the shift in continuous time)."""
    period = 1e-3
    undelayed = frictionless_step_response(fidelity, 0.0)
    two = frictionless_step_response(fidelity, 2 * period)
    assert not two[:8].any() and two[8].any()  # at rest at t_7 = t_5 + 2 T, moving after
    assert np.array_equal(two[2:], undelayed[:-2])
    one_and_a_half = frictionless_step_response(fidelity, 1.5 * period)
    assert not one_and_a_half[:7].any() and one_and_a_half[7].any()  # t_5 + 1.5 T in period 6
    half = frictionless_step_response(fidelity, 1.5 * period - period)
    assert np.array_equal(one_and_a_half[1:], half[:-1])
    fine = frictionless_step_response(fidelity, 0.0, period / 2, step_at=13, steps=160)[::2]
    scale = np.abs(fine).max(axis=0) + 1e-300
    np.testing.assert_allclose(one_and_a_half / scale, fine / scale, rtol=0, atol=1e-12)


@pytest.mark.parametrize("delay_periods", [0.5, 1.5, 2.0])
def test_reset_forgets_the_commands_sent(delay_periods):
    """After a reset no command sent before it acts, however long the delay."""
    drive = DriveParameters(computation_delay_s=delay_periods * 1e-3)
    m = machine("analytical", drive)
    m.reset()
    for _ in range(3):
        m.advance([50.0, 50.0])
    m.reset()
    for _ in range(3):
        assert not np.any(m.advance([0.0, 0.0]).applied_force_n)
        assert not np.any(m.integrator.state)


@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_scales_read_the_motor_points_quantised_to_the_resolution(fidelity):
    resolution = 1e-7
    m = machine(fidelity, DriveParameters(scale_resolution_m=resolution))
    m.reset({"platform_yaw": 3e-6})
    for k in range(50):
        measurement = m.advance([4.0 + 3 * math.sin(0.3 * k), 2.0])
        p, v = measurement.position, measurement.velocity
        for scale, arm in ((SCALE_1, -PLATFORM.d1_m), (SCALE_2, PLATFORM.d2_m)):
            true = p[Y] + arm * p[YAW] - PLATFORM.scale_height_m * p[ROLL]
            assert abs(p[scale] - true) <= 0.5 * resolution * (1 + 1e-9)
            assert abs(p[scale] / resolution - round(p[scale] / resolution)) < 1e-6
            true_rate = v[Y] + arm * v[YAW] - PLATFORM.scale_height_m * v[ROLL]
            assert v[scale] == pytest.approx(true_rate, rel=1e-12, abs=1e-15)
    if fidelity == "analytical":
        assert np.all(p[[X, Z, ROLL, PITCH]] == 0.0) and np.all(v[[X, Z, ROLL, PITCH]] == 0.0)
    else:
        assert abs(p[ROLL]) > 0.0


def test_reset_sets_the_initial_position_and_checks_it():
    m = machine()
    first = m.reset({"platform_y": 0.002, "platform_roll": 1e-6}, {"platform_y": 0.01})
    assert first.position[Y] == 0.002 and first.position[ROLL] == 1e-6
    assert first.velocity[Y] == 0.01
    for bad, match in [({"scale_1": 0.0}, "^scale_1"), ({"platform_q": 0.0}, "^platform_q"),
                       ({"platform_y": float("nan")}, "^platform_y"),
                       ({"platform_y": 0.06}, "^platform_y")]:
        with pytest.raises(ValueError, match=match):
            m.reset(bad)
    with pytest.raises(ValueError, match="^platform_x"):
        machine("analytical").reset({"platform_x": 1e-6})
    assert machine("analytical").reset({"platform_x": 0.0}).position[X] == 0.0


def test_bad_construction_arguments_are_rejected():
    with pytest.raises(ValueError, match="^fidelity"):
        machine("exact")
    with pytest.raises(ValueError, match="^period_s"):
        machine(period_s=0.0)


def test_default_substeps_follow_the_period_and_the_disturbance_band():
    assert machine(period_s=1e-3).substeps == 1
    assert machine(period_s=4e-3).substeps == 4
    assert machine(period_s=1.25e-4).substeps == 1
    band = Disturbances(base_random_rms_z_m_s2=0.1, base_random_high_hz=500.0)
    assert machine(period_s=1e-3, disturbances=band).substeps == 8  # 16 samples per cycle
    assert machine(period_s=1e-3, substeps=3).substeps == 3


@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_the_same_inputs_give_bit_identical_outputs(fidelity):
    noise = Disturbances(seed=7, base_random_rms_y_m_s2=0.05, base_random_rms_z_m_s2=0.2,
                         process_force_x_n=5.0, process_force_amplitude_y_n=0.3,
                         process_force_frequency_hz=37.0)

    def record(disturbances):
        m = machine(fidelity, disturbances=disturbances)
        m.reset()
        return np.array([m.advance([math.sin(0.05 * k), 0.8 * math.sin(0.05 * k)]).position
                         for k in range(300)])

    first, second = record(noise), record(noise)
    assert np.array_equal(first, second)
    other_seed = record(dataclasses.replace(noise, seed=8))
    assert not np.array_equal(first, other_seed)
