"""BagWriter output against rosbags, mcap + mcap_ros2, and its own metadata.yaml."""
import warnings
from pathlib import Path

import pytest
import yaml
from bag_samples import exact_cdr, ros_type_name, run_payloads, stamp, write_run_bag
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String

from experiment_runner.bag import (
    BagWriter,
    message_definition,
    qos_profile,
    type_description_hash,
)
from experiment_runner.bag.writer import (
    MCAP_PROFILE,
    QOS_PRESETS,
    ROSBAG2_METADATA_RECORD,
)
from platform_sim import contract

JAZZY = get_typestore(Stores.ROS2_JAZZY)


def read_metadata_yaml(folder: Path) -> dict:
    return yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory, small_run) -> Path:
    folder = tmp_path_factory.mktemp("bags") / "run"
    write_run_bag(folder, small_run, custom_data={"operator": "ci", "trial": 3})
    return folder


def test_rosbags_reads_and_deserializes_every_message(run_bag, small_run):
    payloads = run_payloads(small_run.steps)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with Reader(run_bag) as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
            seen = dict.fromkeys(counts, 0)
            for connection, _, raw in reader.messages():
                JAZZY.deserialize_cdr(raw, connection.msgtype)
                seen[connection.topic] += 1
            assert reader.message_count == sum(counts.values())
            assert reader.storage.metadata.custom == {"operator": "ci", "trial": "3"}
            assert reader.ros_distro == "jazzy"
    assert seen == counts
    assert counts[contract.STATE_TOPIC] == len(payloads["state"])
    first_state = JAZZY.deserialize_cdr(payloads["state"][0], "sensor_msgs/msg/JointState")
    assert list(first_state.position) == [small_run.position[0, i] for i in
                                          (2, 0, 1, 3, 5, 4, 7, 6)]


def test_mcap_ros2_decodes_every_message(run_bag):
    (path,) = run_bag.glob("*.mcap")
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == MCAP_PROFILE and header.library.startswith("experiment_runner")
        summary = reader.get_summary()
        decoded = sum(1 for _ in reader.iter_decoded_messages())
    assert decoded == summary.statistics.message_count
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
        assert schema.data.decode() == message_definition(schema.name)
        assert channel.metadata["topic_type_hash"] == type_description_hash(schema.name)


def test_metadata_yaml_tells_the_truth_about_the_file(run_bag):
    metadata = read_metadata_yaml(run_bag)
    (path,) = run_bag.glob("*.mcap")
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        last_record = [m for m in reader.iter_metadata() if m.name == ROSBAG2_METADATA_RECORD][-1]
    stats = summary.statistics
    assert metadata["version"] == 9 and metadata["storage_identifier"] == "mcap"
    assert metadata["ros_distro"] == "jazzy"
    assert metadata["relative_file_paths"] == [path.name]
    assert metadata["message_count"] == stats.message_count
    assert metadata["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time
    assert metadata["duration"]["nanoseconds"] == stats.message_end_time - stats.message_start_time
    assert metadata["files"] == [{
        "path": path.name,
        "starting_time": {"nanoseconds_since_epoch": stats.message_start_time},
        "duration": {"nanoseconds": stats.message_end_time - stats.message_start_time},
        "message_count": stats.message_count}]
    assert metadata["compression_format"] == "" and metadata["compression_mode"] == ""
    by_topic = {c.topic: c for c in summary.channels.values()}
    for entry in metadata["topics_with_message_count"]:
        topic = entry["topic_metadata"]
        channel = by_topic[topic["name"]]
        assert entry["message_count"] == stats.channel_message_counts.get(channel.id, 0)
        assert topic["type"] == summary.schemas[channel.schema_id].name
        assert topic["serialization_format"] == "cdr"
        assert topic["type_description_hash"] == channel.metadata["topic_type_hash"]
        assert isinstance(topic["offered_qos_profiles"], list)  # v9: a list, not a string
        assert yaml.safe_load(channel.metadata["offered_qos_profiles"]) == topic[
            "offered_qos_profiles"]
    # The last "rosbag2" record in the MCAP carries the same metadata, as rosbag2 writes it.
    assert yaml.safe_load(last_record.metadata["serialized_metadata"]) == metadata


def test_qos_profiles_use_rosbag2_v9_enums(run_bag):
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
              for t in read_metadata_yaml(run_bag)["topics_with_message_count"]}
    (clock,) = topics[contract.CLOCK_TOPIC]
    assert (clock["history"], clock["depth"], clock["reliability"], clock["durability"]) == (
        "keep_last", 5, "best_effort", "volatile")
    assert topics["/experiment/configuration"][0]["durability"] == "transient_local"
    assert clock["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert clock["liveliness"] == "automatic"
    assert clock["avoid_ros_namespace_conventions"] is False
    assert list(clock) == list(qos_profile("reliable")) and set(QOS_PRESETS) == {
        "reliable", "sensor_data", "transient_local"}


def test_sequence_counts_up_per_channel(run_bag):
    (path,) = run_bag.glob("*.mcap")
    sequences: dict[int, list[int]] = {}
    with open(path, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            sequences.setdefault(channel.id, []).append(message.sequence)
    assert all(s == list(range(len(s))) for s in sequences.values())


def test_payload_bytes_are_stored_exactly(tmp_path):
    message = JointState(header=Header(stamp=stamp(7), frame_id="f"), name=["a"],
                         position=[1.0], velocity=[2.0], effort=[3.0])
    payload = exact_cdr(message)
    with BagWriter(tmp_path / "one", compression="none") as bag:
        bag.add_topic("/joints", ros_type_name(message))
        bag.write("/joints", payload, 7, publish_time_ns=5)
    (path,) = (tmp_path / "one").glob("*.mcap")
    with open(path, "rb") as stream:
        ((_, _, stored),) = make_reader(stream).iter_messages()
    assert (stored.data, stored.log_time, stored.publish_time) == (payload, 7, 5)
    assert deserialize_message(stored.data, JointState) == message


def test_split_bag_lists_its_files_and_rosbags_reads_across(tmp_path, small_run):
    folder = tmp_path / "split"
    write_run_bag(folder, small_run, max_file_bytes=20_000, flush_every_messages=200)
    metadata = read_metadata_yaml(folder)
    names = [f"split_{i}.mcap" for i in range(len(metadata["files"]))]
    assert len(names) >= 3
    assert metadata["relative_file_paths"] == names
    assert set(names) == {p.name for p in folder.glob("*.mcap")}
    assert sum(f["message_count"] for f in metadata["files"]) == metadata["message_count"]
    starts = [f["starting_time"]["nanoseconds_since_epoch"] for f in metadata["files"]]
    assert starts == sorted(starts)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with Reader(folder) as reader:
            assert sum(1 for _ in reader.messages()) == metadata["message_count"]
    sequences = []  # the sequence goes on across files
    for name in names:
        with open(folder / name, "rb") as stream:
            sequences += [m.sequence for _, c, m in make_reader(stream).iter_messages(
                topics=[contract.CLOCK_TOPIC], log_time_order=False)]
    assert sequences == list(range(small_run.steps))


def test_provisional_metadata_exists_while_writing(tmp_path):
    folder = tmp_path / "live"
    bag = BagWriter(folder, custom_data={"run": "a"})
    bag.add_topic(contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock")
    bag.write(contract.CLOCK_TOPIC, exact_cdr(Clock(clock=stamp(1))), 1)
    provisional = read_metadata_yaml(folder)
    assert provisional["relative_file_paths"] == ["live_0.mcap"]
    assert [t["topic_metadata"]["name"] for t in provisional["topics_with_message_count"]] == [
        contract.CLOCK_TOPIC]
    assert provisional["custom_data"] == {"run": "a"}
    assert bag.message_counts == {contract.CLOCK_TOPIC: 1}
    bag.close()
    bag.close()  # idempotent
    assert read_metadata_yaml(folder)["message_count"] == 1


def test_misuse_is_refused(tmp_path):
    folder = tmp_path / "bag"
    bag = BagWriter(folder)
    channel = bag.add_topic("/s", "std_msgs/msg/String")
    with pytest.raises(ValueError, match="already added"):
        bag.add_topic("/s", "std_msgs/msg/String")
    with pytest.raises(KeyError):
        bag.write("/unknown", b"", 0)
    with pytest.raises(ValueError, match="unknown QoS keys"):
        bag.add_topic("/t", "std_msgs/msg/String", {"reliabilty": "reliable"})
    assert bag.add_topic("/u", "std_msgs/msg/String", {"depth": 3}) == channel + 1
    bag.close()
    with pytest.raises(ValueError, match="closed"):
        bag.write(channel, exact_cdr(String(data="x")), 0)
    with pytest.raises(FileExistsError):
        BagWriter(folder)
