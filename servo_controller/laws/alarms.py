"""The controller's servo alarms, without ROS: a latched stop around any control law.

FANUC's excess-error alarm (the travel's following error beyond a limit) and the law's own alarms
(``law.alarms``, e.g. the PDF's synchronisation error) latch: from the period they are seen in
the command is zero force until ``reset``. The controller node and the in-process runner both
command through ``ServoAlarms.command``, so an alarm stops the motion at the same step in both.
"""
import numpy as np

from platform_sim import contract
from platform_sim._kernels import alarm_due
from platform_sim.contract import PlatformMeasurement
from servo_controller.reference import ReferenceSample


class ServoAlarms:
    """``following_error_limit_m``: |reference travel - measured travel| beyond it is an alarm;
    0 = off. ``alarm`` is the latched alarm's one-line description ("" = none)."""

    def __init__(self, following_error_limit_m: float) -> None:
        self.alarm = ""
        self.configure(following_error_limit_m)

    def configure(self, following_error_limit_m: float) -> None:
        """A new following-error limit, from the next period on."""
        if not following_error_limit_m >= 0.0:
            raise ValueError(f"following_error_limit_m: must be >= 0, got "
                             f"{following_error_limit_m}")
        self.following_error_limit_m = float(following_error_limit_m)

    def command(self, law, measurement: PlatformMeasurement, reference: ReferenceSample):
        """``law.compute(measurement, reference)``, or zero force (2,) once an alarm latched.

        The law runs every period either way (its filters and differencing stay current); the
        alarm is checked on this period's measurement, so the period it appears in is stopped.
        """
        forces = law.compute(measurement, reference)
        if self.alarm:
            return np.zeros(2)
        if alarm_due(self.following_error_limit_m, float(reference.position[0]),
                     float(measurement.position[contract.Y]), bool(getattr(law, "alarms", None))):
            self._latch(law, measurement, reference)
            return np.zeros(2)
        return forces

    def _latch(self, law, measurement: PlatformMeasurement, reference: ReferenceSample) -> None:
        limit = self.following_error_limit_m
        error = float(reference.position[0] - measurement.position[contract.Y])
        if limit and abs(error) > limit:
            self.alarm = (f"excess following error: {error * 1e3:.3f} mm beyond "
                          f"{limit * 1e3:g} mm")
        else:
            self.alarm = ", ".join(sorted(law.alarms))
        self.alarm += f" at t = {measurement.time_ns / 1e9:.3f} s"

    def reset(self) -> str:
        """Clear the latched alarm; what was cleared, as a service reply says it."""
        cleared, self.alarm = self.alarm, ""
        return f"cleared: {cleared}" if cleared else "no alarm"
