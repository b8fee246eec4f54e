"""Damaged bags are evidence: each kind of damage, made here from a good bag, is named in one
line and refused by analyse-bag, or with --salvage analysed without exactly the lost
messages; repair-bag rewrites exactly the intact messages. Bad inputs: one line, exit 1.

The reference for what a damaged chunk held is the mcap library's own reading of the good
file (breakup_chunk with CRC check), not our reader.
"""
import json
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from bag_samples import (
    chunk_indexes,
    read_with_rosbags,
    run_payloads,
    synthetic_run,
    write_like_ros2_bag_record,
    write_run_bag,
)
from mcap.data_stream import ReadDataStream
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType

from experiment_runner.analyse_cli import analyse_main, build_report
from experiment_runner.bag import iter_messages, load_run, message_definition, repair_bag
from experiment_runner.bag.reader import BagError, DamagedBagError, iter_raw_messages
from experiment_runner.bag.repair import main as repair_main
from experiment_runner.bag.writer import Topic, qos_profiles, type_description_hash
from platform_sim import contract

STEPS = 3000
DAMAGED_CHUNK = 5
ROOT = Path(__file__).parents[2]


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory) -> Path:
    """A run bag of our writer (zstd, CRCs) in chunks of 600 messages."""
    folder = tmp_path_factory.mktemp("good") / "run"
    write_run_bag(folder, synthetic_run(STEPS), flush_every_messages=600, flush_every_s=3600.0)
    return folder


@pytest.fixture(scope="module")
def plain_bag(tmp_path_factory) -> Path:
    """A bag as `ros2 bag record` writes it by default: uncompressed chunks, no CRCs, so a
    damage shows only in the records' own structure and in the message index."""
    folder = tmp_path_factory.mktemp("plain") / "recorded"
    folder.mkdir()
    payloads = run_payloads(STEPS)
    topics = [Topic(name, type_name, message_definition(type_name),
                    type_description_hash(type_name), tuple(qos_profiles("reliable")))
              for name, type_name in ((contract.STATE_TOPIC, "sensor_msgs/msg/JointState"),
                                      (contract.CLOCK_TOPIC, "rosgraph_msgs/msg/Clock"))]
    time_ns = synthetic_run(STEPS).state_time_ns
    messages = [message for k in range(STEPS) for message in (
        (contract.STATE_TOPIC, int(time_ns[k]), payloads["state"][k]),
        (contract.CLOCK_TOPIC, int(time_ns[k]), payloads["clock"][k]))]
    write_like_ros2_bag_record(folder / "recorded_0.mcap", topics, messages, chunked=True,
                               compression=CompressionType.NONE)
    return folder


def mcap_file(folder: Path) -> Path:
    (path,) = folder.glob("*.mcap")
    return path


def messages_of(path: Path, indexes=None) -> list[tuple[str, int]]:
    """(topic, log time) of the chunks `indexes` point to (all by default), as the mcap
    library reads them."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
        found = []
        for index in indexes if indexes is not None else summary.chunk_indexes:
            stream.seek(index.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(stream))
            found += [(summary.channels[r.channel_id].topic, r.log_time)
                      for r in breakup_chunk(chunk, validate_crc=True) if isinstance(r, Message)]
    return found


def overwrite(path: Path, offset: int, data: bytes) -> None:
    with open(path, "r+b") as stream:
        stream.seek(offset)
        stream.write(data)


def overwrite_compressed_data(path: Path, index) -> None:
    overwrite(path, index.chunk_start_offset + index.chunk_length // 2, b"\xde\xad\xbe\xef" * 8)


def overwrite_chunk_length(path: Path, index) -> None:
    """The chunk record's own length (its contents intact, its framing not)."""
    overwrite(path, index.chunk_start_offset + 1, b"\xff" * 8)


def overwrite_records_length(path: Path, index) -> None:
    """The length of a chunk's records, in its header after the record header, the times,
    the uncompressed size and CRC and the compression name: the mcap library then raises
    OverflowError."""
    compression = path.read_bytes()[index.chunk_start_offset + 37:][:4]
    offset = index.chunk_start_offset + 41 + int.from_bytes(compression, "little")
    overwrite(path, offset, (2**63 + 12345).to_bytes(8, "little"))


def overwrite_first_record_length(path: Path, index) -> None:
    """The length of the first record inside an uncompressed chunk (after the chunk's
    record header and its fields: times, size, CRC, empty compression, records length)."""
    first_record = index.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + 8
    overwrite(path, first_record + 1, (2**63).to_bytes(8, "little"))


DAMAGES = {
    "bytes overwritten in compressed data": ("good_bag", overwrite_compressed_data, "CRC|Zstd"),
    "garbage length in the chunk's header": ("good_bag", overwrite_records_length,
                                             "lengths do not match"),
    "garbage length of a record inside a chunk without CRC": (
        "plain_bag", overwrite_first_record_length, "beyond the chunk's end"),
}


@pytest.fixture(params=list(DAMAGES))
def damaged(request, tmp_path) -> tuple[Path, Path, list, object, str]:
    """(good bag, damaged copy, messages of the damaged chunk, its index, expected cause)."""
    fixture, damage, cause = DAMAGES[request.param]
    good = request.getfixturevalue(fixture)
    folder = tmp_path / good.name
    shutil.copytree(good, folder)
    index = chunk_indexes(mcap_file(folder))[DAMAGED_CHUNK]
    lost = messages_of(mcap_file(good), [index])
    assert len(lost) >= 10
    damage(mcap_file(folder), index)
    return good, folder, lost, index, cause


def remove(messages: list, lost: list) -> list:
    left = Counter(lost)
    kept = []
    for message in messages:
        if left[message]:
            left[message] -= 1
        else:
            kept.append(message)
    return kept


def run_analyse(capsys, *args) -> tuple[int, str, str]:
    code = analyse_main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_the_mcap_library_alone_misses_or_chokes_on_the_damage(damaged):
    """Why the reader checks chunks itself: without CRC or with a length overwritten, the
    library's reading skips messages silently or raises from inside it."""
    _, folder, _, _, _ = damaged
    try:
        with open(mcap_file(folder), "rb") as stream:
            read = sum(1 for _ in make_reader(stream).iter_messages())
    except Exception:  # noqa: BLE001 - any failure is what is shown here
        return
    with open(mcap_file(folder), "rb") as stream:
        assert make_reader(stream).get_summary().statistics.message_count > read


def test_a_damaged_chunk_is_named_and_refused(damaged, capsys):
    _, folder, lost, index, cause = damaged
    with pytest.raises(DamagedBagError, match=cause) as raised:
        list(iter_messages(folder))
    assert raised.value.damage.messages_lost == len(lost)
    if folder.name == "run":  # analyse-bag needs a run's topics
        code, out, err = run_analyse(capsys, folder, "--json")
        assert code == 1
        assert len(err.strip().splitlines()) == 1 and "damaged chunk" in err
        assert all(topic in err for topic in {t for t, _ in lost})
        report = json.loads(out)
        (damage,) = report["damage"]
        assert damage["messages_lost"] == report["messages_lost"] == len(lost)
        assert damage["lost_per_topic"] == dict(Counter(t for t, _ in lost))
        assert (damage["start_ns"], damage["end_ns"]) == (
            index.message_start_time, index.message_end_time)
        assert damage["offset"] == index.chunk_start_offset


def test_salvage_reads_all_but_exactly_the_lost_messages(damaged, capsys):
    good, folder, lost, _, _ = damaged
    found = []
    with pytest.warns(UserWarning, match="damaged chunk"):
        salvaged = [(m.topic, m.log_time_ns)
                    for m in iter_messages(folder, salvage=True, damage=found)]
    assert salvaged == remove([(m.topic, m.log_time_ns) for m in iter_messages(good)], lost)
    assert [d.messages_lost for d in found] == [len(lost)]
    with pytest.warns(UserWarning, match="damaged chunk"):
        raw = [(topic, t, data) for t, topic, data in iter_raw_messages(folder, salvage=True)]
    assert [(topic, t) for topic, t, _ in raw] == salvaged
    with open(mcap_file(good), "rb") as stream:
        written = {(c.topic, m.log_time, m.sequence): m.data
                   for _, c, m in make_reader(stream).iter_messages()}
    assert sorted(raw) == sorted(remove(
        [(topic, t, data) for (topic, t, _), data in written.items()],
        [(topic, t, data) for (topic, t, _), data in written.items() if (topic, t) in lost]))
    with pytest.raises(DamagedBagError):
        list(iter_raw_messages(folder))
    if folder.name != "run":
        return
    lost_states = sorted(t for topic, t in lost if topic == contract.STATE_TOPIC)
    record = load_run(folder, salvage=True)
    np.testing.assert_array_equal(record.state_time_ns, np.setdiff1d(
        synthetic_run(STEPS).state_time_ns, lost_states))
    code, out, err = run_analyse(capsys, folder, "--salvage", "--json")
    assert code == 0
    report = json.loads(out)
    assert report["state_samples"] == STEPS - len(lost_states)
    assert report["messages_lost"] == len(lost)
    # the chunk's steps, each per-step topic's a range of its own, counted by their stamps
    lost_steps = {topic: sorted(t // 1_000_000 for name, t in lost if name == topic)
                  for topic in (contract.CLOCK_TOPIC, contract.STATE_TOPIC,
                                contract.COMMAND_TOPIC)}
    assert all(steps == list(range(steps[0], steps[-1] + 1)) for steps in lost_steps.values())
    assert [(g["topic"], g["first_step"], g["last_step"], g["count"])
            for g in report["gaps"]] == [(topic, steps[0], steps[-1], len(steps))
                                         for topic, steps in lost_steps.items()]
    assert report["metrics_over_gaps"]["record"] == len(lost_states)
    assert [line for line in err.splitlines() if "missing" in line] == [
        f"analyse-bag: missing from {folder}: {report['damage'][0]['text']}",
        *[f"analyse-bag: warning: missing steps: {topic}: {len(steps)} steps missing, "
          f"{steps[0] / 1e3:.3f}-{steps[-1] / 1e3:.3f} s (steps {steps[0]}-{steps[-1]})"
          for topic, steps in lost_steps.items()],
        f"analyse-bag: warning: the metrics are computed over {STEPS - len(lost_states)} "
        f"states with {len(lost_states)} missing (travel, tracking, sync and force span the "
        f"whole record; the vibration window {report['vibration_window_s'][0]:.3f}-"
        f"{report['vibration_window_s'][1]:.3f} s holds "
        f"{report['metrics_over_gaps']['vibration_window']} of them)"]


def test_repair_rewrites_exactly_the_intact_messages(damaged, capsys):
    good, folder, lost, _, _ = damaged
    expected = sorted(remove(messages_of(mcap_file(good)), lost))
    assert repair_main([str(folder)]) == 0
    out = capsys.readouterr().out
    assert "complete, every chunk intact" not in out
    assert f"dropped: {mcap_file(folder).name}: damaged chunk" in out
    assert sorted(read_with_rosbags(folder)) == expected
    assert sorted((m.topic, m.log_time_ns) for m in iter_messages(folder)) == expected
    metadata = yaml.safe_load((folder / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert metadata["message_count"] == len(expected)
    again = repair_bag(folder)
    assert not again.repaired and not again.damage
    assert (folder / (mcap_file(folder).name + ".truncated")).is_file()


def test_a_truncated_file_is_refused_salvaged_and_repaired(good_bag, tmp_path, capsys):
    folder = tmp_path / "run"
    shutil.copytree(good_bag, folder)
    path = mcap_file(folder)
    indexes = chunk_indexes(path)
    cut = indexes[7]
    with open(path, "r+b") as stream:
        stream.truncate(cut.chunk_start_offset + cut.chunk_length // 2)
    intact = messages_of(mcap_file(good_bag), indexes[:7])

    code, out, err = run_analyse(capsys, folder)
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "not closed by its writer" in err and "--salvage" in err
    code, out, err = run_analyse(capsys, folder, "--salvage", "--json")
    assert code == 0
    report = json.loads(out)
    assert [d["kind"] for d in report["damage"]] == ["tail"]
    assert report["messages_lost"] is None  # what followed the cut is unknown
    assert report["damage"][0]["start_ns"] == max(t for _, t in intact)
    assert report["state_samples"] == sum(t == contract.STATE_TOPIC for t, _ in intact)

    report = repair_bag(folder)
    assert report.repaired and [d.kind for d in report.damage] == ["tail"]
    assert sorted(read_with_rosbags(folder)) == sorted(intact)


def test_a_damaged_chunk_before_a_torn_tail_is_skipped_in_file_order(good_bag, tmp_path):
    """Without a summary the chunks are read in file order: a damaged one whose framing holds
    is skipped (its message index records, which follow it, say what it held) and the
    reading goes on to the torn tail."""
    folder = tmp_path / "run"
    shutil.copytree(good_bag, folder)
    path = mcap_file(folder)
    indexes = chunk_indexes(path)
    overwrite_compressed_data(path, indexes[3])
    with open(path, "r+b") as stream:
        stream.truncate(indexes[7].chunk_start_offset + 100)
    good = mcap_file(good_bag)
    lost = messages_of(good, [indexes[3]])
    intact = remove(messages_of(good, indexes[:7]), lost)
    found = []
    with pytest.warns(UserWarning, match="damaged chunk"):
        salvaged = [(m.topic, m.log_time_ns)
                    for m in iter_messages(folder, salvage=True, damage=found)]
    assert sorted(salvaged) == sorted(intact)
    assert [d.kind for d in found] == ["chunk", "tail"]
    assert dict(found[0].lost) == dict(Counter(t for t, _ in lost))
    with pytest.raises(DamagedBagError, match="damaged chunk"):
        list(iter_messages(folder))
    report = repair_bag(folder)
    assert [d.kind for d in report.damage] == ["chunk", "tail"]
    assert report.files[0].messages_dropped is None  # the tail's count is unknown
    assert sorted(read_with_rosbags(folder)) == sorted(intact)


def bad_input(kind: str, good_bag: Path, tmp_path: Path) -> Path:
    folder = tmp_path / "bag"
    if kind == "missing path":
        return folder
    if kind == "empty folder":
        folder.mkdir()
        return folder
    shutil.copytree(good_bag, folder)
    mcap_file(folder).write_text("a text file, not MCAP\n" * 100)  # metadata.yaml still lists it
    return folder


@pytest.mark.parametrize("kind, cause", [
    ("missing path", "does not exist"),
    ("empty folder", "holds no .mcap file"),
    ("not MCAP", "is not an MCAP file"),
])
def test_a_bad_input_is_one_line_and_exit_1(kind, cause, good_bag, tmp_path, capsys):
    folder = bad_input(kind, good_bag, tmp_path)
    for main in (analyse_main, repair_main):
        assert main([str(folder)]) == 1
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1, err
        assert cause in err and "not closed" not in err
    with pytest.raises(BagError, match=cause):
        load_run(folder)


def break_metadata(kind: str, folder: Path) -> None:
    path = folder / "metadata.yaml"
    if kind == "invalid YAML":
        path.write_text("rosbag2_bagfile_information: {version: 9, files: [\n")
    elif kind == "not rosbag2's":
        path.write_text("- just\n- a list\n")
    elif kind == "counts that disagree":
        metadata = yaml.safe_load(path.read_text())
        metadata["rosbag2_bagfile_information"]["message_count"] -= 17
        path.write_text(yaml.safe_dump(metadata))
    else:  # a file listed that is not there
        metadata = yaml.safe_load(path.read_text())
        metadata["rosbag2_bagfile_information"]["relative_file_paths"].append("run_1.mcap")
        path.write_text(yaml.safe_dump(metadata))


@pytest.mark.parametrize("kind, warning", [
    ("invalid YAML", "is not valid YAML"),
    ("not rosbag2's", "has no rosbag2_bagfile_information"),
    ("counts that disagree", f"says {3 * STEPS + 9 - 17} messages where the files hold"),
    ("a file listed that is not there", "lists run_1.mcap, which the folder does not hold"),
])
def test_bad_metadata_is_set_aside_with_a_warning(kind, warning, good_bag, tmp_path, capsys):
    folder = tmp_path / "run"
    shutil.copytree(good_bag, folder)
    break_metadata(kind, folder)
    code, out, err = run_analyse(capsys, folder, "--json")
    assert code == 0
    (line,) = err.strip().splitlines()
    assert line.startswith(f"analyse-bag: warning: {folder / 'metadata.yaml'} ")
    assert warning in line and line.endswith("reading the .mcap files alone")
    report = json.loads(out)
    assert report["state_samples"] == STEPS and report["damage"] == []
    assert len(report["warnings"]) == 1 and warning in report["warnings"][0]

    repair_bag(folder)  # writes a true metadata.yaml; an unreadable one is kept aside
    assert (folder / "metadata.yaml.invalid").is_file() == (
        kind in ("invalid YAML", "not rosbag2's"))
    code, _, err = run_analyse(capsys, folder)
    assert code == 0 and err == ""


def test_an_overwritten_chunk_length_loses_nothing_and_is_repaired(good_bag, tmp_path, capsys):
    """The index still finds the chunk, whose contents pass every check: it is read, and
    repair-bag rewrites the file so that readers in file order get through it too."""
    folder = tmp_path / "run"
    shutil.copytree(good_bag, folder)
    overwrite_chunk_length(mcap_file(folder), chunk_indexes(mcap_file(folder))[DAMAGED_CHUNK])
    good = [(m.topic, m.log_time_ns) for m in iter_messages(good_bag)]
    assert [(m.topic, m.log_time_ns) for m in iter_messages(folder)] == good
    code, out, _ = run_analyse(capsys, folder, "--json")
    assert code == 0 and json.loads(out)["state_samples"] == STEPS

    assert repair_main([str(folder)]) == 0
    out = capsys.readouterr().out
    assert "repaired without its overwritten record headers" in out
    assert "no message lost" in out
    assert sorted(read_with_rosbags(folder)) == sorted(good)
    with open(mcap_file(folder), "rb") as stream:  # file order, as a streaming reader goes
        assert sum(1 for _ in NonSeekingReader(stream).iter_messages()) == len(good)


def test_the_executable_refuses_a_damaged_bag_without_traceback(good_bag, tmp_path):
    folder = tmp_path / "run"
    shutil.copytree(good_bag, folder)
    overwrite_records_length(mcap_file(folder), chunk_indexes(mcap_file(folder))[2])
    result = subprocess.run([sys.executable, "-m", "experiment_runner.analyse_cli",
                             str(folder)], cwd=ROOT, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 1
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "damaged chunk" in result.stderr and "Traceback" not in result.stderr


def test_build_report_names_a_damaged_bag_instead_of_analysing_it(good_bag, tmp_path):
    bags = tmp_path / "results" / "bags"
    shutil.copytree(good_bag, bags / "intact")
    shutil.copytree(good_bag, bags / "damaged")
    overwrite_compressed_data(mcap_file(bags / "damaged"),
                              chunk_indexes(mcap_file(bags / "damaged"))[DAMAGED_CHUNK])
    failed = build_report(tmp_path / "results").failed
    assert failed["damaged"].startswith("REJECTED: ") and "damaged chunk" in failed["damaged"]
    # (The synthetic run's second reference gets the intact bag rejected for another reason.)
    assert "damaged chunk" not in failed.get("intact", "")
