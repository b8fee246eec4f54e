"""Write rosbag2 (Jazzy, metadata version 9) MCAP bags from exact CDR payloads, crash-tolerantly.

Layout, as `ros2 bag record -s mcap` leaves it: <folder>/metadata.yaml and
<folder>/<folder name>_<k>.mcap (k = 0, 1, ... when split). Each MCAP file has profile
"ros2", one ros2msg schema per type, one cdr channel per topic whose metadata holds
"offered_qos_profiles" (a YAML list, v9 enums) and "topic_type_hash" (RIHS01), and a
"rosbag2" metadata record with the serialized bag metadata, written at open and at close.

Crash bound: messages only reach the file inside complete chunks, and the open chunk is
closed (written and flushed to the OS; fsync'ed if asked) once it holds
`flush_every_messages` messages or spans `flush_every_s` of log time. A process killed
with SIGKILL therefore loses at most `flush_every_messages` messages (the open chunk, or
the one being written when it died), all of them logged less than `flush_every_s` before
the last one; `repair_bag` recovers everything before that. The time bound is checked as
messages arrive (there is no timer): call flush() before the loop idles. Without fsync,
flushed chunks survive a killed process but not a power loss. A metadata.yaml listing the
files and topics exists from the start; close() rewrites it with the real counts.

Log-time order: in every file written here, log time never decreases in file order, on any
topic or across topics (readers that go in file order, `ros2 bag play` among them, and the
strict ones, need it). The open chunk's messages are held until the chunk is closed and
handed to the MCAP library sorted by log time (stable: equal times keep their order): a
message that arrives late is *reordered* within the open chunk (counted in `reordered`). One
older than a chunk already closed cannot be: it is *refused* with LogTimeOrderError, before
anything changes; a recorder whose sources lag (diagnostics, parameter events) stamps those
at `max(stamp, log_time_floor_ns)` instead.

A disk that fills: with `space_guard` (BagWriter's default) the bag keeps a reserve file
(.space_reserve, RESERVE_BYTES) for its summary and metadata.yaml, and before each chunk checks
the free space of its filesystem: the chunk is written only if it fits with an estimate of the
summary beside it, and the recording stops (DiskFullError, an OSError with errno ENOSPC) as
soon as the next chunk might not fit. Either way nothing of the file is torn: close() then
releases the reserve and completes the file up to its last chunk (the messages of a chunk that
did not fit are dropped, and counted out of metadata.yaml), so every reader opens it.
"""
import errno
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import yaml
from mcap.writer import CompressionType, Writer

from experiment_runner.bag.schemas import (
    SCHEMA_ENCODING,
    message_definition,
    type_description_hash,
)
from platform_sim.stopping import closing

ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
METADATA_FILE = "metadata.yaml"
STORAGE_IDENTIFIER = "mcap"
SERIALIZATION_FORMAT = "cdr"
MCAP_PROFILE = "ros2"
MCAP_LIBRARY = f"experiment_runner.bag (mcap-python {version('mcap')})"
ROSBAG2_METADATA_RECORD = "rosbag2"  # name of the MCAP metadata record rosbag2 writes
TIME_MAX_NS = 2**63 - 1  # rosbag2's starting_time of a bag or file with no message

COMPRESSIONS = {
    "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE,
}
DEFAULT_CHUNK_SIZE = 768 * 1024  # the MCAP C++ writer's default, which rosbag2 uses
DEFAULT_FLUSH_EVERY_MESSAGES = 500  # ~1/6 s of a 1 kHz loop with 3 messages per step
DEFAULT_FLUSH_EVERY_S = 0.25

# RMW_DURATION_INFINITE as publishers report it in the offered QoS rosbag2 records.
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}


RESERVE_FILE = ".space_reserve"
INTEGER_DIGITS = 20
"""The most characters an integer of metadata.yaml takes (an int64, with its sign)."""
RESERVE_BYTES = 64 * 1024  # metadata.yaml twice (its temporary copy), the runner's last lines


class DiskFullError(OSError):
    """The bag's filesystem cannot take the next chunk: the recording stopped before the disk
    was full. `free_bytes`: what was left; `written`: whether the chunk being closed was."""

    def __init__(self, folder: Path, free_bytes: int, needed_bytes: int, written: bool):
        super().__init__(errno.ENOSPC, f"disk full ({folder}, {format_bytes(free_bytes)} "
                                       f"left)")
        self.folder, self.free_bytes = folder, free_bytes
        self.needed_bytes, self.written = needed_bytes, written


def format_bytes(count: int) -> str:
    for unit, size in (("GB", 1 << 30), ("MB", 1 << 20), ("KB", 1 << 10)):
        if abs(count) >= size:
            return f"{count / size:.1f} {unit}"
    return f"{count} B"


def free_bytes(path: Path) -> int:
    """Bytes an unprivileged writer may still put on the filesystem holding ``path``."""
    stat = os.statvfs(path)
    return stat.f_bavail * stat.f_frsize


class SpaceGuard:
    """The free-space policy of one bag folder: a reserve file, a check before each chunk."""

    def __init__(self, folder: Path, reserve_bytes: int = RESERVE_BYTES):
        self.folder = folder
        self.reserve = folder / RESERVE_FILE
        self.recent: list[int] = []  # bytes the last chunks took in the file
        self.summary_estimate = lambda: 0  # what close() still writes; set by the bag
        with open(self.reserve, "wb") as stream:
            try:
                os.posix_fallocate(stream.fileno(), 0, reserve_bytes)
            except OSError as exc:
                stream.close()
                self.reserve.unlink(missing_ok=True)
                if exc.errno == errno.ENOSPC:
                    raise DiskFullError(folder, free_bytes(folder), reserve_bytes,
                                        False) from None
                raise

    def before_chunk(self, chunk_bytes: int, compressed_bound: Callable[[], int]) -> None:
        """DiskFullError if the chunk and the summary would not fit. ``chunk_bytes``: its
        uncompressed size, a bound of what it takes; near the end of the space the chunk's
        payloads are compressed to bound it closer (``compressed_bound``)."""
        free = free_bytes(self.folder)
        needed = self._bound(chunk_bytes) + self.summary_estimate()
        if free < needed:
            needed = self._bound(compressed_bound()) + self.summary_estimate()
            if free < needed:
                raise DiskFullError(self.folder, free, needed, False)

    def after_chunk(self, written_bytes: int | None) -> None:
        """DiskFullError (the chunk is written) if the next chunk, twice as large as the
        larger of the last two regular ones, and the summary might not fit. None: a chunk
        closed early (a flush()), not a measure of the next."""
        if written_bytes is not None:
            self.recent = [*self.recent[-1:], written_bytes]
        needed = 2 * max(self.recent, default=0) + 8192 + self.summary_estimate()
        free = free_bytes(self.folder)
        if free < needed:
            raise DiskFullError(self.folder, free, needed, True)

    @staticmethod
    def _bound(chunk_bytes: int) -> int:
        # a compressed chunk: at most its input and a few hundred bytes (zstd, lz4 frames);
        # its message index; a filesystem's page rounding
        return chunk_bytes + chunk_bytes // 64 + 8192

    def release(self) -> None:
        self.reserve.unlink(missing_ok=True)


class LogTimeOrderError(ValueError):
    """A message older than the bag's last closed chunk: writing it would make log time run
    backwards in file order."""


def _qos(history: str, depth: int, reliability: str, durability: str) -> dict:
    """A QoS profile with the keys, order and v9 enum strings of rosbag2's YAML encoding."""
    return {
        "history": history,
        "depth": depth,
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(INFINITE_DURATION),
        "lifespan": dict(INFINITE_DURATION),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(INFINITE_DURATION),
        "avoid_ros_namespace_conventions": False,
    }


QOS_PRESETS = {  # history, depth, reliability, durability
    "reliable": ("keep_last", 10, "reliable", "volatile"),  # rclpy's default profile
    "sensor_data": ("keep_last", 5, "best_effort", "volatile"),  # qos_profile_sensor_data
    "transient_local": ("keep_last", 1, "reliable", "transient_local"),  # latched topics
}


def qos_profile(qos: str | Mapping) -> dict:
    """A full QoS mapping from a preset name, or from keys overriding the 'reliable' preset."""
    if isinstance(qos, str):
        return _qos(*QOS_PRESETS[qos])
    profile = qos_profile("reliable")
    unknown = set(qos) - set(profile)
    if unknown:
        raise ValueError(f"unknown QoS keys: {sorted(unknown)}")
    return {**profile, **qos}


def qos_profiles(qos: str | Mapping | Sequence) -> list[dict]:
    """The offered_qos_profiles list (one entry per publisher) for one or several profiles."""
    if isinstance(qos, (str, Mapping)):
        return [qos_profile(qos)]
    return [qos_profile(entry) for entry in qos]


def _yaml(data: object) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False, allow_unicode=True)


def serialize_qos_profiles(profiles: Sequence[Mapping]) -> str:
    """The channel metadata string: rosbag2's serialize_rclcpp_qos_vector (YAML::Dump, v9)."""
    return _yaml(list(profiles)).rstrip("\n")


@dataclass(frozen=True)
class Topic:
    """What a bag stores about a topic, in its MCAP channel and schema and in metadata.yaml."""

    name: str
    type_name: str
    definition: str
    type_hash: str
    qos_profiles: tuple
    schema_encoding: str = SCHEMA_ENCODING

    def channel_metadata(self) -> dict[str, str]:
        return {
            "offered_qos_profiles": serialize_qos_profiles(self.qos_profiles),
            "topic_type_hash": self.type_hash,
        }


@dataclass(frozen=True)
class FileEntry:
    """Per-file facts for metadata.yaml's `files` list."""

    path: str  # relative to the bag folder
    message_count: int
    start_ns: int
    end_ns: int


def bag_metadata(
    topics: Sequence[tuple[Topic, int]],
    files: Sequence[FileEntry],
    custom_data: Mapping[str, str] | None,
) -> dict:
    """rosbag2's BagMetadata (version 9) as a mapping, in rosbag2's key order."""
    used = [f for f in files if f.message_count]
    start = min((f.start_ns for f in used), default=TIME_MAX_NS)
    end = max((f.end_ns for f in used), default=start)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": STORAGE_IDENTIFIER,
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(count for _, count in topics),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": topic.name,
                    "type": topic.type_name,
                    "serialization_format": SERIALIZATION_FORMAT,
                    "offered_qos_profiles": list(topic.qos_profiles),
                    "type_description_hash": topic.type_hash,
                },
                "message_count": count,
            }
            for topic, count in topics
        ],
        # MCAP compresses inside its chunks; rosbag2's own file/message compression is off.
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                "duration": {"nanoseconds": f.end_ns - f.start_ns if f.message_count else 0},
                "message_count": f.message_count,
            }
            for f in files
        ],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ROS_DISTRO,
    }


def serialize_bag_metadata(metadata: Mapping) -> str:
    """The text of the "rosbag2" MCAP metadata record (the mapping without its wrapper key)."""
    return _yaml(dict(metadata))


def write_metadata_yaml(folder: Path, metadata: Mapping, *, fsync: bool = False) -> None:
    """Replace folder/metadata.yaml atomically, so a crash never leaves half a file."""
    temporary = folder / f".{METADATA_FILE}.tmp"
    with open(temporary, "w", encoding="utf-8") as stream:
        stream.write(_yaml({"rosbag2_bagfile_information": dict(metadata)}))
        if fsync:
            stream.flush()
            os.fsync(stream.fileno())
    os.replace(temporary, folder / METADATA_FILE)


def _log_time(message: tuple) -> int:
    return message[2]


class McapFile:
    """One MCAP file of a bag, written in chunks so that a killed writer loses a bounded tail."""

    def __init__(
        self,
        path: Path,
        *,
        compression: str = "zstd",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_every_messages: int = DEFAULT_FLUSH_EVERY_MESSAGES,
        flush_every_s: float = DEFAULT_FLUSH_EVERY_S,
        fsync: bool = False,
        log_time_floor_ns: int = 0,
        refuse_late: bool = True,
        space_guard: SpaceGuard | None = None,
    ):
        """`log_time_floor_ns`: the latest log time already in the bag (a split file starts
        there). `refuse_late=False` writes a message older than a closed chunk anyway (a
        repair copies a foreign file's order as it is)."""
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}")
        if flush_every_messages < 1 or flush_every_s <= 0:
            raise ValueError("flush_every_messages and flush_every_s must be positive")
        self.path = path
        self.counts: dict[int, int] = {}  # channel id -> messages in this file
        self.start_ns = TIME_MAX_NS
        self.end_ns = 0
        self.flushed_bytes = 0
        self._flush_every_messages = flush_every_messages
        self._flush_every_ns = round(flush_every_s * 1e9)
        # The messages since the last flush, as given: what a close() after an interrupted
        # write() replays, since the MCAP library's own state may then be half-updated.
        self.unflushed: list[tuple[int, bytes, int, int, int]] = []
        self._fsync = fsync
        self._unflushed = 0
        self._chunk_start_ns = 0
        self.log_time_floor_ns = log_time_floor_ns  # the last log time of the closed chunks
        self._refuse_late = refuse_late
        self._open_max_ns = log_time_floor_ns  # the latest log time in the open chunk
        self.reordered = 0  # messages put before others of the open chunk
        self._guard = space_guard
        self._compression = compression
        self.chunks = 0  # written with messages
        self._unflushed_bytes = 0
        self._flushed_range = (TIME_MAX_NS, 0)  # start_ns, end_ns of the chunks written
        self._schema_ids: dict[str, int] = {}
        self._stream = open(path, "xb")
        self._mcap = Writer(self._stream, chunk_size=chunk_size,
                            compression=COMPRESSIONS[compression])
        self._mcap.start(profile=MCAP_PROFILE, library=MCAP_LIBRARY)

    def add_channel(self, topic: Topic) -> int:
        """Register the topic's channel (and its type's schema once); return the channel id."""
        schema_id = self._schema_ids.get(topic.type_name)
        if schema_id is None:
            schema_id = self._mcap.register_schema(
                topic.type_name, topic.schema_encoding, topic.definition.encode())
            self._schema_ids[topic.type_name] = schema_id
        channel_id = self._mcap.register_channel(
            topic.name, SERIALIZATION_FORMAT, schema_id, topic.channel_metadata())
        self.counts[channel_id] = 0
        return channel_id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._mcap.add_metadata(name, data)

    def write(self, channel_id: int, payload: bytes, log_time_ns: int, publish_time_ns: int,
              sequence: int) -> None:
        """Append one message to the open chunk; close it when the crash bound says so.
        LogTimeOrderError (nothing written) for a log time before a closed chunk's."""
        if log_time_ns < self.log_time_floor_ns and self._refuse_late:
            raise LogTimeOrderError(
                f"{self.path.name}: log time {log_time_ns} ns is before {self.log_time_floor_ns}"
                f" ns, already in a closed chunk (refused: log time must not decrease in file "
                f"order)")
        if log_time_ns < self._open_max_ns:
            self.reordered += 1
        else:
            self._open_max_ns = log_time_ns
        self.unflushed.append((channel_id, payload, log_time_ns, publish_time_ns, sequence))
        self._unflushed_bytes += len(payload) + 64  # its record, its index entry
        self.counts[channel_id] += 1
        if log_time_ns < self.start_ns:
            self.start_ns = log_time_ns
        if log_time_ns > self.end_ns:
            self.end_ns = log_time_ns
        if not self._unflushed:
            self._chunk_start_ns = log_time_ns
        self._unflushed += 1
        if (self._unflushed >= self._flush_every_messages
                or log_time_ns - self._chunk_start_ns >= self._flush_every_ns):
            self.flush()

    def flush(self, regular: bool = True) -> None:
        """Write the open chunk, sorted by log time, and hand it to the OS (and to the disk
        if fsync was asked). ``regular``: a chunk closed by the crash bound (not early)."""
        if self._guard is not None and self.unflushed:  # nothing written if it raises
            self._guard.before_chunk(self._unflushed_bytes, self._compressed_bound)
        start = self._stream.tell()
        add = self._mcap.add_message
        for channel_id, payload, log_time_ns, publish_time_ns, sequence in sorted(
                self.unflushed, key=_log_time):
            add(channel_id, log_time_ns, payload, publish_time_ns, sequence)
        self._mcap.flush()
        self.log_time_floor_ns = max(self.log_time_floor_ns, self._open_max_ns)
        self._flushed_range = (self.start_ns, self.end_ns)
        if self._fsync:
            os.fsync(self._stream.fileno())
        self._unflushed = 0
        self._unflushed_bytes = 0
        written = bool(self.unflushed)
        self.chunks += written
        self.unflushed.clear()
        self.flushed_bytes = self._stream.tell()
        if self._guard is not None and written:
            self._guard.after_chunk(self.flushed_bytes - start if regular else None)

    def _compressed_bound(self) -> int:
        """About what the open chunk takes compressed: its payloads and record headers,
        compressed as the file's chunks are."""
        data = b"".join(payload + bytes(31) for _, payload, *_ in self.unflushed)
        if self._compression == "zstd":
            import zstandard
            return len(zstandard.compress(data)) + 64 * len(self.counts)
        if self._compression == "lz4":
            import lz4.frame
            return len(lz4.frame.compress(data)) + 64 * len(self.counts)
        return len(data)

    def discard_unflushed(self) -> list[tuple[int, bytes, int, int, int]]:
        """Drop the open chunk's messages (they did not fit); they are counted out."""
        dropped = list(self.unflushed)
        for channel_id, *_ in dropped:
            self.counts[channel_id] -= 1
        self.unflushed.clear()
        self._unflushed = self._unflushed_bytes = 0
        self.start_ns, self.end_ns = self._flushed_range
        return dropped

    def entry(self) -> FileEntry:
        return FileEntry(self.path.name, sum(self.counts.values()), self.start_ns, self.end_ns)

    def abandon(self) -> None:
        """Close the file as it is (whole records up to some chunk), without a summary."""
        self._stream.close()

    def close(self) -> None:
        """Write the open chunk, the summary, index and footer; the file is then complete."""
        if self.unflushed:
            self.flush()
        self._mcap.finish()
        self._stream.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())
        self._stream.close()


class BagWriter:
    """A rosbag2 MCAP bag folder being written; use as a context manager or call close().

    Not thread-safe: one owner calls add_topic/write/close. `write` costs a few
    microseconds: it is meant for the hot path of a lockstep loop.
    """

    def __init__(
        self,
        folder: Path | str,
        *,
        compression: str = "zstd",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_every_messages: int = DEFAULT_FLUSH_EVERY_MESSAGES,
        flush_every_s: float = DEFAULT_FLUSH_EVERY_S,
        fsync: bool = False,
        max_file_bytes: int | None = None,
        custom_data: Mapping[str, str] | None = None,
        space_guard: bool = True,
    ):
        """`max_file_bytes` splits the bag like `ros2 bag record --max-bag-size` (checked
        after each chunk); `fsync` also protects the flushed chunks against power loss;
        `space_guard` stops the recording before the disk is full (DiskFullError)."""
        self.folder = Path(folder)
        if self.folder.exists() and any(self.folder.iterdir()):
            raise FileExistsError(f"bag folder {self.folder} exists and is not empty")
        self.folder.mkdir(parents=True, exist_ok=True)
        self._file_options = {
            "compression": compression, "chunk_size": chunk_size,
            "flush_every_messages": flush_every_messages, "flush_every_s": flush_every_s,
            "fsync": fsync,
        }
        self._fsync = fsync
        self._max_file_bytes = max_file_bytes
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._topics: dict[int, Topic] = {}  # channel id -> topic, in the order added
        self._channel_ids: dict[str, int] = {}
        self._sequences: dict[int, int] = {}  # channel id -> next sequence = messages so far
        self._finished_files: list[FileEntry] = []
        self._file: McapFile | None = None
        self._write_interrupted = False
        self._floor_ns = 0  # of the finished files
        self._reordered = 0  # in the finished files
        self.disk_full: DiskFullError | None = None  # set once the recording stopped for it
        self.dropped = 0  # messages not written because the disk was full
        self._guard = SpaceGuard(self.folder) if space_guard else None
        self._chunks = 0  # in the finished files, for the summary estimate
        self._sizes_key, self._sizes = None, (0, 0)  # _summary_sizes' cache
        if self._guard is not None:
            self._guard.summary_estimate = self._summary_estimate
        self._open_file()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def add_topic(self, name: str, type_name: str,
                  qos: str | Mapping | Sequence = "reliable") -> int:
        """Declare a topic; returns the channel id to pass to write().

        `qos` is a preset ("reliable", "sensor_data", "transient_local"), a mapping of QoS
        keys over "reliable", or a list of those (one per publisher).
        """
        if name in self._channel_ids:
            raise ValueError(f"topic {name} already added")
        topic = Topic(name, type_name, message_definition(type_name),
                      type_description_hash(type_name), tuple(qos_profiles(qos)))
        channel_id = self._require_open().add_channel(topic)
        self._topics[channel_id] = topic
        self._channel_ids[name] = channel_id
        self._sequences[channel_id] = 0
        write_metadata_yaml(self.folder, self._metadata(), fsync=self._fsync)
        return channel_id

    def write(self, channel: int | str, payload: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Record one exact CDR payload; log time is the bag's clock (use simulated time).
        LogTimeOrderError for a log time before log_time_floor_ns (nothing is written)."""
        file = self._file
        if file is None:
            raise ValueError("bag writer is closed")
        if self.disk_full is not None:
            self.dropped += 1
            raise self.disk_full
        if channel.__class__ is str:
            channel = self._channel_ids[channel]
        sequence = self._sequences[channel]
        self._sequences[channel] = sequence + 1
        self._write_interrupted = True  # stays set if a signal's exception escapes below
        try:
            file.write(channel, payload, log_time_ns,
                       log_time_ns if publish_time_ns is None else publish_time_ns, sequence)
        except LogTimeOrderError:  # refused before anything changed
            self._sequences[channel] = sequence
            self._write_interrupted = False
            raise
        except DiskFullError as exc:  # the file is whole up to its last chunk
            self._stop_for_disk_full(exc)
            raise
        if self._max_file_bytes and file.flushed_bytes >= self._max_file_bytes:
            self._roll_over()
        self._write_interrupted = False

    def flush(self) -> None:
        """Put everything written so far on disk now (e.g. before a pause of the loop)."""
        if self.disk_full is not None:
            raise self.disk_full
        try:
            self._require_open().flush(regular=False)
        except DiskFullError as exc:
            self._stop_for_disk_full(exc)
            raise

    def _summary_estimate(self) -> int:
        """A bound of what closing the file writes: its summary (schemas and channels again,
        one index per chunk, statistics), its metadata record, and metadata.yaml."""
        chunks = self._chunks + (self._file.chunks if self._file is not None else 0) + 1
        topics, metadata = self._summary_sizes()
        return 2 * topics + 2 * metadata + chunks * (160 + 24 * len(self._topics)) + 4096

    def _summary_sizes(self) -> tuple[int, int]:
        """The topics' part of the summary and a bound of the metadata's YAML, serialized only
        when a topic or a file is added (the estimate runs before every chunk): the metadata's
        text grows between only through its integers (counts, times), each of at most
        ``INTEGER_DIGITS`` digits."""
        key = (len(self._topics), len(self._finished_files))
        if self._sizes_key != key:
            topics = sum(len(t.definition) + len(t.name) + 160 + len(serialize_qos_profiles(
                t.qos_profiles)) for t in self._topics.values())
            integers = 3 + len(self._topics) + 3 * (len(self._finished_files) + 1)
            metadata = (len(serialize_bag_metadata(self._metadata()))
                        + INTEGER_DIGITS * integers)
            self._sizes_key, self._sizes = key, (topics, metadata)
        return self._sizes

    def _stop_for_disk_full(self, exc: DiskFullError) -> None:
        self._write_interrupted = False
        self.disk_full = exc
        if not exc.written and self._file is not None:
            for channel_id, *_ in self._file.discard_unflushed():
                self._sequences[channel_id] -= 1
                self.dropped += 1

    @property
    def log_time_floor_ns(self) -> int:
        """The earliest log time write() still takes: the last one of the closed chunks."""
        return self._file.log_time_floor_ns if self._file is not None else self._floor_ns

    @property
    def reordered(self) -> int:
        """Messages that arrived after a later one of their chunk and were put before it."""
        return self._reordered + (self._file.reordered if self._file is not None else 0)

    def close(self) -> None:
        """Complete the MCAP file and write the final metadata.yaml; idempotent.

        After a write() that an exception (a KeyboardInterrupt from SIGINT) cut short, the
        MCAP library's open chunk may be half-built: the file is closed as it is on disk and
        completed like repair_bag does, with the unflushed messages written again (the torn
        file is kept as *.truncated). Nothing written is lost.
        """
        with closing():  # a second stop signal must not leave the bag half-closed
            if self._guard is not None and self._file is not None:
                self._guard.release()  # the reserve's space is for what follows
            if self._write_interrupted:
                self._write_interrupted = False
                file, self._file = self._file, None
                from experiment_runner.bag.repair import complete_interrupted_bag  # builds on us
                if file is not None:  # None: cut short between two files of a split
                    file.abandon()
                complete_interrupted_bag(self.folder, self._topics, file)
                return
            if self._file is None:
                return
            self._finish_file()
            write_metadata_yaml(self.folder, self._metadata(), fsync=self._fsync)

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written per topic so far."""
        return {topic.name: self._sequences[cid] for cid, topic in self._topics.items()}

    def _require_open(self) -> McapFile:
        if self._file is None:
            raise ValueError("bag writer is closed")
        return self._file

    def _metadata(self) -> dict:
        files = list(self._finished_files)
        if self._file is not None:
            files.append(self._file.entry())
        return bag_metadata(
            [(topic, self._sequences[cid]) for cid, topic in self._topics.items()],
            files, self._custom_data)

    def _open_file(self) -> None:
        index = len(self._finished_files)
        self._file = McapFile(self.folder / f"{self.folder.name}_{index}.mcap",
                              log_time_floor_ns=self._floor_ns, space_guard=self._guard,
                              **self._file_options)
        for channel_id, topic in self._topics.items():
            if self._file.add_channel(topic) != channel_id:
                raise RuntimeError("channel ids changed across split files")
        metadata = self._metadata()
        self._file.add_metadata(ROSBAG2_METADATA_RECORD,
                                {"serialized_metadata": serialize_bag_metadata(metadata)})
        write_metadata_yaml(self.folder, metadata, fsync=self._fsync)

    def _finish_file(self) -> None:
        file = self._require_open()
        file.flush()
        metadata = self._metadata()
        file.add_metadata(ROSBAG2_METADATA_RECORD,
                          {"serialized_metadata": serialize_bag_metadata(metadata)})
        file.close()
        self._finished_files.append(file.entry())
        self._floor_ns, self._reordered = file.log_time_floor_ns, self._reordered + file.reordered
        self._chunks += file.chunks
        self._file = None

    def _roll_over(self) -> None:
        self._finish_file()
        self._open_file()
