"""The two servo drives' state machine, without ROS: what a drive does with the commands it gets.

States (``Drives.state``): ``servo on`` (commands reach the motors), ``servo off`` (the motors
get zero force), ``emergency stop`` and ``alarm`` (latched: zero force until ``reset``; servo on
is refused meanwhile), ``fault`` (the plant left its valid set, e.g. its travel limit; the model
cannot continue, so reset is refused too). In every state but ``fault`` simulated time goes on:
a disabled drive lets the platform coast, braked by its friction, and the states keep coming.

The plant node maps its services, watchdogs and /diagnostics onto this class; the in-process
runner steps the same class, so alarms, e-stops and resets give the same numbers in both.
"""
import cython
import numpy as np
from cython.cimports.libc.math import fabs

from platform_sim.contract import PlatformMeasurement
from platform_sim.machine import MEASURED, EmulatedMachine, PlantFault

SERVO_ON, SERVO_OFF, EMERGENCY_STOP, ALARM, FAULT = (
    "servo on", "servo off", "emergency stop", "alarm", "fault")
LATCHED = (EMERGENCY_STOP, ALARM, FAULT)
SATURATION_THRESHOLD = 0.999
"""A motor counts as saturated at this fraction of its force limit (the lag never quite
reaches the clipped command)."""


@cython.locals(held=cython.longlong)
def saturation_due(f1, f2, at_limit_n, saturated, period_s, alarm_s, latched):
    """Count the periods each motor has ended at its limit (``saturated``, updated); whether
    the saturation alarm is due."""
    saturated[0] = saturated[0] + 1 if fabs(f1) >= at_limit_n else 0
    saturated[1] = saturated[1] + 1 if fabs(f2) >= at_limit_n else 0
    held = saturated[0] if saturated[0] >= saturated[1] else saturated[1]
    return held > 0 and float(held) * period_s >= alarm_s and not latched


class Drives:
    """The drives of ``machine``: servo on/off, e-stop, alarms and reset around ``advance``.

    ``saturation_alarm_s``: a motor held at its force limit this long (simulated time) raises
    the ``force saturation`` alarm; 0 = off.
    """

    def __init__(self, machine: EmulatedMachine, saturation_alarm_s: float) -> None:
        self.machine = machine
        self.state = SERVO_ON
        self.cause = ""  # why the state is latched
        self.saturated = np.zeros(2, dtype=np.int64)  # per motor: periods in a row at the limit
        self.configure(saturation_alarm_s)

    def configure(self, saturation_alarm_s: float) -> None:
        """A new saturation alarm time, from the next period on."""
        if not saturation_alarm_s >= 0.0:
            raise ValueError(f"saturation_alarm_s: must be >= 0, got {saturation_alarm_s}")
        self.saturation_alarm_s = saturation_alarm_s

    @property
    def enabled(self) -> bool:
        """Whether commands reach the motors."""
        return self.state == SERVO_ON

    @property
    def latched(self) -> bool:
        return self.state in LATCHED

    @property
    def description(self) -> str:
        """One line: the state, and its cause when latched."""
        return self.cause if self.latched else self.state

    def servo_on(self, on: bool) -> tuple[bool, str]:
        """Switch the servo on or off; refused (False, why) while a stop or alarm is latched."""
        if self.latched:
            return False, (f"refused: {self.description} is latched; reset it first"
                           if self.state != FAULT else f"refused: {self.cause}")
        self.state = SERVO_ON if on else SERVO_OFF
        return True, self.state

    def emergency_stop(self) -> str:
        """Disable the drives until ``reset`` (a fault stays a fault)."""
        if self.state != FAULT:
            self.state, self.cause = EMERGENCY_STOP, EMERGENCY_STOP
        return f"{self.description}: drives disabled"

    def raise_alarm(self, cause: str) -> None:
        """Disable the drives until ``reset``, for ``cause`` (a watchdog, an overload)."""
        if self.state != FAULT:
            self.state, self.cause = ALARM, cause

    def reset(self) -> tuple[bool, str]:
        """Clear a latched e-stop or alarm (the servo comes back on); a fault is refused."""
        if self.state == FAULT:
            return False, f"refused: {self.cause}; restart the plant"
        if not self.latched:
            return True, "no alarm"
        cleared, self.state, self.cause = self.cause, SERVO_ON, ""
        self.saturated[:] = 0
        return True, f"cleared: {cleared}"

    def advance(self, force_command_n) -> PlatformMeasurement:
        """One period of the machine with the command, or zero force if the drives are not on.

        A disabled period also discards the commands sent before that have not begun to act
        (a delay beyond one period), so none acts after a stop or once the drives are back.
        Raises what ``EmulatedMachine.advance`` raises; a PlantFault latches the ``fault``
        state. May raise the saturation alarm for the next period on.
        """
        f1, f2 = self.machine.checked_command(force_command_n) if self.enabled else (0.0, 0.0)
        try:
            self.machine.check_fault()
        except PlantFault as exc:
            self.state, self.cause = FAULT, f"plant fault: {exc}"
            raise
        out = np.empty(self.machine.integrator.output.shape[0])
        return self.machine.measured(self.period(f1, f2, out), out)

    def period(self, f1: float, f2: float, out: np.ndarray) -> int:
        """``advance``'s period with the finite command ``f1``, ``f2`` (N), the measurement
        into ``out``: its status, MEASURED unless the plant faulted (then the ``fault`` state
        is latched and PlantFault raised). The in-process loop steps the drives by this."""
        if not self.enabled:
            self.machine.discard_pending_commands()
            f1 = f2 = 0.0
        status = self.machine.period(f1, f2, out)
        if status != MEASURED:
            try:
                self.machine.measured(status, out)
            except PlantFault as exc:
                self.state, self.cause = FAULT, f"plant fault: {exc}"
                raise
        if self.saturation_alarm_s:
            self._watch_saturation()
        return status

    def _watch_saturation(self) -> None:
        """Count the periods each motor ends at its limit (``saturation_due``)."""
        limit_n = self.machine.drive.force_limit_n
        f1, f2 = self.machine.integrator.state[-2:].tolist()
        if saturation_due(f1, f2, SATURATION_THRESHOLD * limit_n, self.saturated,
                          self.machine.period_s, float(self.saturation_alarm_s), self.latched):
            n1, n2 = self.saturated.tolist()
            held = n1 if n1 >= n2 else n2
            self.raise_alarm(f"force saturation: motor {1 if n1 >= n2 else 2} at its "
                             f"{limit_n:g} N limit for {held * self.machine.period_s:g} s")
