"""MCAP files of bus traffic: one channel per key, each with the JSON schema of its message type, and
the msgpack bytes exactly as they were received.

Crash safety: the writer closes its chunk and hands it to the OS every ``flush_interval_s``, so a
recorder killed with SIGKILL loses at most that much. Such a file has no summary or footer; the reader
here reads it anyway, up to its last complete record (the mcap library's stream reader would hand back
a cut-off last record as if it were whole), and :func:`recover` rewrites it with a summary so that
every MCAP tool, Foxglove included, opens it indexed.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Iterator

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.writer import CompressionType, Writer

from schemas.codec import encoding_of, readable_versions
from schemas.messages import MESSAGE_TYPES, READABLE_SCHEMA_VERSIONS, SCHEMA_VERSION, Message
from schemas.self_description import message_schema

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
RECORDING_METADATA = "chorus.recording"  # written first: robot, spec hash, schema version, topics
STATS_METADATA = "chorus.recording_stats"  # written last, on a clean stop: per-key counts and gaps
LIBRARY = "chorus-recorder"
MCAP_MAGIC = b"\x89MCAP0\r\n"


class RecordingError(ValueError):
    """A recording that cannot be read or used, with the file it is about."""

    def __init__(self, path: str | Path, message: str) -> None:
        self.path = str(path)
        super().__init__(f"{self.path}: {message}")


@dataclass(frozen=True)
class ChannelInfo:
    key: str
    type_name: str
    encoding: str  # the Zenoh encoding the messages travelled with


@dataclass(frozen=True)
class RecordedMessage:
    key: str
    type_name: str
    payload: bytes
    log_time_ns: int  # when the recorder received it (wall clock)
    publish_time_ns: int  # header.stamp_ns: capture time
    sequence: int  # header.seq modulo 2**32


def json_schema_bytes(cls: type[Message]) -> bytes:
    """The schema of the recorded (msgpack) form, the one the bus answers under chorus/schemas/<Type>."""
    return json.dumps(message_schema(cls), sort_keys=True).encode()


class RecordingWriter:
    """Writes messages to a new MCAP file. Not thread-safe: one writer thread owns it."""

    def __init__(self, path: str | Path, metadata: dict[str, str], flush_interval_s: float = 0.5,
                 chunk_size: int = 8 * 1024 * 1024) -> None:
        self.path = Path(path)
        try:
            self._file: IO[bytes] = open(self.path, "xb")
        except FileExistsError:
            raise RecordingError(self.path, "already exists; remove it or choose another name") from None
        except OSError as error:
            raise RecordingError(self.path, f"cannot create: {error.strerror or error}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=LIBRARY)
        self._writer.add_metadata(RECORDING_METADATA, metadata)
        self._writer.flush()
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, type[Message]]] = {}

    def channel_type(self, key: str) -> type[Message] | None:
        channel = self._channels.get(key)
        return channel[1] if channel else None

    def _channel(self, key: str, cls: type[Message]) -> int:
        channel = self._channels.get(key)
        if channel is not None:
            return channel[0]
        name = cls.type_name()
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(name, SCHEMA_ENCODING, json_schema_bytes(cls))
        channel_id = self._writer.register_channel(key, MESSAGE_ENCODING, self._schemas[name], metadata={
            "type": name, "encoding": encoding_of(cls), "schema_version": str(SCHEMA_VERSION)})
        self._channels[key] = (channel_id, cls)
        return channel_id

    def write(self, key: str, cls: type[Message], payload: bytes, log_time_ns: int, publish_time_ns: int,
              sequence: int) -> None:
        self._writer.add_message(self._channel(key, cls), log_time=log_time_ns, data=payload,
                                 publish_time=publish_time_ns, sequence=sequence % 2**32)

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self._flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Close the current chunk and hand it to the OS: it survives a SIGKILL from here on."""
        self._writer.flush()
        self._last_flush = time.monotonic()

    def close(self, stats: dict[str, str]) -> None:
        self._writer.add_metadata(STATS_METADATA, stats)
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()


class _Truncated(Exception):
    """The file ends inside a record (or where the next record should start)."""


class _ExactReads:
    """File reads that return all the bytes asked for or raise _Truncated."""

    def __init__(self, file: IO[bytes]) -> None:
        self._file = file

    def read(self, size: int) -> bytes:
        data = self._file.read(size)
        if len(data) != size:
            raise _Truncated
        return data


@dataclass
class RecordingSummary:
    complete: bool  # has its footer: the recorder stopped cleanly (or the file was recovered)
    metadata: dict[str, dict[str, str]]
    channels: dict[str, ChannelInfo]
    counts: dict[str, int] = field(default_factory=dict)
    first_log_ns: int | None = None
    last_log_ns: int | None = None

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


class RecordingReader:
    """Reads a recording in file order (the order the recorder received the messages), whether it was
    closed cleanly or cut short by a crash. ``complete`` is known once a pass has reached the end."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            with open(self.path, "rb") as file:
                magic = file.read(len(MCAP_MAGIC))
        except OSError as error:
            raise RecordingError(self.path, f"cannot read: {error.strerror or error}") from None
        if magic != MCAP_MAGIC:
            raise RecordingError(self.path, "not an MCAP file (wrong magic bytes)")
        self.complete: bool | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.channels: dict[str, ChannelInfo] = {}

    def records(self) -> Iterator[Schema | Channel | McapMessage | Metadata]:
        """Schemas, channels, messages and metadata, up to the footer or the last complete record."""
        with open(self.path, "rb") as file:
            reader = StreamReader(_ExactReads(file), validate_crcs=True)
            self.complete = False
            try:
                for record in reader.records:
                    if isinstance(record, Footer):
                        self.complete = True
                    elif isinstance(record, (Schema, Channel, McapMessage, Metadata)):
                        yield record
            except _Truncated:
                return  # a crash cut the file here; everything before is whole
            except CRCValidationError as error:
                raise RecordingError(self.path, f"corrupt data: {error}") from None
            except (McapError, UnicodeDecodeError) as error:
                raise RecordingError(self.path, f"malformed MCAP: {type(error).__name__}: {error}") from None

    def messages(self, keys: set[str] | None = None) -> Iterator[RecordedMessage]:
        channels: dict[int, ChannelInfo] = {}
        for record in self.records():
            if isinstance(record, Channel):
                channels[record.id] = self._channel_info(record)
            elif isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, McapMessage):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise RecordingError(self.path, f"message on channel {record.channel_id}, which was never declared")
                if keys is None or channel.key in keys:
                    yield RecordedMessage(channel.key, channel.type_name, record.data, record.log_time,
                                          record.publish_time, record.sequence)

    def _channel_info(self, channel: Channel) -> ChannelInfo:
        if channel.message_encoding != MESSAGE_ENCODING:
            raise RecordingError(self.path, f"channel {channel.topic!r} holds {channel.message_encoding!r} messages; "
                                            f"a Chorus recording holds {MESSAGE_ENCODING!r} (was this exported?)")
        type_name = channel.metadata.get("type", "")
        if type_name not in MESSAGE_TYPES:
            raise RecordingError(self.path, f"channel {channel.topic!r} carries unknown message type {type_name!r}; "
                                            f"known: {', '.join(sorted(MESSAGE_TYPES))}")
        info = ChannelInfo(channel.topic, type_name, channel.metadata.get("encoding", ""))
        self.channels[info.key] = info
        return info

    def summary(self) -> RecordingSummary:
        """One pass over the file: channels, metadata, message counts and time span."""
        counts: dict[str, int] = {}
        first = last = None
        for message in self.messages():
            counts[message.key] = counts.get(message.key, 0) + 1
            first = message.log_time_ns if first is None else min(first, message.log_time_ns)
            last = message.log_time_ns if last is None else max(last, message.log_time_ns)
        return RecordingSummary(bool(self.complete), dict(self.metadata), dict(self.channels), counts, first, last)

    def check_usable(self) -> RecordingSummary:
        """The summary, or a RecordingError if this is not a Chorus recording this build can decode."""
        summary = self.summary()
        info = summary.metadata.get(RECORDING_METADATA)
        if info is None:
            raise RecordingError(self.path, f"no {RECORDING_METADATA!r} metadata: not written by chorus record")
        version = info.get("schema_version")
        if version not in {str(v) for v in READABLE_SCHEMA_VERSIONS}:
            raise RecordingError(self.path, f"recorded with schema version {version}; this build reads versions "
                                            f"{readable_versions()}")
        return summary


@dataclass(frozen=True)
class RecoveryReport:
    recovered: bool  # False when the file was complete already (left untouched)
    messages: int


def recover(path: str | Path) -> RecoveryReport:
    """Rewrite a recording that was cut short (no footer) with a summary and index, keeping every complete
    message. The original is replaced atomically only once the rewritten file is on disk."""
    reader = RecordingReader(path)
    summary = reader.summary()
    if summary.complete:
        return RecoveryReport(False, summary.message_count)
    target = Path(path)
    temporary = target.with_name(f".{target.name}.recovering")
    count = 0
    with open(temporary, "wb") as file:
        writer = Writer(file, compression=CompressionType.ZSTD)
        writer.start(profile="", library=LIBRARY)
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for record in reader.records():
            if isinstance(record, Schema):
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                channel_ids[record.id] = writer.register_channel(record.topic, record.message_encoding,
                                                                 schema_ids.get(record.schema_id, 0), dict(record.metadata))
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
            elif record.channel_id in channel_ids:
                writer.add_message(channel_ids[record.channel_id], record.log_time, record.data,
                                   record.publish_time, record.sequence)
                count += 1
        writer.finish()
        file.flush()
        os.fsync(file.fileno())
    os.replace(temporary, target)
    return RecoveryReport(True, count)
