"""A writer killed with SIGKILL leaves a readable bag that loses a bounded tail; repair_bag
completes it. Torn tails at chosen places check the recovery exactly."""
import mmap
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from bag_samples import (
    chunk_indexes,
    exact_cdr,
    read_with_rosbags,
    stamp,
    write_like_ros2_bag_record,
)
from mcap.reader import NonSeekingReader, make_reader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from experiment_runner.bag import (
    BagWriter,
    iter_messages,
    message_definition,
    repair_bag,
    type_description_hash,
)
from experiment_runner.bag.reader import is_complete
from experiment_runner.bag.repair import main as repair_main
from experiment_runner.bag.writer import DEFAULT_FLUSH_EVERY_MESSAGES, Topic, qos_profiles
from experiment_runner.processes import ignore_sigint
from platform_sim import contract

STEP_NS = 1_000_000
TOPICS = [(contract.STATE_TOPIC, "sensor_msgs/msg/JointState"),
          (contract.COMMAND_TOPIC, "sensor_msgs/msg/JointState"),
          (contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock")]

# Writes 3 messages per 1 ms step with the default flush bound until stopped, publishing
# after each write how many writes have returned. It stops on signals as every executable of
# the project does (platform_sim.stopping), and is started with SIGINT ignored, as a job
# started in the background by a script inherits it.
CHILD = """
import mmap, struct, sys, time
from experiment_runner.bag import BagWriter
from platform_sim.stopping import stop_on_signals
stop_on_signals()
folder, counter_file, payload_dir, max_file_bytes = sys.argv[1:5]
topics = {topics!r}
payloads = [open(f"{{payload_dir}}/{{i}}", "rb").read() for i in range(3)]
with open(counter_file, "r+b") as f:
    counter = mmap.mmap(f.fileno(), 8)
try:
    with BagWriter(folder, max_file_bytes=int(max_file_bytes)) as bag:
        channels = [bag.add_topic(name, type_name) for name, type_name in topics]
        deadline = time.monotonic() + 60
        i = 0
        while time.monotonic() < deadline:
            bag.write(channels[i % 3], payloads[i % 3], (i // 3) * {step})
            i += 1
            struct.pack_into("<Q", counter, 0, i)
except KeyboardInterrupt:
    pass
"""
ROOT = Path(__file__).parents[2]


def step_payloads() -> list[bytes]:
    state = JointState(header=Header(stamp=stamp(1), frame_id=contract.STATE_FRAME),
                       name=list(contract.STATE_JOINTS), position=[0.5] * 8,
                       velocity=[0.25] * 8, effort=[1.0] * 8)
    command = JointState(header=Header(stamp=stamp(1)), name=list(contract.MOTOR_JOINTS),
                         effort=[10.0, -10.0])
    return [exact_cdr(state), exact_cdr(command), exact_cdr(Clock(clock=stamp(1)))]


def stream_until_torn(path: Path) -> tuple[list, bool]:
    """Messages mcap's streaming reader gets from a file, and whether it hit a torn end."""
    messages = []
    try:
        with open(path, "rb") as stream:
            for _, channel, message in NonSeekingReader(stream, validate_crcs=True).iter_messages(
                    log_time_order=False):
                messages.append((channel.topic, message.log_time, message.sequence))
    except Exception:
        return messages, True
    return messages, False


def stop_writer_after(tmp_path: Path, writes: int, stop_signal: int) -> tuple[Path, int]:
    """Run the writer in a subprocess, send it `stop_signal` once `writes` writes returned;
    give the bag folder and how many writes had returned."""
    folder, counter_file, payload_dir = tmp_path / "bag", tmp_path / "counter", tmp_path / "p"
    counter_file.write_bytes(bytes(8))
    payload_dir.mkdir()
    for i, payload in enumerate(step_payloads()):
        (payload_dir / str(i)).write_bytes(payload)
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD.format(topics=TOPICS, step=STEP_NS), str(folder),
         str(counter_file), str(payload_dir), "5000"],
        cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, stderr=subprocess.PIPE,
        preexec_fn=ignore_sigint)
    with open(counter_file, "r+b") as f:
        counter = mmap.mmap(f.fileno(), 8)
        deadline = time.monotonic() + 30
        while struct.unpack_from("<Q", counter)[0] < writes and time.monotonic() < deadline:
            assert child.poll() is None, "writer died on its own"
            time.sleep(0.002)
        child.send_signal(stop_signal)
        _, err = child.communicate(timeout=30)
        returned_writes = struct.unpack_from("<Q", counter)[0]
    assert returned_writes >= writes
    assert b"Traceback" not in err and child.returncode in (0, -signal.SIGKILL), err.decode()
    return folder, returned_writes


def test_sigkilled_writer_loses_at_most_the_flush_bound(tmp_path):
    folder, returned_writes = stop_writer_after(tmp_path, 12_345, signal.SIGKILL)
    files = sorted(folder.glob("*.mcap"), key=lambda p: int(p.stem.rpartition("_")[2]))
    assert len(files) >= 2  # split while running: complete files and a torn last one
    streamed, torn = [], []
    for path in files:
        messages, was_torn = stream_until_torn(path)
        streamed += messages
        torn.append(was_torn)
    assert torn[-1] and not any(torn[:-1])
    # What survives is exactly the first messages written, in order...
    expected = [(TOPICS[i % 3][0], (i // 3) * STEP_NS, i // 3) for i in range(len(streamed))]
    assert streamed == expected
    lost = returned_writes - len(streamed)  # one more write may have been under way
    print(f"\nSIGKILL after {returned_writes} writes: {len(streamed)} recovered, {lost} lost "
          f"(bound {DEFAULT_FLUSH_EVERY_MESSAGES})")
    assert -1 <= lost <= DEFAULT_FLUSH_EVERY_MESSAGES
    # ... and our reader gets the same from the unrepaired bag.
    with pytest.warns(UserWarning, match="not closed"):
        assert [(m.topic, m.log_time_ns) for m in iter_messages(folder)] == sorted(
            [(t, lt) for t, lt, _ in streamed], key=lambda m: m[1])

    report = repair_bag(folder)
    assert report.repaired
    assert sum(report.messages_per_topic.values()) == len(streamed)
    assert report.files[-1].kept_original == files[-1].with_name(files[-1].name + ".truncated")
    assert report.files[-1].kept_original.exists()
    assert [f.kept_original for f in report.files[:-1]] == [None] * (len(files) - 1)
    recovered = read_with_rosbags(folder)
    assert sorted(recovered, key=lambda m: m[1]) == sorted(
        [(t, lt) for t, lt, _ in streamed], key=lambda m: m[1])
    metadata = yaml.safe_load((folder / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert metadata["message_count"] == len(streamed)
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in metadata["topics_with_message_count"]} == report.messages_per_topic
    assert not repair_bag(folder).repaired  # a second repair changes nothing


def test_sigint_closes_the_bag_completely(tmp_path):
    """In this tight loop SIGINT mostly lands inside write(): close() still loses nothing."""
    folder, returned_writes = stop_writer_after(tmp_path, 7_777, signal.SIGINT)
    assert all(is_complete(path) for path in folder.glob("*.mcap"))
    recovered = read_with_rosbags(folder)
    # Every returned write is kept, and the interrupted one if it had got far enough.
    assert len(recovered) in (returned_writes, returned_writes + 1)
    assert sorted(recovered, key=lambda m: m[1]) == [
        (TOPICS[i % 3][0], (i // 3) * STEP_NS) for i in range(len(recovered))]
    metadata = yaml.safe_load((folder / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert metadata["message_count"] == len(recovered)


@pytest.mark.parametrize("before", [250, 50])  # after two flushes, before the first one
def test_close_after_an_interrupted_write_loses_nothing(tmp_path, before):
    folder = tmp_path / "bag"
    bag = BagWriter(folder, flush_every_messages=100, flush_every_s=3600.0)
    clock = bag.add_topic(contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock")
    bag.add_topic(contract.STATE_TOPIC, "sensor_msgs/msg/JointState")  # never written
    payload = step_payloads()[2]
    for i in range(before):
        bag.write(clock, payload, i)

    def interrupted(*args):
        raise KeyboardInterrupt

    # A SIGINT inside the MCAP library's code, which the open chunk reaches when it closes
    # (at the next multiple of 100 messages).
    bag._file._mcap.add_message = interrupted
    last = before
    with pytest.raises(KeyboardInterrupt):
        for last in range(before, before + 100):
            bag.write(clock, payload, last)
    assert last == (before // 100 + 1) * 100 - 1  # the write that closed the chunk
    bag.close()
    assert not (folder / ".space_reserve").exists()  # its reserve released
    assert [lt for _, lt in read_with_rosbags(folder)] == list(range(last + 1))
    metadata = yaml.safe_load((folder / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert [(t["topic_metadata"]["name"], t["message_count"])
            for t in metadata["topics_with_message_count"]] == [
        (contract.CLOCK_TOPIC, last + 1), (contract.STATE_TOPIC, 0)]


@pytest.fixture(scope="module")
def complete_bag(tmp_path_factory) -> tuple[Path, int]:
    """A bag whose chunks hold exactly FLUSH messages each."""
    flush = 300
    folder = tmp_path_factory.mktemp("complete") / "bag"
    payloads = step_payloads()
    with BagWriter(folder, flush_every_messages=flush, flush_every_s=3600.0,
                   custom_data={"configuration": "{}"}) as bag:
        channels = [bag.add_topic(name, type_name) for name, type_name in TOPICS]
        for i in range(3000):
            bag.write(channels[i % 3], payloads[i % 3], (i // 3) * STEP_NS)
    return folder, flush


@pytest.mark.parametrize("where, zero_fill", [
    ("middle of chunk 3", False),
    ("message index after chunk 2", False),
    ("middle of chunk 3", True),  # a power loss can leave zeros after the last write
])
def test_repair_recovers_every_complete_chunk(tmp_path, complete_bag, where, zero_fill):
    source, flush = complete_bag
    folder = tmp_path / "bag"
    shutil.copytree(source, folder)
    (path,) = folder.glob("*.mcap")
    chunks = chunk_indexes(path)
    if where == "middle of chunk 3":
        cut = chunks[3].chunk_start_offset + chunks[3].chunk_length // 2
    else:
        cut = chunks[2].chunk_start_offset + chunks[2].chunk_length + 5
    with open(path, "r+b") as stream:
        stream.truncate(cut)
        if zero_fill:
            stream.seek(cut)
            stream.write(bytes(4096))

    report = repair_bag(folder)
    assert sum(report.messages_per_topic.values()) == 3 * flush
    assert report.files[0].discarded_bytes > 0
    recovered = read_with_rosbags(folder)
    assert recovered == [(TOPICS[i % 3][0], (i // 3) * STEP_NS) for i in range(3 * flush)]
    metadata = yaml.safe_load((folder / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert metadata["custom_data"] == {"configuration": "{}"}
    assert metadata["files"][0]["message_count"] == 3 * flush
    with open(path, "rb") as stream:
        assert {c.compression for c in make_reader(stream).get_summary().chunk_indexes} == {
            "zstd"}


def test_repair_cli_reports_per_topic(tmp_path, complete_bag, capsys):
    source, _ = complete_bag
    folder = tmp_path / "bag"
    shutil.copytree(source, folder)
    (path,) = folder.glob("*.mcap")
    with open(path, "r+b") as stream:
        stream.truncate(path.stat().st_size - 100)
    assert repair_main([str(folder)]) == 0
    out = capsys.readouterr().out
    assert "repaired" in out and f"{contract.CLOCK_TOPIC}: " in out


def test_repairs_a_killed_ros2_bag_record(tmp_path):
    """rosbag2 writes metadata.yaml only when it closes: a killed recorder leaves a torn
    MCAP alone, with sequence 0 and no CRCs; its custom_data is in the "rosbag2" record."""
    folder = tmp_path / "recorded"
    folder.mkdir()
    topics = [Topic(name, type_name, message_definition(type_name),
                    type_description_hash(type_name), tuple(qos_profiles("reliable")))
              for name, type_name in TOPICS]
    payloads = step_payloads()
    messages = [(TOPICS[i % 3][0], (i // 3) * STEP_NS, payloads[i % 3]) for i in range(3000)]
    path = folder / "recorded_0.mcap"
    write_like_ros2_bag_record(path, topics, messages, chunked=True,
                               custom_data={"operator": "ci"})
    with open(path, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    with open(path, "r+b") as stream:
        stream.truncate(chunks[-1].chunk_start_offset + 10)  # last chunk torn
    report = repair_bag(folder)
    kept = sum(report.messages_per_topic.values())
    assert 0 < kept < 3000
    assert read_with_rosbags(folder) == [(t, lt) for t, lt, _ in messages[:kept]]
    metadata = yaml.safe_load((folder / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert metadata["custom_data"] == {"operator": "ci"}
    assert metadata["relative_file_paths"] == ["recorded_0.mcap"]
