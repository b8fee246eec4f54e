"""The reference a law tracks: travel y (m) and yaw xi (rad), sampled and interpolated in time.

The trajectory arrives as samples (``/experiment/trajectory``); a law asks for the reference at
the stamp of each state message, which need not fall on a sample.
"""
from dataclasses import dataclass
from math import isfinite

import cython
import numpy as np

from platform_sim import contract

_REFERENCE_SIZE = len(contract.REFERENCE_JOINTS)


def _finite_vector(name: str, value) -> np.ndarray:
    """``value`` as a finite float array of shape (2,), or ValueError naming ``name``."""
    array = np.asarray(value, dtype=float)
    if array.shape != (_REFERENCE_SIZE,):
        raise ValueError(f"{name}: shape {array.shape}, expected ({_REFERENCE_SIZE},)")
    first, second = array.tolist()  # two math.isfinite are far cheaper than np.isfinite
    if not (isfinite(first) and isfinite(second)):
        raise ValueError(f"{name}: must be finite, got {array}")
    return array


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at one instant, ordered as ``contract.REFERENCE_JOINTS`` (y in m, xi in rad).

    Attributes
    ----------
    position, velocity, acceleration : np.ndarray (2,)
        r, r' and r'' of the travel and the yaw (m, m/s, m/s^2; rad, rad/s, rad/s^2).
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    def __post_init__(self) -> None:
        set_field = object.__setattr__
        set_field(self, "position", _finite_vector("position", self.position))
        set_field(self, "velocity", _finite_vector("velocity", self.velocity))
        set_field(self, "acceleration", _finite_vector("acceleration", self.acceleration))

    @classmethod
    def _from_values(cls, values: list) -> "ReferenceSample":
        """From ``[r_y, r_xi, v_y, v_xi, a_y, a_xi]``; the same checks as the constructor.

        The per-period path of ``SampledTrajectory.sample``: the values are Python floats,
        checked with math.isfinite, and the three arrays are built without the generic
        conversions of ``__init__``.
        """
        p0, p1, v0, v1, a0, a1 = values
        if not isfinite(p0 + p1 + v0 + v1 + a0 + a1):  # else all six are finite
            for name, pair in (("position", (p0, p1)), ("velocity", (v0, v1)),
                               ("acceleration", (a0, a1))):
                _finite_vector(name, pair)  # raises naming the first non-finite one
        sample = object.__new__(cls)
        fields = sample.__dict__
        fields["position"] = np.array((p0, p1))
        fields["velocity"] = np.array((v0, v1))
        fields["acceleration"] = np.array((a0, a1))
        return sample

    @classmethod
    def at_rest(cls, position=(0.0, 0.0)) -> "ReferenceSample":
        """A reference standing still at ``position``."""
        return cls(np.asarray(position, dtype=float), np.zeros(2), np.zeros(2))

    @property
    def state(self) -> np.ndarray:
        """The reference as the analytical model's state ``[y, v, xi, w]`` (4,)."""
        return np.array([self.position[0], self.velocity[0], self.position[1], self.velocity[1]])

    @property
    def state_derivative(self) -> np.ndarray:
        """The time derivative of ``state``: ``[v, a, w, alpha]`` (4,)."""
        return np.array([self.velocity[0], self.acceleration[0],
                         self.velocity[1], self.acceleration[1]])


@cython.locals(low=cython.Py_ssize_t, high=cython.Py_ssize_t, middle=cython.Py_ssize_t,
               k=cython.Py_ssize_t, count=cython.Py_ssize_t, joint=cython.Py_ssize_t,
               step_ns=cython.longlong, s=cython.double, h=cython.double, s2=cython.double,
               s3=cython.double, h00=cython.double, h10=cython.double, h01=cython.double,
               h11=cython.double, d00=cython.double, d10=cython.double, d11=cython.double,
               rest=cython.double, p0=cython.double, v0=cython.double, a0=cython.double,
               p1=cython.double, v1=cython.double, a1=cython.double)
def sample_reference(times_ns, table, time_ns, out):
    """``out``: ``[r_y, r_xi, v_y, v_xi, a_y, a_xi]`` at ``time_ns`` (the notes of
    ``SampledTrajectory.sample``), from the sample times (P,) and the table (P, 6) of positions,
    velocities and accelerations."""
    count = times_ns.shape[0]
    if not (count > 0 and table.shape[0] == count and table.shape[1] == 6
            and out.shape[0] == 6):
        raise ValueError("sample_reference: the trajectory's times (P,), table (P, 6) and out"
                         " (6,) do not fit")
    low, high = 0, count  # the first sample after time_ns
    while low < high:
        middle = low + (high - low) // 2
        if times_ns[middle] > time_ns:
            high = middle
        else:
            low = middle + 1
    k = low - 1
    if k < 0 or k >= count - 1:
        k = 0 if k < 0 else count - 1
        for joint in range(6):
            out[joint] = table[k, joint]
        return
    step_ns = times_ns[k + 1] - times_ns[k]
    s = float(time_ns - times_ns[k]) / float(step_ns)
    h = float(step_ns) / 1e9
    s2, s3 = s * s, s * s * s
    h00, h10 = 2.0 * s3 - 3.0 * s2 + 1.0, h * (s3 - 2.0 * s2 + s)
    h01, h11 = -2.0 * s3 + 3.0 * s2, h * (s3 - s2)
    d00, d10, d11 = 6.0 * s2 - 6.0 * s, 3.0 * s2 - 4.0 * s + 1.0, 3.0 * s2 - 2.0 * s
    rest = 1.0 - s
    for joint in range(2):  # travel, then yaw
        p0, v0, a0 = table[k, joint], table[k, 2 + joint], table[k, 4 + joint]
        p1, v1, a1 = table[k + 1, joint], table[k + 1, 2 + joint], table[k + 1, 4 + joint]
        out[joint] = h00 * p0 + h10 * v0 + h01 * p1 + h11 * v1
        out[2 + joint] = d00 * (p0 - p1) / h + d10 * v0 + d11 * v1
        out[4 + joint] = rest * a0 + s * a1


class SampledTrajectory:
    """A reference given at P instants, interpolated between them.

    Between two samples the position is the cubic Hermite spline of the two positions and
    velocities, the velocity is that spline's derivative (so the pair is consistent and exact at
    the samples) and the acceleration is interpolated linearly. Before the first sample the
    first sample is held, after the last the last one (with its velocity and acceleration as
    given: a trajectory meant to stop ends with zero velocity and acceleration).

    Parameters
    ----------
    time_ns : int array (P,), strictly increasing (ns).
    position, velocity, acceleration : float arrays (P, 2), finite.
    """

    def __init__(self, time_ns, position, velocity, acceleration):
        time_ns = np.asarray(time_ns)
        if time_ns.ndim != 1 or time_ns.size == 0:
            raise ValueError(f"time_ns: need a non-empty 1-D array, got shape {time_ns.shape}")
        if not np.issubdtype(time_ns.dtype, np.integer):
            raise ValueError(f"time_ns: need integer nanoseconds, got dtype {time_ns.dtype}")
        if np.any(np.diff(time_ns) <= 0):
            raise ValueError("time_ns: sample times must be strictly increasing")
        self.time_ns = time_ns.astype(np.int64)
        samples = {}
        for name, value in (("position", position), ("velocity", velocity),
                            ("acceleration", acceleration)):
            array = np.asarray(value, dtype=float)
            if array.shape != (time_ns.size, _REFERENCE_SIZE):
                raise ValueError(f"{name}: shape {array.shape}, expected "
                                 f"({time_ns.size}, {_REFERENCE_SIZE})")
            if not np.all(np.isfinite(array)):
                raise ValueError(f"{name}: must be finite")
            samples[name] = array
        self.position = samples["position"]
        self.velocity = samples["velocity"]
        self.acceleration = samples["acceleration"]
        # What sample() reads: taken here, so the samples are those given.
        self.table = np.hstack([self.position, self.velocity, self.acceleration])

    @property
    def duration_ns(self) -> int:
        """Time from the first to the last sample (ns)."""
        return int(self.time_ns[-1] - self.time_ns[0])

    def sample(self, time_ns: int) -> ReferenceSample:
        """The reference at ``time_ns`` (ns, same clock as ``self.time_ns``).

        Notes
        -----
        With ``h = t_{k+1} - t_k`` and ``s = (t - t_k) / h``::

            r(s)  = h00 p_k + h h10 v_k + h01 p_{k+1} + h h11 v_{k+1}
            h00 = 2s^3 - 3s^2 + 1, h10 = s^3 - 2s^2 + s, h01 = -2s^3 + 3s^2, h11 = s^3 - s^2
            r'(s) = dr/ds / h,   r'' = (1 - s) a_k + s a_{k+1}

        by ``sample_reference``, which the in-process loop calls too.
        """
        out = np.empty(3 * _REFERENCE_SIZE)
        sample_reference(self.time_ns, self.table, int(time_ns), out)
        return ReferenceSample._from_values(out.tolist())
