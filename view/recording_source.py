"""An MCAP recording made by ``chorus record`` replayed into the view, at each message's capture time
and at the time the recorder received it."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from schemas.codec import DecodeError, decode
from schemas.messages import MESSAGE_TYPES
from schemas.robot_spec import RobotSpec
from services.recording.mcap_log import RECORDING_METADATA, RecordingError, RecordingReader
from view.logger import ViewLogger
from view.timing import When

FLUSH_EVERY = 2000  # messages between two sends of the batched columns


@dataclass
class RecordingReplay:
    messages: int = 0
    shown: int = 0
    rejected: Counter[str] = field(default_factory=Counter)  # "key: reason" -> count


def open_recording(path: Path, spec: RobotSpec) -> RecordingReader:
    """The reader of a Chorus recording of this robot, or a RecordingError saying why it is not one."""
    reader = RecordingReader(path)
    summary = reader.check_usable()
    recorded_hash = summary.metadata[RECORDING_METADATA].get("robot_spec_hash")
    if recorded_hash not in (None, spec.hash):
        raise RecordingError(path, f"recorded for robot spec {recorded_hash}; the view uses {spec.name} "
                                   f"{spec.hash} (give its --spec)")
    return reader


def replay_recording(logger: ViewLogger, reader: RecordingReader) -> RecordingReplay:
    """Log every message of the recording that the view shows."""
    report = RecordingReplay()
    for recorded in reader.messages():
        report.messages += 1
        try:
            message = decode(recorded.payload, MESSAGE_TYPES[recorded.type_name], logger.spec)
        except DecodeError as error:
            report.rejected[f"{recorded.key}: {error.reason}"] += 1
            continue
        if logger.message(message, When(message.header.stamp_ns, log_ns=recorded.log_time_ns)):
            report.shown += 1
        if report.messages % FLUSH_EVERY == 0:
            logger.flush()
    logger.flush()
    return report
