"""``chorus data build``: an episode dataset from a raw MCAP recording."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from schemas.codec import DecodeError, decode
from schemas.messages import MESSAGE_TYPES, CameraFrame, PolicyCommand, TaskEvent, UpperBodyTargets
from schemas.robot_spec import RobotSpec
from services.recording.assembler import ActionSource, AssemblyReport, EpisodeAssembler
from services.recording.episodes import DatasetWriter, Strategy
from services.recording.mcap_log import RECORDING_METADATA, RecordingError, RecordingReader


@dataclass
class BuildReport:
    assembly: AssemblyReport
    undecodable: int
    cameras: list[str]
    action_source: ActionSource
    whole_input: bool


def build_dataset(recording: str | Path, out: str | Path, spec: RobotSpec, rate_hz: float = 20.0,
                  task: str | None = None, strategy: Strategy = None, cameras: list[str] | None = None,
                  action_source: ActionSource | None = None) -> BuildReport:
    reader = RecordingReader(recording)
    summary = reader.check_usable()
    recorded_hash = summary.metadata[RECORDING_METADATA].get("robot_spec_hash")
    if recorded_hash != spec.hash:
        raise RecordingError(recording, f"recorded for robot spec {recorded_hash}; this build uses {spec.name} {spec.hash} "
                                        "(pass the recording's robot spec)")
    types = {key: MESSAGE_TYPES[channel.type_name] for key, channel in summary.channels.items()}
    present = sorted({key.rsplit("/", 1)[1] for key, cls in types.items() if cls is CameraFrame})
    if cameras is None:
        cameras = present
    missing = sorted(set(cameras) - set(present))
    if missing:
        raise RecordingError(recording, f"no camera channel for {missing}; cameras recorded: {present or 'none'}")
    if action_source is None:
        if UpperBodyTargets in types.values():
            action_source = "cmd/upper"
        elif PolicyCommand in types.values():
            action_source = "policy"
        else:
            raise RecordingError(recording, "no action stream: neither cmd/upper (UpperBodyTargets) nor a policy command was recorded")
    whole_input = TaskEvent not in types.values()
    if whole_input and not task:
        raise RecordingError(recording, "has no task events, so it is built as one episode: give its task (--task)")
    dataset = DatasetWriter(out, spec)
    assembler = EpisodeAssembler(dataset, rate_hz, cameras, action_source, task=task, strategy=strategy,
                                 whole_input=whole_input, source={"recording": str(Path(recording).resolve())})
    undecodable = 0
    for recorded in reader.messages():
        try:
            message = decode(recorded.payload, MESSAGE_TYPES[recorded.type_name], spec)
        except DecodeError:
            undecodable += 1  # the recorder validated it; only a changed spec or a damaged file gets here
            continue
        assembler.add(message)
    return BuildReport(assembler.finish(), undecodable, cameras, action_source, whole_input)
