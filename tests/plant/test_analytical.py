"""The analytical model: paper eq. 10 with the notes' typo fixes."""
import numpy as np
import pytest

from platform_sim.model.analytical import SMOOTH_FRICTION_VELOCITY_M_S, AnalyticalPlatform
from platform_sim.model.parameters import PlatformParameters

PARAMS = PlatformParameters()


def closed_form(sign_v_xi: float) -> tuple[np.ndarray, np.ndarray]:
    """A and B written out from the notes section 1, state [y, v, xi, w]."""
    p = PARAMS
    m, iz, d1, d2 = p.mass_kg, p.yaw_inertia_kg_m2, p.d1_m, p.d2_m
    a = np.array([[0, 1, 0, 0],
                  [0, -p.air_damping_n_s_m / m, p.k_r * sign_v_xi / m, 0],
                  [0, 0, 0, 1],
                  [0, 0, (p.k_e + p.k_m * sign_v_xi) / iz, 0]], dtype=float)
    b = np.array([[0, 0], [1 / m, 1 / m], [0, 0], [-d1 / iz, d2 / iz]])
    return a, b


def jacobians(model: AnalyticalPlatform, x: np.ndarray, u: np.ndarray):
    """Central finite differences of the nonlinear derivative."""
    def column(f, z, i, step):
        e = np.zeros_like(z)
        e[i] = step
        return (f(z + e) - f(z - e)) / (2 * step)
    steps = [1e-6, 1e-6, 1e-9, 1e-6]
    jac_x = np.column_stack([column(lambda z: model.derivative(z, u), x, i, steps[i])
                             for i in range(4)])
    jac_u = np.column_stack([column(lambda z: model.derivative(x, z), u, i, 1e-3)
                             for i in range(2)])
    return jac_x, jac_u


@pytest.mark.parametrize("v, xi", [(0.02, 3e-6), (0.02, -3e-6), (-0.01, 2e-6), (-0.01, -2e-6)])
def test_linearisation_matches_the_closed_form_a_and_b(v, xi):
    model = AnalyticalPlatform(PARAMS)
    x, u = np.array([0.001, v, xi, 0.01]), np.array([3.0, -2.0])
    jac_x, jac_u = jacobians(model, x, u)
    a, b = closed_form(np.sign(v * xi))
    np.testing.assert_allclose(jac_x, a, rtol=1e-6, atol=1e-6 * np.abs(a).max())
    np.testing.assert_allclose(jac_u, b, rtol=1e-9)
    a_model, b_model = model.state_matrices(np.sign(v * xi))
    np.testing.assert_allclose(a_model, a, rtol=1e-12)
    np.testing.assert_allclose(b_model, b, rtol=1e-12)


@pytest.mark.parametrize("v, xi", [(0.02, 3e-6), (-0.01, 2e-6), (0.03, -1e-5)])
def test_the_model_is_b_times_input_minus_matched_friction(v, xi):
    model = AnalyticalPlatform(PARAMS)
    x, u = np.array([0.0, v, xi, -0.02]), np.array([1.5, 4.0])
    a, b = model.state_matrices(np.sign(v * xi))
    np.testing.assert_allclose(model.derivative(x, u), a @ x + b @ (u - model.matched_friction(v)),
                               rtol=1e-12, atol=1e-12)
    d = model.matched_friction(v)
    assert d.sum() == pytest.approx(PARAMS.weight_n * PARAMS.mu_s * np.sign(v))
    assert (b @ d)[3] == pytest.approx(0.0, abs=1e-12)  # no yaw moment from Coulomb friction


def test_smooth_friction_tends_to_coulomb_and_is_continuous_at_rest():
    model = AnalyticalPlatform(PARAMS)
    u = np.zeros(2)
    fast = np.array([0.0, 100 * SMOOTH_FRICTION_VELOCITY_M_S, 1e-6, 0.0])
    np.testing.assert_allclose(model.derivative(fast, u, "smooth"), model.derivative(fast, u),
                               rtol=1e-12)
    step = 1e-12
    slow_plus, slow_minus = fast.copy(), fast.copy()
    slow_plus[1], slow_minus[1] = step, -step
    jump = model.derivative(slow_plus, u, "smooth")[1] - model.derivative(slow_minus, u,
                                                                          "smooth")[1]
    assert abs(jump) < 1e-6
    with pytest.raises(ValueError, match="^friction"):
        model.derivative(fast, u, "viscous")


def test_open_loop_eigenvalues_are_the_notes_ones():
    a, _ = AnalyticalPlatform(PlatformParameters(lateral_stiffness_n_m=5e7)).state_matrices()
    eig = np.linalg.eigvals(a)
    assert np.sort(np.abs(eig.imag))[-1] == pytest.approx(2537, rel=2e-3)  # notes: +-2537j
    assert np.sort(eig.real)[0] == pytest.approx(-1.0 / 7.0, rel=1e-2)  # -b/m = -0.14
