"""``ros2 launch experiment_runner graph.launch.py`` performs a move by itself.

``launch`` cannot be installed here, so the test reads the installed launch file with stand-ins
for launch's classes that record what it asks for, starts exactly those executables with
exactly those arguments and parameters (as launch_ros would pass them), records the run with a
recorder that is not ours (the mcap library's own writer, no metadata.yaml, as a killed
``ros2 bag record`` would leave it), analyses that bag, and stops everything with SIGINT.
"""
import json
import runpy
import subprocess
import sys
import types
from pathlib import Path
from types import SimpleNamespace

import pytest
from ament_index_python.packages import get_package_share_directory
from mcap.writer import Writer
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from experiment_runner.bag.schemas import SCHEMA_ENCODING, message_definition
from experiment_runner.processes import write_parameters_file
from platform_sim import contract, messages

pytestmark = pytest.mark.graph

LAUNCH_FILE = Path(get_package_share_directory("experiment_runner")) / "launch/graph.launch.py"
RECORDED = {contract.CLOCK_TOPIC: Clock, contract.STATE_TOPIC: JointState,
            contract.COMMAND_TOPIC: JointState, contract.TRAJECTORY_TOPIC: JointTrajectory}


def launched_nodes(monkeypatch, descriptions: dict | None = None, **arguments: str
                   ) -> list[dict]:
    """The Node actions of the launch file for ``arguments`` (declared defaults filled in);
    ``descriptions`` gets each argument's description (what ``--show-args`` prints)."""
    declared: dict[str, tuple[str, list | None]] = {}
    descriptions = {} if descriptions is None else descriptions

    def declare(name, default_value="", choices=None, description=None, **_):
        declared[name] = (default_value, choices)
        descriptions[name] = description

    fakes = {"launch": SimpleNamespace(LaunchDescription=lambda entities: entities),
             "launch.actions": SimpleNamespace(DeclareLaunchArgument=declare,
                                               OpaqueFunction=lambda function: function),
             "launch_ros.actions": SimpleNamespace(Node=lambda **kwargs: kwargs)}
    for name, fake in fakes.items():
        monkeypatch.setitem(sys.modules, name, types.SimpleNamespace(**vars(fake)))
    monkeypatch.setitem(sys.modules, "launch_ros", types.SimpleNamespace())
    entities = runpy.run_path(str(LAUNCH_FILE))["generate_launch_description"]()
    unknown = set(arguments) - set(declared)
    assert not unknown, f"not launch arguments: {unknown}"
    configuration = {name: arguments.get(name, default) for name, (default, _) in
                     declared.items()}
    for name, (_, choices) in declared.items():
        assert choices is None or configuration[name] in choices, (name, configuration[name])
    context = SimpleNamespace(launch_configurations=configuration)
    return [node for entity in entities if callable(entity) for node in entity(context)]


def start_as_launch_would(ros_graph, node: dict):
    """launch_ros's command line: arguments, then the node's name and each parameter entry
    (a dict becomes a file of its own) as --params-file, in order."""
    args = list(node.get("arguments", []))
    ros_args = ["--ros-args", "-r", f"__node:={node['name']}"]
    for i, entry in enumerate(node.get("parameters", [])):
        if isinstance(entry, dict):
            entry = write_parameters_file(ros_graph.work_dir / f"{node['name']}.{i}.yaml", entry)
        ros_args += ["--params-file", str(entry)]
    return ros_graph.start(node["name"], node["package"], node["executable"],
                           arguments=args + ros_args)


class OtherRecorder:
    """Raw messages to a plain MCAP file through the mcap library's writer."""

    def __init__(self, ros_graph, path: Path) -> None:
        path.parent.mkdir(parents=True)
        self._stream = open(path, "wb")
        self.writer = Writer(self._stream)
        self.writer.start(profile="ros2", library="test_launch")
        self.counts = dict.fromkeys(RECORDED, 0)
        self.subscriptions = {}
        for topic, msg_type in RECORDED.items():
            type_name = f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"
            schema = self.writer.register_schema(type_name, SCHEMA_ENCODING,
                                                 message_definition(type_name).encode())
            channel = self.writer.register_channel(topic, "cdr", schema)
            latched = topic == contract.TRAJECTORY_TOPIC
            qos = QoSProfile(depth=1 if latched else contract.PER_STEP_HISTORY_DEPTH,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                             else DurabilityPolicy.VOLATILE)
            self.subscriptions[topic] = ros_graph.probe.create_subscription(
                msg_type, topic, self._writes(topic, channel), qos, raw=True)

    def _writes(self, topic: str, channel: int):
        def write(cdr: bytes) -> None:
            now = self.counts[topic]  # log time: the step's simulated time is not needed
            self.writer.add_message(channel, now, cdr, now)
            self.counts[topic] += 1
        return write

    def close(self) -> None:
        self.writer.finish()
        self._stream.close()


def test_the_launch_file_performs_a_move_that_any_recorder_can_record(ros_graph, monkeypatch):
    move = "--profile cyclic --amplitude 0.004 --cycle-period 0.4 --cycles 1 --dwell 0.05"
    nodes = launched_nodes(monkeypatch, reference_args=move)
    assert [n["executable"] for n in nodes] == ["plant", "pdf", "reference"]
    bag = ros_graph.work_dir / "launched_bag"
    recorder = OtherRecorder(ros_graph, bag / "launched_bag_0.mcap")
    states = ros_graph.subscribe(contract.STATE_TOPIC, JointState, raw=True)
    # All at once, as launch starts them, but the reference last: until it arrives the plant
    # re-sends step 0 and nothing moves, so the recorder is matched before the move begins.
    processes = [start_as_launch_would(ros_graph, node) for node in nodes[:2]]
    ros_graph.wait_for(lambda: states and all(
        sub.get_publisher_count() for topic, sub in recorder.subscriptions.items()
        if topic != contract.TRAJECTORY_TOPIC), 60, "the recorder to match plant and controller")
    processes.append(start_as_launch_would(ros_graph, nodes[2]))
    end_of_move_ns = round((0.05 + 0.4 + 2 * 0.05 + 0.3) * 1e9)  # start, move, dwells, settle
    ros_graph.wait_for(lambda: states and messages.decode_state(states[-1]).time_ns
                       >= end_of_move_ns and recorder.counts[contract.TRAJECTORY_TOPIC], 120,
                       "the move to be performed, and the reference recorded")
    for p in processes:  # as Ctrl-C of ros2 launch: SIGINT to each
        assert p.stop() == 0, p.log_tail()
        log = p.log_path.read_text()
        assert "Traceback" not in log and "Exception ignored" not in log, log
    recorder.close()
    travel = [messages.decode_state(s).position[contract.Y] for s in states]
    assert max(travel) > 0.5 * 0.004  # it moved out, far beyond any friction dead band
    analysed = subprocess.run([str(Path(sys.prefix) / "bin/analyse-bag"), str(bag), "--json"],
                              capture_output=True, text=True, timeout=120)
    assert analysed.returncode == 0, analysed.stderr
    metrics = json.loads(analysed.stdout)
    assert metrics["state_samples"] == recorder.counts[contract.STATE_TOPIC]
    assert 0 < metrics["tracking"]["rms_m"] < 0.004  # against the recorded reference


def test_every_launch_argument_has_a_description(monkeypatch):
    """``ros2 launch experiment_runner graph.launch.py --show-args`` explains each one."""
    descriptions: dict = {}
    launched_nodes(monkeypatch, descriptions)
    assert {"controller", "fidelity", "plant_params", "controller_params", "reference",
            "reference_args"} <= set(descriptions)
    assert not [name for name, text in descriptions.items() if not text or len(text) < 20]
