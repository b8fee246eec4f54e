"""Force-command filters of a digital servo: first-order low-pass and biquad notch.

Each filter has a continuous prototype (used by the linear analysis) and its discrete twin by
the bilinear transform with the critical frequency prewarped, so that the discrete filter's gain
at the cutoff (low-pass) or at the centre (notch) is exactly the prototype's there.
"""
import cython
import numpy as np

from servo_controller.laws.common import typed_reduce


@cython.locals(c=cython.Py_ssize_t, i=cython.Py_ssize_t, order=cython.Py_ssize_t,
               value=cython.double, output=cython.double, following=cython.double)
def filter_step(b, a, state, last_output, x, y):
    """``y``: one sample of each channel of ``x`` through ``b(z)/a(z)`` (``a[0] = 1``), in
    transposed direct form II: ``y = b0 x + s_0``, ``s_i <- s_(i+1) + b_(i+1) x - a_(i+1) y``.
    ``state`` (order, channels) and ``last_output`` (channels,) are updated."""
    order = state.shape[0]
    if not (b.shape[0] == a.shape[0] == order + 1 and last_output.shape[0] == state.shape[1]
            == x.shape[0] == y.shape[0]):
        raise ValueError("filter_step: the coefficients, state, last output, x and y do not"
                         " fit")
    for c in range(state.shape[1]):
        value = x[c]
        output = b[0] * value + state[0, c] if order else b[0] * value
        for i in range(order):
            following = state[i + 1, c] if i + 1 < order else 0.0
            state[i, c] = (following + b[i + 1] * value) - a[i + 1] * output
        y[c] = output
        last_output[c] = output


def _check_below_nyquist(name: str, frequency_hz: float, period_s: float) -> None:
    if not 0.0 < frequency_hz < 0.5 / period_s:
        raise ValueError(f"{name}: {frequency_hz} Hz must lie in (0, {0.5 / period_s:g}) Hz, "
                         f"the Nyquist band of the {period_s:g} s period")


def prewarped_hz(frequency_hz: float, period_s: float) -> float:
    """The prototype frequency that the bilinear transform maps onto ``frequency_hz``.

    ``f_w = tan(pi f T) / (pi T)``: the bilinear transform maps the analogue frequency
    ``w_a`` onto the digital ``(2/T) atan(w_a T / 2)``.
    """
    _check_below_nyquist("frequency", frequency_hz, period_s)
    return float(np.tan(np.pi * frequency_hz * period_s) / (np.pi * period_s))


def low_pass_prototype(cutoff_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """``H(s) = w_c / (s + w_c)``, ``w_c = 2 pi f_c``: unit DC gain, -3 dB at the cutoff."""
    wc = 2.0 * np.pi * cutoff_hz
    return np.array([wc]), np.array([1.0, wc])


def notch_prototype(centre_hz: float, q: float, depth_db: float) -> tuple[np.ndarray, np.ndarray]:
    """``H(s) = (s^2 + 2 z_z w0 s + w0^2) / (s^2 + 2 z_p w0 s + w0^2)``.

    ``z_p = 1 / (2 Q)`` (Q = centre / -3 dB bandwidth of a full-depth notch) and
    ``z_z = z_p 10^(-depth/20)``, so that ``|H(j w0)| = z_z / z_p`` is the requested depth;
    unit gain at DC and at high frequency.
    """
    w0 = 2.0 * np.pi * centre_hz
    zeta_pole = 1.0 / (2.0 * q)
    zeta_zero = zeta_pole * 10.0 ** (-depth_db / 20.0)
    return (np.array([1.0, 2.0 * zeta_zero * w0, w0**2]),
            np.array([1.0, 2.0 * zeta_pole * w0, w0**2]))


def discrete_low_pass(cutoff_hz: float, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """z-domain (b, a) of the low-pass, bilinear with the cutoff prewarped."""
    _check_below_nyquist("cutoff", cutoff_hz, period_s)
    from scipy import signal  # the design only: scipy.signal takes a second to import
    return signal.bilinear(*low_pass_prototype(prewarped_hz(cutoff_hz, period_s)),
                           fs=1.0 / period_s)


def discrete_notch(centre_hz: float, q: float, depth_db: float,
                   period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """z-domain (b, a) of the notch, bilinear with the centre prewarped."""
    _check_below_nyquist("notch centre", centre_hz, period_s)
    from scipy import signal  # the design only: scipy.signal takes a second to import
    return signal.bilinear(*notch_prototype(prewarped_hz(centre_hz, period_s), q, depth_db),
                           fs=1.0 / period_s)


IDENTITY = (np.array([1.0]), np.array([1.0]))


class DiscreteFilter:
    """``b(z)/a(z)`` applied to each of ``channels`` signals (one per motor), transposed DF II.

    Parameters
    ----------
    b, a : array_like
        Numerator and denominator in powers of ``z^-1``; ``a[0] != 0``. ``IDENTITY`` passes the
        signal through.
    channels : int
        Number of independent signals filtered with the same coefficients.

    Notes
    -----
    Each sample is ``filter_step``'s, which the laws call every period.
    """

    def __init__(self, b, a, channels: int = 2):
        self.channels = channels
        self.last_output = np.zeros(channels)
        self._last_output = self.last_output
        self._set(b, a)
        self.reset()

    def _set(self, b, a) -> None:
        b, a = np.atleast_1d(np.asarray(b, dtype=float)), np.atleast_1d(np.asarray(a, dtype=float))
        if a[0] == 0.0 or not (np.all(np.isfinite(b)) and np.all(np.isfinite(a))):
            raise ValueError(f"filter coefficients must be finite with a[0] != 0: b={b}, a={a}")
        order = max(b.size, a.size) - 1
        self.b = np.pad(b, (0, order + 1 - b.size)) / a[0]
        self.a = np.pad(a, (0, order + 1 - a.size)) / a[0]
        self._b, self._a = self.b, self.a

    def __reduce__(self):
        return typed_reduce(self)

    def _set_state(self, state: np.ndarray) -> None:
        self.state = np.ascontiguousarray(state, dtype=float)
        self._state = self.state

    @property
    def order(self) -> int:
        return self.b.size - 1

    def reset(self) -> None:
        """Zero the state (a filter at rest with zero input)."""
        self._set_state(np.zeros((self.order, self.channels)))  # transposed DF II
        self.last_output[:] = 0.0

    def set_coefficients(self, b, a) -> None:
        """New coefficients between two samples, continuing from the last output.

        The state of the new filter is its steady state for the constant input that gives the
        last output, so a retune (a gain change, a notch moved) causes no output jump; unchanged
        coefficients leave the state untouched.
        """
        old_b, old_a = self.b, self.a
        self._set(b, a)
        if np.array_equal(old_b, self.b) and np.array_equal(old_a, self.a):
            return
        dc_gain = self.b.sum() / self.a.sum() if self.a.sum() != 0.0 else 0.0
        last_output = self.last_output
        steady_input = last_output / dc_gain if dc_gain != 0.0 else np.zeros(self.channels)
        steady_output = dc_gain * steady_input
        # In steady state s_i = sum_{j > i} (b_j x - a_j y).
        tail_b = np.cumsum(self.b[:0:-1])[::-1]
        tail_a = np.cumsum(self.a[:0:-1])[::-1]
        self._set_state(np.outer(tail_b, steady_input) - np.outer(tail_a, steady_output))

    def step_into(self, x, y):
        """``y``: one filtered sample of each channel of ``x`` (``filter_step``)."""
        filter_step(self._b, self._a, self._state, self._last_output, x, y)

    def step(self, x: np.ndarray) -> np.ndarray:
        """Filter one sample of each channel (``x`` shape (channels,))."""
        y = np.empty(self.channels)
        self.step_into(np.ascontiguousarray(x, dtype=float), y)
        return y
