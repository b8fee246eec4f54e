"""The design workflow's in-process runs stop where the graph's runner would: at an alarm."""
import pytest

from experiment_runner.design.cli import _command, run
from experiment_runner.experiment import Experiment
from experiment_runner.inprocess import AlarmStop

STEP = {"name": "alarmed", "controller": "pdf", "plant": {"fidelity": "analytical"},
        "controller_parameters": {"pk1v": 1600.0, "pk2v": -149.56},
        "trajectory": {"profile": "step", "amplitude_m": 0.005, "start_s": 0.02,
                       "settle_s": 0.1}}


def test_an_in_process_design_run_fails_at_its_servo_alarm_with_the_reason(tmp_path):
    free = run(Experiment.from_dict(STEP), tmp_path, in_process=True)
    assert not free.diagnostics
    tight = Experiment.from_dict({**STEP, "controller_parameters": {
        **STEP["controller_parameters"], "following_error_limit_m": 1e-4}})
    with pytest.raises(AlarmStop, match=r"alarmed: excess following error: .* at t = "):
        run(tight, tmp_path, in_process=True)


def test_the_workflow_commands_exit_1_on_such_a_stop(capsys):
    def body(args):
        raise AlarmStop("alarmed: excess following error")
    assert _command(lambda argv: None, body, []) == 1
    assert "the drives stopped in the in-process run: alarmed" in capsys.readouterr().err
