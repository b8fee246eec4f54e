"""A node that dies, hangs or fails: the others notice, the runner finalises the bag and exits
non-zero within 5 s of the detection with a one-line reason; no process is left behind."""
import os
import signal
import time

import numpy as np
import pytest
from faults_support import (
    no_processes_left,
    node_pid,
    recorded_steps,
    start_runner,
    wait_until,
)

from experiment_runner.bag.reader import bag_info, load_run
from experiment_runner.experiment import Experiment
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.processes import GraphError
from platform_sim.machine import EmulatedMachine

pytestmark = pytest.mark.graph

LONG_RUN = ("plant.fidelity=analytical", "trajectory.duration_s=60",
            "plant.loop.command_timeout_s=1.0")


def finish(runner, timeout_s: float = 20.0) -> tuple[int, str]:
    _, err = runner.communicate(timeout=timeout_s)
    lines = [line for line in err.splitlines() if line.startswith("experiment-runner:")]
    assert len(lines) == 1, err
    return runner.returncode, lines[0]


def assert_bag_complete_up_to_the_fault(out, name="fault"):
    info = bag_info(out / "bags" / name)
    assert info["complete"]
    run = load_run(out / "bags" / name)
    steps = run.state_time_ns // 1_000_000
    assert np.array_equal(steps, np.arange(steps.size)) and steps.size > 100
    return run


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killed_controller_ends_the_run(tmp_path, sig):
    # The watchdog well beyond the exit's detection: a SIGTERM'd controller closes cleanly,
    # which on a loaded host took longer than a 1 s watchdog, whose alarm then ended the run.
    runner = start_runner(tmp_path, *LONG_RUN, "plant.loop.command_timeout_s=10.0")
    wait_until(lambda: recorded_steps(tmp_path) >= 1000, 60, "1000 recorded steps", runner)
    os.kill(node_pid(tmp_path, "controller.yaml"), sig)
    killed = time.monotonic()
    code, reason = finish(runner)
    assert time.monotonic() - killed < 5.0 + 1.0  # detection is immediate here (exit code)
    assert code == 1 and "controller exited" in reason
    assert_bag_complete_up_to_the_fault(tmp_path)
    wait_until(lambda: no_processes_left(tmp_path), 10, "no process left")


def test_hung_controller_trips_the_plant_watchdog(tmp_path):
    runner = start_runner(tmp_path, *LONG_RUN)
    wait_until(lambda: recorded_steps(tmp_path) >= 1000, 60, "1000 recorded steps", runner)
    controller = node_pid(tmp_path, "controller.yaml")
    os.kill(controller, signal.SIGSTOP)  # alive but silent: only a watchdog can tell
    try:
        code, reason = finish(runner, 30)
    finally:
        if os.path.exists(f"/proc/{controller}"):
            os.kill(controller, signal.SIGCONT)
    assert code == 1 and "watchdog: no command for step" in reason
    run = assert_bag_complete_up_to_the_fault(tmp_path)
    errors = [d for d in run.diagnostics if d.level == 2 and "watchdog" in d.message]
    assert errors and errors[0].name.startswith("platform_sim")  # the alarm is in the bag
    wait_until(lambda: no_processes_left(tmp_path), 15, "no process left")


def test_a_failing_plant_ends_the_run_with_the_bag_closed(tmp_path, monkeypatch):
    """The plant lives in the runner's process: a bug in it (an exception out of a callback)
    must end the run like a dead node does, with the bag complete and no process left."""
    period = EmulatedMachine.period
    calls = [0]

    def failing_period(self, f1, f2, out):
        calls[0] += 1
        if calls[0] == 1500:
            raise RuntimeError("injected plant bug")
        return period(self, f1, f2, out)

    monkeypatch.setattr(EmulatedMachine, "period", failing_period)
    experiment = Experiment.from_dict({"name": "fault", "plant": {"fidelity": "analytical"},
                                       "trajectory": {"duration_s": 5}})
    with pytest.raises(GraphError, match=r"RuntimeError at step 1499: injected plant bug"):
        run_experiment(experiment, tmp_path / "bags" / "fault",
                       options=RunOptions(show_progress=False))
    run = assert_bag_complete_up_to_the_fault(tmp_path)
    assert run.state_time_ns.size == 1500 and run.command_force_n.shape[0] == 1499
    assert "injected plant bug" in (tmp_path / "bags" / "fault.logs" /
                                    "experiment_runner.traceback").read_text()
    wait_until(lambda: no_processes_left(tmp_path), 10, "no process left")
