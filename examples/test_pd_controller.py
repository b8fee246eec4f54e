"""A topic-level test of a controller of your own, run through the experiment runner.

The pattern to copy: install the controller where ``ros2 run`` finds it (here a prefix of its
own in the test's folder), run an experiment with ``--controller external``, read the bag.
"""
import sys
from pathlib import Path

from experiment_runner.bag.reader import load_run
from experiment_runner.testing import install_executable, run_experiment_runner
from platform_sim.contract import Y

CONTROLLER = Path(__file__).with_name("pd_controller.py")
MOVE = ["--set", "trajectory.amplitude_m=0.01", "--set", "trajectory.cycle_period_s=0.5",
        "--set", "trajectory.cycles=1"]


def test_the_pd_controller_follows_a_10_mm_move(tmp_path):
    prefix = install_executable(tmp_path / "install", "my_package", "pd_controller",
                                [sys.executable, str(CONTROLLER)])
    run = run_experiment_runner(
        ["--controller", "external", "--set", "external_package=my_package",
         "--set", "external_executable=pd_controller", "--name", "pd", *MOVE,
         "--output", str(tmp_path / "out"), "--quiet"], prefixes=(prefix,))
    assert run.returncode == 0, run.stderr
    record = load_run(tmp_path / "out/bags/pd")
    reference = record.reference.position[:, 0]
    travel = record.position[:, Y]
    assert len(travel) == len(record.command_force_n) == len(reference) - 1  # every step
    assert abs(travel.max() - 0.01) < 0.05 * 0.01  # reached the stroke's end within 5 %
    assert abs(travel[-1]) < 0.01 * 0.01  # and came back
