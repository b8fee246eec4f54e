"""Log time never decreases in file order in a bag BagWriter writes: a late message is
reordered within the open chunk, one older than a closed chunk is refused (nothing written)."""
import pytest
from bag_samples import read_with_rosbags, run_payloads, write_like_ros2_bag_record
from mcap.reader import make_reader

from experiment_runner.bag import BagWriter
from experiment_runner.bag.checks import log_time_decreases
from experiment_runner.bag.reader import bag_info, iter_messages
from experiment_runner.bag.schemas import message_definition, type_description_hash
from experiment_runner.bag.writer import LogTimeOrderError, Topic, qos_profiles
from platform_sim import contract

MS = 1_000_000


def test_a_late_message_is_reordered_within_the_open_chunk(tmp_path):
    payloads = run_payloads(10)
    folder = tmp_path / "bag"
    with BagWriter(folder, flush_every_messages=100, flush_every_s=3600.0) as bag:
        clock = bag.add_topic(contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock")
        diagnostics = bag.add_topic(contract.DIAGNOSTICS_TOPIC,
                                    "diagnostic_msgs/msg/DiagnosticArray")
        for step in range(10):
            bag.write(clock, payloads["clock"][step], step * MS)
        bag.write(diagnostics, payloads["diagnostics"], 3 * MS)  # late, on another topic
        bag.write(diagnostics, payloads["diagnostics"], 9 * MS)  # equal: not reordered
        bag.write(clock, payloads["clock"][0], 2 * MS)  # late on its own topic
        assert bag.reordered == 2
    assert log_time_decreases(folder) == []
    times = [t for _, t in read_with_rosbags(folder)]
    assert times == sorted(times) and len(times) == 13
    # stable: the clock message of 3 ms written before the late diagnostics stays first
    topics_at_3 = [m.topic for m in iter_messages(folder) if m.log_time_ns == 3 * MS]
    assert topics_at_3 == [contract.CLOCK_TOPIC, contract.DIAGNOSTICS_TOPIC]


@pytest.mark.parametrize("split", [False, True])
def test_a_message_older_than_a_closed_chunk_is_refused(tmp_path, split):
    payloads = run_payloads(300)
    folder = tmp_path / "bag"
    options = {"max_file_bytes": 1} if split else {}  # split: a new file after each chunk
    bag = BagWriter(folder, flush_every_messages=100, flush_every_s=3600.0, **options)
    clock = bag.add_topic(contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock")
    for step in range(150):
        bag.write(clock, payloads["clock"][step], step * MS)
    assert bag.log_time_floor_ns == 99 * MS
    bag.write(clock, payloads["clock"][0], 99 * MS)  # the floor itself is taken
    with pytest.raises(LogTimeOrderError, match="refused: log time must not decrease"):
        bag.write(clock, payloads["clock"][0], 98 * MS)
    assert bag.message_counts[contract.CLOCK_TOPIC] == 151  # the refused one not counted
    bag.write(clock, payloads["clock"][150], 150 * MS)
    bag.close()
    assert len(bag_info(folder)["files"]) == (2 if split else 1)  # the floor crossed files
    assert log_time_decreases(folder) == []
    times = [t for _, t in read_with_rosbags(folder)]
    assert times == sorted([*range(0, 151 * MS, MS), 99 * MS])
    sequences = []
    # the sequence numbers have no hole either
    for path in sorted(folder.glob("*.mcap")):
        with open(path, "rb") as stream:
            sequences += [m.sequence for _, _, m in make_reader(stream).iter_messages(
                log_time_order=False)]
    assert sorted(sequences) == list(range(152))


def test_the_check_finds_a_decrease_in_a_file_written_without_the_writer(tmp_path):
    """The check itself can fail: a file whose log time runs backwards is flagged."""
    folder = tmp_path / "foreign"
    folder.mkdir()
    topic = Topic(contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock",
                  message_definition("rosgraph_msgs/msg/Clock"),
                  type_description_hash("rosgraph_msgs/msg/Clock"),
                  tuple(qos_profiles("reliable")))
    payload = run_payloads(1)["clock"][0]
    write_like_ros2_bag_record(folder / "foreign_0.mcap", [topic],
                               [(topic.name, t * MS, payload) for t in (0, 2, 1, 3)],
                               chunked=True)
    assert log_time_decreases(folder) == [
        f"foreign_0.mcap: {topic.name} at {MS} ns after {topic.name} at {2 * MS} ns"]
