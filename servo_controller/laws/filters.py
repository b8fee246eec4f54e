"""Force-command filters of a digital servo: first-order low-pass and biquad notch.

Each filter has a continuous prototype (used by the linear analysis) and its discrete twin by
the bilinear transform with the critical frequency prewarped, so that the discrete filter's gain
at the cutoff (low-pass) or at the centre (notch) is exactly the prototype's there.
"""
import numpy as np
from scipy import signal

from platform_sim._kernels import filter_step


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
    return signal.bilinear(*low_pass_prototype(prewarped_hz(cutoff_hz, period_s)),
                           fs=1.0 / period_s)


def discrete_notch(centre_hz: float, q: float, depth_db: float,
                   period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """z-domain (b, a) of the notch, bilinear with the centre prewarped."""
    _check_below_nyquist("notch centre", centre_hz, period_s)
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
    Each sample is ``filter_step``'s, which the in-process loop calls too.
    """

    def __init__(self, b, a, channels: int = 2):
        self.channels = channels
        self.last_output = np.zeros(channels)
        self._set(b, a)
        self.reset()

    def _set(self, b, a) -> None:
        b, a = np.atleast_1d(np.asarray(b, dtype=float)), np.atleast_1d(np.asarray(a, dtype=float))
        if a[0] == 0.0 or not (np.all(np.isfinite(b)) and np.all(np.isfinite(a))):
            raise ValueError(f"filter coefficients must be finite with a[0] != 0: b={b}, a={a}")
        order = max(b.size, a.size) - 1
        self.b = np.pad(b, (0, order + 1 - b.size)) / a[0]
        self.a = np.pad(a, (0, order + 1 - a.size)) / a[0]

    @property
    def order(self) -> int:
        return self.b.size - 1

    @property
    def kernel_arguments(self) -> tuple[np.ndarray, ...]:
        """The first arguments of ``filter_step``: coefficients, state, last output."""
        return self.b, self.a, self.state, self.last_output

    def reset(self) -> None:
        """Zero the state (a filter at rest with zero input)."""
        self.state = np.zeros((self.order, self.channels))  # transposed DF II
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
        self.state = np.outer(tail_b, steady_input) - np.outer(tail_a, steady_output)

    def step(self, x: np.ndarray) -> np.ndarray:
        """Filter one sample of each channel (``x`` shape (channels,))."""
        y = np.empty(self.channels)
        filter_step(*self.kernel_arguments, np.ascontiguousarray(x, dtype=float), y)
        return y
