"""The emulated machine: a platform model plus its two servo drives, stepped one control period
at a time. The plant node and the in-process runner both drive this class; it has no clock and
no randomness of its own, so the same commands give bit-identical measurements.
"""
import math

import cython
import numpy as np
from cython.cimports.libc.math import copysign, fabs, floor, fmod, isfinite

from platform_sim.contract import SCALE_1, SCALE_2, STATE_JOINTS, PlatformMeasurement, Y
from platform_sim.model.analytical import AnalyticalPlatform
from platform_sim.model.disturbances import Disturbances
from platform_sim.model.high_fidelity import HighFidelityPlatform
from platform_sim.model.integrator import PiecewiseExactIntegrator

if cython.compiled:  # at C level (integrator.pxd)
    from cython.cimports.platform_sim.model.integrator import apply_map
else:
    from platform_sim.model.integrator import apply_map
from platform_sim.model.parameters import DriveParameters, PlatformParameters

FIDELITIES = ("analytical", "high_fidelity")
NO_FORCE = (0.0, 0.0)

MAX_SUBSTEP_S = 1e-3
"""Longest substep without disturbances: the default substep count is ``ceil(period / this)``.

With the exact sliding maps and the kink corrections the integrator's error against scipy's
LSODA (rtol 1e-10, atol 1e-13) stays below 1e-10 m over 1 s at one 1 ms substep of 8 cells
for both models (tests/plant/test_integrator_accuracy.py), so accuracy does not ask for more;
stick/slip events are located within their cell to rounding, whatever its length."""

DISTURBANCE_SAMPLES_PER_CYCLE = 16
"""Disturbances are sampled at substep middles and held: at 16 samples per cycle of their
highest frequency the held input's amplitude error, ``1 - sinc(pi f h)``, is below 0.7 %."""


MEASURED, NON_FINITE, BEYOND_TRAVEL, UNCOMMON = 0, 1, 2, 3
"""What a period reports: its measurement; a state that is not finite, or beyond the travel
limit (the machine faults); a period the common case does not cover (nothing done).

``measure`` takes the measurement of the state (the scales rounded half to even to the
resolution); ``period_commands`` the forces acting before and after the period's switch and
the clipped command; ``common_machine_period`` is ``advance`` in the common case (no
disturbance: the integrator's ``CommonPeriod``), all or nothing. They are typed by
``machine.pxd`` and compiled with the integrator's."""


def round_half_even(x):
    """``x`` rounded to an integer, halves to even, a zero with the sign of ``x`` (C's
    nearbyint in the default rounding mode), written out so that the compiled and the
    interpreted module agree."""
    whole = floor(x)
    rest = x - whole
    if rest > 0.5 or (rest == 0.5 and fmod(whole, 2.0) != 0.0):
        whole += 1.0
    return copysign(whole, x) if whole == 0.0 else whole


class Measure:
    """What ``measure`` needs besides the state: the output matrix (positions then velocities),
    the travel limit and the scales' resolution."""

    def __init__(self, output, travel_limit_m, resolution_m):
        if not (output.shape[0] >= 2 * (SCALE_2 + 1) and output.shape[0] % 2 == 0):
            raise ValueError("the output matrix does not fit the state's joints")
        self.output, self.travel_limit_m, self.resolution_m = output, travel_limit_m, resolution_m

    @cython.locals(i=cython.Py_ssize_t, total=cython.double)
    def measure(self, w, n, out):
        """``out``: the measurement of ``w[:n]`` (the scales rounded half to even to the
        resolution); its status."""
        if not (self.output.shape[1] == n <= w.shape[0] and out.shape[0] == self.output.shape[0]):
            raise ValueError("measure: w and out do not fit the output")
        total = 0.0
        for i in range(n):
            total += w[i]
        if not isfinite(total):
            return NON_FINITE
        apply_map(self.output, w, out)
        if fabs(out[Y]) > self.travel_limit_m:
            return BEYOND_TRAVEL
        out[SCALE_1] = round_half_even(out[SCALE_1] / self.resolution_m) * self.resolution_m
        out[SCALE_2] = round_half_even(out[SCALE_2] / self.resolution_m) * self.resolution_m
        return MEASURED


def period_commands(f1, f2, limit_n, sent, delayed):
    """The forces acting before the switch and after it, and the clipped command:
    ``(before_1, before_2, after_1, after_2, clipped_1, clipped_2)``; ``sent``: the last two
    clipped commands (2, 2), newest first."""
    f1 = -limit_n if -limit_n > f1 else f1
    f2 = -limit_n if -limit_n > f2 else f2
    clipped_1 = limit_n if limit_n < f1 else f1
    clipped_2 = limit_n if limit_n < f2 else f2
    if delayed:
        return sent[1, 0], sent[1, 1], sent[0, 0], sent[0, 1], clipped_1, clipped_2
    return sent[0, 0], sent[0, 1], clipped_1, clipped_2, clipped_1, clipped_2


def common_machine_period(f1, f2, limit_n, sent, delayed, period, measurement, out):
    """``EmulatedMachine.advance`` in the common case: UNCOMMON (nothing changed), or the
    period taken (``period``: the integrator's CommonPeriod) and what ``measure`` reports."""
    before_1, before_2, after_1, after_2, clipped_1, clipped_2 = period_commands(
        f1, f2, limit_n, sent, delayed)
    if not period.advance(before_1, before_2, after_1, after_2):
        return UNCOMMON
    sent[1, 0], sent[1, 1] = sent[0, 0], sent[0, 1]
    sent[0, 0], sent[0, 1] = clipped_1, clipped_2
    return measurement.measure(period.work, period.n, out)


class PlantFault(RuntimeError):  # noqa: N818 (the contract's name)
    """The plant's state left its valid set (non-finite, or beyond the travel limits)."""


class EmulatedMachine:
    """A platform model (``fidelity``) with force-limited, lagged drives and quantised scales.

    Notes
    -----
    Per period k (length T, ``period_ns`` exactly): the command passed to ``advance`` is
    clipped to ``+-force_limit_n``; it acts from ``computation_delay_s`` after the period's
    start (up to two periods later, ``DriveParameters.split_delay``) until the next one takes
    over, so the machine holds the last two commands (zero after ``reset``); the current loop
    lags the acting command with ``tau F' = F_cmd - F``. The returned measurement is taken
    at the end of the period,
    ``t = (k + 1) T``: positions and velocities in contract.STATE_JOINTS order, the scales
    ``y + x_s yaw - z_s roll`` at the motors' x (``x_s = -d1, +d2``) and the scales' height
    z_s, rounded (half to even) to the scale resolution; the scale velocities are the true
    ones. The analytical fidelity has no x, z, roll or pitch: they read 0.
    """

    def __init__(self, fidelity: str, platform: PlatformParameters, drive: DriveParameters,
                 period_s: float, substeps: int | None = None,
                 disturbances: Disturbances | None = None):
        if fidelity not in FIDELITIES:
            raise ValueError(f"fidelity: {fidelity!r} is not one of {', '.join(FIDELITIES)}")
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s: must be a positive finite time, got {period_s}")
        self.fidelity, self.period_s = fidelity, period_s
        self.period_ns = round(period_s * 1e9)
        self._requested_substeps = substeps
        self._build(platform, drive, disturbances)
        self.reset()

    def _build(self, platform: PlatformParameters, drive: DriveParameters,
               disturbances: Disturbances | None) -> None:
        """Model and integrator for these parameters (ValueError before any change)."""
        delay_periods, switch_s = drive.split_delay(self.period_s)
        if disturbances is not None and disturbances.is_zero:
            disturbances = None
        substeps = self._requested_substeps or self.default_substeps(self.period_s, disturbances)
        model = (AnalyticalPlatform(platform) if self.fidelity == "analytical"
                 else HighFidelityPlatform(platform))
        integrator = PiecewiseExactIntegrator(
            model.linear_plant, drive.current_loop_time_constant_s, self.period_s, substeps,
            switch_s)
        self.platform, self.drive, self.model, self.integrator = platform, drive, model, integrator
        self._delay_periods = delay_periods
        self.substeps = substeps
        self.disturbances = disturbances
        self._substep_middles_s = (np.arange(substeps) + 0.5) * (self.period_s / substeps)
        self._force_limit_n = float(drive.force_limit_n)
        self._travel_limit_m = float(platform.travel_limit_m)
        self._measure = Measure(integrator.output, self._travel_limit_m,
                                float(drive.scale_resolution_m))

    def reconfigure(self, platform: PlatformParameters, drive: DriveParameters,
                    disturbances: Disturbances | None = None) -> None:
        """New platform, drive and disturbance parameters from the next period on.

        The state (friction contacts stuck or sliding included), the step and the commands
        sent carry over, so a live parameter change acts like a change of the machine between
        two periods (a new delay: the commands really sent act by it). ValueError, and the
        machine unchanged, if the new set does not fit (a delay longer than two periods, a
        travel limit the platform is already beyond).
        """
        state, stuck = self.integrator.state.copy(), list(self.integrator.stuck)
        travel = float(self._measurement.position[Y])
        if abs(travel) > platform.travel_limit_m:
            raise ValueError(f"travel_limit_m: the platform is at {travel:.6g} m, beyond"
                             f" +-{platform.travel_limit_m} m")
        self._build(platform, drive, disturbances)
        self.integrator.reset(state, stuck)

    @staticmethod
    def default_substeps(period_s: float, disturbances: Disturbances | None) -> int:
        """``ceil(period / MAX_SUBSTEP_S)``, or more to sample the disturbances' band."""
        shortest_s = MAX_SUBSTEP_S
        if disturbances is not None and disturbances.max_frequency_hz > 0.0:
            shortest_s = min(shortest_s, 1.0 / (DISTURBANCE_SAMPLES_PER_CYCLE
                                                * disturbances.max_frequency_hz))
        return max(1, math.ceil(period_s / shortest_s - 1e-9))

    def reset(self, initial_position: dict[str, float] | None = None,
              initial_velocity: dict[str, float] | None = None) -> PlatformMeasurement:
        """Back to step 0 at rest (or at the given joint positions and velocities), no fault.

        Keys are platform joints of contract.STATE_JOINTS (not the scales); the analytical
        fidelity takes platform_y and platform_yaw only. Returns the measurement at t = 0.
        """
        state = np.zeros(self.integrator.n_states)
        for values, index_of in ((initial_position, self.model.position_index),
                                 (initial_velocity, self.model.velocity_index)):
            for joint, value in (values or {}).items():
                if joint not in STATE_JOINTS[:SCALE_1]:
                    raise ValueError(f"{joint}: not a platform joint of {STATE_JOINTS[:SCALE_1]}")
                if not math.isfinite(value):
                    raise ValueError(f"{joint}: must be finite, got {value}")
                try:
                    state[index_of(joint)] = value
                except KeyError:
                    if value != 0.0:
                        raise ValueError(f"{joint}: the {self.fidelity} model has no such"
                                         f" degree of freedom") from None
        if abs(state[self.model.position_index("platform_y")]) > self._travel_limit_m:
            raise ValueError(f"platform_y: beyond the travel limit +-{self._travel_limit_m} m")
        self.integrator.reset(state)
        self._sent_commands_n = np.zeros((2, 2))  # the last two, newest first
        self._step_index = 0
        self._fault: str | None = None
        return self._measure_now()

    @property
    def step_index(self) -> int:
        return self._step_index

    @property
    def time_ns(self) -> int:
        return self._step_index * self.period_ns

    @property
    def measurement(self) -> PlatformMeasurement:
        return self._measurement

    def discard_pending_commands(self) -> None:
        """Zero the commands sent that have not begun to act (the drives were disabled).

        The command acting now runs on to this period's switch, as a delay within one period
        lets the previous command do; the one that would take over there (a delay beyond one
        period) never acts, nor does anything after the drives come back.
        """
        if self._delay_periods:
            self._sent_commands_n[0] = NO_FORCE

    def advance(self, force_command_n) -> PlatformMeasurement:
        """Apply the motor force commands (2,) in N for one period; the measurement at its end.

        Raises ValueError (state untouched) for a command that is not two finite numbers, and
        PlantFault if the state leaves its valid set, or has left it and not been reset since.
        """
        f1, f2 = self.checked_command(force_command_n)
        self.check_fault()
        out = np.empty(self.integrator.output.shape[0])
        return self.measured(self.period(f1, f2, out), out)

    @staticmethod
    def checked_command(force_command_n) -> tuple[float, float]:
        """The command as two finite floats; ValueError otherwise."""
        try:
            command = np.asarray(force_command_n, dtype=float)
        except (TypeError, ValueError) as error:
            raise ValueError(f"force_command_n: not numeric ({error})") from None
        if command.shape != (2,):
            raise ValueError(f"force_command_n: must have shape (2,), got {command.shape}")
        f1, f2 = command.tolist()
        if not (math.isfinite(f1) and math.isfinite(f2)):
            raise ValueError(f"force_command_n: must be finite, got {[f1, f2]}")
        return f1, f2

    def check_fault(self) -> None:
        """PlantFault if the state has left its valid set and not been reset since."""
        if self._fault is not None:
            raise PlantFault(f"{self._fault}; reset the machine to continue")

    def period(self, f1: float, f2: float, out: np.ndarray) -> int:
        """One period with the finite force commands ``f1``, ``f2`` (N): the measurement at its
        end into ``out``, and its status, which ``measured`` makes a measurement or a fault.
        ``advance`` and the in-process loop both step the machine by this."""
        common = None if self.disturbances is not None else self.integrator.common_period()
        status = UNCOMMON if common is None else common_machine_period(
            f1, f2, self._force_limit_n, self._sent_commands_n, self.delayed, common,
            self._measure, out)
        if status == UNCOMMON:
            disturbance = None
            if self.disturbances is not None:
                disturbance = self.disturbances.inputs(self._step_index * self.period_s
                                                       + self._substep_middles_s)
            before_1, before_2, after_1, after_2, clipped_1, clipped_2 = period_commands(
                f1, f2, self._force_limit_n, self._sent_commands_n, self.delayed)
            self.integrator.advance((before_1, before_2), (after_1, after_2), disturbance)
            self._sent_commands_n[1] = self._sent_commands_n[0]
            self._sent_commands_n[0] = clipped_1, clipped_2
            status = self._measure.measure(self.integrator.work, self.integrator.n_states, out)
        self._step_index += 1
        return status

    @property
    def delayed(self) -> bool:
        """Whether a command acts from the next period on (a delay beyond one period)."""
        return self._delay_periods > 0

    @property
    def sent_commands(self) -> np.ndarray:
        """The last two clipped commands (2, 2), newest first (the array itself)."""
        return self._sent_commands_n

    def measured(self, status: int, out: np.ndarray) -> PlatformMeasurement:
        """The measurement ``measure`` wrote into ``out`` at the current step, now the
        machine's ``measurement``, or PlantFault for the fault it reported."""
        if status == NON_FINITE:
            self._fault = f"non-finite plant state at step {self._step_index}"
        elif status == BEYOND_TRAVEL:
            self._fault = (f"travel y = {float(out[Y]):.6g} m beyond the limit"
                           f" +-{self._travel_limit_m} m at step {self._step_index}")
        if self._fault is not None:
            raise PlantFault(self._fault)
        self._measurement = PlatformMeasurement(
            time_ns=self._step_index * self.period_ns, position=out[:SCALE_2 + 1],
            velocity=out[SCALE_2 + 1:], applied_force_n=self.integrator.state[-2:].copy())
        return self._measurement

    def _measure_now(self) -> PlatformMeasurement:
        """The measurement of the current state; faults on a non-finite or out-of-travel one."""
        out = np.empty(self.integrator.output.shape[0])
        return self.measured(self._measure.measure(self.integrator.work,
                                                   self.integrator.n_states, out), out)
