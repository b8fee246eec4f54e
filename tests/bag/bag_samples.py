"""Real CDR payloads (rclpy) and a synthetic lockstep run, for the bag tests.

(A module of its own name, not conftest: other test folders have a conftest too.)
"""
import functools
import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from experiment_runner.bag import BagWriter, message_definition
from experiment_runner.bag.reader import CONFIGURATION_TOPIC
from experiment_runner.bag.writer import MCAP_PROFILE, ROSBAG2_METADATA_RECORD
from platform_sim import contract

_codecs: dict[str, tuple] = {}
JAZZY = get_typestore(Stores.ROS2_JAZZY)


def ros_type_name(message) -> str:
    return f"{type(message).__module__.split('.')[0]}/msg/{type(message).__name__}"


def exact_cdr(message) -> bytes:
    """rclpy's CDR of `message`, cut to the exact payload (Fast DDS may append junk bytes).

    The length is that of mcap_ros2's re-encoding of rclpy's bytes (padding bytes may
    differ: Fast DDS leaves them uninitialised, so the bytes are not compared). The cut is
    proven exact, not assumed: rclpy decodes it back to `message` and refuses one byte less.
    """
    type_name = ros_type_name(message)
    if type_name not in _codecs:
        definition = message_definition(type_name)
        _codecs[type_name] = (generate_dynamic(type_name, definition)[type_name],
                              serialize_dynamic(type_name, definition)[type_name])
    decode, encode = _codecs[type_name]
    buffer = bytes(serialize_message(message))
    exact = buffer[: len(encode(decode(buffer)))]
    assert deserialize_message(exact, type(message)) == message
    with pytest.raises(RuntimeError):  # rclpy's RMWError: buffer too short
        deserialize_message(exact[:-1], type(message))
    return exact


def stamp(time_ns: int) -> Time:
    return Time(sec=time_ns // 1_000_000_000, nanosec=time_ns % 1_000_000_000)


STEP_NS = 1_000_000  # 1 kHz
# The plant publishes its joints in a different order than the contract's: map by name.
STATE_ORDER = (2, 0, 1, 3, 5, 4, 7, 6)
STATE_NAMES = [contract.STATE_JOINTS[i] for i in STATE_ORDER]


@dataclass(frozen=True)
class SyntheticRun:
    """What a run bag holds, as the arrays load_run must give back."""

    steps: int
    state_time_ns: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    applied_force_n: np.ndarray
    command_force_n: np.ndarray
    reference_time_ns: np.ndarray
    reference_position: np.ndarray
    reference_velocity: np.ndarray
    reference_acceleration: np.ndarray
    configuration: dict


def synthetic_run(steps: int) -> SyntheticRun:
    time_ns = 5_000_000_000 + np.arange(steps, dtype=np.int64) * STEP_NS
    k = np.arange(steps)[:, None]
    position = 0.001 * k + np.arange(8)
    velocity = -0.002 * k + 10 * np.arange(8)
    effort = np.zeros((steps, 8))
    effort[:, contract.SCALE_1] = 3.0 + 0.1 * k[:, 0]
    effort[:, contract.SCALE_2] = -4.0 - 0.1 * k[:, 0]
    points = 5
    return SyntheticRun(
        steps=steps,
        state_time_ns=time_ns,
        position=position,
        velocity=velocity,
        applied_force_n=effort[:, [contract.SCALE_1, contract.SCALE_2]],
        command_force_n=np.column_stack([0.5 * k[:, 0], -0.25 * k[:, 0]]),
        reference_time_ns=time_ns[0] + 250_000_000 * np.arange(points),
        reference_position=np.column_stack([np.linspace(0, 1, points),
                                            np.linspace(0, 0.1, points)]),
        reference_velocity=np.column_stack([np.full(points, 2.0), np.full(points, 0.2)]),
        reference_acceleration=np.column_stack([np.zeros(points), np.ones(points)]),
        configuration={"plant": {"mass_kg": 12.5}, "controller": "pid", "seed": 7},
    )


def state_message(run: SyntheticRun, step: int) -> JointState:
    return JointState(
        header=Header(stamp=stamp(int(run.state_time_ns[step])), frame_id=contract.STATE_FRAME),
        name=STATE_NAMES,
        position=[float(run.position[step, i]) for i in STATE_ORDER],
        velocity=[float(run.velocity[step, i]) for i in STATE_ORDER],
        effort=[float(run.applied_force_n[step, 0]) if i == contract.SCALE_1
                else float(run.applied_force_n[step, 1]) if i == contract.SCALE_2 else 0.0
                for i in STATE_ORDER],
    )


def command_message(run: SyntheticRun, step: int) -> JointState:
    # Motor names in reverse order, to check the mapping by name.
    return JointState(
        header=Header(stamp=stamp(int(run.state_time_ns[step]))),
        name=list(reversed(contract.MOTOR_JOINTS)),
        effort=[float(run.command_force_n[step, 1]), float(run.command_force_n[step, 0])],
    )


def trajectory_message(run: SyntheticRun, scale: float = 1.0) -> JointTrajectory:
    start = int(run.reference_time_ns[0])
    order = [1, 0]  # joint names reversed
    return JointTrajectory(
        header=Header(stamp=stamp(start)),
        joint_names=[contract.REFERENCE_JOINTS[i] for i in order],
        points=[
            JointTrajectoryPoint(
                positions=[scale * float(run.reference_position[p, i]) for i in order],
                velocities=[scale * float(run.reference_velocity[p, i]) for i in order],
                accelerations=[scale * float(run.reference_acceleration[p, i]) for i in order],
                time_from_start=Duration(sec=int(t - start) // 10**9,
                                         nanosec=int(t - start) % 10**9))
            for p, t in enumerate(run.reference_time_ns)
        ],
    )


def diagnostics_message(time_ns: int) -> DiagnosticArray:
    return DiagnosticArray(header=Header(stamp=stamp(time_ns)), status=[
        DiagnosticStatus(level=DiagnosticStatus.OK, name="plant", message="running",
                         values=[KeyValue(key="step_ns", value="1000000")]),
        DiagnosticStatus(level=DiagnosticStatus.WARN, name="servo", message="saturated",
                         values=[KeyValue(key="motor", value="motor_1"),
                                 KeyValue(key="force_n", value="250")]),
    ])


@functools.cache
def run_payloads(steps: int) -> dict:
    """Exact CDR of every message of synthetic_run(steps), made once per test session."""
    run = synthetic_run(steps)
    return {
        "configuration": exact_cdr(String(data=json.dumps(run.configuration))),
        # A first, superseded reference, then the one the run follows.
        "trajectories": [exact_cdr(trajectory_message(run, scale=-1.0)),
                         exact_cdr(trajectory_message(run))],
        "state": [exact_cdr(state_message(run, k)) for k in range(steps)],
        "command": [exact_cdr(command_message(run, k)) for k in range(steps)],
        "clock": [exact_cdr(Clock(clock=stamp(int(t)))) for t in run.state_time_ns],
        "diagnostics": exact_cdr(diagnostics_message(int(run.state_time_ns[0]))),
    }


DIAGNOSTICS_EVERY_STEPS = 500


def write_run_bag(folder, run: SyntheticRun, *, configuration_on_topic: bool = True,
                  **writer_options) -> None:
    """A run as the recorder writes it: latched configuration and trajectory first, then
    per step state, command and clock; diagnostics every DIAGNOSTICS_EVERY_STEPS steps."""
    payloads = run_payloads(run.steps)
    with BagWriter(folder, **writer_options) as bag:
        configuration = bag.add_topic(CONFIGURATION_TOPIC, "std_msgs/msg/String",
                                      "transient_local")
        trajectory = bag.add_topic(contract.TRAJECTORY_TOPIC,
                                   "trajectory_msgs/msg/JointTrajectory", "transient_local")
        state = bag.add_topic(contract.STATE_TOPIC, "sensor_msgs/msg/JointState")
        command = bag.add_topic(contract.COMMAND_TOPIC, "sensor_msgs/msg/JointState")
        clock = bag.add_topic(contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock", "sensor_data")
        diagnostics = bag.add_topic(contract.DIAGNOSTICS_TOPIC,
                                    "diagnostic_msgs/msg/DiagnosticArray")
        start = int(run.state_time_ns[0])
        if configuration_on_topic:
            bag.write(configuration, payloads["configuration"], start)
        for payload in payloads["trajectories"]:
            bag.write(trajectory, payload, start)
        for step in range(run.steps):
            time_ns = int(run.state_time_ns[step])
            bag.write(state, payloads["state"][step], time_ns)
            bag.write(command, payloads["command"][step], time_ns)
            bag.write(clock, payloads["clock"][step], time_ns)
            if step % DIAGNOSTICS_EVERY_STEPS == 0:
                bag.write(diagnostics, payloads["diagnostics"], time_ns)


def write_like_ros2_bag_record(path, topics, messages, *, chunked, custom_data=None,
                               compression=CompressionType.ZSTD):
    """An MCAP file as rosbag2's plugin writes one: sequence 0, no CRCs, chunked with zstd
    (storage config compression: Zstd; or none, its default) or unchunked (the 'fastwrite'
    preset), and a "rosbag2" metadata record at the start carrying the custom_data."""
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=compression, use_chunking=chunked,
                        enable_crcs=False, chunk_size=4096)
        writer.start(profile=MCAP_PROFILE, library="libmcap 1.4.0")
        writer.add_metadata(ROSBAG2_METADATA_RECORD, {"serialized_metadata": yaml.safe_dump(
            {"version": 9, "custom_data": custom_data or {}})})
        channel_ids = {}
        for topic in topics:
            schema = writer.register_schema(topic.type_name, "ros2msg", topic.definition.encode())
            channel_ids[topic.name] = writer.register_channel(
                topic.name, "cdr", schema, topic.channel_metadata())
        for topic_name, log_time, payload in messages:
            writer.add_message(channel_ids[topic_name], log_time, payload, log_time, sequence=0)
        writer.finish()


def read_with_rosbags(folder: Path) -> list[tuple[str, int]]:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with Reader(folder) as reader:
            for connection in reader.connections:
                assert connection.msgcount == sum(
                    1 for _ in reader.messages(connections=[connection]))
            messages = []
            for connection, log_time, raw in reader.messages():
                JAZZY.deserialize_cdr(raw, connection.msgtype)
                messages.append((connection.topic, log_time))
    return messages


def chunk_indexes(path: Path) -> list:
    with open(path, "rb") as stream:
        return make_reader(stream).get_summary().chunk_indexes
