"""Closed-loop frequency responses by sine sweep, as FANUC's SERVO GUIDE measures them.

Velocity loop: a logarithmic sweep added to both motors' velocity commands, the response the
motors' velocities from their scales (differenced, as the drive measures them); position
loop: the sweep added to the position commands, the response the scale positions. Both
common-mode (the travel). The sweep starts and ends at rest, so the full record's DFTs are
those of transients and ``T = Y E* / |E|^2`` holds at every bin with power, at the record's
resolution (Welch segments would blur the low end, where the bandwidth of a slow loop lies);
the Welch coherence of the response with the sweep goes with it (a rough indicator: each
segment of a sweep holds its own band). Read off: the -3 dB bandwidth (both loops have unit
gain at DC) and the resonance peak.
"""
import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy import signal

from experiment_runner.bag.reader import RunRecord
from experiment_runner.experiment import Experiment
from experiment_runner.trajectories import TrajectorySpec
from platform_sim import contract
from servo_controller.laws.excitation import Excitation, ExcitationSignal

LOOPS = {"velocity": "velocity_command", "position": "position_command"}
SWEEP_START_S = 0.1
SETTLE_S = 1.0
COHERENCE_SEGMENTS = 8
"""The coherence is a Welch estimate over this many segments of the record."""
POWER_FLOOR = 1e-4
"""Bins where the sweep's power is below this fraction of its peak carry no estimate."""


def sweep_experiment(base: Experiment, loop: str, f0_hz: float, f1_hz: float,
                     amplitude: float, duration_s: float) -> Experiment:
    """``base`` (a PDF experiment) holding at 0 with a common-mode sweep injected into the
    ``loop`` ("velocity": m/s, or "position": m)."""
    if base.controller != "pdf":
        raise ValueError(f"controller: the sweeps inject into the PDF servo's velocity or"
                         f" position command, not into {base.controller!r}")
    if loop not in LOOPS:
        raise ValueError(f"loop: {loop!r} is not one of {', '.join(LOOPS)}")
    sweep = Excitation(kind="chirp", injection=LOOPS[loop], mode="common", amplitude=amplitude,
                       f0_hz=f0_hz, f1_hz=f1_hz, start_s=SWEEP_START_S, duration_s=duration_s,
                       ramp_s=min(0.1 * duration_s, 2.0 / f0_hz))
    parameters = {k: v for k, v in base.controller_parameters.items()
                  if not k.startswith("excitation")}
    parameters.update({f"excitation.{f.name}": getattr(sweep, f.name)
                       for f in dataclasses.fields(sweep)})
    return base.with_changes(
        name=f"{base.name}_{loop}_sweep", controller_parameters=parameters,
        trajectory=TrajectorySpec(profile="hold",
                                  duration_s=SWEEP_START_S + duration_s + SETTLE_S))


@dataclass(frozen=True)
class ClosedLoopResponse:
    loop: str
    frequency_hz: np.ndarray
    response: np.ndarray  # complex, output per injected unit
    coherence: np.ndarray  # Welch coherence interpolated to frequency_hz

    @property
    def magnitude_db(self) -> np.ndarray:
        return 20.0 * np.log10(np.abs(self.response))

    @property
    def phase_deg(self) -> np.ndarray:
        return np.degrees(np.unwrap(np.angle(self.response)))

    @property
    def bandwidth_hz(self) -> float:
        """Where the gain first falls below -3 dB (both loops have unit gain at DC)."""
        db = self.magnitude_db
        below = np.nonzero(db < -3.0)[0]
        if below.size == 0 or below[0] == 0:
            return float("nan")
        k = below[0]
        fraction = (db[k - 1] + 3.0) / (db[k - 1] - db[k])
        return float(self.frequency_hz[k - 1] * (self.frequency_hz[k]
                                                 / self.frequency_hz[k - 1]) ** fraction)

    @property
    def peak(self) -> tuple[float, float]:
        """(frequency in Hz, gain in dB) of the largest gain: the resonance peak."""
        k = int(np.argmax(self.magnitude_db))
        return float(self.frequency_hz[k]), float(self.magnitude_db[k])

    def summary(self) -> str:
        frequency, gain = self.peak
        peak = ("no resonance peak (the gain falls from the lowest frequency)"
                if frequency == self.frequency_hz[0] else
                f"resonance peak {gain:+.2f} dB at {frequency:.3g} Hz")
        return f"{self.loop} loop: bandwidth (-3 dB) {self.bandwidth_hz:.3g} Hz, {peak}"


def closed_loop_response(record: RunRecord, experiment: Experiment | None = None
                         ) -> ClosedLoopResponse:
    """The closed-loop response of a sweep run (a bag's ``load_run`` or ``run_in_process``)."""
    experiment = experiment or Experiment.from_dict(record.configuration["experiment"])
    sweep = experiment.controller_config().excitation
    loop = next((name for name, point in LOOPS.items() if point == sweep.injection), None)
    if loop is None or sweep.kind != "chirp" or sweep.mode != "common":
        raise ValueError("the run is not a common-mode sweep of the velocity or position"
                         " command")
    period = experiment.period_s
    scales = record.position[:, [contract.SCALE_1, contract.SCALE_2]].mean(axis=1)
    output = (np.diff(scales, prepend=scales[0]) / period if loop == "velocity" else scales)
    injected = ExcitationSignal(sweep).components(record.state_time_ns * 1e-9)[:, 0]
    e, y = np.fft.rfft(injected), np.fft.rfft(output - output[0])
    frequency = np.fft.rfftfreq(injected.size, period)
    power = np.abs(e) ** 2
    band = (power > POWER_FLOOR * power.max()) & (frequency >= sweep.f0_hz) & (
        frequency <= sweep.f1_hz)
    segment = max(256, injected.size // COHERENCE_SEGMENTS)
    welch_frequency, coherence = signal.coherence(injected, output, 1.0 / period,
                                                  nperseg=segment)
    return ClosedLoopResponse(loop, frequency[band], (y * np.conj(e))[band] / power[band],
                              np.interp(frequency[band], welch_frequency, coherence))
