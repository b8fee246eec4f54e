"""An experiment without ROS: the same machine, drives, law and alarms, stepped in one loop.

For sweeps, design studies and tests. It performs exactly the computation of the lockstep graph
(same configuration objects, the same drive state machine and servo alarms, same float64 values
through the messages), so a graph run's bag and an in-process run of one experiment agree to the
last bit; the tests hold both to that, alarms, e-stops and resets included. Where the graph's
runner stops at the first alarm, this run goes on (drives disabled, or zero force) to its last
step and lists the drive and alarm changes as its diagnostics.

Each step is one period of the objects the nodes step: the reference's sample, the law's period
(``LawPeriod.step``), the servo alarms' ``passes``, the drives' ``period`` (and the machine's in
it). For the laws we ship, ``run_steps`` takes them, compiled with them (typed by its
``@cython.locals``, calling the stages' functions at C level); a user's law goes through
``ServoAlarms.command`` and ``Drives.advance`` with the measurement and reference objects, as
the controller and plant nodes do.
"""
from collections.abc import Callable, Iterable, Mapping

import cython
import numpy as np

from experiment_runner.bag.reader import DiagnosticEntry, ReferenceTrajectory, RunRecord
from experiment_runner.experiment import Experiment
from platform_sim.drive_state import Drives
from platform_sim.machine import MEASURED
from servo_controller.laws.alarms import ServoAlarms
from servo_controller.laws.common import FORCES, check_reference, kernel_forces
from servo_controller.reference import ReferenceSample, SampledTrajectory

if cython.compiled:  # at C level (the .pxd files' declarations)
    from cython.cimports.servo_controller.laws.common import LawPeriod
    from cython.cimports.servo_controller.reference import sample_reference
else:
    from servo_controller.laws.common import LawPeriod
    from servo_controller.reference import sample_reference

PROGRESS_STEPS = 1000
"""Steps between two calls of a run's progress callback."""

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
                   drive_events: Mapping[int, Iterable[str]] | None = None,
                   compiled_loop: bool = True) -> RunRecord:
    """Run ``experiment`` for its number of steps; the result has a bag's layout.

    ``drive_events``: step -> names of DRIVE_EVENTS, applied in order before that step's command
    is computed (so they act on it and on the plant's advance to the next step).
    ``compiled_loop``: step the laws we ship in ``run_steps``; False takes every step through
    ``ServoAlarms.command`` and ``Drives.advance`` with the measurement and reference objects,
    as the graph's nodes do: the same record, bit for bit, several times slower.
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
    records = (time_ns, position, velocity, applied, command)
    run = (run_steps if compiled_loop and isinstance(getattr(law, "law", None), LawPeriod)
           and type(reference) is SampledTrajectory else run_objects)
    diagnostics: list[DiagnosticEntry] = []
    seen = (drives.description, alarms.alarm)
    k = 0
    while k < steps:
        for name in events.get(k, ()):
            DRIVE_EVENTS[name](drives, alarms)
        stop = k + 1 if k in events else min(
            [steps, (k // PROGRESS_STEPS + 1) * PROGRESS_STEPS] + [e for e in events if e > k])
        k = run(k, stop, records, drives, law, alarms, reference)
        if (drives.description, alarms.alarm) != seen:
            seen = (drives.description, alarms.alarm)
            diagnostics.append(_entry(machine.time_ns, drives, alarms))
        if progress is not None and k % PROGRESS_STEPS == 0:
            progress(k, steps)
    return RunRecord(
        state_time_ns=time_ns, position=position, velocity=velocity, applied_force_n=applied,
        command_time_ns=time_ns.copy(), command_force_n=command, clock_time_ns=time_ns.copy(),
        reference=ReferenceTrajectory(time_ns=reference.time_ns, position=reference.position,
                                      velocity=reference.velocity,
                                      acceleration=reference.acceleration),
        diagnostics=tuple(diagnostics), configuration={"experiment": experiment.to_dict(),
                                                       "source": "in-process"})


def _state(drives: Drives, alarms: ServoAlarms) -> tuple:
    """What a diagnostic lists: a step that changes it ends a run of steps."""
    return drives.state, drives.cause, alarms.alarm


def run_objects(k: int, stop: int, records: tuple, drives: Drives, law, alarms: ServoAlarms,
                reference) -> int:
    """``run_steps`` through the nodes' object interfaces, for any law and reference."""
    time_ns, position, velocity, applied, command = records
    seen = _state(drives, alarms)
    m = drives.machine.measurement
    while k < stop:
        time_ns[k], position[k], velocity[k], applied[k] = (m.time_ns, m.position, m.velocity,
                                                            m.applied_force_n)
        command[k] = alarms.command(law, m, reference.sample(m.time_ns))
        m = drives.advance(command[k])
        k += 1
        if _state(drives, alarms) != seen:
            break
    return k


@cython.locals(law_period=LawPeriod, here=cython.double[::1], ahead=cython.double[::1],
               sample=cython.double[::1], forces=cython.double[::1], injected=cython.double[::1],
               out=cython.double[::1], work=cython.double[::1], times=cython.longlong[::1],
               table=cython.double[:, ::1], time_ns=cython.longlong[::1],
               position=cython.double[:, ::1], velocity=cython.double[:, ::1],
               applied=cython.double[:, ::1], command=cython.double[:, ::1],
               i=cython.Py_ssize_t, half=cython.Py_ssize_t, n=cython.Py_ssize_t,
               period_ns=cython.longlong)
def run_steps(k, stop, records, drives, law, alarms, reference):
    """Steps ``k`` to ``stop`` of ``run_in_process``, or to the first after which the drives'
    or the alarms' state has changed (so that it is listed): the step reached.

    Each step: its measurement into the records; the reference's sample; the law's period
    (``law.law``, with the injected excitation if any); ``alarms.passes``; the command into
    the records; ``drives.period``, which takes the machine to the next measurement.
    """
    time_ns, position, velocity, applied, command = records
    machine = drives.machine
    law_period, excitation = law.law, law.excitation
    times, table = reference.time_ns, reference.table
    measured = np.concatenate((machine.measurement.position, machine.measurement.velocity))
    out = measured  # the drives write each next measurement into it
    half = out.shape[0] // 2
    here, ahead = np.array(out[:half]), np.array(out[half:])
    sample, forces, injected = np.empty(6), np.empty(2), np.zeros(2)
    work, n, period_ns = machine.integrator.work, machine.integrator.n_states, machine.period_ns
    seen = _state(drives, alarms)
    while k < stop:
        time_ns[k] = k * period_ns
        for i in range(half):
            position[k, i] = here[i]
            velocity[k, i] = ahead[i]
        applied[k, 0], applied[k, 1] = work[n - 2], work[n - 1]
        sample_reference(times, table, time_ns[k], sample)
        if not (sample[0] + sample[1] + sample[2] + sample[3] + sample[4] + sample[5]) * 0.0 \
                == 0.0:  # not finite: the check that raises, as the law's compute does
            check_reference(ReferenceSample(np.asarray(sample[:2]), np.asarray(sample[2:4]),
                                            np.asarray(sample[4:])))
        if excitation is not None:
            injected[0], injected[1] = excitation.per_motor(time_ns[k]).tolist()
        if law_period.step(here, ahead, sample, injected, forces) != FORCES:
            kernel_forces(1, np.asarray(forces))  # raises, as the law's compute does
        if not alarms.passes(law, time_ns[k], sample[0], here[0]):
            forces[0] = forces[1] = 0.0
        command[k, 0], command[k, 1] = forces[0], forces[1]
        drives.period(forces[0], forces[1], measured)
        for i in range(half):
            here[i] = out[i]
            ahead[i] = out[half + i]
        k += 1
        if _state(drives, alarms) != seen:
            break
    machine.measured(MEASURED, measured.copy())
    return k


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
