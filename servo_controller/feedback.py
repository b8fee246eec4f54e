"""What a controller measures: the true state (as in the paper) or the two emulated scales.

The choice is a user setting recorded with each run, because it matters: from the scales the
velocity is a difference of quantised positions, and the yaw is a difference of two scales
(notes 3(e): the 1e-6 rad yaw quantum times the SMC's yaw gain is about 0.75 N of chatter).
"""
from dataclasses import dataclass
from math import isfinite
from typing import Literal, get_args

import cython
import numpy as np

from platform_sim import contract
from platform_sim.contract import SCALE_1, SCALE_2, YAW, Y

FeedbackSource = Literal["true_state", "scales"]
FEEDBACK_SOURCES: tuple[str, ...] = get_args(FeedbackSource)
_STATE_SIZE = len(contract.STATE_JOINTS)
_FORCE_SIZE = len(contract.MOTOR_JOINTS)
_STATE_SHAPE, _FORCE_SHAPE = (_STATE_SIZE,), (_FORCE_SIZE,)
_FLOAT = np.dtype(float)


@dataclass(frozen=True)
class Feedback:
    """One period's estimate of the platform's motion, in the centroid and per motor.

    ``y, v`` travel (m, m/s); ``xi, w`` yaw (rad, rad/s); ``y1, v1`` and ``y2, v2`` motor 1's
    and motor 2's travel (m, m/s), related by ``y1 = y - d1 xi`` and ``y2 = y + d2 xi``.
    """

    y: float
    v: float
    xi: float
    w: float
    y1: float
    v1: float
    y2: float
    v2: float

    @property
    def state(self) -> np.ndarray:
        """The analytical model's state ``[y, v, xi, w]`` (4,)."""
        return np.array([self.y, self.v, self.xi, self.w])


def check_measurement(measurement: contract.PlatformMeasurement) -> None:
    """Raise ValueError unless the measurement's arrays have their shapes and are finite."""
    for name, size in (("position", _STATE_SIZE), ("velocity", _STATE_SIZE),
                       ("applied_force_n", len(contract.MOTOR_JOINTS))):
        array = np.asarray(getattr(measurement, name), dtype=float)
        if array.shape != (size,):
            raise ValueError(f"measurement.{name}: shape {array.shape}, expected ({size},)")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"measurement.{name}: must be finite, got {array}")


class FeedbackEstimator:
    """Turns each ``PlatformMeasurement`` into a ``Feedback`` for the selected source.

    Parameters
    ----------
    source : "true_state" or "scales"
        ``true_state``: y, xi and their rates from the measurement's platform_y and
        platform_yaw entries; the motors' travel follows from the geometry.
        ``scales``: the two scale positions y1, y2 only, with
        ``y = (d2 y1 + d1 y2) / (d1 + d2)``, ``xi = (y2 - y1) / (d1 + d2)`` and velocities by
        backward differencing over the control period, ``v_i = (y_i[k] - y_i[k-1]) / T``
        (zero on the first period after ``reset``, when there is no previous sample).
    d1_m, d2_m : float
        Motor 1's and motor 2's distances to the centroid (m), ``d1 + d2 > 0``.
    period_s : float
        The control period T (s).

    Notes
    -----
    The estimator always remembers the last scale positions, whatever the source, so that
    ``source``, ``d1_m`` and ``d2_m`` may be changed between two periods without losing the
    differencing state. That memory is ``previous`` (three floats); a law points it into its
    own state vector, which its kernel updates.
    """

    def __init__(self, source: FeedbackSource, d1_m: float, d2_m: float, period_s: float):
        if not (np.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s: must be > 0, got {period_s}")
        self.period_s = float(period_s)
        self.configure(source, d1_m, d2_m)
        self.previous = np.zeros(3)  # the last scale positions, and 1.0 once there are any

    def configure(self, source: FeedbackSource, d1_m: float, d2_m: float) -> None:
        """Change the source or the geometry; the differencing memory is kept."""
        if source not in FEEDBACK_SOURCES:
            raise ValueError(f"feedback_source: {source!r} is not one of "
                             f"{', '.join(FEEDBACK_SOURCES)}")
        if not d1_m + d2_m > 0.0:
            raise ValueError(f"d1_m + d2_m must be > 0, got {d1_m} + {d2_m}")
        self.source, self.d1_m, self.d2_m = source, float(d1_m), float(d2_m)

    @property
    def kernel_constants(self) -> tuple[bool, float, float, float]:
        """The first arguments of ``feedback_values``."""
        return self.source == "scales", self.d1_m, self.d2_m, self.period_s

    def reset(self) -> None:
        """Forget the previous scale sample (the next velocity from the scales is zero)."""
        self.previous[:] = 0.0

    def update(self, measurement: contract.PlatformMeasurement) -> Feedback:
        """The feedback for this period; ValueError on a malformed or non-finite measurement."""
        return Feedback(*self.update_values(measurement))

    def update_values(self, measurement: contract.PlatformMeasurement) -> tuple[float, ...]:
        """``update`` as the tuple ``(y, v, xi, w, y1, v1, y2, v2)`` of floats, by the kernel
        ``feedback_values``, which the laws call every period."""
        out = np.empty(8)
        feedback_values(*self.kernel_constants, *checked_arrays(measurement), self.previous, out)
        return tuple(out.tolist())


@cython.locals(scale_1=cython.double, scale_2=cython.double, last_1=cython.double,
               last_2=cython.double, seen=cython.bint, v1=cython.double, v2=cython.double,
               span=cython.double)
def feedback_values(from_scales, d1, d2, period_s, position, velocity, previous, out):
    """``out``: ``(y, v, xi, w, y1, v1, y2, v2)`` (``FeedbackEstimator``'s notes) from one
    measurement's position and velocity; ``previous``: the last scale positions and whether
    there are any (1.0), updated whatever the source."""
    if not (position.shape[0] == velocity.shape[0] >= SCALE_2 + 1 and previous.shape[0] == 3
            and out.shape[0] == 8):
        raise ValueError("feedback_values: position and velocity need the state's joints,"
                         " previous (3,) and out (8,)")
    scale_1, scale_2 = position[SCALE_1], position[SCALE_2]
    seen = previous[2] != 0.0
    last_1, last_2 = previous[0], previous[1]
    previous[0], previous[1], previous[2] = scale_1, scale_2, 1.0
    if not from_scales:
        out[0], out[1], out[2], out[3] = position[Y], velocity[Y], position[YAW], velocity[YAW]
        out[4] = position[Y] - d1 * position[YAW]
        out[5] = velocity[Y] - d1 * velocity[YAW]
        out[6] = position[Y] + d2 * position[YAW]
        out[7] = velocity[Y] + d2 * velocity[YAW]
        return
    v1 = (scale_1 - last_1) / period_s if seen else 0.0
    v2 = (scale_2 - last_2) / period_s if seen else 0.0
    span = d1 + d2
    out[0] = (d2 * scale_1 + d1 * scale_2) / span
    out[1] = (d2 * v1 + d1 * v2) / span
    out[2] = (scale_2 - scale_1) / span
    out[3] = (v2 - v1) / span
    out[4], out[5], out[6], out[7] = scale_1, v1, scale_2, v2


def checked_arrays(measurement: contract.PlatformMeasurement) -> tuple[np.ndarray, np.ndarray]:
    """The measurement's position and velocity as contiguous float arrays, after
    ``check_measurement``'s checks (done in full only if the cheap ones fail)."""
    position, velocity = measurement.position, measurement.velocity
    force = measurement.applied_force_n
    if (type(position) is np.ndarray and type(velocity) is np.ndarray
            and type(force) is np.ndarray and position.dtype == _FLOAT
            and velocity.dtype == _FLOAT and force.dtype == _FLOAT
            and position.shape == _STATE_SHAPE and velocity.shape == _STATE_SHAPE
            and force.shape == _FORCE_SHAPE):
        # The sum is finite unless an entry is not (or it overflows: then the full check).
        if isfinite(sum(position.tolist()) + sum(velocity.tolist()) + sum(force.tolist())):
            return np.ascontiguousarray(position), np.ascontiguousarray(velocity)
    check_measurement(measurement)
    return (np.ascontiguousarray(measurement.position, dtype=float),
            np.ascontiguousarray(measurement.velocity, dtype=float))
