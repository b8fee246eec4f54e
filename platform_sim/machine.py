"""The emulated machine: a platform model plus its two servo drives, stepped one control period
at a time. The plant node and the in-process runner both drive this class; it has no clock and
no randomness of its own, so the same commands give bit-identical measurements.
"""
import math

import numpy as np

from platform_sim._kernels import STATUS, common_machine_period, measure, period_commands
from platform_sim.contract import SCALE_1, SCALE_2, STATE_JOINTS, PlatformMeasurement, Y
from platform_sim.model.analytical import AnalyticalPlatform
from platform_sim.model.disturbances import Disturbances
from platform_sim.model.high_fidelity import HighFidelityPlatform
from platform_sim.model.integrator import PiecewiseExactIntegrator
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


MEASURED, NON_FINITE, BEYOND_TRAVEL, UNCOMMON = (
    STATUS[name] for name in ("measured", "non_finite", "beyond_travel", "uncommon"))
"""What a period's kernels report: its measurement; a state that is not finite, or beyond the
travel limit (the machine faults); a period the common case does not cover (nothing done).

The kernels (platform_sim/kernels.c): ``measure`` takes the measurement of the state (the
scales rounded half to even to the resolution); ``period_commands`` the forces acting before
and after the period's switch and the clipped command; ``common_machine_period`` is ``advance``
in the common case (no disturbance: the kernel ``common_period`` on the integrator's
``common_period_arguments``), all or nothing."""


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
        self._resolution_m = float(drive.scale_resolution_m)
        self._travel_limit_m = float(platform.travel_limit_m)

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
        self._measurement = self._measure()
        return self._measurement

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
        try:
            command = np.asarray(force_command_n, dtype=float)
        except (TypeError, ValueError) as error:
            raise ValueError(f"force_command_n: not numeric ({error})") from None
        if command.shape != (2,):
            raise ValueError(f"force_command_n: must have shape (2,), got {command.shape}")
        f1, f2 = command.tolist()
        if not (math.isfinite(f1) and math.isfinite(f2)):
            raise ValueError(f"force_command_n: must be finite, got {[f1, f2]}")
        if self._fault is not None:
            raise PlantFault(f"{self._fault}; reset the machine to continue")
        arguments = (None if self.disturbances is not None
                     else self.integrator.common_period_arguments())
        delayed, out = self.delayed, np.empty(self.integrator.output.shape[0])
        status = UNCOMMON if arguments is None else common_machine_period(
            f1, f2, self._force_limit_n, self._sent_commands_n, delayed, *arguments,
            *self.measure_limits, out)
        if status == UNCOMMON:
            disturbance = None
            if self.disturbances is not None:
                disturbance = self.disturbances.inputs(self._step_index * self.period_s
                                                       + self._substep_middles_s)
            commands = np.empty((3, 2))
            period_commands(f1, f2, self._force_limit_n, self._sent_commands_n, delayed,
                            commands)
            self.integrator.advance(commands[0], commands[1], disturbance)
            self._sent_commands_n[1] = self._sent_commands_n[0]
            self._sent_commands_n[0] = commands[2]
            status = self._measure_into(out)
        self._step_index += 1
        self._measurement = self.measured(status, out)
        return self._measurement

    @property
    def delayed(self) -> bool:
        """Whether a command acts from the next period on (a delay beyond one period)."""
        return self._delay_periods > 0

    @property
    def sent_commands(self) -> np.ndarray:
        """The last two clipped commands (2, 2), newest first (the array itself)."""
        return self._sent_commands_n

    @property
    def measure_limits(self) -> tuple:
        """``measure``'s and ``common_machine_period``'s last arguments before their output:
        the output matrix, the travel limit and the scale resolution."""
        return self.integrator.output, self._travel_limit_m, self._resolution_m

    def advanced_to(self, step_index: int, measured: np.ndarray) -> PlatformMeasurement:
        """After ``common_machine_period`` was run to ``step_index`` outside this class (the
        in-process loop), with ``measured`` its last measurement: the machine's step and
        measurement move there."""
        self._step_index = step_index
        self._measurement = self.measured(MEASURED, measured.copy())
        return self._measurement

    def _measure_into(self, out: np.ndarray) -> int:
        """``measure`` of the current state into ``out``: its status."""
        return measure(self.integrator.work, self.integrator.n_states, *self.measure_limits, out)

    def measured(self, status: int, out: np.ndarray) -> PlatformMeasurement:
        """The measurement ``measure`` wrote into ``out`` at the current step, or PlantFault
        for the fault it reported."""
        if status == NON_FINITE:
            self._fault = f"non-finite plant state at step {self._step_index}"
        elif status == BEYOND_TRAVEL:
            self._fault = (f"travel y = {float(out[Y]):.6g} m beyond the limit"
                           f" +-{self._travel_limit_m} m at step {self._step_index}")
        if self._fault is not None:
            raise PlantFault(self._fault)
        return PlatformMeasurement(time_ns=self._step_index * self.period_ns,
                                   position=out[:SCALE_2 + 1], velocity=out[SCALE_2 + 1:],
                                   applied_force_n=self.integrator.state[-2:].copy())

    def _measure(self) -> PlatformMeasurement:
        """The measurement of the current state; faults on a non-finite or out-of-travel one."""
        out = np.empty(self.integrator.output.shape[0])
        return self.measured(self._measure_into(out), out)
