"""The controller's servo alarms, without ROS: a latched stop around any control law.

FANUC's excess-error alarm (the travel's following error beyond a limit) and the law's own alarms
(``law.alarms``, e.g. the PDF's synchronisation error) latch: from the period they are seen in
the command is zero force until ``reset``. The controller node and the in-process runner both
command through ``ServoAlarms.command``, so an alarm stops the motion at the same step in both.
"""
import numpy as np
from cython.cimports.libc.math import fabs

from platform_sim import contract
from platform_sim.contract import PlatformMeasurement
from servo_controller.reference import ReferenceSample


def alarm_due(limit_m, reference_y, measured_y, law_alarm):
    """Whether a servo alarm latches: the following error beyond its limit (0 = off), or the
    law's own alarm."""
    return (limit_m != 0.0 and fabs(reference_y - measured_y) > limit_m) or law_alarm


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
        if self.passes(law, measurement.time_ns, float(reference.position[0]),
                       float(measurement.position[contract.Y])):
            return forces
        return np.zeros(2)

    def passes(self, law, time_ns, reference_y, measured_y):
        """Whether this period's forces reach the drives: not once an alarm is latched, nor
        from the period one is seen in (it latches then). The in-process loop asks this too."""
        if self.alarm:
            return False
        if alarm_due(self.following_error_limit_m, reference_y, measured_y,
                     bool(getattr(law, "alarms", None))):
            self._latch(law, time_ns, reference_y - measured_y)
            return False
        return True

    def _latch(self, law, time_ns: int, error: float) -> None:
        limit = self.following_error_limit_m
        if limit and abs(error) > limit:
            self.alarm = (f"excess following error: {error * 1e3:.3f} mm beyond "
                          f"{limit * 1e3:g} mm")
        else:
            self.alarm = ", ".join(sorted(law.alarms))
        self.alarm += f" at t = {time_ns / 1e9:.3f} s"

    def reset(self) -> str:
        """Clear the latched alarm; what was cleared, as a service reply says it."""
        cleared, self.alarm = self.alarm, ""
        return f"cleared: {cleared}" if cleared else "no alarm"
