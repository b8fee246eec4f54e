"""Disturbance inputs: the machine base's vibration and the process (grinding) force.

Both are deterministic functions of time (seeded randomness only), evaluated by the sampled
model at each substep's middle and held over the substep, so that any run is reproducible bit
for bit and needs no state. The high-fidelity model takes all six components; the analytical
model takes the travel component ``F_tool_y - m a_base_y`` only.
"""
from dataclasses import dataclass, field

import numpy as np

from platform_sim.contract import AXIS_NAMES
from platform_sim.parameter_spec import spec, validate_fields


@dataclass(frozen=True)
class Disturbances:
    """Base acceleration (band-limited random plus sines) and the process force at the tool.

    Notes
    -----
    Random base vibration, per axis: a random-phase multisine of ``base_random_components``
    lines at seeded random frequencies, uniform in ``[low, high]`` Hz, each of amplitude
    ``rms sqrt(2 / N)``, so that its RMS is ``base_random_rms_*`` and its spectrum is flat in
    the band (in expectation) and empty outside. Unlike filtered white noise it is band-limited
    exactly and can be evaluated at any time without state.

    Sines: ``sum_k A_k sin(2 pi f_k t)`` along ``base_sine_axis``.

    Process force at the tool point, per axis: ``F + A sin(2 pi f t)`` (N); a grinding wheel's
    force is mostly a constant normal and tangential part plus a component at the wheel's
    rotation or its harmonics.
    """

    seed: int = field(default=0, metadata=spec(
        "seed of the random base vibration's frequencies and phases", low=0))
    base_random_rms_x_m_s2: float = field(default=0.0, metadata=spec(
        "RMS of the base's random acceleration along x", unit="m/s^2", low=0.0, high=1e3))
    base_random_rms_y_m_s2: float = field(default=0.0, metadata=spec(
        "RMS of the base's random acceleration along y", unit="m/s^2", low=0.0, high=1e3))
    base_random_rms_z_m_s2: float = field(default=0.0, metadata=spec(
        "RMS of the base's random acceleration along z", unit="m/s^2", low=0.0, high=1e3))
    base_random_low_hz: float = field(default=10.0, metadata=spec(
        "lower edge of the random base vibration's band", unit="Hz", low=0.0, high=1e5))
    base_random_high_hz: float = field(default=500.0, metadata=spec(
        "upper edge of the random base vibration's band", unit="Hz", low=0.0, high=1e5))
    base_random_components: int = field(default=64, metadata=spec(
        "number of sine lines of the random base vibration", low=1, high=4096))
    base_sine_axis: str = field(default="vertical", metadata=spec(
        "axis of the base's sinusoidal acceleration (x, y, z of the frame)", choices=AXIS_NAMES))
    # One line of zero amplitude by default: a ROS parameter cannot hold an empty array (it
    # would be left unset, and a `ros2 param dump` would lose it).
    base_sine_frequencies_hz: tuple[float, ...] = field(default=(50.0,), metadata=spec(
        "frequencies of the base's sinusoidal acceleration", unit="Hz", low=0.0, high=1e5))
    base_sine_amplitudes_m_s2: tuple[float, ...] = field(default=(0.0,), metadata=spec(
        "amplitudes of the base's sinusoidal acceleration, one per frequency", unit="m/s^2",
        low=0.0, high=1e3))
    process_force_x_n: float = field(default=0.0, metadata=spec(
        "constant process force at the tool along x", unit="N", low=-1e4, high=1e4))
    process_force_y_n: float = field(default=0.0, metadata=spec(
        "constant process force at the tool along y (the travel)", unit="N", low=-1e4,
        high=1e4))
    process_force_z_n: float = field(default=0.0, metadata=spec(
        "constant process force at the tool along z", unit="N", low=-1e4, high=1e4))
    process_force_amplitude_x_n: float = field(default=0.0, metadata=spec(
        "amplitude of the process force's sinusoidal part along x", unit="N", low=0.0,
        high=1e4))
    process_force_amplitude_y_n: float = field(default=0.0, metadata=spec(
        "amplitude of the process force's sinusoidal part along y", unit="N", low=0.0,
        high=1e4))
    process_force_amplitude_z_n: float = field(default=0.0, metadata=spec(
        "amplitude of the process force's sinusoidal part along z", unit="N", low=0.0,
        high=1e4))
    process_force_frequency_hz: float = field(default=0.0, metadata=spec(
        "frequency of the process force's sinusoidal part", unit="Hz", low=0.0, high=1e5))

    def __post_init__(self) -> None:
        validate_fields(self)
        if self.base_random_high_hz < self.base_random_low_hz:
            raise ValueError(f"base_random_high_hz: {self.base_random_high_hz} is below"
                             f" base_random_low_hz {self.base_random_low_hz}")
        if len(self.base_sine_frequencies_hz) != len(self.base_sine_amplitudes_m_s2):
            raise ValueError(f"base_sine_amplitudes_m_s2: {len(self.base_sine_amplitudes_m_s2)}"
                             f" amplitudes for {len(self.base_sine_frequencies_hz)} frequencies")
        rng = np.random.default_rng(self.seed)
        n = self.base_random_components
        rms = np.array([self.base_random_rms_x_m_s2, self.base_random_rms_y_m_s2,
                        self.base_random_rms_z_m_s2])
        random_omega = 2 * np.pi * rng.uniform(self.base_random_low_hz, self.base_random_high_hz,
                                               (3, n))
        random_phase = rng.uniform(0.0, 2 * np.pi, (3, n))
        axis = AXIS_NAMES.index(self.base_sine_axis)
        sine_count = len(self.base_sine_frequencies_hz)
        # All base lines as one table: axis, angular frequency, phase, amplitude.
        lines_axis = np.concatenate([np.repeat(np.arange(3), n), np.full(sine_count, axis)])
        lines_omega = np.concatenate([random_omega.ravel(),
                                      2 * np.pi * np.array(self.base_sine_frequencies_hz)])
        lines_phase = np.concatenate([random_phase.ravel(), np.zeros(sine_count)])
        lines_amplitude = np.concatenate([np.repeat(rms * np.sqrt(2.0 / n), n),
                                          np.array(self.base_sine_amplitudes_m_s2)])
        active = lines_amplitude > 0.0
        lines_to_axes = np.zeros((int(active.sum()), 3))
        lines_to_axes[np.arange(int(active.sum())), lines_axis[active]] = lines_amplitude[active]
        object.__setattr__(self, "_base_lines", (lines_omega[active], lines_phase[active],
                                                 lines_to_axes))

    @property
    def process_force_constant_n(self) -> np.ndarray:
        return np.array([self.process_force_x_n, self.process_force_y_n, self.process_force_z_n])

    @property
    def process_force_amplitude_n(self) -> np.ndarray:
        return np.array([self.process_force_amplitude_x_n, self.process_force_amplitude_y_n,
                         self.process_force_amplitude_z_n])

    @property
    def is_zero(self) -> bool:
        """No disturbance at all: the sampled model can skip evaluating it."""
        return (self._base_lines[2].size == 0 and not np.any(self.process_force_constant_n)
                and not np.any(self.process_force_amplitude_n))

    @property
    def max_frequency_hz(self) -> float:
        """The highest frequency present (0 for constant or no disturbances)."""
        omega = self._base_lines[0]
        frequencies = [float(omega.max()) / (2 * np.pi)] if omega.size else []
        if np.any(self.process_force_amplitude_n):
            frequencies.append(self.process_force_frequency_hz)
        return max(frequencies, default=0.0)

    def base_acceleration(self, t_s: np.ndarray) -> np.ndarray:
        """Base acceleration (k, 3) in m/s^2 at the times t_s (k,)."""
        omega, phase, to_axes = self._base_lines
        return np.sin(np.outer(t_s, omega) + phase) @ to_axes

    def process_force(self, t_s: np.ndarray) -> np.ndarray:
        """Process force at the tool point (k, 3) in N at the times t_s (k,)."""
        wave = np.sin(2 * np.pi * self.process_force_frequency_hz * np.asarray(t_s))
        return self.process_force_constant_n + np.outer(wave, self.process_force_amplitude_n)

    def inputs(self, t_s: np.ndarray) -> np.ndarray:
        """The models' disturbance vector ``[F_tool (3), a_base (3)]`` (k, 6) at t_s (k,)."""
        return np.hstack([self.process_force(t_s), self.base_acceleration(t_s)])
