"""Reference moves for the experiments, sampled at the control period (no rclpy).

The paper's 30 mm cyclic motion is a travel from 0 to ``amplitude_m`` and back, repeated; the
profile of each half cycle is chosen by ``shape``: "cycloid" (jerk-bounded at the ends, zero
velocity and acceleration at both ends, the usual choice for a servo test) or "sine"
(y = A (1 - cos(2 pi t / T)) / 2, continuous velocity, acceleration jumps at the start and end).
"step" is a step of ``amplitude_m`` at ``start_s`` (zero reference velocity: the paper's step
response); "hold" keeps the reference at zero (initial-condition responses: the plant starts off
the reference).
"""
from dataclasses import dataclass, field

import numpy as np

from platform_sim.parameter_spec import spec, validate_fields
from servo_controller.reference import SampledTrajectory


@dataclass(frozen=True)
class TrajectorySpec:
    profile: str = field(default="cyclic", metadata=spec(
        "reference: cyclic moves, a step, or holding zero", choices=("cyclic", "step", "hold")))
    shape: str = field(default="cycloid", metadata=spec(
        "cyclic moves: the profile of each half cycle", choices=("cycloid", "sine")))
    amplitude_m: float = field(default=0.03, metadata=spec(
        "travel of the move (cyclic: peak, from 0), or the step size", "m", -0.2, 0.2))
    cycle_period_s: float = field(default=1.0, metadata=spec(
        "cyclic: duration of one out-and-back cycle, dwell excluded", "s", 1e-3, 1000.0))
    cycles: int = field(default=2, metadata=spec("cyclic: number of cycles", "", 1, 100000))
    dwell_s: float = field(default=0.1, metadata=spec(
        "cyclic: rest at each end of a stroke", "s", 0.0, 1000.0))
    start_s: float = field(default=0.05, metadata=spec(
        "time of the start of the first move (or of the step)", "s", 0.0, 1000.0))
    duration_s: float = field(default=0.0, metadata=spec(
        "length of the experiment; 0 = the move's own length plus settle_s", "s", 0.0, 1e6))
    settle_s: float = field(default=0.3, metadata=spec(
        "time after the end of the move, when duration_s is 0", "s", 0.0, 1000.0))

    def __post_init__(self) -> None:
        validate_fields(self)

    @property
    def move_duration_s(self) -> float:
        if self.profile == "cyclic":
            return self.cycles * (self.cycle_period_s + 2 * self.dwell_s)
        return 0.0

    @property
    def total_duration_s(self) -> float:
        return self.duration_s or self.start_s + self.move_duration_s + self.settle_s


def _half_cycle(tau: np.ndarray, shape: str):
    """Normalised rise 0 -> 1 over tau in [0, 1]: (s, ds/dtau, d2s/dtau2)."""
    if shape == "cycloid":
        w = 2 * np.pi
        return (tau - np.sin(w * tau) / w, 1 - np.cos(w * tau), w * np.sin(w * tau))
    w = np.pi
    return ((1 - np.cos(w * tau)) / 2, w * np.sin(w * tau) / 2, w * w * np.cos(w * tau) / 2)


def sample(trajectory: TrajectorySpec, period_s: float) -> SampledTrajectory:
    """The reference at every control period of the experiment (travel; yaw reference 0)."""
    period_ns = round(period_s * 1e9)
    steps = int(round(trajectory.total_duration_s / period_s))
    time_ns = np.arange(steps + 1, dtype=np.int64) * period_ns
    t = time_ns / 1e9
    y = np.zeros_like(t)
    v = np.zeros_like(t)
    a = np.zeros_like(t)
    if trajectory.profile == "step":
        y[t >= trajectory.start_s] = trajectory.amplitude_m
    elif trajectory.profile == "cyclic":
        half = trajectory.cycle_period_s / 2
        stroke = half + trajectory.dwell_s  # one stroke: a move, then a dwell
        local = t - trajectory.start_s
        active = (local >= 0) & (local < trajectory.move_duration_s)
        index = np.floor(np.where(active, local, 0) / stroke).astype(int)
        in_stroke = np.where(active, local - index * stroke, 0)
        moving = active & (in_stroke < half)
        tau = np.clip(in_stroke / half, 0, 1)
        s, ds, dds = _half_cycle(tau, trajectory.shape)
        outward = index % 2 == 0
        amp = trajectory.amplitude_m
        y = np.where(active, np.where(outward, amp * np.where(moving, s, 1.0),
                                      amp * (1 - np.where(moving, s, 1.0))), 0.0)
        sign = np.where(outward, 1.0, -1.0)
        v = np.where(moving, sign * amp * ds / half, 0.0)
        a = np.where(moving, sign * amp * dds / half**2, 0.0)
    zeros = np.zeros_like(t)
    return SampledTrajectory(time_ns=time_ns, position=np.column_stack([y, zeros]),
                             velocity=np.column_stack([v, zeros]),
                             acceleration=np.column_stack([a, zeros]))
