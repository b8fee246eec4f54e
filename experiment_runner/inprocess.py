"""An experiment without ROS: the same machine, drives, law and alarms, stepped in one loop.

For sweeps, design studies and tests. It performs exactly the computation of the lockstep graph
(same configuration objects, the same drive state machine and servo alarms, same float64 values
through the messages), so a graph run's bag and an in-process run of one experiment agree to the
last bit; the tests hold both to that, alarms, e-stops and resets included. Where the graph's
runner stops at the first alarm, this run goes on (drives disabled, or zero force) to its last
step and lists the drive and alarm changes as its diagnostics. The steps in which nothing but
arithmetic happens run in one compiled loop of the kernels the nodes call once a period
(``run_common_steps``); every other step goes through the nodes' own objects.
"""
from collections.abc import Callable, Iterable, Mapping

import numpy as np

from experiment_runner.bag.reader import DiagnosticEntry, ReferenceTrajectory, RunRecord
from experiment_runner.experiment import Experiment
from platform_sim._kernels import STATUS, common_steps
from platform_sim.drive_state import SATURATION_THRESHOLD, Drives
from platform_sim.machine import EmulatedMachine
from servo_controller.laws import pdf, smc
from servo_controller.laws.alarms import ServoAlarms
from servo_controller.reference import SampledTrajectory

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
    ``compiled_loop``: take the steps in which only arithmetic happens in one compiled loop
    (``run_common_steps``); False takes every step through the Python objects, one kernel call
    at a time as the graph's nodes do: the same record, bit for bit, several times slower.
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
    diagnostics: list[DiagnosticEntry] = []
    seen = (drives.description, alarms.alarm)
    sample, guarded, advance = reference.sample, alarms.command, drives.advance
    k = 0
    while k < steps:
        if compiled_loop and k not in events:  # common steps to the next event or report
            stop = min([steps, (k // PROGRESS_STEPS + 1) * PROGRESS_STEPS]
                       + [e for e in events if e > k])
            reached = run_common_steps(k, stop, records, machine, drives, law, alarms, reference)
            if reached > k:
                m, k = machine.measurement, reached
                if progress is not None and k % PROGRESS_STEPS == 0:
                    progress(k, steps)
                if k == stop:
                    continue
            # else step k is one for Python (the loop has just given it back: no retry)
        time_ns[k], position[k], velocity[k], applied[k] = (m.time_ns, m.position, m.velocity,
                                                            m.applied_force_n)
        for name in events.get(k, ()):
            DRIVE_EVENTS[name](drives, alarms)
        command[k] = guarded(law, m, sample(m.time_ns))
        m = advance(command[k])
        if (drives.description, alarms.alarm) != seen:
            seen = (drives.description, alarms.alarm)
            diagnostics.append(_entry(m.time_ns, drives, alarms))
        k += 1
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


PDF_LAW, SMC_LAW = STATUS["pdf_law"], STATUS["smc_law"]
_NO_FILTER = (np.ones(1), np.ones(1), np.zeros((0, 2)), np.zeros(2))  # the SMC has none


def run_common_steps(k: int, stop: int, records: tuple, machine: EmulatedMachine,
                     drives: Drives, law, alarms: ServoAlarms, reference) -> int:
    """Steps ``k`` to at most ``stop`` as the loop of ``run_in_process`` would take them, by
    the kernel ``common_steps`` (platform_sim/kernels.c); the step reached (``k``: none, that
    step is to be taken in Python).

    The kernel strings together the kernels the nodes call one period at a time: the
    reference's sample, the law (``pdf_step`` or ``smc_step``), the servo alarms' check, the
    drives' period (``common_machine_period``) and their saturation counts. It takes the steps
    in which nothing but that arithmetic happens, each all or nothing: where a step would do
    more (an alarm latch, a plant period that is not the common case, a fault, a force that
    is not finite) its state is put back and the loop returns that step. Only for the PDF and
    the SMC without an excitation, a sampled reference and a machine without disturbances.
    """
    if (type(law) not in (pdf.PdfServo, smc.SlidingModeController)
            or type(reference) is not SampledTrajectory or machine.disturbances is not None):
        return k
    law_arguments = law.kernel_arguments
    plant_arguments = machine.integrator.common_period_arguments()
    if law_arguments is None or plant_arguments is None:
        return k
    if isinstance(law, pdf.PdfServo):
        law_arguments = (PDF_LAW, *law_arguments)
    else:
        law_arguments = (SMC_LAW, *law_arguments, *_NO_FILTER, *_NO_FILTER)
    m = machine.measurement
    measured = np.concatenate((m.position, m.velocity))
    limit_n = machine.drive.force_limit_n
    reached = common_steps(
        k, stop, machine.period_ns, *records, reference.time_ns, reference.table,
        *law_arguments, alarms.following_error_limit_m, bool(alarms.alarm), drives.enabled,
        drives.latched, float(drives.saturation_alarm_s), SATURATION_THRESHOLD * limit_n,
        drives.saturated, machine.period_s, float(limit_n), machine.sent_commands,
        machine.delayed, *plant_arguments, *machine.measure_limits, measured)
    if reached > k:
        machine.advanced_to(reached, measured)
    return reached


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
