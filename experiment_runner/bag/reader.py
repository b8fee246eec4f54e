"""Read rosbag2 MCAP bag folders: decoded messages in log-time order, or a run as numpy arrays.

Works on bags written by BagWriter and by `ros2 bag record -s mcap` (compressed or not,
chunked or not, split into several files, MCAP sequence 0). Every chunk read is checked
(records.py): a damaged one raises DamagedBagError naming what it held, or, when salvaging,
is skipped and listed. A file whose writer was killed (no summary, torn tail) is read up to
its last intact record, with a warning: repair_bag makes it complete. A metadata.yaml that
is invalid or disagrees with the files is set aside, with a warning: the .mcap files are
the evidence.
"""
import heapq
import json
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from operator import itemgetter
from pathlib import Path, PurePath
from typing import Any, NamedTuple

import numpy as np
import yaml
from mcap.records import Channel, Message, Schema
from mcap.summary import Summary
from mcap_ros2.decoder import DecoderFactory

from experiment_runner.bag.records import (
    BagError,
    Damage,
    DamagedBagError,
    IntactRecords,
    check_magic,
    is_complete,
    read_indexed_chunk,
    read_summary,
)
from experiment_runner.bag.writer import METADATA_FILE
from platform_sim import contract
from servo_controller.trajectory_layout import plain_layout_arrays

CONFIGURATION_TOPIC = "/experiment/configuration"  # std_msgs/String, JSON, latched


class BagWarning(UserWarning):
    """Something about a bag that its reader worked around (said once, on stderr)."""


class BagDamageWarning(BagWarning):
    """A damaged part of a bag that a salvaging read skipped, or a torn tail."""


class BagMessage(NamedTuple):
    topic: str
    log_time_ns: int
    message: Any  # as decoded by mcap_ros2 (attribute access like the ROS message)


def read_metadata(folder: Path | str) -> dict | None:
    """The bag's metadata.yaml content (under rosbag2_bagfile_information), None if it has
    none; BagError if it is not a rosbag2 metadata file."""
    path = Path(folder) / METADATA_FILE
    if not path.is_file():
        return None
    try:
        content = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BagError(f"{path} is not valid YAML ({first_line})") from None
    information = content.get("rosbag2_bagfile_information") if isinstance(
        content, dict) else None
    if not isinstance(information, dict):
        raise BagError(f"{path} has no rosbag2_bagfile_information mapping")
    return information


def _tolerant_metadata(folder: Path) -> dict | None:
    try:
        return read_metadata(folder)
    except BagError as problem:
        warnings.warn(f"{problem}: reading the .mcap files alone", BagWarning, stacklevel=3)
        return None


def _split_index(path: Path) -> tuple[int, str]:
    stem = path.stem
    suffix = stem.rpartition("_")[2]
    return (int(suffix) if suffix.isdigit() else -1, stem)


def _listed_files(folder: Path, metadata: dict | None) -> list[Path]:
    # Old rosbag2 versions stored paths with the folder prefixed: keep the name only.
    listed = [folder / PurePath(str(p)).name
              for p in (metadata or {}).get("relative_file_paths") or []]
    unlisted = sorted(set(folder.glob("*.mcap")) - set(listed), key=_split_index)
    return listed + unlisted


def bag_files(folder: Path | str) -> list[Path]:
    """The bag's MCAP files in recording order: those metadata.yaml lists, then any other
    (a recorder killed before writing metadata.yaml) by split index."""
    folder = Path(folder)
    return _listed_files(folder, _tolerant_metadata(folder))


def _metadata_disagreement(metadata: Mapping, files: list[Path]) -> str | None:
    """How metadata.yaml contradicts the files it describes (None if it does not, or if a
    file was not closed: a recorder's provisional metadata.yaml is behind its files)."""
    missing = [path.name for path in files if not path.is_file()]
    if missing:
        return f"lists {', '.join(missing)}, which the folder does not hold"
    summaries = [read_summary(path) for path in files]
    if any(summary is None or summary.statistics is None for summary in summaries):
        return None
    counts: dict[str, int] = {}
    for summary in summaries:
        for channel_id, count in summary.statistics.channel_message_counts.items():
            topic = summary.channels[channel_id].topic
            counts[topic] = counts.get(topic, 0) + count
    try:
        said_total = int(metadata["message_count"])
        said = {entry["topic_metadata"]["name"]: int(entry["message_count"])
                for entry in metadata.get("topics_with_message_count") or []}
    except (KeyError, TypeError, ValueError):
        return "lacks or garbles its message counts"
    total = sum(counts.values())
    if said_total != total:
        return f"says {said_total} messages where the files hold {total}"
    wrong = [f"{topic} {said[topic]} (files: {counts.get(topic, 0)})" for topic in said
             if said[topic] != counts.get(topic, 0)]
    return f"miscounts {', '.join(wrong)}" if wrong else None


@dataclass(frozen=True)
class BagFolder:
    """A bag folder whose files are MCAP files; its metadata.yaml if it can be trusted."""

    path: Path
    files: tuple[Path, ...]
    metadata: dict | None


def open_bag(folder: "Path | str | BagFolder") -> BagFolder:
    """Check a bag folder before reading it: BagError (one line) for a missing path, a
    folder without .mcap file or a file that is not MCAP. A metadata.yaml that is invalid
    or disagrees with the files is set aside with a warning."""
    if isinstance(folder, BagFolder):
        return folder
    folder = Path(folder)
    if not folder.exists():
        raise BagError(f"{folder} does not exist")
    if not folder.is_dir():
        raise BagError(f"{folder} is not a folder (a rosbag2 bag is a folder of .mcap files)")
    metadata = _tolerant_metadata(folder)
    files = _listed_files(folder, metadata)
    if metadata is not None:
        for path in files:
            if path.is_file():
                check_magic(path)
        problem = _metadata_disagreement(metadata, files)
        if problem:
            warnings.warn(f"{folder / METADATA_FILE} {problem}: reading the .mcap files alone",
                          BagWarning, stacklevel=2)
            metadata = None
            files = _listed_files(folder, None)
    if not files:
        raise BagError(f"{folder} holds no .mcap file (not a rosbag2 MCAP bag)")
    for path in files:
        check_magic(path)
    return BagFolder(folder, tuple(files), metadata)


class _DamageLog:
    """Where a read puts the damage it meets: a damaged chunk is refused (DamagedBagError)
    unless salvaging; whatever is read past is listed and warned about."""

    def __init__(self, salvage: bool):
        self.salvage = salvage
        self.found: list[Damage] = []

    def add(self, damage: Damage) -> None:
        if damage.kind == "chunk" and not self.salvage:
            raise DamagedBagError(damage)
        self.found.append(damage)
        what = "reading its intact part (repair-bag completes it)" if damage.kind == "tail" \
            else "skipped"
        warnings.warn(f"{damage}: {what}", BagDamageWarning, stacklevel=4)


# A unit is a chunk's messages, or one message outside chunks, with the unit's start time.
_Unit = tuple[int, list[tuple[Channel, Message]]]


def _chunk_units(path: Path, summary: Summary, topics: set[str] | None, log: _DamageLog
                 ) -> Iterator[_Unit]:
    """The chunks holding wanted topics, by start time, read through the summary's index."""
    channels = summary.channels
    wanted = {cid for cid, channel in channels.items()
              if topics is None or channel.topic in topics}
    indexes = sorted(summary.chunk_indexes,
                     key=lambda index: (index.message_start_time, index.chunk_start_offset))
    with open(path, "rb") as stream:
        for index in indexes:
            if index.message_index_offsets and wanted.isdisjoint(index.message_index_offsets):
                continue
            records = read_indexed_chunk(stream, path, index, channels)
            if isinstance(records, Damage):
                log.add(records)
                continue
            yield index.message_start_time, [
                (channels[record.channel_id], record) for record in records
                if isinstance(record, Message) and record.channel_id in wanted]


def _file_order_units(path: Path, topics: set[str] | None, schemas: dict[int, Schema],
                      log: _DamageLog) -> Iterator[_Unit]:
    """Units in file order, for files without chunk index (unchunked, or never closed);
    fills `schemas` as their records come (before any message that needs them)."""
    channels: dict[int, Channel] = {}
    chunk_of_unit, unit = None, None
    records = IntactRecords(path)
    reported = 0
    for record, chunk in records:
        for damage in records.damage[reported:]:
            log.add(damage)
        reported = len(records.damage)
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            if chunk is None or chunk is not chunk_of_unit:
                if unit is not None:
                    yield unit
                chunk_of_unit = chunk
                unit = (record.log_time if chunk is None else chunk.message_start_time, [])
            channel = channels[record.channel_id]
            if topics is None or channel.topic in topics:
                unit[1].append((channel, record))
    for damage in records.damage[reported:]:
        log.add(damage)
    if unit is not None:
        yield unit


def _log_time_order(units: Iterable[_Unit], path: Path) -> Iterator[tuple[Channel, Message]]:
    """Merge units given in order of their start time into log-time order.

    A message waits only until a unit starts after it, so memory is bounded by the
    overlap of chunks. Exact for units from a chunk index; for units in file order it
    needs them to start in time order, as rosbag2's and BagWriter's do (warned if not).
    """
    pending: list = []  # heap of (log time, arrival, channel, message)
    arrival = 0
    last_yielded = -(2**63)
    warned = False
    for start, messages in units:
        while pending and pending[0][0] < start:
            entry = heapq.heappop(pending)
            last_yielded = entry[0]
            yield entry[2:]
        for channel, message in messages:
            if message.log_time < last_yielded and not warned:
                warnings.warn(f"{path}: messages too far out of log-time order to sort "
                              "while streaming", stacklevel=2)
                warned = True
            heapq.heappush(pending, (message.log_time, arrival, channel, message))
            arrival += 1
    while pending:
        yield heapq.heappop(pending)[2:]


class _Decoders:
    """mcap_ros2 decoders, built once per distinct schema (shared across split files)."""

    def __init__(self):
        self._by_schema: dict[tuple, Callable[[bytes], Any]] = {}

    def for_channel(self, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
        if schema is None:
            raise ValueError(f"topic {channel.topic} has no schema: cannot decode it")
        key = (schema.name, schema.encoding, schema.data, channel.message_encoding)
        decoder = self._by_schema.get(key)
        if decoder is None:
            decoder = DecoderFactory().decoder_for(channel.message_encoding, schema)
            if decoder is None:
                raise ValueError(f"topic {channel.topic}: no decoder for {schema.encoding} "
                                 f"schema with {channel.message_encoding} messages")
            self._by_schema[key] = decoder
        return decoder


# A decoder for one topic's bytes that may decline (None): then the schema's decoder is used.
FastDecoder = Callable[[bytes], Any]


def _with_fallback(fast: FastDecoder, generic: Callable[[bytes], Any]) -> Callable[[bytes], Any]:
    def decode(data: bytes) -> Any:
        try:
            decoded = fast(data)
        except ValueError:
            decoded = None
        return generic(data) if decoded is None else decoded
    return decode


def _file_records(path: Path, topics: set[str] | None, log: _DamageLog
                  ) -> tuple[dict[int, Schema], Iterator[tuple[Channel, Message]]]:
    """The schemas of one MCAP file (filled as it is read) and its checked messages on
    `topics`, in log-time order."""
    summary = read_summary(path)
    if summary is not None and summary.chunk_indexes:
        return summary.schemas, _log_time_order(_chunk_units(path, summary, topics, log), path)
    schemas: dict[int, Schema] = {}
    return schemas, _log_time_order(_file_order_units(path, topics, schemas, log), path)


def _merged(streams: list[Iterator[tuple]]) -> Iterator[tuple]:
    return streams[0] if len(streams) == 1 else heapq.merge(*streams, key=itemgetter(0))


def _damage_log(salvage: bool, damage: list[Damage] | None) -> _DamageLog:
    log = _DamageLog(salvage)
    if damage is not None:
        log.found = damage
    return log


def iter_raw_messages(folder: "Path | str | BagFolder", topics: Iterable[str] | None = None,
                      *, salvage: bool = False, damage: list[Damage] | None = None
                      ) -> Iterator[tuple[int, str, bytes]]:
    """(log time, topic, CDR bytes) of a bag's messages in log-time order across its split
    files, every chunk checked; ``salvage`` and ``damage`` as for iter_messages."""
    bag = open_bag(folder)
    wanted = None if topics is None else set(topics)
    log = _damage_log(salvage, damage)

    def raw(path: Path) -> Iterator[tuple[int, str, bytes]]:
        for channel, message in _file_records(path, wanted, log)[1]:
            yield message.log_time, channel.topic, message.data

    yield from _merged([raw(path) for path in bag.files])


def _file_messages(path: Path, topics: set[str] | None, decoders: _Decoders,
                   fast: Mapping[str, FastDecoder], log: _DamageLog
                   ) -> Iterator[tuple[int, str, Any]]:
    """(log time, topic, decoded message) of one MCAP file, in log-time order."""
    schemas, messages = _file_records(path, topics, log)
    by_channel: dict[int, Callable[[bytes], Any]] = {}
    for channel, message in messages:
        decode = by_channel.get(channel.id)
        if decode is None:
            decode = decoders.for_channel(schemas.get(channel.schema_id), channel)
            if channel.topic in fast:
                decode = _with_fallback(fast[channel.topic], decode)
            by_channel[channel.id] = decode
        try:
            decoded = decode(message.data)
        except Exception as exc:  # bytes that passed every check but are not the type's CDR
            raise BagError(f"{path.name}: the {channel.topic} message at log time "
                           f"{message.log_time} does not decode ({type(exc).__name__}: {exc})"
                           ) from None
        yield message.log_time, channel.topic, decoded


def iter_messages(folder: "Path | str | BagFolder", topics: Iterable[str] | None = None,
                  fast: Mapping[str, FastDecoder] | None = None, *, salvage: bool = False,
                  damage: list[Damage] | None = None) -> Iterator[BagMessage]:
    """Decoded messages of a bag folder in log-time order, across its split files.

    ``fast`` maps a topic to a decoder of its own that returns None (or raises ValueError)
    for bytes it does not handle; those go through the schema's decoder. A damaged chunk
    raises DamagedBagError, or with ``salvage`` is skipped; what was read past (damaged
    chunks, torn tails) is appended to ``damage``.
    """
    bag = open_bag(folder)
    wanted = None if topics is None else set(topics)
    decoders = _Decoders()
    log = _damage_log(salvage, damage)
    for log_time_ns, topic, message in _merged(
            [_file_messages(path, wanted, decoders, fast or {}, log) for path in bag.files]):
        yield BagMessage(topic, log_time_ns, message)


@dataclass(frozen=True)
class McapOverview:
    """What one MCAP file holds, from its summary (or from a scan if it was not closed)."""

    path: Path
    complete: bool
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    message_counts: dict[int, int]  # channel id -> messages
    start_ns: int | None
    end_ns: int | None
    damage: tuple[Damage, ...] = ()  # found by the scan (a closed file's chunks are not read)


def mcap_overview(path: Path) -> McapOverview:
    summary = read_summary(path)
    if summary is not None and summary.statistics is not None:
        stats = summary.statistics
        counted = stats.message_count > 0
        return McapOverview(path, True, summary.schemas, summary.channels,
                            dict(stats.channel_message_counts),
                            stats.message_start_time if counted else None,
                            stats.message_end_time if counted else None)
    schemas, channels, counts = {}, {}, {}
    start = end = None  # running bounds: a torn file's overview costs no memory per message
    records = IntactRecords(path)
    for record, _ in records:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            t = record.log_time
            start, end = (t, t) if start is None else (min(start, t), max(end, t))
    return McapOverview(path, is_complete(path), schemas, channels, counts, start, end,
                        tuple(records.damage))


def bag_info(folder: "Path | str | BagFolder") -> dict:
    """Topics (type, count), message count, start, end and duration of a bag, per file too."""
    bag = open_bag(folder)
    overviews = [mcap_overview(path) for path in bag.files]
    topics: dict[str, dict] = {}
    for overview in overviews:
        for channel_id, channel in overview.channels.items():
            schema = overview.schemas.get(channel.schema_id)
            entry = topics.setdefault(channel.topic, {
                "type": schema.name if schema else "", "message_count": 0})
            entry["message_count"] += overview.message_counts.get(channel_id, 0)
    starts = [o.start_ns for o in overviews if o.start_ns is not None]
    ends = [o.end_ns for o in overviews if o.end_ns is not None]
    start, end = min(starts, default=None), max(ends, default=None)
    return {
        "folder": str(bag.path),
        "complete": all(o.complete for o in overviews),
        "message_count": sum(e["message_count"] for e in topics.values()),
        "start_ns": start,
        "end_ns": end,
        "duration_ns": None if start is None else end - start,
        "topics": topics,
        "files": [{"path": o.path.name, "complete": o.complete,
                   "message_count": sum(o.message_counts.values()),
                   "start_ns": o.start_ns, "end_ns": o.end_ns} for o in overviews],
        "custom_data": (bag.metadata or {}).get("custom_data") or {},
    }


# ---- load_run: a run as arrays -------------------------------------------------------


class DiagnosticEntry(NamedTuple):
    time_ns: int
    name: str
    level: int
    message: str
    values: dict[str, str]


@dataclass(frozen=True)
class ReferenceTrajectory:
    """The reference of travel and yaw (contract.REFERENCE_JOINTS), one row per point."""

    time_ns: np.ndarray  # (P,) header stamp + time_from_start
    position: np.ndarray  # (P, 2)
    velocity: np.ndarray  # (P, 2)
    acceleration: np.ndarray  # (P, 2)


@dataclass(frozen=True)
class RunRecord:
    """One recorded run as arrays; times are header stamps in ns, NaN where not sent."""

    state_time_ns: np.ndarray  # (N,) int64
    position: np.ndarray  # (N, 8) ordered as contract.STATE_JOINTS
    velocity: np.ndarray  # (N, 8)
    applied_force_n: np.ndarray  # (N, 2) state effort at scale_1, scale_2
    command_time_ns: np.ndarray  # (M,) int64
    command_force_n: np.ndarray  # (M, 2) effort of contract.MOTOR_JOINTS
    clock_time_ns: np.ndarray  # (C,) int64
    reference: ReferenceTrajectory  # from the last trajectory message
    diagnostics: tuple[DiagnosticEntry, ...]
    configuration: dict
    damage: tuple[Damage, ...] = ()  # what a salvaging load (or a torn tail) read past


class _GrowingArray:
    """Rows appended one at a time into blocks that double, from 1024 rows up to 65536: the
    memory held is the rows' own within a factor of 2 at any length, with no copy per row."""

    _FIRST_BLOCK_ROWS = 1024
    _MAX_BLOCK_ROWS = 65536

    def __init__(self, width: int | None, dtype: type = np.float64):
        self._width = width
        self._dtype = dtype
        self._fill = np.nan if np.issubdtype(dtype, np.floating) else 0
        self._blocks: list[np.ndarray] = []
        self._block = self._new_block(self._FIRST_BLOCK_ROWS)
        self._used = 0

    def _new_block(self, rows: int) -> np.ndarray:
        shape = (rows,) if self._width is None else (rows, self._width)
        return np.full(shape, self._fill, self._dtype)

    def next_row(self) -> tuple[np.ndarray, int]:
        """The block and index of a fresh row (filled with NaN or 0)."""
        if self._used == len(self._block):
            self._blocks.append(self._block)
            self._block = self._new_block(min(2 * len(self._block), self._MAX_BLOCK_ROWS))
            self._used = 0
        self._used += 1
        return self._block, self._used - 1

    def append(self, value: Any) -> None:
        block, row = self.next_row()
        block[row] = value

    def take(self) -> np.ndarray:
        """All rows as one array; the blocks are released, so take it once, at the end."""
        rows = np.concatenate([*self._blocks, self._block[: self._used]])
        self._blocks, self._block, self._used = [], self._block[:0], 0
        return rows


class _JointColumns:
    """Scatters per-joint values into a fixed joint order, by name (cached per name list)."""

    def __init__(self, joints: tuple[str, ...]):
        self._columns = {name: i for i, name in enumerate(joints)}
        self._width = len(joints)
        self._layouts: dict[tuple[str, ...], tuple[list[int], list[int]] | None] = {}

    def _layout(self, names: tuple[str, ...]) -> tuple[list[int], list[int]] | None:
        """(source indices, target columns), or None if names are exactly the fixed order."""
        layout = self._layouts.get(names, False)
        if layout is False:
            if list(names) == list(self._columns):
                layout = None
            else:
                pairs = [(i, self._columns[n]) for i, n in enumerate(names) if n in self._columns]
                layout = ([i for i, _ in pairs], [c for _, c in pairs])
            self._layouts[names] = layout
        return layout

    def put(self, names: tuple[str, ...], values: Any, target: np.ndarray, row: int) -> None:
        """Write `values` (one per name, or empty = not sent) into target[row]."""
        if len(values) == 0:
            return
        if len(values) != len(names):
            raise ValueError(f"{len(values)} values for {len(names)} joint names")
        layout = self._layout(names)
        if layout is None:
            target[row] = values
        elif layout[0]:
            target[row, layout[1]] = np.asarray(values)[layout[0]]

    def rows(self, names: tuple[str, ...], values: Iterable) -> np.ndarray:
        """(len(values), width) array from a short sequence of per-point value lists."""
        values = list(values)
        out = np.full((len(values), self._width), np.nan)
        for row, point_values in enumerate(values):
            self.put(names, point_values, out, row)
        return out


def _stamp_ns(stamp: Any) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class _RunAccumulator:
    """Folds the messages of a run into growing arrays, one handler per topic."""

    def __init__(self):
        self.state_time = _GrowingArray(None, np.int64)
        self.position = _GrowingArray(len(contract.STATE_JOINTS))
        self.velocity = _GrowingArray(len(contract.STATE_JOINTS))
        self.applied_force = _GrowingArray(2)
        self.command_time = _GrowingArray(None, np.int64)
        self.command_force = _GrowingArray(len(contract.MOTOR_JOINTS))
        self.clock_time = _GrowingArray(None, np.int64)
        self.trajectory = None
        self.diagnostics: list[DiagnosticEntry] = []
        self.configuration: dict | None = None
        self._state_joints = _JointColumns(contract.STATE_JOINTS)
        self._scale_joints = _JointColumns((contract.STATE_JOINTS[contract.SCALE_1],
                                            contract.STATE_JOINTS[contract.SCALE_2]))
        self._motor_joints = _JointColumns(contract.MOTOR_JOINTS)
        self._reference_joints = _JointColumns(contract.REFERENCE_JOINTS)
        self.handlers = {
            contract.STATE_TOPIC: self._state,
            contract.COMMAND_TOPIC: self._command,
            contract.CLOCK_TOPIC: self._clock,
            contract.TRAJECTORY_TOPIC: self._trajectory,
            contract.DIAGNOSTICS_TOPIC: self._diagnostics,
            CONFIGURATION_TOPIC: self._configuration,
        }

    def _state(self, message: Any, _log_time_ns: int) -> None:
        names = tuple(message.name)
        self.state_time.append(_stamp_ns(message.header.stamp))
        for values, target in ((message.position, self.position),
                               (message.velocity, self.velocity)):
            block, row = target.next_row()
            self._state_joints.put(names, values, block, row)
        block, row = self.applied_force.next_row()
        self._scale_joints.put(names, message.effort, block, row)

    def _command(self, message: Any, _log_time_ns: int) -> None:
        self.command_time.append(_stamp_ns(message.header.stamp))
        block, row = self.command_force.next_row()
        self._motor_joints.put(tuple(message.name), message.effort, block, row)

    def _clock(self, message: Any, _log_time_ns: int) -> None:
        self.clock_time.append(_stamp_ns(message.clock))

    def _trajectory(self, message: Any, _log_time_ns: int) -> None:
        self.trajectory = message  # only the last one is kept; a ReferenceTrajectory if plain

    def _diagnostics(self, message: Any, log_time_ns: int) -> None:
        # An unstamped array (stamp 0) is placed at the time it was recorded.
        time_ns = _stamp_ns(message.header.stamp) or log_time_ns
        self.diagnostics.extend(
            DiagnosticEntry(time_ns, status.name, int(status.level), status.message,
                            {kv.key: kv.value for kv in status.values})
            for status in message.status)

    def _configuration(self, message: Any, _log_time_ns: int) -> None:
        self.configuration = json.loads(message.data)

    def reference(self) -> ReferenceTrajectory:
        message = self.trajectory
        if message is None:
            empty = np.empty((0, len(contract.REFERENCE_JOINTS)))
            return ReferenceTrajectory(np.empty(0, np.int64), empty, empty.copy(), empty.copy())
        if isinstance(message, ReferenceTrajectory):
            return message
        names = tuple(message.joint_names)
        start = _stamp_ns(message.header.stamp)
        points = message.points
        columns = self._reference_joints
        return ReferenceTrajectory(
            np.array([start + _stamp_ns(p.time_from_start) for p in points], np.int64),
            columns.rows(names, (p.positions for p in points)),
            columns.rows(names, (p.velocities for p in points)),
            columns.rows(names, (p.accelerations for p in points)),
        )


def _plain_reference(cdr: bytes) -> ReferenceTrajectory | None:
    arrays = plain_layout_arrays(cdr)
    return None if arrays is None else ReferenceTrajectory(*arrays)


def load_run(folder: "Path | str | BagFolder", *, salvage: bool = False) -> RunRecord:
    """Load a run's state, commands, clock, reference, diagnostics and configuration.

    A damaged chunk raises DamagedBagError; with ``salvage`` the intact rest is loaded and
    the record's ``damage`` lists what is missing.
    """
    bag = open_bag(folder)
    run = _RunAccumulator()
    handlers = run.handlers
    damage: list[Damage] = []
    # The reference (60 001 points for 60 s) decodes as arrays, not as a Python object a point.
    for topic, log_time_ns, message in iter_messages(
            bag, topics=handlers, fast={contract.TRAJECTORY_TOPIC: _plain_reference},
            salvage=salvage, damage=damage):
        handlers[topic](message, log_time_ns)
    configuration = run.configuration
    if configuration is None:
        custom = (bag.metadata or {}).get("custom_data") or {}
        configuration = json.loads(custom["configuration"]) if "configuration" in custom else {}
    return RunRecord(
        state_time_ns=run.state_time.take(),
        position=run.position.take(),
        velocity=run.velocity.take(),
        applied_force_n=run.applied_force.take(),
        command_time_ns=run.command_time.take(),
        command_force_n=run.command_force.take(),
        clock_time_ns=run.clock_time.take(),
        reference=run.reference(),
        diagnostics=tuple(run.diagnostics),
        configuration=configuration,
        damage=tuple(damage),
    )
