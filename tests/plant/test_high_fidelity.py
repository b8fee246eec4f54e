"""The high-fidelity model's physics, checked against closed forms derived here, and its
reduction to the analytical model."""
import math
from dataclasses import replace

import numpy as np
import pytest

from platform_sim.contract import PITCH, ROLL, YAW, X, Y, Z
from platform_sim.machine import EmulatedMachine
from platform_sim.model.disturbances import Disturbances
from platform_sim.model.parameters import DriveParameters, PlatformParameters

DEFAULT = PlatformParameters()
DRIVE = DriveParameters()
# Decoupled bearing modes: layout symmetric about the centroid, springs at the centroid's
# height, no structural mode; lossless.
SYMMETRIC_LOSSLESS = replace(DEFAULT, block_centre_offset_x_m=0.0, block_centre_offset_y_m=0.0,
                             bearing_height_m=0.0, resonance_modal_mass_kg=0.0, mu_s=0.0,
                             lateral_damping_n_s_m=0.0, vertical_damping_n_s_m=0.0,
                             air_damping_n_s_m=0.0)
MOTOR_SPLIT = np.array([DEFAULT.d2_m, DEFAULT.d1_m]) / (DEFAULT.d1_m + DEFAULT.d2_m)


def run(fidelity, platform, forces, steps, period_s=1e-3, disturbances=None, **initial):
    """Positions and velocities (steps, 8) of an open-loop run; forces: (2,) or k -> (2,)."""
    machine = EmulatedMachine(fidelity, platform, DRIVE, period_s, disturbances=disturbances)
    machine.reset(**initial)
    out = [machine.advance(forces(k) if callable(forces) else forces) for k in range(steps)]
    return (np.array([m.position for m in out]), np.array([m.velocity for m in out]), machine)


def zero_crossing_frequency_hz(signal: np.ndarray, period_s: float) -> float:
    """Mean frequency from the first to the last zero crossing (linearly interpolated)."""
    s = signal - signal.mean()
    k = np.flatnonzero(np.sign(s[:-1]) != np.sign(s[1:]))
    times = (k + s[k] / (s[k] - s[k + 1])) * period_s
    return (len(times) - 1) / (2.0 * (times[-1] - times[0]))


@pytest.mark.parametrize("joint, index, displacement, predicted", [
    # m x'' = -4 k_t x; m z'' = -4 k_v z; about x: I_x roll'' = -k_v sum y_i^2 roll, etc.
    ("platform_x", X, 1e-6, lambda p: math.sqrt(4 * p.lateral_stiffness_n_m / p.mass_kg)),
    ("platform_z", Z, 1e-6, lambda p: math.sqrt(4 * p.vertical_stiffness_n_m / p.mass_kg)),
    ("platform_roll", ROLL, 1e-5, lambda p: math.sqrt(
        4 * p.vertical_stiffness_n_m * p.block_half_span_y_m ** 2 / p.inertia_kg_m2[0])),
    ("platform_pitch", PITCH, 1e-5, lambda p: math.sqrt(
        4 * p.vertical_stiffness_n_m * p.block_half_span_x_m ** 2 / p.inertia_kg_m2[1])),
    ("platform_yaw", YAW, 1e-5, lambda p: math.sqrt(
        4 * p.lateral_stiffness_n_m * p.block_half_span_y_m ** 2 / p.inertia_kg_m2[2])),
])
def test_free_vibration_of_each_bearing_mode_at_the_predicted_frequency(joint, index,
                                                                        displacement, predicted):
    period_s = 2e-5
    position, _, _ = run("high_fidelity", SYMMETRIC_LOSSLESS, np.zeros(2), 2500, period_s,
                         initial_position={joint: displacement})
    expected_hz = predicted(SYMMETRIC_LOSSLESS) / (2 * math.pi)
    assert zero_crossing_frequency_hz(position[:, index], period_s) == pytest.approx(
        expected_hz, rel=0.01)
    others = np.delete(position[:, :6], [index, Y], axis=1)
    assert np.abs(others).max() < 1e-9 * np.abs(position[:, index]).max()  # decoupled


def test_structural_mode_rings_at_its_free_free_frequency():
    """Modal mass m_r on k_r = m_r w_r^2 against the rest of a body free along y:
    w^2 = k_r m / (m_r (m - m_r))."""
    p = replace(SYMMETRIC_LOSSLESS, resonance_modal_mass_kg=0.5, resonance_height_m=0.0,
                resonance_damping_ratio=0.0, resonance_frequency_hz=600.0)
    period_s = 2e-5
    machine = EmulatedMachine("high_fidelity", p, DRIVE, period_s)
    state = np.zeros(machine.integrator.n_states)
    state[6] = 1e-6  # the modal coordinate, after the six rigid ones
    machine.integrator.reset(state)
    travel = np.array([machine.advance(np.zeros(2)).position[Y] for _ in range(2500)])
    m, m_r = p.mass_kg, p.resonance_modal_mass_kg
    expected_hz = 600.0 * math.sqrt(m / (m - m_r))
    assert zero_crossing_frequency_hz(travel, period_s) == pytest.approx(expected_hz, rel=0.01)


@pytest.mark.parametrize("fidelity", ["analytical", "high_fidelity"])
def test_forces_in_the_ratio_d2_to_d1_produce_no_yaw(fidelity):
    """Exactly none without friction and without a roll moment (motors' force line and the
    mode at the centroid's height). With them, a little: the rails' breakaway from stick is not
    quite simultaneous, and roll couples into yaw through the blocks' offset layout (roll ->
    pitch by k_v sum x_i y_i, pitch -> yaw by k_t z_b sum y_i); both stay a thousand times
    below the yaw of equal forces."""
    ideal = replace(DEFAULT, mu_s=0.0, motor_height_m=0.0, resonance_height_m=0.0)
    balanced, _, _ = run(fidelity, ideal, 10.0 * MOTOR_SPLIT, 100)
    assert balanced[-1, Y] > 1e-4
    assert np.abs(balanced[:, YAW]).max() < 1e-15
    unbalanced, _, _ = run(fidelity, DEFAULT, np.array([5.0, 5.0]), 100)
    realistic, _, _ = run(fidelity, DEFAULT, 10.0 * MOTOR_SPLIT, 100)
    static_unbalanced = (DEFAULT.d2_m - DEFAULT.d1_m) * 5.0 / -DEFAULT.k_e
    assert np.abs(unbalanced[:, YAW]).max() > static_unbalanced
    assert np.abs(realistic[:, YAW]).max() < 1e-3 * np.abs(unbalanced[:, YAW]).max()


@pytest.mark.parametrize("fidelity, period_s, steps", [("analytical", 1e-4, 400),
                                                       ("high_fidelity", 1e-3, 300)])
def test_a_moment_couple_yaws_the_platform_by_moment_over_yaw_stiffness(fidelity, period_s,
                                                                        steps):
    """F1 = -F2 = -F: no net travel force, yaw moment -d1 F1 + d2 F2 = (d1 + d2) F, held by
    k_t sum y_i^2 (y_i symmetric, so that no x or pitch motion couples in). The analytical
    model has no yaw damping: its yaw oscillates about the static value, midway between its
    extremes; the high-fidelity one settles on it."""
    p = replace(DEFAULT, block_centre_offset_y_m=0.0, mu_s=0.0)
    force = 2.0
    position, _, _ = run(fidelity, p, np.array([-force, force]), steps, period_s=period_s)
    static = (-p.d1_m * (-force) + p.d2_m * force) / (
        p.lateral_stiffness_n_m * float(np.sum(p.block_positions_m[:, 1] ** 2)))
    settled = position[steps // 2:, YAW]
    assert 0.5 * (settled.max() + settled.min()) == pytest.approx(static, rel=0.01)
    if fidelity == "high_fidelity":
        assert np.ptp(settled) < 0.01 * static


def energy(machine: EmulatedMachine) -> float:
    """Kinetic plus elastic energy, J, of the high-fidelity state [q, r, q', r']."""
    model, state = machine.model, machine.integrator.state
    n = model.n_dof
    q, dq = state[:n], state[n:2 * n]
    return 0.5 * dq @ model.mass_matrix @ dq + 0.5 * q @ model.stiffness_matrix @ q


def analytical_energy(position: np.ndarray, velocity: np.ndarray, p) -> np.ndarray:
    return (0.5 * p.mass_kg * velocity[:, Y] ** 2 + 0.5 * p.yaw_inertia_kg_m2
            * velocity[:, YAW] ** 2 - 0.5 * p.k_e * position[:, YAW] ** 2)


LOSSLESS = replace(DEFAULT, mu_s=0.0, lateral_damping_n_s_m=0.0, vertical_damping_n_s_m=0.0,
                   air_damping_n_s_m=0.0, resonance_damping_ratio=0.0)
INITIAL = {"initial_position": {"platform_x": 1e-6, "platform_z": -2e-6, "platform_roll": 1e-5,
                                "platform_pitch": -1e-5, "platform_yaw": 2e-5},
           "initial_velocity": {"platform_y": 0.01}}


def energies(platform, steps=200):
    machine = EmulatedMachine("high_fidelity", platform, DRIVE, 1e-3)
    machine.reset(**INITIAL)
    values = [energy(machine)]
    for _ in range(steps):
        machine.advance(np.zeros(2))
        values.append(energy(machine))
    return np.array(values)


def test_energy_is_conserved_without_friction_and_damping():
    e = energies(LOSSLESS)
    assert np.abs(e - e[0]).max() < 1e-10 * e[0]
    analytical = replace(LOSSLESS, mu_s=0.0)
    position, velocity, _ = run("analytical", analytical, np.zeros(2), 200,
                                initial_position={"platform_yaw": 2e-5},
                                initial_velocity={"platform_y": 0.01})
    e = analytical_energy(position, velocity, analytical)
    assert np.abs(e - e[0]).max() < 1e-10 * e[0]


@pytest.mark.parametrize("losses", [
    {"lateral_damping_n_s_m": 600.0, "vertical_damping_n_s_m": 600.0},
    {"air_damping_n_s_m": 1.0},
    {"mu_s": 0.003},
])
def test_energy_is_dissipated_with_friction_or_damping(losses):
    e = energies(replace(LOSSLESS, **losses))
    assert np.all(np.diff(e) <= 1e-12 * e[0])
    assert e[-1] < 0.99 * e[0]


@pytest.mark.parametrize("fidelity, breakaway", [
    ("analytical", DEFAULT.weight_n * DEFAULT.mu_s),  # the paper has no static friction
    ("high_fidelity", DEFAULT.weight_n * DEFAULT.mu_s * DEFAULT.breakaway_friction_factor),
])
def test_a_force_below_breakaway_sticks_and_one_above_moves(fidelity, breakaway):
    """The force ramps up over 0.1 s and holds (a step would rock the platform in roll about
    the rails, and a rigid stick has to absorb that too: it breaks away a few per cent early).
    Stuck, the rails' contact points do not move at all; the high-fidelity centroid still
    rocks with the roll, y = z_b roll - x_rail yaw."""
    def ramp(level):
        return lambda k: min(1.0, k / 100) * level * MOTOR_SPLIT
    stuck, _, _ = run(fidelity, DEFAULT, ramp(0.95 * breakaway), 300)
    for rail_x in DEFAULT.block_positions_m[::2, 0]:
        contact = stuck[:, Y] + rail_x * stuck[:, YAW] - DEFAULT.bearing_height_m * stuck[:, ROLL]
        assert np.abs(contact).max() < 1e-15
    moving, _, _ = run(fidelity, DEFAULT, ramp(1.05 * breakaway), 300)
    assert moving[-1, Y] > 1e-5


@pytest.mark.parametrize("fidelity, tolerance_m", [("analytical", 1e-9),
                                                   ("high_fidelity", 2e-8)])
def test_a_sliding_platform_stops_where_coulomb_friction_predicts_and_stays(fidelity,
                                                                            tolerance_m):
    """m v' = -W mu_s - b v from v0: stops at t_s = (m/b) ln(1 + b v0 / (W mu_s)) at
    y_s = (m/b)(v0 + W mu_s/b)(1 - exp(-b t_s/m)) - W mu_s t_s / b. The high-fidelity
    platform also rocks in roll about the rails when the friction force vanishes."""
    p, v0 = DEFAULT, 0.01
    position, velocity, machine = run(fidelity, p, np.zeros(2), 450,
                                      initial_velocity={"platform_y": v0})
    coulomb, b, m = p.weight_n * p.mu_s, p.air_damping_n_s_m, p.mass_kg
    t_stop = m / b * math.log(1 + b * v0 / coulomb)
    y_stop = m / b * (v0 + coulomb / b) * (1 - math.exp(-b * t_stop / m)) - coulomb / b * t_stop
    stopped = slice(math.ceil(t_stop / 1e-3) + 2, None)
    assert position[-1, Y] == pytest.approx(y_stop, abs=tolerance_m)
    assert np.ptp(position[stopped, Y]) < tolerance_m
    assert np.abs(velocity[stopped, Y]).max() < 1e-5
    assert all(machine.integrator.stuck)


def test_a_force_at_the_tool_height_pitches_the_platform_as_statics_predicts():
    """Lateral springs k_t at height z_b, vertical ones k_v at x = +-hx (symmetric layout):
    [[4k_t, 4k_t z_b], [4k_t z_b, 4k_t z_b^2 + 4k_v hx^2]] [x, pitch] = [F, h_tool F]."""
    p = replace(DEFAULT, block_centre_offset_x_m=0.0, block_centre_offset_y_m=0.0)
    force = 20.0
    position, _, _ = run("high_fidelity", p, np.zeros(2), 300,
                         disturbances=Disturbances(process_force_x_n=force))
    kt, kv, zb = p.lateral_stiffness_n_m, p.vertical_stiffness_n_m, p.bearing_height_m
    stiffness = np.array([[4 * kt, 4 * kt * zb],
                          [4 * kt * zb, 4 * kt * zb ** 2 + 4 * kv * p.block_half_span_x_m ** 2]])
    x, pitch = np.linalg.solve(stiffness, [force, p.tool_height_m * force])
    assert position[-1, X] == pytest.approx(x, rel=1e-6)
    assert position[-1, PITCH] == pytest.approx(pitch, rel=1e-6)


def test_a_travel_force_at_the_tool_height_held_by_friction_rolls_the_platform():
    """F_y at h_tool against the rails' friction -F_y at z_b: roll moment -(h - z_b) F_y on
    the roll stiffness k_v sum y_i^2."""
    p = replace(DEFAULT, block_centre_offset_x_m=0.0, block_centre_offset_y_m=0.0)
    force = 0.2  # below breakaway
    position, _, _ = run("high_fidelity", p, np.zeros(2), 300,
                         disturbances=Disturbances(process_force_y_n=force))
    roll = (-(p.tool_height_m - p.bearing_height_m) * force
            / (4 * p.vertical_stiffness_n_m * p.block_half_span_y_m ** 2))
    assert position[-1, ROLL] == pytest.approx(roll, rel=1e-3)


REDUCIBLE = replace(DEFAULT, bearing_height_m=0.0, motor_height_m=0.0, scale_height_m=0.0,
                    tool_height_m=0.0, block_centre_offset_y_m=0.0, resonance_modal_mass_kg=0.0,
                    lateral_damping_n_s_m=0.0, vertical_damping_n_s_m=0.0)


def open_loop_forces(k: int) -> np.ndarray:
    t = k * 1e-3
    return (np.array([3.0, 2.0]) * np.sin(2 * np.pi * 2 * t)
            + np.array([0.5 * np.sin(2 * np.pi * 40 * t), 0.0]))


def test_the_small_angle_rigid_yaw_reduction_is_the_analytical_model():
    """No heights (no Abbe coupling), blocks symmetric in y (x and yaw decouple), no mode and
    no bearing damping (the analytical model has none), sliding in one direction: the
    high-fidelity travel and yaw are the analytical model's, friction terms k_r, k_m included."""
    initial = {"initial_velocity": {"platform_y": 0.05}}
    analytical, _, _ = run("analytical", REDUCIBLE, open_loop_forces, 500, **initial)
    high, _, _ = run("high_fidelity", REDUCIBLE, open_loop_forces, 500, **initial)
    assert np.abs(analytical[:, YAW]).max() > 5e-7
    np.testing.assert_allclose(high[:, [Y, YAW]], analytical[:, [Y, YAW]], rtol=0,
                               atol=1e-12)
    assert np.abs(high[:, [X, Z, ROLL, PITCH]]).max() < 1e-20


def test_high_fidelity_and_analytical_models_agree_on_an_open_loop_move():
    """Default parameters, +-25 mm reversing move from rest: travel within 2 um (1e-4 of the
    stroke), yaw within 20 % of its peak. What remains different: the structural mode, the
    Abbe coupling (roll from the motors' force line below the centroid, read by the scales
    at their height), the yaw stiffness (x free: k_t (sum y^2 - (sum y)^2 / 4), 0.6 % lower),
    the bearings' damping, breakaway friction, and stuck rails that also hold the yaw."""
    analytical, _, _ = run("analytical", DEFAULT, open_loop_forces, 500)
    high, _, _ = run("high_fidelity", DEFAULT, open_loop_forces, 500)
    assert np.abs(analytical[:, Y]).max() > 0.02
    assert np.abs(high[:, Y] - analytical[:, Y]).max() < 2e-6
    assert np.abs(high[:, YAW] - analytical[:, YAW]).max() < 0.2 * np.abs(analytical[:, YAW]).max()
    assert np.abs(high[:, ROLL]).max() > 1e-7  # Abbe: the analytical model has none
    assert np.all(analytical[:, [X, Z, ROLL, PITCH]] == 0.0)


def test_a_ramped_force_breaks_away_when_it_first_exceeds_the_friction_then_slides():
    """Ideal drive, commands ramping by r per period: the platform sticks until the held
    command exceeds W mu_s (the analytical model's breakaway level), then slides by
    m v' = F_k - W mu_s - b v, piecewise in closed form: v -> c/b + (v - c/b) e^{-b T/m}.
    The 1 MHz current loop delays the force by tau = 0.16 us: allow y off by 2 v tau."""
    p, period_s, ramp_n = DEFAULT, 1e-4, 0.004
    drive = DriveParameters(current_loop_bandwidth_hz=1e6)
    machine = EmulatedMachine("analytical", p, drive, period_s)
    machine.reset()
    coulomb, b, m = p.weight_n * p.mu_s, p.air_damping_n_s_m, p.mass_kg
    drive_tau = drive.current_loop_time_constant_s
    y = v = 0.0
    for k in range(1, 121):
        command = k * ramp_n
        measurement = machine.advance(command * MOTOR_SPLIT)
        if command > coulomb or v > 0.0:
            c = command - coulomb
            decay = math.exp(-b * period_s / m)
            y += c / b * period_s + (v - c / b) * m / b * (1 - decay)
            v = c / b + (v - c / b) * decay
        assert measurement.position[Y] == pytest.approx(y, abs=2 * v * drive_tau + 1e-18)
    assert y > 1e-7


def test_smooth_friction_of_the_high_fidelity_model_tends_to_coulomb():
    from platform_sim.model.high_fidelity import HighFidelityPlatform
    model = HighFidelityPlatform(DEFAULT)
    x = np.zeros(model.n_states)
    x[model.velocity_index("platform_y")] = 1.0
    u = np.array([1.0, 2.0])
    np.testing.assert_allclose(model.derivative(x, u, "smooth"), model.derivative(x, u),
                               rtol=1e-12)
    x[model.velocity_index("platform_y")] = 0.0
    np.testing.assert_array_equal(model.derivative(x, u, "smooth"), model.derivative(x, u))
