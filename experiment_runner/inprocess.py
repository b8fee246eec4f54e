"""An experiment without ROS: the same machine, drives, law and alarms, stepped in one loop.

For sweeps, design studies and tests. It performs exactly the computation of the lockstep graph
(same configuration objects, the same drive state machine and servo alarms, same float64 values
through the messages), so a graph run's bag and an in-process run of one experiment agree to the
last bit; the tests hold both to that, alarms, e-stops and resets included. Where the graph's
runner stops at the first alarm, this run goes on (drives disabled, or zero force) to its last
step and lists the drive and alarm changes as its diagnostics.
"""
from collections.abc import Callable, Iterable, Mapping

import numpy as np

from experiment_runner.bag.reader import DiagnosticEntry, ReferenceTrajectory, RunRecord
from experiment_runner.experiment import Experiment
from platform_sim.drive_state import Drives
from servo_controller.laws.alarms import ServoAlarms

DRIVE_EVENTS: dict[str, Callable[[Drives, ServoAlarms], object]] = {
    "servo_on": lambda drives, alarms: drives.servo_on(True),  # /platform/servo_on true
    "servo_off": lambda drives, alarms: drives.servo_on(False),  # /platform/servo_on false
    "emergency_stop": lambda drives, alarms: drives.emergency_stop(),  # /platform/emergency_stop
    "reset_alarm": lambda drives, alarms: drives.reset(),  # /platform/reset_alarm
    "controller_reset_alarm": lambda drives, alarms: alarms.reset(),  # the controller's
}
"""What a service call does, by name; in the graph the service is called while the plant holds
the step's state back (``loop.pause_at_step``), so both act from that step's command on."""


def run_in_process(experiment: Experiment,
                   progress: Callable[[int, int], None] | None = None,
                   drive_events: Mapping[int, Iterable[str]] | None = None) -> RunRecord:
    """Run ``experiment`` for its number of steps; the result has a bag's layout.

    ``drive_events``: step -> names of DRIVE_EVENTS, applied in order before that step's command
    is computed (so they act on it and on the plant's advance to the next step).
    """
    if experiment.spec is None:
        raise ValueError(f"controller: {experiment.controller!r} runs only in the graph")
    events = {int(k): tuple(v) for k, v in (drive_events or {}).items()}
    unknown = sorted({e for names in events.values() for e in names} - set(DRIVE_EVENTS))
    if unknown:
        raise ValueError(f"drive_events: unknown event {unknown[0]!r}; known: "
                         f"{', '.join(DRIVE_EVENTS)}")
    steps = experiment.steps
    machine = experiment.plant.build_machine()
    drives = Drives(machine, experiment.plant.loop.saturation_alarm_s)
    alarms = ServoAlarms(experiment.controller_ros_parameters()["following_error_limit_m"])
    law = experiment.spec.build(experiment.controller_config(), experiment.period_s)
    reference = experiment.reference()
    m = machine.reset(experiment.plant.initial_position)
    time_ns = np.empty(steps, dtype=np.int64)
    position = np.empty((steps, m.position.size))
    velocity = np.empty_like(position)
    applied = np.empty((steps, 2))
    command = np.empty((steps, 2))
    diagnostics: list[DiagnosticEntry] = []
    seen = (drives.description, alarms.alarm)
    sample, guarded, advance = reference.sample, alarms.command, drives.advance
    for k in range(steps):
        time_ns[k], position[k], velocity[k], applied[k] = (m.time_ns, m.position, m.velocity,
                                                            m.applied_force_n)
        for name in events.get(k, ()):
            DRIVE_EVENTS[name](drives, alarms)
        command[k] = guarded(law, m, sample(m.time_ns))
        m = advance(command[k])
        if (drives.description, alarms.alarm) != seen:
            seen = (drives.description, alarms.alarm)
            diagnostics.append(_entry(m.time_ns, drives, alarms))
        if progress is not None and (k + 1) % 1000 == 0:
            progress(k + 1, steps)
    return RunRecord(
        state_time_ns=time_ns, position=position, velocity=velocity, applied_force_n=applied,
        command_time_ns=time_ns.copy(), command_force_n=command, clock_time_ns=time_ns.copy(),
        reference=ReferenceTrajectory(time_ns=reference.time_ns, position=reference.position,
                                      velocity=reference.velocity,
                                      acceleration=reference.acceleration),
        diagnostics=tuple(diagnostics), configuration={"experiment": experiment.to_dict(),
                                                       "source": "in-process"})


class AlarmStop(RuntimeError):
    """An in-process run's drive or servo alarm latched: where the graph's runner ends a run."""


def first_alarm(record: RunRecord) -> str | None:
    """What latched first, a servo alarm or the drives' (e-stop, alarm, fault), or None; from
    there an in-process run went on without force, so what follows is a stopped machine's."""
    entry = next((entry for entry in record.diagnostics if entry.level == 2), None)
    if entry is None:
        return None
    servo, drive = entry.values["servo_alarm"], entry.values["alarm"]
    return servo if servo != "none" else f"{entry.values['drive_state']}: {drive}"


def _entry(time_ns: int, drives: Drives, alarms: ServoAlarms) -> DiagnosticEntry:
    """The drive state and the servo alarm as one diagnostic (level 2 if either is latched)."""
    level = 2 if drives.latched or alarms.alarm else 0
    message = "; ".join(filter(None, (drives.description, alarms.alarm)))
    return DiagnosticEntry(time_ns, "in-process: drives and servo alarms", level, message,
                           {"drive_state": drives.state, "alarm": drives.cause or "none",
                            "servo_alarm": alarms.alarm or "none"})
