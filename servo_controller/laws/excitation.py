"""Test signals a control law injects: log chirps and random-phase multisines, per motor.

An identification or frequency-response experiment needs a known signal inside the closed
loop (notes section 4: what SERVO GUIDE offers). The laws evaluate it from the measurement's
``time_ns``, so it needs no clock and no state, a graph run and an in-process run inject the
same numbers, and the analysis can regenerate it from the configuration a bag carries.

Per motor the signal is ``[c - d, c + d]``: c the common-mode part (travel), d the
differential part (yaw: motor 1 at -d1, motor 2 at +d2).
"""
from dataclasses import dataclass, field

import numpy as np

from platform_sim.parameter_spec import spec, validate_fields

EXCITATION_KINDS = ("none", "chirp", "multisine")
EXCITATION_MODES = ("common", "differential", "both", "sequential")
INJECTION_POINTS = ("force", "velocity_command", "position_command")
PEAK_GRID_SAMPLES_PER_CYCLE = 16
"""The multisine is scaled to its peak on a grid of this many samples per cycle of its highest
line: the peak between grid points exceeds it by at most ``1 - cos(pi / 16)``, 2 %."""


@dataclass(frozen=True)
class Excitation:
    """An injected test signal (off by default).

    Notes
    -----
    ``chirp``: ``sin(phi(t))`` with the instantaneous frequency ``f0 (f1/f0)^(t/D)`` (a
    logarithmic sweep over the duration D, equal time per octave). ``multisine``: the lines
    ``k / P`` (P = ``multisine_period_s``) between f0 and f1, ``multisine_lines`` of them
    log-spaced, with seeded random phases, periodic in P so that an analysis over whole
    periods has no leakage. ``mode``: ``common`` c only, ``differential`` d only, ``both``
    c and d at once with half the amplitude each (the chirp's d sweeps down while c sweeps
    up; the multisine's c and d take alternate lines, so they are orthogonal over a period),
    ``sequential`` c over the first half of the duration, then d over the second, each at the
    full amplitude (each half a sweep of its own; the travel's friction is then identified
    without the yaw vibration, which makes the rails slide back and forth at every travel
    reversal). ``|signal| <= amplitude`` per motor. A raised-cosine ramp of ``ramp_s`` fades
    each part in and out; the signal is zero outside ``[start_s, start_s + duration_s]``.
    """

    kind: str = field(default="none", metadata=spec(
        "injected test signal: none, a logarithmic chirp or a random-phase multisine",
        choices=EXCITATION_KINDS))
    injection: str = field(default="force", metadata=spec(
        "where it is added: the force command (N), the velocity command (m/s, PDF only) or"
        " the position command (m, PDF only)", choices=INJECTION_POINTS))
    mode: str = field(default="common", metadata=spec(
        "common (same sign on both motors: travel), differential (opposite: yaw) or both",
        choices=EXCITATION_MODES))
    amplitude: float = field(default=0.0, metadata=spec(
        "peak per motor, in the unit of the injection point (N, m/s or m)", low=0.0, high=1e4))
    f0_hz: float = field(default=1.0, metadata=spec(
        "start frequency of the chirp, lowest line of the multisine", unit="Hz", low=1e-3,
        high=1e6))
    f1_hz: float = field(default=100.0, metadata=spec(
        "end frequency of the chirp, highest line of the multisine", unit="Hz", low=1e-3,
        high=1e6))
    start_s: float = field(default=0.0, metadata=spec(
        "time at which the signal starts", unit="s", low=0.0, high=1e6))
    duration_s: float = field(default=1.0, metadata=spec(
        "length of the signal (the chirp's sweep time)", unit="s", low=1e-6, high=1e6))
    ramp_s: float = field(default=0.0, metadata=spec(
        "raised-cosine fade-in and fade-out time", unit="s", low=0.0, high=1e6))
    multisine_period_s: float = field(default=1.0, metadata=spec(
        "multisine period P: the lines are multiples of 1/P", unit="s", low=1e-3, high=1e4))
    multisine_lines: int = field(default=64, metadata=spec(
        "number of multisine lines (fewer if f0..f1 holds fewer multiples of 1/P)", low=1,
        high=100000))
    seed: int = field(default=0, metadata=spec(
        "seed of the multisine's random phases", low=0, high=2**31 - 1))

    def __post_init__(self) -> None:
        validate_fields(self)
        if self.f1_hz < self.f0_hz:
            raise ValueError(f"f1_hz: {self.f1_hz} Hz is below f0_hz {self.f0_hz} Hz")
        if 2.0 * self.ramp_s > self.part_duration_s:
            raise ValueError(f"ramp_s: two ramps of {self.ramp_s} s do not fit in a part of"
                             f" {self.part_duration_s} s")
        if self.kind == "multisine" and int(np.floor(self.f1_hz * self.multisine_period_s)) < (
                int(np.ceil(self.f0_hz * self.multisine_period_s))):
            raise ValueError(f"multisine_period_s: no multiple of 1/{self.multisine_period_s} s"
                             f" lies in [{self.f0_hz}, {self.f1_hz}] Hz")

    @property
    def is_active(self) -> bool:
        return self.kind != "none" and self.amplitude > 0.0

    @property
    def parts(self) -> tuple[int, ...]:
        """The parts the signal has: 0 the common, 1 the differential."""
        return {"common": (0,), "differential": (1,)}.get(self.mode, (0, 1))

    @property
    def part_duration_s(self) -> float:
        return self.duration_s / 2.0 if self.mode == "sequential" else self.duration_s

    def part_window_s(self, part: int) -> tuple[float, float]:
        """(start, end) time of the common (0) or differential (1) part, absolute."""
        start = self.start_s + (part * self.part_duration_s if self.mode == "sequential"
                                else 0.0)
        return start, start + self.part_duration_s


def _log_sweep_phase(t: np.ndarray, f_start: float, f_end: float, duration: float) -> np.ndarray:
    """``2 pi int_0^t f`` for ``f = f_start (f_end / f_start)^(t / D)`` (rad)."""
    if np.isclose(f_start, f_end):
        return 2.0 * np.pi * f_start * t
    rate = duration / np.log(f_end / f_start)
    return 2.0 * np.pi * f_start * rate * np.expm1(t / rate)


def multisine_lines_hz(params: Excitation) -> np.ndarray:
    """The multisine's line frequencies (Hz), ascending: log-spaced multiples of 1/P."""
    period = params.multisine_period_s
    low, high = int(np.ceil(params.f0_hz * period)), int(np.floor(params.f1_hz * period))
    harmonics = np.unique(np.round(np.geomspace(low, high, params.multisine_lines)).astype(int))
    return harmonics / period


class ExcitationSignal:
    """Evaluates an ``Excitation`` at any time: per motor, or as its common/differential parts."""

    def __init__(self, params: Excitation):
        self.params = params
        if params.kind == "multisine":
            lines = multisine_lines_hz(params)
            phases = np.random.default_rng(params.seed).uniform(0.0, 2.0 * np.pi, lines.size)
            # both: c and d on alternate lines (a single line goes to c); else all lines each
            owner = np.arange(lines.size) % 2 if params.mode == "both" else None
            self._lines = [(lines, phases) if owner is None else
                           (lines[owner == part], phases[owner == part]) for part in (0, 1)]
            grid = np.arange(round(PEAK_GRID_SAMPLES_PER_CYCLE * lines[-1]
                                   * params.multisine_period_s)) / (
                PEAK_GRID_SAMPLES_PER_CYCLE * lines[-1])
            self._scale = [1.0 / np.max(np.abs(self._sum_of_lines(grid, part)))
                           if self._lines[part][0].size else 0.0 for part in (0, 1)]

    def part_lines_hz(self, part: int) -> np.ndarray:
        """The multisine lines (Hz) of the common (0) or the differential (1) part."""
        if self.params.kind != "multisine":
            raise ValueError(f"kind: a {self.params.kind!r} excitation has no lines")
        return self._lines[part][0]

    def _sum_of_lines(self, t: np.ndarray, part: int) -> np.ndarray:
        frequencies, phases = self._lines[part]
        return np.cos(2.0 * np.pi * np.multiply.outer(t, frequencies) + phases).sum(axis=-1)

    def _envelope(self, tau: np.ndarray) -> np.ndarray:
        """1 inside a part, raised-cosine ramps at its ends, 0 outside (tau from its start)."""
        p = self.params
        length = p.part_duration_s
        inside = (tau >= 0.0) & (tau <= length)
        if p.ramp_s <= 0.0:
            return inside.astype(float)
        edge = np.clip(np.minimum(tau, length - tau) / p.ramp_s, 0.0, 1.0)
        return np.where(inside, 0.5 - 0.5 * np.cos(np.pi * edge), 0.0)

    def components(self, time_s) -> np.ndarray:
        """(..., 2): the common part c and the differential part d at ``time_s``."""
        p = self.params
        t = np.asarray(time_s, dtype=float)
        out = np.zeros(t.shape + (2,))
        if not p.is_active:
            return out
        share = p.amplitude / 2.0 if p.mode == "both" else p.amplitude
        length = p.part_duration_s
        for part in p.parts:
            tau = t - p.part_window_s(part)[0]
            clipped = np.clip(tau, 0.0, length)
            if p.kind == "chirp":
                ends = (p.f1_hz, p.f0_hz) if part == 1 and p.mode == "both" else (p.f0_hz,
                                                                                 p.f1_hz)
                wave = np.sin(_log_sweep_phase(clipped, *ends, length))
            else:
                wave = self._scale[part] * self._sum_of_lines(clipped, part)
            out[..., part] = share * self._envelope(tau) * wave
        return out

    def per_motor(self, time_ns: int) -> np.ndarray:
        """(2,): the signal on motor 1 and motor 2, ``[c - d, c + d]``, at ``time_ns``."""
        common, differential = self.components(time_ns * 1e-9)
        return np.array([common - differential, common + differential])
