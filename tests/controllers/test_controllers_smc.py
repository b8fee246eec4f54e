"""The sliding-mode controller: its design checks against the notes' numbers, and its closed
loop on the emulated analytical machine (reaching, sliding, tracking)."""
import copy
from dataclasses import replace

import numpy as np
import pytest
from controllers_sim import constant_reference, ideal_drive, measurement, run_closed_loop

from platform_sim.model.analytical import AnalyticalPlatform
from servo_controller.laws.smc import SlidingModeController, SmcParameters, design_smc
from servo_controller.reference import ReferenceSample

PERIOD_S = 100e-6  # notes 3(b): the SMC needs <= 100 us
NOMINAL = SmcParameters()
MODEL = NOMINAL.design_model


def nominal_design(params: SmcParameters = NOMINAL):
    return design_smc(params.design_model, params)


def test_equivalent_dynamics_have_two_zeros_and_the_requested_sliding_poles():
    design = nominal_design()
    a = AnalyticalPlatform(MODEL).state_matrices(0.0)[0]
    assert np.all(np.abs(design.reaching_eigenvalues) <= 1e-9 * np.linalg.norm(a))
    np.testing.assert_allclose(np.sort(design.sliding_eigenvalues.real), [-100.0, -11.0],
                               rtol=1e-9)
    assert np.all(np.abs(design.sliding_eigenvalues.imag) < 1e-9)
    assert design.sliding_stable and design.is_stable


def test_layer_gains_reduce_to_the_notes_pdf_numbers():
    """Summed travel gains m K1 l1 / phi1 and m l1 - b + m K1 / phi1 (notes 3: 27500 N/m and
    2576 N s/m for m = 7 kg; the plate here weighs 6.996 kg), split d2 : d1."""
    g = nominal_design().layer_gain
    m, b, lam = MODEL.mass_kg, MODEL.air_damping_n_s_m, 11.0
    k1, phi1 = NOMINAL.k1, NOMINAL.phi1
    assert g[:, 0].sum() == pytest.approx(m * k1 * lam / phi1, rel=1e-12)
    assert g[:, 1].sum() == pytest.approx(m * lam - b + m * k1 / phi1, rel=1e-12)
    assert g[:, 0].sum() == pytest.approx(27500.0, rel=1e-3)
    assert g[:, 1].sum() == pytest.approx(2576.0, rel=1e-3)
    assert g[0, 0] / g[1, 0] == pytest.approx(MODEL.d2_m / MODEL.d1_m, rel=1e-12)
    np.testing.assert_allclose(g[:, 0], [14850.0, 12650.0], rtol=1e-3)
    # the mean per motor is the paper's PK1V = 13800, PK2V = -1290 within its rounding
    assert g[:, 0].mean() == pytest.approx(13800.0, rel=0.005)
    assert -g[:, 1].mean() == pytest.approx(-1290.0, rel=0.005)


def test_boundary_layer_moves_the_zeros_to_minus_k_over_phi():
    design = nominal_design()
    np.testing.assert_allclose(design.boundary_layer_poles, [-40 / 0.112, -400.0], rtol=1e-12)
    np.testing.assert_allclose(np.sort(design.layer_poles.real),
                               np.sort([-11.0, -100.0, -40 / 0.112, -400.0]), rtol=1e-9)


def test_net_yaw_stiffness_and_the_k_e_error_that_destabilises_it():
    """Notes 3(b): H A x feeds back about 75 200 of the bearings' 77 200 N m/rad, leaving
    Iz K2 |p2| / phi2 (about 2000); over-estimating |k_e| by that fraction (~3 %) zeroes it."""
    design = nominal_design()
    iz = MODEL.yaw_inertia_kg_m2
    closed_form = iz * NOMINAL.k2 * 100.0 / NOMINAL.phi2
    assert design.bearing_yaw_stiffness == pytest.approx(-MODEL.k_e, rel=1e-12)
    assert design.net_yaw_stiffness == pytest.approx(closed_form, rel=1e-9)
    assert design.net_yaw_stiffness == pytest.approx(2000.0, rel=1e-3)
    assert -design.control_yaw_stiffness == pytest.approx(75200.0, rel=1e-3)
    assert design.destabilising_k_e_error == pytest.approx(closed_form / -MODEL.k_e, rel=1e-9)
    assert 0.02 < design.destabilising_k_e_error < 0.035
    # check the number independently: a model whose k_t (so k_e) is that much larger
    over = replace(NOMINAL, design_model=replace(
        MODEL, lateral_stiffness_n_m=MODEL.lateral_stiffness_n_m
        * (1 + design.destabilising_k_e_error)))
    assert abs(design_smc(MODEL, over).net_yaw_stiffness) < 1e-6 * design.bearing_yaw_stiffness


def test_catalogue_stiffness_in_the_model_destabilises_the_effective_plant():
    """Notes 3(b): the catalogue k_t = 5e7 in the model on the 1.2e7 plant: a pole at +1967."""
    catalogue = replace(NOMINAL, design_model=replace(MODEL, lateral_stiffness_n_m=5e7))
    design = design_smc(MODEL, catalogue)
    assert not design.is_stable and "boundary layer unstable" in design.report()
    assert design.layer_poles.real.max() == pytest.approx(1967.0, rel=1e-3)


def test_reaching_margin_is_k_minus_the_matched_friction():
    design = nominal_design()
    friction = MODEL.gravity_m_s2 * MODEL.mu_s  # (H B d)_1 = W mu_s / m
    np.testing.assert_allclose(design.friction_bound, [friction, 0.0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(design.reaching_margin, [40.0 - friction, 40.0], rtol=1e-12)
    assert not nominal_design(replace(NOMINAL, k1=0.5 * friction)).reaches


def test_failing_designs_are_refused_unless_allowed():
    with pytest.raises(ValueError, match="sliding dynamics unstable"):
        SlidingModeController(replace(NOMINAL, sliding_pole_travel=5.0), PERIOD_S)
    with pytest.raises(ValueError, match="reaching margin"):
        SlidingModeController(replace(NOMINAL, k1=0.01), PERIOD_S)
    law = SlidingModeController(replace(NOMINAL, sliding_pole_travel=5.0,
                                        allow_unstable_design=True), PERIOD_S)
    assert len(law.warnings) == 1 and "sliding dynamics unstable" in law.warnings[0]
    with pytest.raises(ValueError, match="singular"):
        design_smc(MODEL, replace(NOMINAL, design_model=replace(MODEL, d1_m=1e-15, d2_m=0.0)))


def test_report_prints_the_checks():
    text = nominal_design().report()
    for needle in ("H =", "reaching", "-357.143", "27485", "net 1998", "stable: True"):
        assert needle in text


def reaching_run(gain: float):
    """A 30 mm step with a 1 rad/s yaw-rate kick: both S outside their layers at t = 0. The
    force limits are lifted (1e4 N): cancelling the bearings' yaw torque (k_e xi, 77 N m per
    mrad) takes more than 300 N, and this test is about the law, not the drive."""
    params = replace(NOMINAL, k1=gain, k2=gain, force_limit_n=1e4)
    law = SlidingModeController(params, PERIOD_S)
    run = run_closed_loop(law, MODEL, PERIOD_S, 0.3, constant_reference(0.03),
                          drive=ideal_drive(1e4), initial_velocity={"platform_yaw": 1.0},
                          record=lambda law: law.sliding_variable)
    return run, law.design


@pytest.fixture(scope="module")
def reaching_runs():
    return {gain: reaching_run(gain) for gain in (20.0, 40.0, 80.0)}


def test_lyapunov_function_falls_outside_the_boundary_layer(reaching_runs):
    for run, design in reaching_runs.values():
        s = run.recorded
        outside = np.any(np.abs(s) > design.boundary_layer, axis=1)
        assert outside[0]
        v = np.sum(s**2, axis=1)
        leaves = np.nonzero(~outside)[0][0]
        assert np.all(np.diff(v[:leaves + 1]) < 0.0)
        assert not np.any(outside[leaves:])  # the layer is invariant once reached


def test_reaching_time_meets_the_reaching_law_and_falls_as_k_rises(reaching_runs):
    """|S_i| reaches phi_i no later than (|S_i(0)| - phi_i) / margin_i + T (one sample)."""
    times = []
    for run, design in reaching_runs.values():
        s = np.abs(run.recorded)
        reached = [run.time_s[np.argmax(s[:, i] <= design.boundary_layer[i])] for i in range(2)]
        bound = (s[0] - design.boundary_layer) / design.reaching_margin + PERIOD_S
        assert np.all(np.array(reached) <= bound)
        times.append(reached)
    times = np.array(times)
    assert np.all(np.diff(times, axis=0) < 0.0)


def decay_rate(time_s, error, low, high):
    window = (np.abs(error) > low) & (np.abs(error) < high)
    return np.polyfit(time_s[window], np.log(np.abs(error[window])), 1)[0]


def test_travel_error_decays_at_the_sliding_pole(reaching_runs):
    run, _ = reaching_runs[40.0]
    after = run.time_s > 0.05  # on the surface; |e| >> the 7.5 um friction dead band
    rate = decay_rate(run.time_s[after], run.travel_error[after], 1e-3, 0.02)
    assert rate == pytest.approx(-11.0, rel=0.01)


def yaw_decay_rate(period_s: float) -> float:
    law = SlidingModeController(replace(NOMINAL, force_limit_n=1e4), period_s)
    run = run_closed_loop(law, MODEL, period_s, 0.12, constant_reference(),
                          drive=ideal_drive(1e4), initial_velocity={"platform_yaw": 1.0})
    after = run.time_s > 0.04
    return decay_rate(run.time_s[after], run.yaw_error[after], 1e-6, 1e-4)


def test_yaw_error_decays_at_the_sliding_pole_as_the_period_shrinks():
    """The yaw surface holds only if the period is short: the law cancels 75 000 of the
    bearings' 77 000 N m/rad one sample late (notes 3(b)); at 10 us the rate is within 3 %."""
    fine, coarse = yaw_decay_rate(10e-6), yaw_decay_rate(100e-6)
    assert fine == pytest.approx(-100.0, rel=0.03)
    assert abs(coarse + 100.0) > abs(fine + 100.0)


def cyclic_move(t: float) -> ReferenceSample:
    """0 -> 30 mm -> 0 in 1 s: 15 mm (1 - cos 2 pi t)."""
    w, amplitude = 2 * np.pi, 0.015
    return ReferenceSample(np.array([amplitude * (1 - np.cos(w * t)), 0.0]),
                           np.array([amplitude * w * np.sin(w * t), 0.0]),
                           np.array([amplitude * w**2 * np.cos(w * t), 0.0]))


def friction_dead_band(design) -> float:
    """|e_y| <= |HBd|_1 phi1 / (K1 |p1|): in the layer S1 is the friction through
    phi/(s phi + K) and e_y is S1 through 1/(s - p1), both of positive impulse response."""
    return design.friction_bound[0] * NOMINAL.phi1 / (NOMINAL.k1 * 11.0)


def test_tracks_a_30_mm_cyclic_move_within_the_friction_dead_band():
    law = SlidingModeController(NOMINAL, PERIOD_S)
    run = run_closed_loop(law, MODEL, PERIOD_S, 2.0, cyclic_move)
    assert np.abs(run.travel_error).max() <= friction_dead_band(law.design)  # 7.49 um


def test_tracks_the_cyclic_move_from_the_scales():
    """From the scales the velocity is a backward difference: it lags by T/2 (error up to
    a_max T / 2) and is quantised to q / T; that error enters S1 and then e_y through 1/|p1|."""
    law = SlidingModeController(replace(NOMINAL, feedback_source="scales"), PERIOD_S)
    run = run_closed_loop(law, MODEL, PERIOD_S, 2.0, cyclic_move)
    velocity_error = 0.015 * (2 * np.pi) ** 2 * PERIOD_S / 2 + 1e-9 / PERIOD_S
    bound = friction_dead_band(law.design) + velocity_error / 11.0
    assert np.abs(run.travel_error).max() <= bound


def test_sign_switching_equals_saturation_outside_the_layer():
    far = measurement(y=-0.02, v=0.0, xi=0.0, w=0.5)  # |S| > phi for both
    reference = ReferenceSample.at_rest()
    forces = [SlidingModeController(replace(NOMINAL, switching=mode), PERIOD_S).compute(
        far, reference) for mode in ("saturation", "sign")]
    np.testing.assert_array_equal(forces[0], forces[1])


def test_set_parameters_keeps_the_feedback_state_and_changes_the_output_as_predicted():
    params = replace(NOMINAL, feedback_source="scales")
    law = SlidingModeController(params, PERIOD_S)
    for k in range(5):
        law.compute(measurement(k * 100_000, scales=(1e-7 * k, 1.2e-7 * k)),
                    ReferenceSample.at_rest((1e-3, 0.0)))
    unchanged = copy.deepcopy(law)
    law.set_parameters(replace(params, k1=80.0))
    m = measurement(500_000, scales=(5e-7, 6e-7))
    reference = ReferenceSample.at_rest((1e-3, 0.0))
    change = law.compute(m, reference) - unchanged.compute(m, reference)
    np.testing.assert_array_equal(law.sliding_variable, unchanged.sliding_variable)
    switch = np.clip(law.sliding_variable / law.design.boundary_layer, -1, 1)
    predicted = law.design.hb_inverse @ np.array([-(80.0 - 40.0) * switch[0], 0.0])
    np.testing.assert_allclose(change, predicted, rtol=1e-12)


def test_non_finite_inputs_and_results_raise_instead_of_returning_nan():
    law = SlidingModeController(NOMINAL, PERIOD_S)
    bad = measurement()
    bad.position[0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        law.compute(bad, ReferenceSample.at_rest())
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(ValueError, match="finite"):
        law.compute(measurement(xi=1e306), ReferenceSample.at_rest())
    with pytest.raises(ValueError, match="finite"):
        SmcParameters(k1=float("inf"))
