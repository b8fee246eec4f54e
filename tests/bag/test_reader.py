"""load_run / iter_messages / bag_info on our bags and on bags laid out like ros2 bag record's."""
import json
import tracemalloc

import numpy as np
import pytest
from bag_samples import (
    DIAGNOSTICS_EVERY_STEPS,
    exact_cdr,
    run_payloads,
    write_like_ros2_bag_record,
    write_run_bag,
)
from sensor_msgs.msg import JointState

from experiment_runner.bag import (
    BagWriter,
    bag_info,
    iter_messages,
    load_run,
    message_definition,
    type_description_hash,
)
from experiment_runner.bag.writer import (
    FileEntry,
    Topic,
    bag_metadata,
    qos_profiles,
    write_metadata_yaml,
)
from platform_sim import contract, messages
from platform_sim.contract import PlatformMeasurement
from servo_controller.reference import SampledTrajectory
from servo_controller.trajectory_layout import plain_layout_arrays, trajectory_cdr


def assert_run_matches(record, run):
    np.testing.assert_array_equal(record.state_time_ns, run.state_time_ns)
    assert record.state_time_ns.dtype == np.int64
    np.testing.assert_array_equal(record.position, run.position)
    np.testing.assert_array_equal(record.velocity, run.velocity)
    np.testing.assert_array_equal(record.applied_force_n, run.applied_force_n)
    np.testing.assert_array_equal(record.command_time_ns, run.state_time_ns)
    np.testing.assert_array_equal(record.command_force_n, run.command_force_n)
    np.testing.assert_array_equal(record.clock_time_ns, run.state_time_ns)
    np.testing.assert_array_equal(record.reference.time_ns, run.reference_time_ns)
    np.testing.assert_array_equal(record.reference.position, run.reference_position)
    np.testing.assert_array_equal(record.reference.velocity, run.reference_velocity)
    np.testing.assert_array_equal(record.reference.acceleration, run.reference_acceleration)
    assert record.configuration == run.configuration
    expected_arrays = -(-run.steps // DIAGNOSTICS_EVERY_STEPS)
    assert len(record.diagnostics) == 2 * expected_arrays
    plant, servo = record.diagnostics[:2]
    assert (plant.time_ns, plant.name, plant.level, plant.message) == (
        run.state_time_ns[0], "plant", 0, "running")
    assert servo.level == 1 and servo.values == {"motor": "motor_1", "force_n": "250"}


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_load_run_gives_back_the_run(tmp_path, small_run, compression):
    write_run_bag(tmp_path / "run", small_run, compression=compression)
    assert_run_matches(load_run(tmp_path / "run"), small_run)


def test_split_bag_is_read_in_order_across_files(tmp_path, small_run):
    folder = tmp_path / "split"
    write_run_bag(folder, small_run, max_file_bytes=20_000, flush_every_messages=200)
    files = sorted(folder.glob("*.mcap"))
    assert len(files) >= 3
    assert_run_matches(load_run(folder), small_run)
    times = [m.log_time_ns for m in iter_messages(folder)]
    assert times == sorted(times)
    assert len(times) == bag_info(folder)["message_count"] == 3 * small_run.steps + 2 + 1 + 3


def test_configuration_falls_back_to_custom_data(tmp_path, small_run):
    folder = tmp_path / "run"
    write_run_bag(folder, small_run, configuration_on_topic=False,
                  custom_data={"configuration": json.dumps({"from": "custom_data"})})
    assert load_run(folder).configuration == {"from": "custom_data"}


def test_iter_messages_filters_topics_and_decodes(tmp_path, small_run):
    write_run_bag(tmp_path / "run", small_run)
    clock = list(iter_messages(tmp_path / "run", topics=[contract.CLOCK_TOPIC]))
    assert {m.topic for m in clock} == {contract.CLOCK_TOPIC}
    assert [m.message.clock.nanosec for m in clock[:3]] == [0, 1_000_000, 2_000_000]
    assert [m.log_time_ns for m in clock] == list(small_run.state_time_ns)


def test_bag_info_counts_topics(tmp_path, small_run):
    write_run_bag(tmp_path / "run", small_run)
    info = bag_info(tmp_path / "run")
    assert info["complete"]
    assert info["topics"][contract.STATE_TOPIC] == {
        "type": "sensor_msgs/msg/JointState", "message_count": small_run.steps}
    assert info["topics"][contract.TRAJECTORY_TOPIC]["message_count"] == 2
    assert info["start_ns"] == small_run.state_time_ns[0]
    assert info["duration_ns"] == small_run.state_time_ns[-1] - small_run.state_time_ns[0]


@pytest.mark.parametrize("chunked", [True, False])
def test_reads_a_split_ros2_bag_record_layout(tmp_path, small_run, chunked):
    """Two files as --max-bag-size leaves them, messages within a file slightly out of
    log-time order (receive order), metadata.yaml listing both."""
    folder = tmp_path / "recorded"
    folder.mkdir()
    payloads = run_payloads(small_run.steps)
    topics = [Topic(name, type_name, message_definition(type_name),
                    type_description_hash(type_name), tuple(qos_profiles("reliable")))
              for name, type_name in [(contract.STATE_TOPIC, "sensor_msgs/msg/JointState"),
                                      (contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock")]]
    messages = []
    for step, time_ns in enumerate(small_run.state_time_ns):
        messages.append((contract.CLOCK_TOPIC, int(time_ns), payloads["clock"][step]))
        messages.append((contract.STATE_TOPIC, int(time_ns) - 1, payloads["state"][step]))
    half = len(messages) // 2
    entries = []
    for index, part in enumerate([messages[:half], messages[half:]]):
        name = f"recorded_{index}.mcap"
        write_like_ros2_bag_record(folder / name, topics, part, chunked=chunked)
        times = [t for _, t, _ in part]
        entries.append(FileEntry(name, len(part), min(times), max(times)))
    counts = [(t, sum(1 for m in messages if m[0] == t.name)) for t in topics]
    write_metadata_yaml(folder, bag_metadata(counts, entries, None))

    read = [(m.topic, m.log_time_ns) for m in iter_messages(folder)]
    assert read == sorted(((t, lt) for t, lt, _ in messages), key=lambda x: x[1])
    record = load_run(folder)
    np.testing.assert_array_equal(record.position, small_run.position)
    np.testing.assert_array_equal(record.clock_time_ns, small_run.state_time_ns)
    assert record.command_time_ns.shape == (0,) and record.command_force_n.shape == (0, 2)
    assert record.reference.position.shape == (0, 2) and record.configuration == {}


def test_joint_arrays_left_empty_read_as_nan(tmp_path):
    folder = tmp_path / "partial"
    with BagWriter(folder) as bag:
        bag.add_topic(contract.STATE_TOPIC, "sensor_msgs/msg/JointState")
        only_travel = JointState(name=["platform_y", "unknown_joint"], position=[1.5, 9.0])
        bag.write(contract.STATE_TOPIC, exact_cdr(only_travel), 10)
    record = load_run(folder)
    assert record.position[0, contract.Y] == 1.5
    assert np.isnan(record.position[0, 1:]).all() and np.isnan(record.velocity).all()
    assert np.isnan(record.applied_force_n).all()


def test_a_reference_in_the_runners_layout_reads_as_the_arrays_it_was_made_of(tmp_path):
    """The runner's reference is decoded as arrays (no Python object per point); the bytes
    are a JointTrajectory, so the schema's decoder reads the same values."""
    times = 5_000_000 + np.arange(50, dtype=np.int64) * 1_000_000
    t = np.linspace(0.0, 1.0, 50)
    trajectory = SampledTrajectory(times, np.c_[t, 0.1 * t], np.c_[t ** 2, 0 * t],
                                   np.c_[np.sin(t), np.cos(t)])
    cdr = trajectory_cdr(trajectory, start_ns=5_000_000)
    assert plain_layout_arrays(cdr) is not None  # the reader's fast path takes it
    with BagWriter(tmp_path / "bag") as bag:
        bag.write(bag.add_topic(contract.TRAJECTORY_TOPIC, "trajectory_msgs/msg/JointTrajectory",
                                "transient_local"), cdr, 0)
    reference = load_run(tmp_path / "bag").reference
    generic = next(iter_messages(tmp_path / "bag")).message
    assert [p.positions[0] for p in generic.points] == trajectory.position[:, 0].tolist()
    for name in ("time_ns", "position", "velocity", "acceleration"):
        np.testing.assert_array_equal(getattr(reference, name), getattr(trajectory, name))


def test_load_run_needs_little_more_memory_than_the_arrays_it_returns(tmp_path):
    """The analysis' memory is bounded by the decoded arrays it keeps, not by the bag: a long
    reference must not be built as a Python object per point, nor rows kept twice."""
    steps = 20_000
    times = np.arange(steps, dtype=np.int64) * 1_000_000
    t = times / 1e9
    reference = SampledTrajectory(times, np.c_[t, 0 * t], np.c_[0 * t + 1, 0 * t],
                                  np.zeros((steps, 2)))
    with BagWriter(tmp_path / "bag") as bag:
        channels = {topic: bag.add_topic(topic, type_name) for topic, type_name in (
            (contract.STATE_TOPIC, "sensor_msgs/msg/JointState"),
            (contract.COMMAND_TOPIC, "sensor_msgs/msg/JointState"),
            (contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock"))}
        bag.write(bag.add_topic(contract.TRAJECTORY_TOPIC, "trajectory_msgs/msg/JointTrajectory",
                                "transient_local"), trajectory_cdr(reference), 0)
        for k, time_ns in enumerate(times.tolist()):
            m = PlatformMeasurement(time_ns, [k * 1e-6] * 8, [1e-3] * 8, [1.0, 2.0])
            bag.write(channels[contract.STATE_TOPIC], messages.encode_state(m), time_ns)
            bag.write(channels[contract.COMMAND_TOPIC],
                      messages.encode_command(time_ns, np.array([1.0, 2.0])), time_ns)
            bag.write(channels[contract.CLOCK_TOPIC], messages.clock_cdr(time_ns), time_ns)
    load_run(tmp_path / "bag")  # decoders and caches built once, outside the measurement
    tracemalloc.start()
    try:
        record = load_run(tmp_path / "bag")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    kept = sum(v.nbytes for v in vars(record).values() if isinstance(v, np.ndarray)) + sum(
        v.nbytes for v in vars(record.reference).values())
    assert record.state_time_ns.size == steps and record.reference.time_ns.size == steps
    assert peak < 2.5 * kept, (peak / 2**20, kept / 2**20)
