"""MCAP records read strictly: every chunk checked, every damaged part described.

The mcap library skips what it does not recognise (unknown opcodes, a chunk without CRC
check), so bytes overwritten inside a chunk can silently cost messages, or raise from deep
inside it. Here a chunk's framing, decompression, CRC (when its writer stored one), record
lengths, record types, message times and, when the file has an index, message counts are
all checked; a chunk that fails is a Damage that names its file, offset, cause, topics, time
range and lost messages as far as the file still tells them.
"""
import io
import os
import struct
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.summary import Summary

MCAP_MAGIC = b"\x89MCAP0\r\n"
RECORD_HEADER = struct.Struct("<BQ")
_FOOTER_RECORD_SIZE = RECORD_HEADER.size + 20
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, CRC, compression length
_LENGTH_64 = struct.Struct("<Q")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")  # record header, channel id, records length
_MESSAGE_INDEX_ENTRY_BYTES = 16
# Records outside chunks, by opcode (private opcodes 0x80-0xFF are skipped, as the spec says).
_TOP_LEVEL_RECORDS = {
    Opcode.HEADER: Header, Opcode.FOOTER: Footer, Opcode.SCHEMA: Schema,
    Opcode.CHANNEL: Channel, Opcode.MESSAGE_INDEX: MessageIndex,
    Opcode.CHUNK_INDEX: ChunkIndex, Opcode.ATTACHMENT: Attachment,
    Opcode.ATTACHMENT_INDEX: AttachmentIndex, Opcode.STATISTICS: Statistics,
    Opcode.METADATA: Metadata, Opcode.METADATA_INDEX: MetadataIndex,
    Opcode.SUMMARY_OFFSET: SummaryOffset, Opcode.DATA_END: DataEnd,
}
_PRIVATE_OPCODES = 0x80


class BagError(ValueError):
    """A bag that cannot be read as asked; the message is one line naming the cause."""


@dataclass(frozen=True)
class Damage:
    """A part of an MCAP file that cannot be read as written, and what it held.

    kind "chunk": one chunk, skipped; `lost` counts its messages per topic (None if its
    index cannot tell). kind "framing": a record header of a closed file overwritten where
    its index reads past it (nothing lost, but readers in file order stop there). kind
    "tail": the file ends in a torn or unparsable record, or without its footer; what
    followed (after start_ns, the last intact log time) is unknown.
    """

    path: Path
    kind: str
    offset: int  # where the damaged part starts in the file
    length: int  # its bytes
    cause: str
    topics: tuple[str, ...] = ()
    lost: Mapping[str, int] | None = None
    start_ns: int | None = None
    end_ns: int | None = None

    @property
    def messages_lost(self) -> int | None:
        return None if self.lost is None else sum(self.lost.values())

    def __str__(self) -> str:
        if self.kind == "framing":
            return (f"{self.path.name}: {self.cause} at byte {self.offset} (no message lost: "
                    "the index finds every chunk; readers in file order stop there)")
        if self.kind == "tail":
            text = f"{self.path.name}: {self.cause}; unread after byte {self.offset}"
            text += f" ({self.length} bytes)" if self.length else ""
            return text + ("" if self.start_ns is None else
                           f", after log time {self.start_ns * 1e-9:.6f} s")
        lost = ("messages lost: unknown number" if self.lost is None
                else f"{self.messages_lost} messages lost")
        topics = ", ".join(f"{topic} {self.lost[topic]}" if self.lost else topic
                           for topic in self.topics) or "topics unknown"
        times = ("" if self.start_ns is None else
                 f", log time {self.start_ns * 1e-9:.6f}-{self.end_ns * 1e-9:.6f} s")
        return (f"{self.path.name}: damaged chunk at byte {self.offset} ({self.cause}): "
                f"{lost} ({topics}){times}")

    def as_dict(self) -> dict:
        return {"file": self.path.name, "kind": self.kind, "offset": self.offset,
                "length": self.length, "cause": self.cause, "topics": list(self.topics),
                "messages_lost": self.messages_lost,
                "lost_per_topic": None if self.lost is None else dict(self.lost),
                "start_ns": self.start_ns, "end_ns": self.end_ns, "text": str(self)}


class DamagedBagError(BagError):
    """A bag refused for a damaged part: one line naming it, and what to do about it."""

    def __init__(self, damage: Damage):
        fix = "repair-bag completes the file" if damage.kind == "tail" else \
            "repair-bag rewrites the file without it"
        super().__init__(f"{damage.path.parent}: {damage} (--salvage reads what is intact, "
                         f"{fix})")
        self.damage = damage


def check_magic(path: Path) -> None:
    """Refuse a file that does not start as an MCAP file, with its one-line reason."""
    with open(path, "rb") as stream:
        start = stream.read(len(MCAP_MAGIC))
    if start != MCAP_MAGIC:
        what = "is empty" if not start else "does not start with the MCAP magic"
        raise BagError(f"{path} is not an MCAP file (it {what})")


def is_complete(path: Path) -> bool:
    """True if the MCAP file ends with a footer and the closing magic (its writer closed it)."""
    with open(path, "rb") as stream:
        size = os.fstat(stream.fileno()).st_size
        if size < len(MCAP_MAGIC) * 2 + _FOOTER_RECORD_SIZE:
            return False
        stream.seek(size - len(MCAP_MAGIC) - _FOOTER_RECORD_SIZE)
        tail = stream.read()
    opcode, length = RECORD_HEADER.unpack_from(tail)
    return opcode == Opcode.FOOTER and length == 20 and tail.endswith(MCAP_MAGIC)


def read_summary(path: Path) -> Summary | None:
    """The summary of a closed file; None if it has none or it cannot be read (the file
    is then read in file order, which checks everything too)."""
    if not is_complete(path):
        return None
    try:
        with open(path, "rb") as stream:
            return make_reader(stream).get_summary()
    except Exception:  # a damaged summary section: the data section is still there
        return None


def _parse_chunk(body: bytes) -> Chunk:
    start, end, uncompressed_size, crc, compression_length = _CHUNK_HEAD.unpack_from(body)
    position = _CHUNK_HEAD.size + compression_length
    (records_length,) = _LENGTH_64.unpack_from(body, position)
    compression = body[_CHUNK_HEAD.size:position].decode()
    position += _LENGTH_64.size
    if position + records_length != len(body):
        raise ValueError("its header's lengths do not match its record length")
    if end < start:
        raise ValueError("its time range ends before it starts")
    return Chunk(compression=compression, data=body[position:], message_end_time=end,
                 message_start_time=start, uncompressed_crc=crc,
                 uncompressed_size=uncompressed_size)


def _decompressed(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        data = zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unknown compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f"{len(data)} bytes decompressed where its header says "
                         f"{chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("CRC mismatch")
    return data


def _read_fields(record_type: type, body: bytes) -> McapRecord:
    """A record read by the mcap library from exactly its bytes (none left, none missing)."""
    stream = ReadDataStream(io.BytesIO(body))
    record = record_type.read(stream)
    if stream.count != len(body):
        raise ValueError(f"a {record_type.__name__} record's fields do not fill its length")
    return record


def chunk_records(chunk: Chunk, channels: Mapping[int, Channel]) -> list[McapRecord]:
    """The schemas, channels and messages of a chunk, each checked; ValueError names the
    first fault. `channels`: those defined before the chunk."""
    data = _decompressed(chunk)
    records: list[McapRecord] = []
    known = set(channels)
    position, size = 0, len(data)
    start, end = chunk.message_start_time, chunk.message_end_time
    while position < size:
        if position + RECORD_HEADER.size > size:
            raise ValueError("a record header cut by the chunk's end")
        opcode, length = RECORD_HEADER.unpack_from(data, position)
        body_start = position + RECORD_HEADER.size
        position = body_start + length
        if position > size:
            raise ValueError(f"a record length ({length} bytes) beyond the chunk's end")
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE_HEAD.size:
                raise ValueError("a message record shorter than its fixed fields")
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(
                data, body_start)
            if channel_id not in known:
                raise ValueError(f"a message on channel {channel_id}, which no record defines")
            if not start <= log_time <= end:
                raise ValueError(f"a message at log time {log_time} outside the chunk's range")
            records.append(Message(channel_id=channel_id, log_time=log_time,
                                   data=data[body_start + _MESSAGE_HEAD.size:position],
                                   publish_time=publish_time, sequence=sequence))
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            record = _read_fields(Schema if opcode == Opcode.SCHEMA else Channel,
                                  data[body_start:position])
            if isinstance(record, Channel):
                known.add(record.id)
            records.append(record)
        else:
            raise ValueError(f"a record of opcode {opcode:#04x} inside the chunk")
    return records


def _checked(what: str, read, *args):
    """read(*args), any exception of the parse turned into ValueError naming `what`."""
    try:
        return read(*args)
    except ValueError:
        raise
    except Exception as exc:  # struct, decompressor, EndOfFile, Overflow: all mean damage
        raise ValueError(f"{what}: {type(exc).__name__}: {exc}") from None


def indexed_message_counts(stream, index: ChunkIndex) -> dict[int, int] | None:
    """Messages per channel that the chunk's message index records list (None if they
    cannot be read): from their lengths, without reading their entries."""
    counts = {}
    for channel_id, offset in index.message_index_offsets.items():
        stream.seek(offset)
        head = stream.read(_MESSAGE_INDEX_HEAD.size)
        if len(head) != _MESSAGE_INDEX_HEAD.size:
            return None
        opcode, length, indexed_channel, records_length = _MESSAGE_INDEX_HEAD.unpack(head)
        if (opcode != Opcode.MESSAGE_INDEX or indexed_channel != channel_id
                or records_length % _MESSAGE_INDEX_ENTRY_BYTES or length != records_length + 6):
            return None
        if records_length:
            counts[channel_id] = records_length // _MESSAGE_INDEX_ENTRY_BYTES
    return counts


def message_counts(records: list[McapRecord]) -> dict[int, int]:
    counts: dict[int, int] = {}
    for record in records:
        if isinstance(record, Message):
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
    return counts


def _topic_names(channel_ids, channels: Mapping[int, Channel]) -> list[str]:
    return [channels[c].topic if c in channels else f"channel {c}" for c in channel_ids]


def _lost_per_topic(counts: Mapping[int, int] | None, channels: Mapping[int, Channel]
                    ) -> dict[str, int] | None:
    if counts is None:
        return None
    lost: dict[str, int] = {}
    for topic, count in zip(_topic_names(counts, channels), counts.values(), strict=True):
        lost[topic] = lost.get(topic, 0) + count
    return lost


def chunk_damage(path: Path, index: ChunkIndex, cause: str, channels: Mapping[int, Channel],
                 counts: Mapping[int, int] | None) -> Damage:
    """The damage of an indexed chunk, described from its index (which the damage spared)."""
    topics = tuple(dict.fromkeys(_topic_names(sorted(index.message_index_offsets), channels)))
    return Damage(path, "chunk", index.chunk_start_offset, index.chunk_length, cause, topics,
                  _lost_per_topic(counts, channels), index.message_start_time,
                  index.message_end_time)


def indexed_chunk_records(stream, index: ChunkIndex, channels: Mapping[int, Channel]
                          ) -> list[McapRecord]:
    """The records of the chunk a chunk index points to, checked against that index too."""
    stream.seek(index.chunk_start_offset)
    raw = stream.read(index.chunk_length)
    if len(raw) != index.chunk_length:
        raise ValueError("cut by the end of the file")
    # Its record length is not needed (the index has it): a wrong one is framing_damage's.
    if raw[0] != Opcode.CHUNK:
        raise ValueError(f"its record header is overwritten (opcode {raw[0]:#04x})")
    chunk = _checked("its header", _parse_chunk, raw[RECORD_HEADER.size:])
    if (chunk.message_start_time, chunk.message_end_time) != (
            index.message_start_time, index.message_end_time):
        raise ValueError("its time range differs from its index's")
    records = _checked("its records", chunk_records, chunk, channels)
    expected = indexed_message_counts(stream, index)
    found = message_counts(records)
    if expected is not None and expected != found:
        raise ValueError(f"it holds {sum(found.values())} messages where its index lists "
                         f"{sum(expected.values())}")
    return records


def framing_damage(path: Path) -> Damage | None:
    """Where a walk over a closed file's record headers, from its magic to its footer, goes
    off its records (None if it reaches the footer): what a reader without the index stops
    at, although the index still finds every chunk. Reads the headers only."""
    with open(path, "rb") as stream:
        size = os.fstat(stream.fileno()).st_size
        position = len(MCAP_MAGIC)
        while position + RECORD_HEADER.size <= size:
            stream.seek(position)
            opcode, length = RECORD_HEADER.unpack(stream.read(RECORD_HEADER.size))
            known = (opcode in _TOP_LEVEL_RECORDS or opcode >= _PRIVATE_OPCODES
                     or opcode in (Opcode.MESSAGE, Opcode.CHUNK))
            if not known or position + RECORD_HEADER.size + length > size:
                return Damage(path, "framing", position, RECORD_HEADER.size,
                              f"a record header overwritten (opcode {opcode:#04x}, "
                              f"length {length})", lost={})
            if opcode == Opcode.FOOTER:
                return None
            position += RECORD_HEADER.size + length
    return Damage(path, "framing", position, size - position, "no footer", lost={})


def _top_level_record(opcode: int, body: bytes) -> McapRecord:
    """A record outside chunks, parsed from exactly its bytes; ValueError if it does not."""
    if opcode == Opcode.MESSAGE:
        return _checked("message", Message.read, ReadDataStream(io.BytesIO(body)), len(body))
    record_type = _TOP_LEVEL_RECORDS.get(opcode)
    if record_type is None:
        raise ValueError(f"unknown opcode {opcode:#04x}")
    return _checked(record_type.__name__, _read_fields, record_type, body)


def read_indexed_chunk(stream, path: Path, index: ChunkIndex, channels: Mapping[int, Channel]
                       ) -> list[McapRecord] | Damage:
    """The checked records of an indexed chunk, or its Damage."""
    try:
        return indexed_chunk_records(stream, index, channels)
    except ValueError as fault:
        return chunk_damage(path, index, str(fault), channels,
                            indexed_message_counts(stream, index))


@dataclass
class _PendingChunkDamage:
    """A damaged chunk met in file order; its message index records (which follow it)
    tell which channels and how many messages it held."""

    offset: int
    length: int
    cause: str
    start_ns: int | None
    end_ns: int | None
    counts: dict[int, int] = field(default_factory=dict)

    def damage(self, path: Path, channels: Mapping[int, Channel]) -> Damage:
        topics = tuple(dict.fromkeys(_topic_names(self.counts, channels)))
        return Damage(path, "chunk", self.offset, self.length, self.cause, topics,
                      _lost_per_topic(self.counts, channels) if self.counts else None,
                      self.start_ns, self.end_ns)


class IntactRecords:
    """Records of an MCAP file in file order, each with the chunk it came from (or None).

    Everything yielded is exactly what was written. A chunk whose framing holds but whose
    contents fail a check is skipped and listed in `damage`; iteration stops at the first
    record that is incomplete or whose framing does not parse (a torn tail, listed too, as
    is a file without footer). Chunk records themselves are not yielded, their contents are.
    `intact_bytes` is then the length of the file's part that was read.
    """

    def __init__(self, path: Path):
        self.path = path
        self.intact_bytes = 0
        self.damage: list[Damage] = []

    def __iter__(self) -> Iterator[tuple[McapRecord, Chunk | None]]:
        self.damage = []
        channels: dict[int, Channel] = {}
        pending: _PendingChunkDamage | None = None
        footer_seen = False
        last_log_time = None
        with open(self.path, "rb") as stream:
            size = os.fstat(stream.fileno()).st_size
            if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise BagError(f"{self.path} is not an MCAP file")
            self.intact_bytes = position = len(MCAP_MAGIC)
            unclosed = "" if is_complete(self.path) else "not closed by its writer: "
            cause = "no footer"
            while position + RECORD_HEADER.size <= size and not footer_seen:
                record_start = position
                opcode, length = RECORD_HEADER.unpack(stream.read(RECORD_HEADER.size))
                position += RECORD_HEADER.size + length
                if opcode == 0 or position > size:
                    cause = ("zeroed bytes" if opcode == 0 else
                             f"a record of {length} bytes beyond the file's end")
                    break
                body = stream.read(length)
                if pending is not None and opcode != Opcode.MESSAGE_INDEX:
                    self.damage.append(pending.damage(self.path, channels))
                    pending = None
                if opcode == Opcode.CHUNK:
                    try:
                        chunk = _checked("its header", _parse_chunk, body)
                        inner = _checked("its records", chunk_records, chunk, channels)
                    except ValueError as fault:
                        head = _CHUNK_HEAD.unpack_from(body) if len(body) >= 32 else (None,) * 2
                        pending = _PendingChunkDamage(record_start, position - record_start,
                                                      str(fault), head[0], head[1])
                        self.intact_bytes = position
                        continue
                    self.intact_bytes = position
                    for record in inner:
                        if isinstance(record, Channel):
                            channels[record.id] = record
                        yield record, chunk
                    if chunk.message_end_time >= (last_log_time or 0) and any(
                            isinstance(record, Message) for record in inner):
                        last_log_time = chunk.message_end_time
                    continue
                if opcode >= _PRIVATE_OPCODES:
                    self.intact_bytes = position
                    continue
                try:
                    record = _top_level_record(opcode, body)
                    if isinstance(record, Message) and record.channel_id not in channels:
                        raise ValueError(f"a message on channel {record.channel_id}, which "
                                         "no record defines")
                except ValueError as fault:
                    cause = f"an unreadable record at byte {record_start} ({fault})"
                    break
                self.intact_bytes = position
                if isinstance(record, MessageIndex) and pending is not None:
                    pending.counts[record.channel_id] = len(record.records)
                    continue
                if isinstance(record, Channel):
                    channels[record.id] = record
                footer_seen = isinstance(record, Footer)
                if isinstance(record, Message):
                    last_log_time = max(record.log_time, last_log_time or 0)
                yield record, None
            if pending is not None:
                self.damage.append(pending.damage(self.path, channels))
            if not footer_seen:
                self.damage.append(Damage(self.path, "tail", self.intact_bytes,
                                          size - self.intact_bytes, unclosed + cause,
                                          start_ns=last_log_time))


class IndexedRecords:
    """The records of a closed file read through its summary, in file order: schemas and
    channels, metadata records, then every chunk's contents, each with its chunk index.

    A damaged chunk (any check of indexed_chunk_records failing) is skipped and listed in
    `damage`; the index still finds every chunk after it, which a scan in file order cannot
    once a record's length is overwritten.
    """

    def __init__(self, path: Path, summary: Summary):
        self.path = path
        self.summary = summary
        self.damage: list[Damage] = []

    def __iter__(self) -> Iterator[tuple[McapRecord, ChunkIndex | None]]:
        self.damage = []
        summary = self.summary
        for record in (*summary.schemas.values(), *summary.channels.values()):
            yield record, None
        with open(self.path, "rb") as stream:
            for metadata_index in sorted(summary.metadata_indexes, key=lambda m: m.offset):
                stream.seek(metadata_index.offset)
                raw = stream.read(metadata_index.length)
                try:
                    record = _top_level_record(raw[0], raw[RECORD_HEADER.size:])
                except (ValueError, IndexError):
                    continue  # a metadata record is not a message: nothing of the run is lost
                yield record, None
            for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
                records = read_indexed_chunk(stream, self.path, index, summary.channels)
                if isinstance(records, Damage):
                    self.damage.append(records)
                    continue
                for record in records:
                    yield record, index


def file_records(path: Path) -> "IndexedRecords | IntactRecords":
    """The checked records of a file: through its chunk index if it has one, else in file
    order (a file never closed, or not chunked)."""
    summary = read_summary(path)
    if summary is not None and summary.chunk_indexes:
        return IndexedRecords(path, summary)
    return IntactRecords(path)
