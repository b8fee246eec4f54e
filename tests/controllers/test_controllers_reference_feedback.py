"""ReferenceSample / SampledTrajectory interpolation and validation; FeedbackEstimator."""
import numpy as np
import pytest
from controllers_sim import measurement

from servo_controller.feedback import FeedbackEstimator
from servo_controller.reference import ReferenceSample, SampledTrajectory

D1, D2 = 0.046, 0.054


def cubic(t):
    """A cubic in t per joint (cubic Hermite reproduces it exactly, its r'' is linear)."""
    c = np.array([[0.001, -0.002], [0.03, 0.01], [-0.2, 0.05], [0.7, -0.3]])
    p = c[0] + c[1] * t + c[2] * t**2 + c[3] * t**3
    v = c[1] + 2 * c[2] * t + 3 * c[3] * t**2
    a = 2 * c[2] + 6 * c[3] * t
    return p, v, a


def sampled_cubic(times_s):
    ns = np.round(np.asarray(times_s) * 1e9).astype(np.int64)
    p, v, a = zip(*(cubic(t) for t in ns / 1e9), strict=True)
    return SampledTrajectory(ns, np.array(p), np.array(v), np.array(a))


def test_trajectory_reproduces_a_cubic_between_and_at_samples():
    trajectory = sampled_cubic([0.0, 0.1, 0.35, 0.4])
    for t in np.linspace(0.0, 0.4, 37):
        sample = trajectory.sample(round(t * 1e9))
        p, v, a = cubic(round(t * 1e9) / 1e9)
        np.testing.assert_allclose(sample.position, p, rtol=0, atol=1e-15)
        np.testing.assert_allclose(sample.velocity, v, rtol=0, atol=1e-13)
        np.testing.assert_allclose(sample.acceleration, a, rtol=0, atol=1e-12)
    assert trajectory.duration_ns == 400_000_000


def test_trajectory_holds_first_and_last_sample():
    trajectory = sampled_cubic([0.1, 0.2])
    first, last = trajectory.sample(0), trajectory.sample(10**10)
    np.testing.assert_array_equal(first.position, trajectory.position[0])
    np.testing.assert_array_equal(last.velocity, trajectory.velocity[-1])
    np.testing.assert_array_equal(last.acceleration, trajectory.acceleration[-1])


@pytest.mark.parametrize("times, values, reason", [
    ([0, 0], np.zeros((2, 2)), "strictly increasing"),
    ([0, 2, 1], np.zeros((3, 2)), "strictly increasing"),
    ([0.0, 1.0], np.zeros((2, 2)), "integer"),
    ([0, 1], np.zeros((2, 3)), "shape"),
    ([0, 1], np.array([[0.0, np.nan], [0.0, 0.0]]), "finite"),
    ([], np.zeros((0, 2)), "non-empty"),
])
def test_trajectory_validation(times, values, reason):
    with pytest.raises(ValueError, match=reason):
        SampledTrajectory(np.array(times), values, values, values)


def test_reference_sample_rejects_bad_values():
    with pytest.raises(ValueError, match="finite"):
        ReferenceSample(np.array([0.0, np.inf]), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="shape"):
        ReferenceSample(np.zeros(3), np.zeros(2), np.zeros(2))


def test_true_state_feedback_maps_the_centroid_to_the_motors():
    estimator = FeedbackEstimator("true_state", D1, D2, 1e-3)
    fb = estimator.update(measurement(y=0.01, v=0.2, xi=1e-4, w=-0.3, scales=(9.0, 9.0)))
    assert (fb.y, fb.v, fb.xi, fb.w) == (0.01, 0.2, 1e-4, -0.3)  # the scales are not used
    assert fb.y1 == pytest.approx(0.01 - D1 * 1e-4) and fb.y2 == pytest.approx(0.01 + D2 * 1e-4)
    assert fb.v1 == pytest.approx(0.2 + D1 * 0.3) and fb.v2 == pytest.approx(0.2 - D2 * 0.3)


def test_scale_feedback_reconstructs_the_centroid_and_differences_velocity():
    period = 1e-3
    estimator = FeedbackEstimator("scales", D1, D2, period)
    y, xi = 0.02, 3e-5
    first = estimator.update(measurement(scales=(y - D1 * xi, y + D2 * xi), v=5.0))
    assert first.y == pytest.approx(y, abs=1e-15) and first.xi == pytest.approx(xi, rel=1e-9)
    assert (first.v, first.w, first.v1, first.v2) == (0.0, 0.0, 0.0, 0.0)  # nothing to difference
    dy, dxi = 1e-6, -2e-7
    second = estimator.update(measurement(scales=(y + dy - D1 * (xi + dxi),
                                                  y + dy + D2 * (xi + dxi))))
    assert second.v == pytest.approx(dy / period, rel=1e-6)
    assert second.w == pytest.approx(dxi / period, rel=1e-6)
    assert second.v1 == pytest.approx((dy - D1 * dxi) / period, rel=1e-6)


def test_feedback_source_change_keeps_the_differencing_memory():
    estimator = FeedbackEstimator("true_state", D1, D2, 1e-3)
    estimator.update(measurement(scales=(0.0, 0.0)))
    estimator.configure("scales", D1, D2)
    assert estimator.update(measurement(scales=(1e-6, 1e-6))).v == pytest.approx(1e-3)
    estimator.reset()
    assert estimator.update(measurement(scales=(2e-6, 2e-6))).v == 0.0


def test_feedback_rejects_non_finite_and_misshapen_measurements():
    estimator = FeedbackEstimator("scales", D1, D2, 1e-3)
    bad = measurement()
    bad.position[3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        estimator.update(bad)
    with pytest.raises(ValueError, match="feedback_source"):
        FeedbackEstimator("encoder", D1, D2, 1e-3)
