"""A topic-level test of a controller of your own, run through the experiment runner.

The pattern to copy: install the controller where ``ros2 run`` finds it (here a prefix of its
own in the test's folder), run an experiment with ``--controller external``, read the bag.
"""
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from sensor_msgs.msg import JointState

from experiment_runner.bag.reader import load_run
from experiment_runner.testing import install_executable, run_experiment_runner
from experiment_runner.trajectories import TrajectorySpec, sample
from platform_sim import contract
from platform_sim.contract import Y
from platform_sim.loop_entities import PER_STEP_QOS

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


def stop_signals_caught(pid: int) -> bool:
    """Whether the process has installed its own handler of SIGTERM (the example does, with
    SIGINT's, as its first statement; Python itself never catches SIGTERM)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = int(next(line.split()[1] for line in status.splitlines()
                    if line.startswith("SigCgt:")), 16)
    return bool(mask & (1 << (signal.SIGTERM - 1)))


def stopped_at_a_random_moment(ros_graph, states: list, rng: random.Random,
                               while_running: bool, what: str) -> subprocess.Popen:
    """The example started, then SIGINT once to three times (and maybe SIGTERM after, as
    ros2 launch escalates) at a random moment within 0.3 s of its handlers being installed,
    or of the loop running with it; waited for."""
    example = subprocess.Popen([sys.executable, str(CONTROLLER)], env=ros_graph.env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    try:
        ros_graph.wait_for(lambda: stop_signals_caught(example.pid)
                           or example.poll() is not None, 30, f"{what}: the handlers")
        if while_running:
            before = len(states)
            ros_graph.wait_for(lambda: len(states) > before + 20 or example.poll() is not None,
                               120, f"{what}: the loop")
        signals = [signal.SIGINT] * rng.randint(1, 3) + [signal.SIGTERM] * rng.randint(0, 1)
        for sig, delay in zip(signals, [rng.uniform(0.0, 0.3)] + [
                rng.uniform(0.0, 0.05) for _ in signals[1:]], strict=True):
            moment = time.monotonic() + delay  # the random moment is the point of the test
            ros_graph.wait_for(lambda: time.monotonic() >= moment, 1, "the moment")  # noqa: B023
            example.send_signal(sig)
        example.out, example.err = example.communicate(timeout=30)
    finally:
        if example.poll() is None:
            example.kill()
            example.wait()
    return example


def test_the_example_stops_with_exit_0_whatever_the_moment_of_repeated_sigints(ros_graph):
    """As ros2 launch stops it, at random moments: while it imports and starts, or while it
    answers states; exit 0, no traceback, its last line printed. The moment before its first
    statement (the interpreter's own start) is not covered: no code of the example runs yet."""
    seed = random.randrange(2**32)
    rng = random.Random(seed)
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, PER_STEP_QOS, raw=True)
    ros_graph.publish_trajectory(sample(TrajectorySpec(profile="hold", duration_s=60), 1e-3))
    for attempt in range(8):
        plant = ros_graph.start_plant(fidelity="analytical")
        what = f"attempt {attempt} (seed {seed})"
        example = stopped_at_a_random_moment(ros_graph, states, rng, attempt % 2 == 1, what)
        assert example.returncode == 0, f"{what}: exit {example.returncode}: {example.err}"
        assert "Traceback" not in example.err and "Exception" not in example.err, (
            f"{what}: {example.err}")
        last = example.out.splitlines()[-1:]
        assert last in (["pd_controller: stopped"], ["pd_controller: stopped while starting"]
                        ), f"{what}: {example.out!r}"
        assert plant.stop() == 0
