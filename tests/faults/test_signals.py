"""Stopping: one SIGINT (or SIGTERM) stops every executable cleanly, a second one cannot cut the
closing short, and both work when the process inherited SIGINT ignored, as a job started in the
background by a script does (the nodes are also started with the default a terminal gives).
Cleanly: the documented exit code, no "Traceback" and no "Exception ignored" in the output,
every bag closed and complete."""
import itertools
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from ament_index_python.packages import get_package_prefix
from faults_support import no_processes_left, recorded_steps, start_runner, wait_until
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from experiment_runner.bag.reader import bag_info, iter_messages
from experiment_runner.bag.writer import BagWriter
from experiment_runner.foxglove_bridge import free_port
from experiment_runner.processes import ignore_sigint
from experiment_runner.trajectories import TrajectorySpec, sample
from platform_sim import contract, messages
from platform_sim.contract import PlatformMeasurement

pytestmark = pytest.mark.graph

# What a user or ros2 launch sends: one signal; Ctrl-C in the terminal and launch forwarding it
# (two SIGINTs a few ms apart); launch escalating; a service manager's SIGTERM.
SEQUENCES = {"sigint": [signal.SIGINT], "sigint twice": [signal.SIGINT, signal.SIGINT],
             "sigint then sigterm": [signal.SIGINT, signal.SIGTERM],
             "sigterm": [signal.SIGTERM]}
UNCLEAN = ("Traceback", "Exception ignored")
# SIGINT as a background job of a script inherits it, or as started from a terminal
INHERITED = {"sigint ignored": signal.SIG_IGN, "sigint default": signal.SIG_DFL}


@pytest.fixture(params=INHERITED)
def inherited(request) -> int:
    """The SIGINT disposition the executable under test inherits."""
    return INHERITED[request.param]


def send(pid: int, sequence: list[int], gap_s: float = 0.005) -> None:
    for sig in sequence:
        os.kill(pid, sig)
        time.sleep(gap_s)


def assert_clean(output: str) -> None:
    for marker in UNCLEAN:
        assert marker not in output, output


def assert_bag_complete(bag: Path) -> None:
    """Closed, and metadata.yaml and the MCAP summary count exactly the messages it holds."""
    info = bag_info(bag)
    assert info["complete"], info
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in metadata["topics_with_message_count"]}
    held = Counter(item.topic for item in iter_messages(bag))
    assert counts == {topic: entry["message_count"] for topic, entry in info["topics"].items()}
    assert counts == {topic: held[topic] for topic in counts}
    assert counts[contract.STATE_TOPIC] > 0


def stop_and_check(process, sequence: list[int], gap_s: float = 0.005) -> None:
    send(process.pid, sequence, gap_s)
    try:
        code = process.popen.wait(15)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{process.name} still running 15 s after {sequence}") from None
    output = process.log_path.read_text(errors="replace")
    assert code == 0, output
    assert_clean(output)


@pytest.mark.parametrize("sequence", ["sigint twice", "sigterm"])
def test_a_running_plant_stops_cleanly(ros_graph, inherited, sequence):
    ros_graph.child_sigint = inherited
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, raw=True)
    ros_graph.act_as_controller(lambda measurement: np.array([1.0, 1.0]))
    plant = ros_graph.start_plant(fidelity="analytical")
    ros_graph.wait_for(lambda: len(states) > 300, 60, "300 steps of the loop")
    stop_and_check(plant, SEQUENCES[sequence])


@pytest.mark.parametrize("package, executable", [("platform_sim", "plant"),
                                                 ("servo_controller", "pdf"),
                                                 ("experiment_runner", "runner")])
def test_a_signal_while_the_executable_starts_stops_it_quietly(ros_graph, inherited, package,
                                                                executable):
    """Importing a node's modules takes seconds. A SIGINT then was lost by a background job
    (it ran on until a second signal) or printed a KeyboardInterrupt traceback. The signal is
    sent here as soon as rclpy's library is loaded: the module's imports have begun, and take
    a second or more from there."""
    ros_graph.child_sigint = inherited
    process = ros_graph.start(executable, package, executable)
    maps, deadline = Path(f"/proc/{process.pid}/maps"), time.monotonic() + 30
    while "librcl.so" not in maps.read_text():
        assert process.popen.poll() is None and time.monotonic() < deadline, \
            process.log_path.read_text(errors="replace")
        time.sleep(0.001)
    stop_and_check(process, SEQUENCES["sigint"])


def act_as_plant(ros_graph, period_s: float = 0.002) -> None:
    """States of a platform at rest, one per ``period_s`` of wall time, stamped 1 ms apart
    (the controllers' following-error alarm is off: the platform does not follow)."""
    states = ros_graph.publisher(contract.STATE_TOPIC, JointState)
    joints, steps = len(contract.STATE_JOINTS), itertools.count()
    ros_graph.probe.create_timer(period_s, lambda: states.publish(messages.encode_state(
        PlatformMeasurement(next(steps) * 1_000_000, np.zeros(joints), np.zeros(joints),
                            np.zeros(2)))))


@pytest.mark.parametrize("controller, stops", [("smc", 4), ("pdf", 12)])
def test_a_running_controller_stops_cleanly_every_time(ros_graph, controller, stops):
    """Each sequence in turn, on a controller answering a stream of states, started with
    SIGINT ignored and not in turn. The pdf node is stopped twelve times: the InvalidHandle
    message of an executor collected after its context came about one stop in five."""
    commands = ros_graph.subscribe(contract.COMMAND_TOPIC, JointState, raw=True)
    ros_graph.publish_trajectory(sample(TrajectorySpec(profile="cyclic", cycle_period_s=0.5,
                                                       cycles=200), 1e-3))
    act_as_plant(ros_graph)
    for attempt in range(stops):
        ros_graph.child_sigint = list(INHERITED.values())[attempt % 2]
        before = len(commands)
        process = ros_graph.start_controller(controller, following_error_limit_m=0.0)
        ros_graph.wait_for(lambda before=before: len(commands) > before + 100, 30,
                           f"{controller} {attempt} answering")
        stop_and_check(process, list(SEQUENCES.values())[attempt % len(SEQUENCES)])


def test_player_stops_cleanly(ros_graph, tmp_path):
    bag = tmp_path / "bag"
    with BagWriter(bag) as writer:
        channel = writer.add_topic(contract.STATE_TOPIC, "sensor_msgs/msg/JointState")
        for k in range(2000):
            writer.write(channel, serialize_message(JointState(name=["platform_y"])),
                         k * 1_000_000)
    clocks = ros_graph.subscribe(contract.CLOCK_TOPIC, Clock)
    for sequence in ("sigint", "sigint twice"):
        player = ros_graph.start("player", "experiment_runner", "player",
                                 arguments=[str(bag), "--rate", "0.1"])
        ros_graph.wait_for(lambda: len(clocks) > 5, 30, "the replay's clock")
        stop_and_check(player, SEQUENCES[sequence])
        clocks.clear()


@pytest.mark.parametrize("sequence, gap_s", [("sigint", 0.005), ("sigint twice", 0.005),
                                             ("sigint twice", 0.25), ("sigterm", 0.005)])
def test_foxglove_bridge_stops_cleanly(ros_graph, sequence, gap_s):
    """0.25 s: the second signal comes while the bridge closes (it gives its clients half a
    second to get what it holds)."""
    bridge = ros_graph.start("foxglove_bridge", "experiment_runner", "foxglove_bridge",
                             arguments=["--port", str(free_port())])
    ros_graph.wait_for(lambda: "ws://" in bridge.log_path.read_text(errors="replace"), 30,
                       "the bridge's server")
    stop_and_check(bridge, SEQUENCES[sequence], gap_s)


@pytest.mark.parametrize("sequence", ["sigint then sigterm"])
def test_runner_stops_cleanly_with_a_complete_bag(tmp_path, sequence):
    runner = start_runner(tmp_path, "plant.fidelity=analytical", "trajectory.duration_s=60")
    wait_until(lambda: recorded_steps(tmp_path) >= 300, 60, "300 recorded steps", runner)
    send(runner.pid, SEQUENCES[sequence])
    _, err = runner.communicate(timeout=30)
    assert runner.returncode == 1 and "interrupted at step" in err, err
    assert_clean(err)
    assert_bag_complete(tmp_path / "bags" / "fault")
    wait_until(lambda: no_processes_left(tmp_path), 10, "no process left")


def test_paper_run_stops_cleanly_and_says_what_ran(tmp_path):
    script = Path(get_package_prefix("experiment_runner")) / "bin/run-paper-experiments"
    results = tmp_path / "results"
    paper = subprocess.Popen(
        [str(script), "--results", str(results), "--quiet", "--only", "cyclic_pdf_reduced",
         "--set", "cycles=30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, preexec_fn=ignore_sigint)
    bag = results / "bags" / "cyclic_pdf_reduced"
    wait_until(lambda: recorded_steps(results, "cyclic_pdf_reduced") >= 300, 60,
               "300 recorded steps", paper)
    send(paper.pid, SEQUENCES["sigint twice"])
    out, err = paper.communicate(timeout=30)
    assert paper.returncode == 1 and "interrupted at step" in err, out + err
    assert_clean(out + err)
    assert_bag_complete(bag)
    runs = json.loads((results / "runs.json").read_text())["runs"]
    assert runs["cyclic_pdf_reduced"]["status"].startswith("FAILED: ")
    assert "interrupted at step" in runs["cyclic_pdf_reduced"]["status"]
    assert not (results / "report.md").exists()  # stopped, not analysed


# The policy itself, in a bare process: a signal inside a closing section waits for its end;
# a later one is ignored; a node being destroyed is not interrupted.
POLICY = textwrap.dedent("""
    import os, signal, sys, time
    from platform_sim.stopping import closing, stop_on_signals
    stop_on_signals()
    raised = []
    try:
        with closing():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            raised.append("inside")  # not reached if the signal cut the section short
    except KeyboardInterrupt:
        raised.append("at the end")
    os.kill(os.getpid(), signal.SIGINT)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(0.05)
    print(raised)
""")

SLOW_DESTROY = textwrap.dedent("""
    import sys, time
    from rclpy.node import Node
    from platform_sim.node_main import spin_node

    class SlowToDestroy(Node):
        def __init__(self):
            super().__init__("slow_to_destroy")
            self.create_timer(0.01, lambda: print("spinning", flush=True))
        def destroy_node(self):
            print("destroying", flush=True)
            time.sleep(1.0)
            super().destroy_node()
            print("destroyed", flush=True)

    sys.exit(spin_node(SlowToDestroy, "slow_to_destroy"))
""")


def bare_process(code: str, sigint: int = signal.SIG_IGN, env: dict | None = None
                 ) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, sigint))



def test_a_signal_during_closing_takes_effect_at_its_end_and_later_ones_are_ignored(inherited):
    child = bare_process(POLICY, inherited)
    out, err = child.communicate(timeout=30)
    assert child.returncode == 0 and out.strip() == "['inside', 'at the end']", out + err


def test_signals_inside_destroy_node_do_not_interrupt_it(ros_graph, inherited):
    child = bare_process(SLOW_DESTROY, inherited, ros_graph.env)
    assert child.stdout.readline().strip() == "spinning"
    os.kill(child.pid, signal.SIGINT)
    while child.stdout.readline().strip() != "destroying":
        pass
    send(child.pid, SEQUENCES["sigint then sigterm"])
    out, err = child.communicate(timeout=30)
    assert child.returncode == 0 and out.strip() == "destroyed", out + err
    assert_clean(err)
