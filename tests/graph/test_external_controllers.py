"""Controllers of the user's own, through the runner: any valid JointState command is taken,
and a wrong one ends the run with the plant's reason in the runner's line."""
import sys
from pathlib import Path

import pytest

from experiment_runner.bag.reader import load_run
from experiment_runner.testing import install_executable, run_experiment_runner

pytestmark = pytest.mark.graph

EXAMPLE = Path(__file__).parents[2] / "examples" / "pd_controller.py"
MOVE = ["--set", "trajectory.amplitude_m=0.002", "--set", "trajectory.cycle_period_s=0.2",
        "--set", "trajectory.cycles=1", "--set", "trajectory.settle_s=0.05"]

# The example's node with another way of writing its command (the body of its command method).
VARIANT = '''
import importlib.util
from sensor_msgs.msg import JointState
spec = importlib.util.spec_from_file_location("example", {example!r})
example = importlib.util.module_from_spec(spec)
spec.loader.exec_module(example)

def command(self, stamp, force_1, force_2):
{body}
    msg.header.stamp = stamp
    return msg

example.PdController.command = command
example.main()
'''
REVERSED_WITH_POSITIONS = '''    msg = JointState(name=["motor_2", "motor_1"],
                     effort=[force_2, force_1], position=[0.0, 0.0], velocity=[])
    msg.header.frame_id = "base_link"'''
MOTOR_2_MISSING = '''    msg = JointState(name=["motor_1"], effort=[force_1])'''


def run_with(tmp_path: Path, command: list[str], *settings: str):
    prefix = install_executable(tmp_path / "install", "users_package", "controller", command)
    return run_experiment_runner(
        ["--controller", "external", "--set", "external_package=users_package",
         "--set", "external_executable=controller", "--name", "run", *MOVE, *settings,
         "--output", str(tmp_path / "out"), "--quiet"], prefixes=(prefix,), timeout_s=300)


def variant(tmp_path: Path, body: str) -> list[str]:
    script = tmp_path / "variant_controller.py"
    script.write_text(VARIANT.format(example=str(EXAMPLE), body=body))
    return [sys.executable, str(script)]


def assert_complete(tmp_path: Path, run) -> None:
    assert run.returncode == 0, run.stderr
    record = load_run(tmp_path / "out/bags/run")
    assert len(record.command_force_n) == len(record.reference.time_ns) - 1
    assert record.command_force_n[:, 0].tolist() == record.command_force_n[:, 1].tolist()


def test_a_command_with_frame_id_set_is_taken(tmp_path):
    run = run_with(tmp_path, [sys.executable, str(EXAMPLE)],
                   "--set", "controller_parameters.frame_id=platform_base")
    assert_complete(tmp_path, run)


def test_a_command_with_names_reversed_and_positions_filled_is_taken(tmp_path):
    assert_complete(tmp_path, run_with(tmp_path, variant(tmp_path, REVERSED_WITH_POSITIONS)))


def test_a_command_without_motor_2_ends_the_run_with_that_reason(tmp_path):
    run = run_with(tmp_path, variant(tmp_path, MOTOR_2_MISSING))
    assert run.returncode == 1
    line = run.stderr.strip().splitlines()[-1]
    assert "the plant rejected" in line and "no effort for motor_2" in line, run.stderr
    assert "Traceback" not in run.stderr
