"""The in-process run's compiled loop takes its steps exactly as the nodes' objects do.

``run_in_process`` steps the laws we ship in ``run_steps``, compiled with the law, alarm, drive
and machine modules; with ``compiled_loop=False`` every step goes through
``ServoAlarms.command`` and ``Drives.advance`` with the measurement and reference objects, as in
the graph's nodes. Both must give the same record to the bit, through alarms, e-stops, resets
and delays, and the compiled loop must have taken every step (else this test proves nothing).
"""
import pytest

import experiment_runner.inprocess as inprocess
from experiment_runner.experiment import Experiment
from experiment_runner.inprocess import run_in_process

RECORDED = ("state_time_ns", "position", "velocity", "applied_force_n", "command_force_n")


def cyclic(controller: str, fidelity: str, seconds: float = 0.8, **sections) -> Experiment:
    return Experiment.from_dict({
        "name": "compiled", "controller": controller, "plant": {"fidelity": fidelity,
                                                                **sections.pop("plant", {})},
        "trajectory": {"profile": "cyclic", "amplitude_m": 0.03, "cycle_period_s": 0.4,
                       "cycles": 1, "dwell_s": 0.05, "settle_s": seconds - 0.5}, **sections})


# Drives too weak to catch up after a stop (saturation alarms), a 5 mm following-error limit,
# and service calls: servo off and on, an e-stop, resets of both alarms.
ALARMING = cyclic("smc", "analytical", 0.9,
                  plant={"platform": {"mu_s": 0.2}, "drive": {"force_limit_n": 30.0},
                         "loop": {"saturation_alarm_s": 0.005}},
                  controller_parameters={"following_error_limit_m": 0.005})
EVENTS = {80: ["servo_off"], 90: ["servo_on"], 105: ["reset_alarm"], 108: ["emergency_stop"],
          112: ["servo_on"], 118: ["reset_alarm"],
          440: ["reset_alarm", "controller_reset_alarm"], 560: ["reset_alarm"]}

CASES = {
    "pdf, high fidelity": (cyclic("pdf", "high_fidelity"), None),
    "smc, high fidelity (stick-slip)": (cyclic("smc", "high_fidelity"), None),
    "pdf, analytical": (cyclic("pdf", "analytical"), None),
    # the scales, both filters, a position loop every 2 ms, sync control, a delay of 1.5 periods
    "pdf, every option": (cyclic(
        "pdf", "high_fidelity", plant={"drive": {"computation_delay_s": 1.5e-3}},
        controller_parameters={"feedback_source": "scales", "torque_filter_hz": 300.0,
                               "notch_frequency_hz": 250.0, "position_gain_per_s": 30.0,
                               "position_loop_period_s": 2e-3, "tandem_sync_gain": 50.0,
                               "velocity_loop_feedforward": 0.5,
                               "acceleration_feedforward": 0.8}), None),
    "pdf, a sync alarm": (cyclic("pdf", "high_fidelity", controller_parameters={
        "sync_error_limit_m": 1e-9}), None),
    "smc, alarms and service calls": (ALARMING, EVENTS),
    # an identification's excitation, injected at the force command
    "smc, an excitation": (cyclic("smc", "analytical", controller_parameters={"excitation": {
        "kind": "chirp", "amplitude": 5.0, "f0_hz": 5.0, "f1_hz": 200.0,
        "duration_s": 0.6}}), None),
}


@pytest.mark.parametrize("case", CASES)
def test_the_compiled_loop_gives_the_python_paths_record_to_the_bit(case, monkeypatch):
    experiment, events = CASES[case]
    taken = []
    step_by_step = run_in_process(experiment, drive_events=events, compiled_loop=False)

    def counted(k, stop, *arguments):
        reached = compiled(k, stop, *arguments)
        taken.append(reached - k)
        return reached

    compiled = inprocess.run_steps
    monkeypatch.setattr(inprocess, "run_steps", counted)
    record = run_in_process(experiment, drive_events=events)
    for name in RECORDED:  # bytes: signed zeros too
        assert getattr(record, name).tobytes() == getattr(step_by_step, name).tobytes(), name
    assert record.diagnostics == step_by_step.diagnostics
    assert sum(taken) == experiment.steps


def test_the_alarm_cases_do_raise_their_alarms():
    """The cases above go through what they are named for."""
    sync = run_in_process(CASES["pdf, a sync alarm"][0])
    assert any("sync_error" in d.message for d in sync.diagnostics)
    alarming = run_in_process(ALARMING, drive_events=EVENTS)
    messages = " | ".join(d.message for d in alarming.diagnostics)
    for cause in ("force saturation", "excess following error", "emergency stop", "servo off"):
        assert cause in messages, messages
