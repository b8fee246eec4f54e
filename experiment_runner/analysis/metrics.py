"""Metrics of one recorded run, as pure functions on arrays (SI units in and out).

The functions take plain numpy arrays, so they can be tested on signals with a known answer
and used without the bag reader. ``RunArrays.from_record`` adapts any object with the
``RunRecord`` attribute names (``state_time_ns``, ``position``, ``velocity``,
``applied_force_n``, ``command_time_ns``, ``command_force_n``, ``reference``); times become
seconds from the first state sample. ``summarise_run`` computes everything for one run as a
JSON-serialisable dict; ``analyse_stream`` computes the chunk-friendly part of it from a
sequence of record slices, so a long bag need not fit in memory.
"""
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy import signal

from platform_sim.contract import MOTOR_JOINTS, PITCH, ROLL, SCALE_1, SCALE_2, YAW, X, Y, Z

TRAVEL, YAW_REFERENCE = 0, 1  # columns of the reference (contract.REFERENCE_JOINTS)
MIN_WINDOW_SAMPLES = 64  # below this, filtering and spectra say nothing about a steady state
FILTER_ORDER = 4
WELCH_SEGMENT = 1024
# The closed-loop poles of both controllers lie below 5 Hz (-11, -21 rad/s); the bearing and
# yaw modes, the SMC's switching and the scales' quantum lie far above 20 Hz.
DEFAULT_VIBRATION_BAND_HZ = (20.0, None)  # the convergence tail is not a vibration
DEFAULT_CHATTERING_CUTOFF_HZ = 50.0  # below the 500 Hz Nyquist of a 1 ms command


# ---------------------------------------------------------------- result types


class Vibration(NamedTuple):
    half_peak_to_peak: float  # the paper's "+-" amplitude
    rms: float
    dominant_frequency_hz: float  # nan for a flat signal
    decay_rate_per_s: float  # of the envelope: > 0 decaying, ~0 sustained, < 0 growing


class TrackingError(NamedTuple):
    rms: float
    max_abs: float
    mean: float


class Chattering(NamedTuple):
    high_frequency_energy_fraction: float
    high_pass_rms: float
    reversals_per_s: float


class SyncError(NamedTuple):
    rms: float
    max_abs: float


# ---------------------------------------------------------------- step response


def _after_start(t_s, y, target, start_s):
    """Samples at or after ``start_s``, and the step size measured from the first of them."""
    t_s, y = np.asarray(t_s, float), np.asarray(y, float)
    keep = t_s >= start_s
    if not keep.any():
        raise ValueError(f"no samples at or after start_s = {start_s} s")
    t, y = t_s[keep], y[keep]
    return t, y, target - y[0]


def _nonzero_step(step):
    if step == 0.0:
        raise ValueError("the signal starts on its target: the step size is zero")
    return step


def settling_time(t_s, y, target, *, band_fraction=0.02, band_abs=None, start_s=0.0) -> float:
    """Time from ``start_s`` until ``y`` last enters, and then stays in, the band around target.

    The band is ``band_abs`` (in the unit of y) if given, else ``band_fraction`` of the step,
    the step being ``target - y`` at the first sample at or after ``start_s``. The exit from the
    band is interpolated linearly between the last sample outside and the next one. Returns 0
    if the signal never leaves the band and inf if it is outside at the end of the record.
    """
    t, y, step = _after_start(t_s, y, target, start_s)
    band = band_abs if band_abs is not None else band_fraction * abs(_nonzero_step(step))
    excess = np.abs(y - target) - band  # > 0 outside the band
    outside = np.flatnonzero(excess > 0)
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == len(t) - 1:
        return np.inf
    fraction = excess[last] / (excess[last] - excess[last + 1])
    return float(t[last] + fraction * (t[last + 1] - t[last]) - start_s)


def overshoot(t_s, y, target, *, start_s=0.0) -> float:
    """Largest excursion beyond the target, as a fraction of the step (0 if none)."""
    _, y, step = _after_start(t_s, y, target, start_s)
    beyond = (y - target) * np.sign(_nonzero_step(step))
    return float(max(0.0, beyond.max()) / abs(step))


def _first_crossing(t, progress, level) -> float:
    reached = np.flatnonzero(progress >= level)
    if reached.size == 0:
        return np.inf
    k = reached[0]
    if k == 0:
        return float(t[0])
    fraction = (level - progress[k - 1]) / (progress[k] - progress[k - 1])
    return float(t[k - 1] + fraction * (t[k] - t[k - 1]))


def rise_time(t_s, y, target, *, start_s=0.0, low_fraction=0.1, high_fraction=0.9) -> float:
    """Time between the first crossings of 10 % and 90 % of the step (inf if 90 % is never met).

    Crossings are interpolated linearly between samples.
    """
    t, y, step = _after_start(t_s, y, target, start_s)
    progress = (y - y[0]) / _nonzero_step(step)
    high = _first_crossing(t, progress, high_fraction)
    return high - _first_crossing(t, progress, low_fraction) if np.isfinite(high) else np.inf


# ---------------------------------------------------------------- vibration


def _in_window(t_s, x, window):
    t_s, x = np.asarray(t_s, float), np.asarray(x, float)
    if window is None:
        return t_s, x
    keep = (t_s >= window[0]) & (t_s <= window[1])
    return t_s[keep], x[keep]


def _uniformly_sampled(t_s, x):
    """The series on a uniform grid (filters and spectra assume one); jitter < 1 % is kept."""
    steps = np.diff(t_s)
    period = float(np.median(steps))
    if np.ptp(steps) <= 0.01 * period:
        return t_s, x, period
    grid = t_s[0] + period * np.arange(int(np.floor((t_s[-1] - t_s[0]) / period)) + 1)
    return grid, np.interp(grid, t_s, x), period


def _open_edges(band_hz, sample_rate_hz):
    """(f_lo, f_hi) with None for an open side (None, 0, or at or above Nyquist)."""
    low, high = band_hz
    return (low if low else None), (high if high and high < 0.5 * sample_rate_hz else None)


def _butterworth(band_hz, sample_rate_hz):
    """Second-order sections of a Butterworth filter for (f_lo, f_hi); None: nothing to do."""
    low, high = _open_edges(band_hz, sample_rate_hz)
    if low and high:
        return signal.butter(FILTER_ORDER, (low, high), "bandpass", fs=sample_rate_hz,
                             output="sos")
    if low:
        return signal.butter(FILTER_ORDER, low, "highpass", fs=sample_rate_hz, output="sos")
    if high:
        return signal.butter(FILTER_ORDER, high, "lowpass", fs=sample_rate_hz, output="sos")
    return None


def _filter_guard(band_hz, sample_rate_hz) -> int:
    """Samples at each end of a filtered series where the filter still rings from the end.

    No extension of a finite series continues it smoothly, so a zero-phase filter rings at
    both ends. Three periods of the lowest cut-off cover that ringing (the slowest Butterworth
    pole, damping about 0.38, decays by e^-7 in them); statistics leave these samples out.
    """
    edges = [edge for edge in _open_edges(band_hz, sample_rate_hz) if edge]
    return int(np.ceil(3 * sample_rate_hz / min(edges))) if edges else 0


def _band_limited(x, band_hz, sample_rate_hz):
    """x filtered zero-phase to band_hz, and the slice of it clear of edge ringing.

    The series' linear trend is taken out first (a trend is not a vibration, and it would
    ring at the edges); the ``_filter_guard`` samples at each end are outside the slice.
    """
    sos = _butterworth(band_hz, sample_rate_hz)
    if sos is None:
        return x, slice(None)
    guard = _filter_guard(band_hz, sample_rate_hz)
    if len(x) < 2 * guard + MIN_WINDOW_SAMPLES:
        raise ValueError(f"{len(x)} samples are too few to filter to {band_hz} Hz: "
                         f"{2 * guard + MIN_WINDOW_SAMPLES} needed")
    return signal.sosfiltfilt(sos, signal.detrend(x)), slice(guard, len(x) - guard)


def dominant_frequency(t_s, x) -> float:
    """Frequency of the largest peak of the Hann-windowed spectrum (DC excluded), in Hz.

    The spectrum is zero-padded four times and the peak interpolated by a parabola through
    the log magnitudes of its three bins; the bins of the window's main lobe around DC are
    skipped. Returns nan for a flat signal.
    """
    _, x, period = _uniformly_sampled(np.asarray(t_s, float), np.asarray(x, float))
    x = x - x.mean()
    n_fft = 4 * 2 ** int(np.ceil(np.log2(len(x))))
    magnitude = np.abs(np.fft.rfft(x * np.hanning(len(x)), n_fft))
    dc_lobe = int(np.ceil(2 * n_fft / len(x))) + 1  # the Hann main lobe of the mean
    k = int(np.argmax(magnitude[dc_lobe:])) + dc_lobe
    if magnitude[k] == 0.0:
        return np.nan
    offset = 0.0
    if k + 1 < len(magnitude) and magnitude[k - 1] > 0 and magnitude[k + 1] > 0:
        below, peak, above = np.log(magnitude[k - 1:k + 2])
        offset = 0.5 * (below - above) / (below - 2 * peak + above)
    return float((k + offset) / (n_fft * period))


def _envelope_decay_rate(t, x) -> float:
    """Slope of -log(Hilbert envelope) over the middle 80 % of the window (edges ring)."""
    envelope = np.abs(signal.hilbert(x))
    middle = slice(len(x) // 10, len(x) - len(x) // 10)
    envelope, t = envelope[middle], t[middle]
    if envelope.max() == 0.0:
        return np.nan
    log_envelope = np.log(np.maximum(envelope, 1e-12 * envelope.max()))
    return float(-np.polyfit(t - t[0], log_envelope, 1)[0])


def vibration_amplitude(t_s, x, *, window=None, band_hz=None, detrend="linear") -> Vibration:
    """Steady-state vibration of ``x`` over ``window`` = (t0, t1) s (None: the whole record).

    With ``band_hz`` = (f_lo, f_hi) (None or 0 opens a side) the whole series is first
    band-limited by a zero-phase 4th-order Butterworth filter (``sosfiltfilt``), so that the
    samples around the window, not an invented extension, feed the filter at the window's
    edges; the filter's ringing at the ends of the record (``_filter_guard``: three periods of
    the lowest cut-off) is left out of the window. The windowed signal is then detrended
    (``"linear"``, ``"constant"`` or None: a drift or an offset is not a vibration).
    Returns half the peak-to-peak (the paper's +- amplitude), the RMS, the dominant frequency
    and the decay rate of the Hilbert envelope (1/s), which tells a sustained vibration from a
    decaying one.
    """
    t, x, period = _uniformly_sampled(np.asarray(t_s, float), np.asarray(x, float))
    if band_hz is not None:
        x, kept = _band_limited(x, band_hz, 1.0 / period)
        t, x = t[kept], x[kept]
    t, x = _in_window(t, x, window)
    if len(t) < MIN_WINDOW_SAMPLES:
        raise ValueError(f"{len(t)} samples in the window; at least {MIN_WINDOW_SAMPLES} needed")
    if detrend:
        x = signal.detrend(x, type=detrend)
    return Vibration(half_peak_to_peak=float(0.5 * np.ptp(x)),
                     rms=float(np.sqrt(np.mean(x ** 2))),
                     dominant_frequency_hz=dominant_frequency(t, x),
                     decay_rate_per_s=_envelope_decay_rate(t, x))


# ---------------------------------------------------------------- tracking, sync, phase


def tracking_error_signal(t_s, y, ref_t_s, ref_y):
    """(t, y - ref) on the samples of y from the reference's first time on.

    The reference is interpolated linearly onto t and held after its last point.
    """
    t_s, y = np.asarray(t_s, float), np.asarray(y, float)
    ref_t_s = np.asarray(ref_t_s, float)
    keep = t_s >= ref_t_s[0]
    return t_s[keep], y[keep] - np.interp(t_s[keep], ref_t_s, np.asarray(ref_y, float))


def tracking_error(t_s, y, ref_t_s, ref_y, *, window=None) -> TrackingError:
    """RMS, max |.| and mean of the error y - ref (see ``tracking_error_signal``) in window."""
    _, error = _in_window(*tracking_error_signal(t_s, y, ref_t_s, ref_y), window)
    return TrackingError(rms=float(np.sqrt(np.mean(error ** 2))),
                         max_abs=float(np.max(np.abs(error))), mean=float(np.mean(error)))


def sync_error(scale_1, scale_2, commanded_difference=None) -> SyncError:
    """RMS and max |.| of (scale_1 - scale_2 - commanded_difference): how far the two motor
    scales are out of step beyond what the yaw reference asks (None: no difference asked)."""
    difference = np.asarray(scale_1, float) - np.asarray(scale_2, float)
    if commanded_difference is not None:
        difference = difference - commanded_difference
    return SyncError(rms=float(np.sqrt(np.mean(difference ** 2))),
                     max_abs=float(np.max(np.abs(difference))))


def phase_portrait(t_s, y, target, *, velocity=None):
    """(error, error rate) for a phase portrait: error = y - target (scalar or per sample).

    The rate is ``velocity`` minus the target's rate if the velocity is given, else the
    numerical derivative of the error.
    """
    t_s, y = np.asarray(t_s, float), np.asarray(y, float)
    target = np.broadcast_to(np.asarray(target, float), y.shape)
    error = y - target
    if velocity is None:
        return error, np.gradient(error, t_s)
    return error, np.asarray(velocity, float) - np.gradient(target, t_s)


# ---------------------------------------------------------------- chattering, streaming


def _nonzero_step_signs(x):
    signs = np.sign(np.diff(x))
    return signs[signs != 0]


def _count_sign_changes(signs) -> int:
    return int(np.count_nonzero(signs[1:] != signs[:-1]))


def reversal_count(x) -> int:
    """How often the series reverses direction: sign changes of its first difference, with
    samples that do not move (zero difference) skipped."""
    return _count_sign_changes(_nonzero_step_signs(np.asarray(x, float)))


def chattering(t_s, force, *, cutoff_hz) -> Chattering:
    """How much of a force command is chatter, above ``cutoff_hz`` (Hz), three ways.

    - high-frequency energy fraction: the Welch PSD (mean removed) summed above the cutoff
      over its sum at all frequencies, i.e. the share of the force's variance above it;
    - high-pass RMS (N): RMS of the zero-phase 4th-order Butterworth high-passed force,
      its edge ringing left out (``_filter_guard``);
    - reversals per second: sign changes of the force's first difference (``reversal_count``)
      over the record's duration. A smooth command reverses twice per period of its slowest
      motion; a switching one up to once per sample.
    """
    t_s, force = np.asarray(t_s, float), np.asarray(force, float)
    _, uniform, period = _uniformly_sampled(t_s, force)
    frequencies, psd = signal.welch(uniform, fs=1.0 / period,
                                    nperseg=min(len(uniform), WELCH_SEGMENT))
    total = psd.sum()
    fraction = float(psd[frequencies > cutoff_hz].sum() / total) if total > 0 else 0.0
    high_passed, kept = _band_limited(uniform, (cutoff_hz, None), 1.0 / period)
    high_passed = high_passed[kept]
    return Chattering(high_frequency_energy_fraction=fraction,
                      high_pass_rms=float(np.sqrt(np.mean(high_passed ** 2))),
                      reversals_per_s=reversal_count(force) / float(t_s[-1] - t_s[0]))


class RunningStats:
    """RMS, mean, max |x| and direction reversals of a series that arrives in chunks.

    Feeding the chunks of a series one by one gives the same numbers as the array functions
    on the whole series (reversals across a chunk boundary included).
    """

    def __init__(self) -> None:
        self.count = 0
        self.reversals = 0
        self.max_abs = np.nan
        self._sum = 0.0
        self._sum_of_squares = 0.0
        self._last_value: float | None = None
        self._last_step_sign = 0.0

    def update(self, values) -> None:
        values = np.asarray(values, float).ravel()
        if values.size == 0:
            return
        self.count += values.size
        self._sum += float(values.sum())
        self._sum_of_squares += float(np.dot(values, values))
        self.max_abs = float(np.fmax(self.max_abs, np.max(np.abs(values))))
        history = values if self._last_value is None else np.append(self._last_value, values)
        signs = _nonzero_step_signs(history)
        if self._last_step_sign:
            signs = np.append(self._last_step_sign, signs)
        self.reversals += _count_sign_changes(signs)
        if signs.size:
            self._last_step_sign = float(signs[-1])
        self._last_value = float(values[-1])

    @property
    def mean(self) -> float:
        return self._sum / self.count if self.count else np.nan

    @property
    def rms(self) -> float:
        return float(np.sqrt(self._sum_of_squares / self.count)) if self.count else np.nan


# ---------------------------------------------------------------- run adapter


def _seconds(time_ns, origin_ns) -> np.ndarray:
    """Nanosecond stamps as seconds from origin (subtracting in int64 keeps the precision)."""
    return (np.asarray(time_ns, np.int64) - np.int64(origin_ns)) * 1e-9


@dataclass(frozen=True)
class Reference:
    """The recorded reference, travel (m) and yaw (rad) columns, times in run seconds."""

    t_s: np.ndarray
    position: np.ndarray  # (P, 2)
    velocity: np.ndarray  # (P, 2)

    @classmethod
    def from_record(cls, reference, origin_ns) -> "Reference | None":
        """None when the run has no reference (an open-loop run). Points are put in time
        order (interpolation needs it); velocities that were not sent (missing or NaN) are
        the derivative of the positions."""
        if reference is None or len(reference.time_ns) == 0:
            return None
        order = np.argsort(np.asarray(reference.time_ns, np.int64), kind="stable")
        t_s = _seconds(reference.time_ns, origin_ns)[order]
        position = np.asarray(reference.position, float).reshape(-1, 2)[order]
        velocity = np.asarray(reference.velocity, float).reshape(-1, 2)
        if velocity.shape != position.shape or not np.isfinite(velocity).all():
            velocity = (np.gradient(position, t_s, axis=0) if len(t_s) > 1
                        else np.zeros_like(position))
        else:
            velocity = velocity[order]
        return cls(t_s=t_s, position=position, velocity=velocity)

    def position_at(self, t_s, column) -> np.ndarray:
        return np.interp(t_s, self.t_s, self.position[:, column])

    def velocity_at(self, t_s, column) -> np.ndarray:
        return np.interp(t_s, self.t_s, self.velocity[:, column])

    @property
    def move_start_s(self) -> float:
        """Time of the first travel sample that differs from the first one (the step), or the
        first time if the reference holds still (an initial-condition response)."""
        travel = self.position[:, TRAVEL]
        moved = np.flatnonzero(travel != travel[0])
        return float(self.t_s[moved[0]] if moved.size else self.t_s[0])


@dataclass(frozen=True)
class RunArrays:
    """A run as arrays with times in seconds from its first state sample."""

    t_s: np.ndarray
    position: np.ndarray  # (N, 8), contract.STATE_JOINTS
    velocity: np.ndarray  # (N, 8)
    applied_force_n: np.ndarray  # (N, 2)
    command_t_s: np.ndarray
    command_force_n: np.ndarray  # (M, 2)
    reference: Reference | None

    @classmethod
    def from_record(cls, record) -> "RunArrays":
        """Adapt any object with the RunRecord attribute names (a RunArrays passes through)."""
        if isinstance(record, RunArrays):
            return record
        origin = int(record.state_time_ns[0])
        return cls(t_s=_seconds(record.state_time_ns, origin),
                   position=np.asarray(record.position, float),
                   velocity=np.asarray(record.velocity, float),
                   applied_force_n=np.asarray(record.applied_force_n, float),
                   command_t_s=_seconds(record.command_time_ns, origin),
                   command_force_n=np.asarray(record.command_force_n, float).reshape(-1, 2),
                   reference=Reference.from_record(record.reference, origin))

    def error(self, joint, column):
        """The joint minus its reference column (the joint itself when there is none)."""
        if self.reference is None:
            return self.position[:, joint]
        return self.position[:, joint] - self.reference.position_at(self.t_s, column)


# ---------------------------------------------------------------- one run


def _number(value) -> float | None:
    """A JSON-safe float: None for nan or inf (the dict says why, e.g. ``settled``)."""
    value = float(value)
    return value if np.isfinite(value) else None


def _travel_error(t_s, position, reference: Reference):
    return tracking_error_signal(t_s, position[:, Y], reference.t_s,
                                 reference.position[:, TRAVEL])[1]


def _commanded_scale_difference(t_s, reference: Reference | None, motor_span_m):
    """scale_1 - scale_2 that the yaw reference asks for: y1 - y2 = -(d1 + d2) xi_ref."""
    if motor_span_m is None or reference is None:
        return None
    return -motor_span_m * reference.position_at(t_s, YAW_REFERENCE)


def _travel_metrics(run: RunArrays, band_fraction, band_abs):
    ref = run.reference
    start = max(ref.move_start_s, float(run.t_s[0]))
    target = float(ref.position[-1, TRAVEL])
    y = run.position[:, Y]
    step = target - float(y[run.t_s >= start][0])
    if step == 0.0 and band_abs is None:
        return None  # no step to scale the band by (a cyclic move back to its start)
    band = band_abs if band_abs is not None else band_fraction * abs(step)
    settling = settling_time(run.t_s, y, target, band_abs=band, start_s=start)
    with_step = step != 0.0
    return {"start_s": start, "initial_m": target - step, "target_m": target, "step_m": step,
            "settle_band_m": band, "settled": bool(np.isfinite(settling)),
            "settling_time_s": _number(settling),
            "overshoot_fraction": overshoot(run.t_s, y, target, start_s=start)
            if with_step else None,
            "rise_time_s": _number(rise_time(run.t_s, y, target, start_s=start))
            if with_step else None}


VIBRATION_SIGNALS = {  # name: (joint, reference column or None, unit)
    "x": (X, None, "m"), "y": (Y, TRAVEL, "m"), "z": (Z, None, "m"),
    "roll": (ROLL, None, "rad"), "pitch": (PITCH, None, "rad"), "yaw": (YAW, YAW_REFERENCE, "rad"),
}


def _vibration_window(run: RunArrays, travel, window_s, band_hz):
    """The stated window, else from settling to the end, else the record's final quarter.

    "After settling" needs MIN_WINDOW_SAMPLES clear of the filter's ringing at the end of the
    record; otherwise the run settled too late to show a steady state.
    """
    end = float(run.t_s[-1])
    if window_s is not None:
        return tuple(window_s), "given"
    if travel is not None and travel["settled"]:
        start = travel["start_s"] + travel["settling_time_s"]
        sample_rate = 1.0 / float(np.median(np.diff(run.t_s)))
        guard_s = 0.0 if band_hz is None else _filter_guard(band_hz, sample_rate) / sample_rate
        if np.count_nonzero((run.t_s >= start) & (run.t_s <= end - guard_s)) >= (
                MIN_WINDOW_SAMPLES):
            return (start, end), "after settling"
    final_quarter = (end - 0.25 * (end - float(run.t_s[0])), end)
    return final_quarter, "final quarter of the record (not settled, or settled too late)"


def _vibration_metrics(run: RunArrays, window, band_hz):
    """Per signal, the band-limited vibration and the unfiltered (detrended) half
    peak-to-peak; None if the window is too short for the band."""
    result = {}
    for name, (joint, column, unit) in VIBRATION_SIGNALS.items():
        signal_ = run.position[:, joint] if column is None else run.error(joint, column)
        try:
            vibration = vibration_amplitude(run.t_s, signal_, window=window, band_hz=band_hz)
            unfiltered = vibration_amplitude(run.t_s, signal_, window=window)
        except ValueError:
            return None
        result[name] = {"unit": unit, **{k: _number(v) for k, v in vibration._asdict().items()},
                        "half_peak_to_peak_unfiltered": unfiltered.half_peak_to_peak}
    return result


def run_difference(run, baseline) -> dict:
    """How far a run's travel and yaw are from a baseline run's, on the run's samples within
    the baseline's time span (each run's time counted from its first state sample): RMS and
    max |.| of the differences, and the RMS of the travel difference relative to the
    baseline's travel range (max - min; None if it is 0)."""
    run, baseline = RunArrays.from_record(run), RunArrays.from_record(baseline)
    keep = (run.t_s >= baseline.t_s[0]) & (run.t_s <= baseline.t_s[-1])
    t = run.t_s[keep]

    def difference(joint):
        return run.position[keep, joint] - np.interp(t, baseline.t_s, baseline.position[:, joint])

    travel, yaw = difference(Y), difference(YAW)
    travel_rms = float(np.sqrt(np.mean(travel ** 2)))
    travel_range = float(np.ptp(baseline.position[:, Y]))
    return {"travel_rms_m": travel_rms, "travel_max_abs_m": float(np.max(np.abs(travel))),
            "travel_range_m": travel_range,
            "travel_relative_rms": travel_rms / travel_range if travel_range > 0 else None,
            "yaw_rms_rad": float(np.sqrt(np.mean(yaw ** 2))),
            "yaw_max_abs_rad": float(np.max(np.abs(yaw)))}


def summarise_run(record, *, settle_band_abs_m=None, settle_band_fraction=0.02,
                  vibration_window_s=None, vibration_band_hz=DEFAULT_VIBRATION_BAND_HZ,
                  chattering_cutoff_hz=DEFAULT_CHATTERING_CUTOFF_HZ, motor_span_m=None,
                  baselines: Mapping[str, Any] | None = None) -> dict:
    """Every metric of one run, as a JSON-serialisable dict (SI units; None = undefined).

    - travel: step response of platform_y towards the reference's final value, from the
      reference's first move (``Reference.move_start_s``): settling into the absolute band
      ``settle_band_abs_m`` or ``settle_band_fraction`` of the step, overshoot, 10-90 % rise;
      None without a reference, or when the step is zero and no absolute band is given.
    - vibration: ``vibration_amplitude`` of x, z, roll, pitch and of the travel and yaw errors
      (minus their references) over ``vibration_window_s``, else from settling to the end, else
      over the final quarter of the record; linear detrend, band ``vibration_band_hz``
      (default: above 20 Hz, so that the exponential approach to the target that remains
      after entering a 2 % band is not counted as vibration; the unfiltered half
      peak-to-peak is kept beside it); None if the window is too short for the band.
    - tracking: travel error against the reference over the whole record; steady_state_error_m
      is its mean over the vibration window (a friction dead band shows there).
    - command_force: per motor, RMS, max |.| and ``chattering`` with ``chattering_cutoff_hz``.
    - sync: ``sync_error`` of the scales; the commanded difference is -motor_span_m * yaw_ref
      when ``motor_span_m`` (d1 + d2) is given, else zero.
    - difference_from: ``run_difference`` to each of ``baselines`` ({name: run}).
    """
    run = RunArrays.from_record(record)
    ref = run.reference
    travel = None if ref is None else _travel_metrics(run, settle_band_fraction, settle_band_abs_m)
    window, basis = _vibration_window(run, travel, vibration_window_s, vibration_band_hz)
    sync = sync_error(run.position[:, SCALE_1], run.position[:, SCALE_2],
                      _commanded_scale_difference(run.t_s, ref, motor_span_m))
    return {
        "settings": {"settle_band_abs_m": settle_band_abs_m,
                     "settle_band_fraction": settle_band_fraction,
                     "vibration_band_hz": vibration_band_hz,
                     "chattering_cutoff_hz": chattering_cutoff_hz, "motor_span_m": motor_span_m},
        "duration_s": float(run.t_s[-1] - run.t_s[0]),
        "state_samples": len(run.t_s),
        "sample_period_s": float(np.median(np.diff(run.t_s))),
        "travel": travel,
        "vibration_window_s": list(window),
        "vibration_window_basis": basis,
        "vibration": _vibration_metrics(run, window, vibration_band_hz),
        "tracking": None if ref is None else _tracking_metrics(run, window),
        # None for a record without commands (a recorder that took the state alone)
        "command_force": {motor: _command_force_metrics(run.command_t_s, run.command_force_n[:, k],
                                                        chattering_cutoff_hz)
                          for k, motor in enumerate(MOTOR_JOINTS)}
        if len(run.command_t_s) >= 2 else None,
        "peak_applied_force_n": float(np.max(np.abs(run.applied_force_n))),
        "sync": {"rms_m": sync.rms, "max_abs_m": sync.max_abs},
        "difference_from": {name: run_difference(run, other)
                            for name, other in (baselines or {}).items()},
    }


def _tracking_metrics(run: RunArrays, steady_window) -> dict:
    arrays = (run.t_s, run.position[:, Y], run.reference.t_s, run.reference.position[:, TRAVEL])
    error = tracking_error(*arrays)
    return {"rms_m": error.rms, "max_abs_m": error.max_abs, "mean_m": error.mean,
            "steady_state_error_m": tracking_error(*arrays, window=steady_window).mean}


def _command_force_metrics(t_s, force, cutoff_hz) -> dict:
    chatter = chattering(t_s, force, cutoff_hz=cutoff_hz)
    return {"rms_n": float(np.sqrt(np.mean(force ** 2))),
            "max_abs_n": float(np.max(np.abs(force))),
            "reversals_per_s": chatter.reversals_per_s,
            "high_frequency_energy_fraction": chatter.high_frequency_energy_fraction,
            "high_pass_rms_n": chatter.high_pass_rms}


def analyse_stream(chunks: Iterable[Any], reference, *, motor_span_m=None) -> dict:
    """The chunk-friendly part of ``summarise_run`` from consecutive slices of a record.

    Each chunk has the RunRecord attributes ``state_time_ns``, ``position``,
    ``command_time_ns`` and ``command_force_n`` for a stretch of the run; ``reference`` is the
    whole (small) reference. Returns the ``tracking`` (without steady_state_error_m), ``sync``
    and ``command_force`` (RMS, max |.|, reversals per second) entries of ``summarise_run``,
    computed with ``RunningStats`` instead of on whole arrays.
    """
    tracking, sync = RunningStats(), RunningStats()
    forces = {motor: RunningStats() for motor in MOTOR_JOINTS}
    origin = ref = first_command_s = last_command_s = None
    for chunk in chunks:
        if origin is None:
            origin = int(chunk.state_time_ns[0])
            ref = Reference.from_record(reference, origin)
        t_s = _seconds(chunk.state_time_ns, origin)
        position = np.asarray(chunk.position, float)
        if ref is not None:
            tracking.update(_travel_error(t_s, position, ref))
        commanded = _commanded_scale_difference(t_s, ref, motor_span_m)
        sync.update(position[:, SCALE_1] - position[:, SCALE_2] - (
            0.0 if commanded is None else commanded))
        command_t_s = _seconds(chunk.command_time_ns, origin)
        if command_t_s.size:
            first_command_s = command_t_s[0] if first_command_s is None else first_command_s
            last_command_s = command_t_s[-1]
        command_force = np.asarray(chunk.command_force_n, float).reshape(-1, 2)
        for k, stats in enumerate(forces.values()):
            stats.update(command_force[:, k])
    duration = float(last_command_s - first_command_s)
    tracking_entry = None if ref is None else {
        "rms_m": tracking.rms, "max_abs_m": tracking.max_abs, "mean_m": tracking.mean}
    return {"tracking": tracking_entry,
            "sync": {"rms_m": sync.rms, "max_abs_m": sync.max_abs},
            "command_force": {motor: {"rms_n": stats.rms, "max_abs_n": stats.max_abs,
                                      "reversals_per_s": stats.reversals / duration}
                              for motor, stats in forces.items()}}
