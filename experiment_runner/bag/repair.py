"""Complete a killed writer's bag, or rewrite a damaged one: its MCAP files and metadata.yaml.

Every chunk of every file is checked (records.py). A file without footer, or with a
damaged chunk, is rewritten from its intact records (through its chunk index when it has
one, else in file order up to its last intact record) as a complete MCAP (schemas, channels,
chunk and message indexes, statistics, summary) with the same channels, times, sequences
and chunk compression; the original is kept beside it as <name>.mcap.truncated, and the
report says what was dropped (which chunks: topics, messages, times; torn bytes). Files
closed and intact are left alone. Then metadata.yaml is rewritten with the real counts,
keeping the bag's custom_data (an unreadable one is kept as metadata.yaml.invalid). Works on
bags of `ros2 bag record` too (which write metadata.yaml only when they close).

CLI: `repair-bag <folder>...` (or `python -m experiment_runner.bag.repair`).
"""
import argparse
import dataclasses
import os
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.records import Channel, Message, Metadata, Schema

from experiment_runner.bag.gaps import describe, step_report
from experiment_runner.bag.reader import (
    BagError,
    BagWarning,
    bag_files,
    mcap_overview,
    open_bag,
    read_metadata,
)
from experiment_runner.bag.records import Damage, file_records, framing_damage, is_complete
from experiment_runner.bag.writer import (
    METADATA_FILE,
    RESERVE_FILE,
    ROSBAG2_METADATA_RECORD,
    TIME_MAX_NS,
    FileEntry,
    McapFile,
    Topic,
    bag_metadata,
    serialize_bag_metadata,
    write_metadata_yaml,
)

TRUNCATED_SUFFIX = ".truncated"
INVALID_METADATA_SUFFIX = ".invalid"
REWRITE_CHUNK_MESSAGES = 10_000  # chunks of a rewritten file (its chunk_size bounds them too)


@dataclass(frozen=True)
class FileRepair:
    path: Path
    kept_original: Path | None  # the torn or damaged original, or None if it was intact
    messages: int  # in the file as it is now
    discarded_bytes: int  # of the original: its damaged chunks and its torn tail
    damage: tuple[Damage, ...] = ()  # what was dropped

    @property
    def messages_dropped(self) -> int | None:
        """Messages of the damaged chunks (None if a torn tail or an index leaves it open)."""
        counts = [d.messages_lost for d in self.damage]
        return None if None in counts else sum(counts)

    def describe(self) -> str:
        if self.kept_original is None:
            return f"{self.path.name}: {self.messages} messages (complete, every chunk intact)"
        chunks = sum(d.kind == "chunk" for d in self.damage)
        dropped = ", ".join(
            ([f"{chunks} damaged chunk{'s' * (chunks != 1)}"] if chunks else [])
            + (["its torn tail"] if any(d.kind == "tail" for d in self.damage) else [])
            + (["its overwritten record headers"] if any(
                d.kind == "framing" for d in self.damage) else []))
        lines = [f"{self.path.name}: {self.messages} messages (repaired without {dropped}: "
                 f"{self.discarded_bytes} bytes dropped, original kept as "
                 f"{self.kept_original.name})"]
        return "\n".join(lines + [f"    dropped: {damage}" for damage in self.damage])


@dataclass(frozen=True)
class RepairReport:
    folder: Path
    files: tuple[FileRepair, ...]
    messages_per_topic: dict[str, int]  # recovered (or already there) per topic

    @property
    def repaired(self) -> bool:
        return any(f.kept_original for f in self.files)

    @property
    def damage(self) -> tuple[Damage, ...]:
        return tuple(d for f in self.files for d in f.damage)

    def __str__(self) -> str:
        lines = [f"{self.folder}: {sum(self.messages_per_topic.values())} messages"]
        lines += [f"  {f.describe()}" for f in self.files]
        lines += [f"  {topic}: {count}" for topic, count in self.messages_per_topic.items()]
        return "\n".join(lines)


def _topic(channel: Channel, schema: Schema | None) -> Topic:
    """The Topic a channel describes, with the QoS and type hash rosbag2 put in its metadata."""
    profiles = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "")) or []
    return Topic(
        name=channel.topic,
        type_name=schema.name if schema else "",
        definition=schema.data.decode() if schema else "",
        type_hash=channel.metadata.get("topic_type_hash", ""),
        qos_profiles=tuple(profiles),
        schema_encoding=schema.encoding if schema else "",
    )


class _BagTally:
    """Topics and counts gathered over the bag's files, for the new metadata.yaml."""

    def __init__(self):
        self.topics: dict[str, Topic] = {}
        self.counts: dict[str, int] = {}
        self.files: list[FileEntry] = []

    def add_topic(self, topic: Topic) -> None:
        self.topics.setdefault(topic.name, topic)
        self.counts.setdefault(topic.name, 0)

    def metadata(self, custom_data: dict | None) -> dict:
        return bag_metadata([(t, self.counts[name]) for name, t in self.topics.items()],
                            self.files, custom_data)


def _chunk_compression(path: Path) -> str:
    """The compression of the file's first intact chunk, to keep it in the rewritten file."""
    for _, chunk in file_records(path):
        if chunk is not None:
            return chunk.compression or "none"
    return "none"


@dataclass(frozen=True)
class _Unflushed:
    """What a BagWriter interrupted inside write() still held: its topics by channel id and
    the messages (channel id, payload, log time, publish time, sequence) since its last
    flush, some of which may have reached the file."""

    topics: Mapping[int, Topic]
    messages: Sequence[tuple[int, bytes, int, int, int]]


def _rewrite(path: Path, tally: _BagTally, unflushed: _Unflushed | None,
             framing: list[Damage]) -> tuple[FileRepair, dict | None]:
    """Rewrite a torn or damaged file from its intact records; returns its repair and the
    custom_data it carried. `framing`: its overwritten record headers, for the report."""
    temporary = path.with_name(path.name + ".repairing")
    temporary.unlink(missing_ok=True)
    output = McapFile(temporary, compression=_chunk_compression(path),
                      flush_every_messages=REWRITE_CHUNK_MESSAGES, flush_every_s=3600.0,
                      refuse_late=False)  # a foreign file's order is copied as it is
    records = file_records(path)
    schemas: dict[int, Schema] = {}
    new_channel_ids: dict[int, int] = {}  # in the torn file -> in the rewritten one
    topic_names: dict[int, str] = {}  # new channel id -> topic
    last_sequences: dict[int, int] = {}  # torn file's channel id -> last sequence copied
    custom_data = None

    def add_channel(channel_id: int, topic: Topic) -> None:
        tally.add_topic(topic)
        new_channel_ids[channel_id] = output.add_channel(topic)
        topic_names[new_channel_ids[channel_id]] = topic.name

    try:
        for record, _ in records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel) and record.id not in new_channel_ids:
                add_channel(record.id, _topic(record, schemas.get(record.schema_id)))
            elif isinstance(record, Message):
                output.write(new_channel_ids[record.channel_id], record.data, record.log_time,
                             record.publish_time, record.sequence)
                last_sequences[record.channel_id] = max(  # a chunk is sorted by log time
                    record.sequence, last_sequences.get(record.channel_id, -1))
            elif isinstance(record, Metadata) and record.name == ROSBAG2_METADATA_RECORD:
                # Its counts are stale (rewritten below); the custom_data is what is kept.
                serialized = record.metadata.get("serialized_metadata")
                custom_data = (yaml.safe_load(serialized or "") or {}).get("custom_data")
            elif isinstance(record, Metadata):
                output.add_metadata(record.name, record.metadata)
        if unflushed is not None:
            for channel_id, topic in unflushed.topics.items():
                if channel_id not in new_channel_ids:
                    add_channel(channel_id, topic)
            for channel_id, payload, log_time, publish_time, sequence in unflushed.messages:
                if sequence > last_sequences.get(channel_id, -1):  # not on disk yet
                    output.write(new_channel_ids[channel_id], payload, log_time, publish_time,
                                 sequence)
        for new_id, count in output.counts.items():
            tally.counts[topic_names[new_id]] += count
        entry = dataclasses.replace(output.entry(), path=path.name)
        tally.files.append(entry)
        output.add_metadata(ROSBAG2_METADATA_RECORD, {
            "serialized_metadata": serialize_bag_metadata(tally.metadata(custom_data))})
        output.close()
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    original = path.with_name(path.name + TRUNCATED_SUFFIX)
    damage = tuple(framing + records.damage)
    dropped_bytes = sum(d.length for d in damage if d.kind != "framing")
    os.replace(path, original)
    os.replace(temporary, path)
    return FileRepair(path, original, entry.message_count, dropped_bytes, damage), custom_data


def _damage_of(path: Path) -> list[Damage]:
    """What a full checked read of a closed file finds damaged, its framing included."""
    records = file_records(path)
    for _ in records:
        pass
    framing = framing_damage(path)
    return records.damage + ([framing] if framing else [])


def _old_metadata(folder: Path) -> dict:
    """The bag's metadata.yaml to take custom_data from; an unreadable one is set aside
    (renamed, not deleted: it may be all that holds what the operator wrote there)."""
    try:
        return read_metadata(folder) or {}
    except BagError:
        path = folder / METADATA_FILE
        os.replace(path, path.with_name(path.name + INVALID_METADATA_SUFFIX))
        return {}


def _repair(folder: Path, files: Sequence[Path], unflushed_by_file: Mapping[Path, _Unflushed],
            check_closed_files: bool) -> RepairReport:
    old_metadata = _old_metadata(folder)
    tally = _BagTally()
    repairs = []
    custom_data = old_metadata.get("custom_data")
    for path in files:
        damage = _damage_of(path) if check_closed_files and is_complete(path) else []
        if is_complete(path) and not damage:
            overview = mcap_overview(path)
            for channel_id, channel in overview.channels.items():
                tally.add_topic(_topic(channel, overview.schemas.get(channel.schema_id)))
                tally.counts[channel.topic] += overview.message_counts.get(channel_id, 0)
            count = sum(overview.message_counts.values())
            start, end = overview.start_ns, overview.end_ns
            tally.files.append(FileEntry(path.name, count,
                                         TIME_MAX_NS if start is None else start,
                                         0 if end is None else end))
            repairs.append(FileRepair(path, None, count, 0))
        else:
            repair, file_custom_data = _rewrite(path, tally, unflushed_by_file.get(path),
                                                [d for d in damage if d.kind == "framing"])
            repairs.append(repair)
            custom_data = custom_data or file_custom_data
    write_metadata_yaml(folder, tally.metadata(custom_data))
    (folder / RESERVE_FILE).unlink(missing_ok=True)  # a killed writer's space reserve
    return RepairReport(folder, tuple(repairs), dict(tally.counts))


def repair_bag(folder: Path | str) -> RepairReport:
    """Make every MCAP file of the bag complete and intact and metadata.yaml true;
    idempotent. BagError (one line) for a folder that is not an MCAP bag."""
    with warnings.catch_warnings():  # a metadata.yaml that disagrees is what is repaired
        warnings.simplefilter("ignore", BagWarning)
        bag = open_bag(folder)
    return _repair(bag.path, bag.files, {}, check_closed_files=True)


def complete_interrupted_bag(folder: Path, topics: Mapping[int, Topic],
                             file: McapFile | None) -> RepairReport:
    """repair_bag for BagWriter.close() after an interrupted write: the file it was writing
    also gets the topics and unflushed messages that had not reached it yet."""
    unflushed = {} if file is None else {file.path: _Unflushed(topics, file.unflushed)}
    return _repair(folder, bag_files(folder), unflushed, check_closed_files=False)


def main(argv: list[str] | None = None) -> int:
    """repair-bag <folder>...: complete bags left by a killed recorder, rewrite damaged ones;
    then name the steps the bag lacks (by their stamps), whatever lost them."""
    parser = argparse.ArgumentParser(prog="repair-bag", description=main.__doc__)
    parser.add_argument("folders", nargs="+", type=Path, metavar="folder")
    arguments = parser.parse_args(argv)
    status = 0
    for folder in arguments.folders:
        try:
            print(repair_bag(folder))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", BagWarning)
                print(f"  steps: {describe(step_report(folder), folder)}")
        except (BagError, OSError) as exc:
            print(f"repair-bag: {exc}", file=sys.stderr)
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
