"""The data verbs of ``chorus``: record, replay, export, data (build, info, view, export) and the recorder
and dataset benchmarks. ``register(app)`` adds them to the ``chorus`` command (``cli.app``).

This module does not import ``services.cli``: the few helpers both need are here.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import threading
import time
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from pydantic import ValidationError
from rich.table import Table

from robots import default_spec, load_spec
from schemas.config_files import ConfigError, problems_of
from schemas.messages import MESSAGE_TYPES, Message
from schemas.robot_spec import RobotSpec
from services.bus import BusConfig, EndpointInUse, Publisher
from services.cli_common import (ConnectOption, JsonOption, ManifestOption, RobotOption, console, err, fail, interrupt,
                                 router_endpoints, tool_bus)
from services.logs import setup_logging
from services.manifest import DEFAULT_ROUTER_ENDPOINT

REPLAY_SETTLE_S = 0.5

SpecOption = Annotated[Optional[Path], typer.Option("--spec", help="robot spec.yaml (default: the built-in humanoid)")]

export_app = typer.Typer(help="Re-encode a recording for other tools.", no_args_is_help=True)
data_app = typer.Typer(help="Episode datasets: build from a recording, inspect, view, export.", no_args_is_help=True)


def _spec(path: Path | None) -> RobotSpec:
    try:
        return load_spec(path) if path is not None else default_spec()
    except ConfigError as error:
        fail(str(error))


# -- chorus record -------------------------------------------------------------------------------------------

def record(
    out: Annotated[Path, typer.Argument(help="MCAP file to create (or, with --recover, to repair)")],
    topics: Annotated[list[str], typer.Option("--topics", help="key expression to record (repeatable); "
                                                               "relative to chorus/<robot>/")] = ["**"],
    duration: Annotated[Optional[float], typer.Option(help="stop after this many seconds")] = None,
    flush_interval: Annotated[float, typer.Option(help="seconds between flushes: the most a crash can lose")] = 0.5,
    recover: Annotated[bool, typer.Option("--recover", help="rewrite a recording cut short by a crash with its index")] = False,
    robot: RobotOption = "sim0", spec: SpecOption = None, connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT,
    manifest: ManifestOption = None, json_output: JsonOption = False,
) -> None:
    """Record topics to an MCAP file (the original bytes, a JSON schema per channel).

    Ctrl-C or --duration stops it cleanly; a killed recorder leaves a file whose complete messages all
    load, and --recover rewrites such a file with its index.
    """
    from services.recording.mcap_log import RecordingError
    from services.recording.mcap_log import recover as recover_file
    from services.recording.service import RecorderService
    from services.service import ServiceContext

    if recover:
        try:
            report = recover_file(out)
        except RecordingError as error:
            fail(str(error))
        summary = {"output": str(out), "recovered": report.recovered, "messages": report.messages}
        if json_output:
            print(json.dumps(summary))
        elif report.recovered:
            console.print(f"{out}: rewritten with its index; {report.messages} complete messages kept")
        else:
            console.print(f"{out}: complete already ({report.messages} messages); left as it is")
        return
    if out.exists():
        fail(f"{out}: already exists; remove it or choose another name")
    setup_logging("WARNING")  # sequence gaps and rejected messages, rate-limited, on stderr
    params = {"output": str(out), "topics": topics, "duration_s": duration, "flush_interval_s": flush_interval}
    endpoints = router_endpoints(connect, manifest)
    context = ServiceContext(
        name=f"record-{os.getpid()}", kind="recorder", host=socket.gethostname().split(".")[0], robot=robot,
        spec=_spec(spec), bus_config=BusConfig(mode="client", connect=endpoints, listen=[]), params=params)
    try:
        service = RecorderService(context)
    except ValidationError as error:
        fail("; ".join(f"{field}: {message.removeprefix('Value error, ')}" for field, message in problems_of(error)))
    if not json_output:
        err.print(f"recording {', '.join(topics)} to {out} through {', '.join(endpoints)}; Ctrl-C stops", highlight=False)
    try:
        service.run()
    except RecordingError as error:
        fail(str(error))
    except Exception as error:
        if service.bus is None:
            fail(f"cannot reach a Zenoh router at {connect}: {error}. Is `chorus up` (or `chorus router`) running?")
        raise
    stats = service.final
    if json_output:
        print(json.dumps({"output": str(out), **stats.to_dict()}))
        return
    table = Table(title=f"{out}: {stats.recorded} messages, {out.stat().st_size / 2**20:.1f} MiB")
    for column in ("key", "recorded", "MiB", "sequence gaps", "rejected"):
        table.add_column(column)
    for key, s in sorted(stats.keys.items()):
        rejected = ", ".join(f"{reason} {n}" for reason, n in s.rejected.items()) or "0"
        table.add_row(key, str(s.recorded), f"{s.bytes / 2**20:.2f}", str(s.sequence_gaps), rejected)
    console.print(table)
    if stats.dropped:
        err.print(f"[bold red]{stats.dropped} messages lost:[/] the writer could not keep up (queue full)")
    if stats.sequence_gaps:
        err.print(f"[yellow]{stats.sequence_gaps} messages missing upstream (sequence gaps)[/]")


# -- chorus replay -------------------------------------------------------------------------------------------

def replay(
    file: Annotated[Path, typer.Argument(help="MCAP recording made by chorus record")],
    rate: Annotated[float, typer.Option(help="speed factor: 2 plays twice as fast")] = 1.0,
    loop: Annotated[bool, typer.Option("--loop", help="start over at the end, until Ctrl-C")] = False,
    topics: Annotated[Optional[list[str]], typer.Option("--topics", help="only keys matching this expression (repeatable)")] = None,
    connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT, manifest: ManifestOption = None, json_output: JsonOption = False,
) -> None:
    """Publish a recording again: the original bytes on the original keys, with the original timing."""
    from services.recording.mcap_log import RecordingError
    from services.recording.replay import Replayer

    if not rate > 0:
        fail(f"--rate must be positive, got {rate}")
    publishers: dict[str, Publisher] = {}
    bus = tool_bus(router_endpoints(connect, manifest), producer="chorus-replay")

    def publish(key: str, cls: type[Message], payload: bytes) -> None:
        publishers[key].send_bytes(payload)

    stop = threading.Event()
    with bus:
        try:
            replayer = Replayer(str(file), publish, rate=rate, loop=loop, topics=topics)
        except RecordingError as error:
            fail(str(error))
        # Every publisher declared, and its subscribers' interest arrived, before the first message: a
        # sample put on a just-declared publisher can miss subscribers the router has not told it about.
        for key, type_name in replayer.key_types().items():
            publishers[key] = bus.publisher(key, MESSAGE_TYPES[type_name], block_when_congested=True)
        time.sleep(REPLAY_SETTLE_S)
        signal.signal(signal.SIGTERM, interrupt)
        try:
            stats = replayer.run(stop)
        except KeyboardInterrupt:
            stop.set()
            stats = None
    if stats is None:
        return
    if json_output:
        print(json.dumps({"published": stats.published, "loops": stats.loops, "late_max_ms": stats.late_max_ms}))
    else:
        console.print(f"replayed {stats.total} messages on {len(stats.published)} keys from {file} "
                      f"(worst lateness {stats.late_max_ms:.1f} ms)")


# -- chorus export foxglove ----------------------------------------------------------------------------------

@export_app.command("foxglove")
def export_foxglove(
    source: Annotated[Path, typer.Argument(help="MCAP recording made by chorus record")],
    out: Annotated[Path, typer.Argument(help="MCAP file to write, with JSON messages")],
    spec: SpecOption = None,
    json_output: JsonOption = False,
) -> None:
    """Re-encode as JSON with Foxglove schemas (camera frames as foxglove.RawImage, the robot's frames as
    foxglove.FrameTransforms from its joint states) to open in Foxglove."""
    from robots import DEFAULT_SPEC_PATH
    from services.recording.foxglove import export_foxglove as export
    from services.recording.mcap_log import RecordingError

    if out.exists():
        fail(f"{out}: already exists; remove it or choose another name")
    _spec(spec)  # a broken spec file is named before the recording is read
    try:
        report = export(source, out, spec if spec is not None else DEFAULT_SPEC_PATH)
    except RecordingError as error:
        out.unlink(missing_ok=True)
        fail(str(error))
    if json_output:
        print(json.dumps({"output": str(out), "written": report.written, "undecodable": report.undecodable,
                          "no_transforms": report.no_transforms}))
    else:
        console.print(f"{out}: {sum(report.written.values())} messages on {len(report.written)} topics"
                      + (f"; {report.undecodable} undecodable skipped" if report.undecodable else ""))
        if report.no_transforms:
            err.print(f"[yellow]no frame transforms:[/] {report.no_transforms}", highlight=False)


# -- chorus foxglove -----------------------------------------------------------------------------------------

def foxglove_live(
    robot: RobotOption = "sim0", connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT, manifest: ManifestOption = None,
    host: Annotated[str, typer.Option(help="address the Foxglove WebSocket server listens on")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=0, max=65535, help="its port (0: any free one)")] = 8765,
    spec: SpecOption = None,
    duration: Annotated[Optional[float], typer.Option(min=0.0, help="stop after this many seconds (default: Ctrl-C)")] = None,
) -> None:
    """Serve the live stack to Foxglove (Open connection → Foxglove WebSocket): images, the robot's frames, every message."""
    from robots import DEFAULT_SPEC_PATH
    from schemas.topics import Topics
    from services.foxglove_live import FoxgloveBridge
    from services.recording.foxglove import FoxgloveConverter

    try:
        topics = Topics(robot)
    except ValueError as error:
        fail(f"--robot: {error}")
    _spec(spec)  # a broken spec file is named before anything starts
    converter = FoxgloveConverter(spec if spec is not None else DEFAULT_SPEC_PATH)
    endpoints = router_endpoints(connect, manifest)
    with tool_bus(endpoints, producer="chorus-foxglove") as bus:
        try:
            bridge = FoxgloveBridge(bus, topics, converter, host=host, port=port)
        except Exception as error:  # the SDK raises its own error type when it cannot bind
            fail(f"cannot serve Foxglove on {host}:{port}: {error}")
        console.print(f"serving {topics.all} to Foxglove at ws://{host}:{bridge.server.port} "
                      f"(Open connection → Foxglove WebSocket); Ctrl-C stops", highlight=False)
        signal.signal(signal.SIGTERM, interrupt)
        try:
            report = bridge.run(duration)
        except KeyboardInterrupt:
            report = bridge.report
        finally:
            bridge.close()
    lost = f", {report.dropped} dropped (the server fell behind)" if report.dropped else ""
    rejected = "; ".join(f"{where} {count}" for where, count in report.rejected.most_common(5))
    console.print(f"{report.received} messages received, {sum(report.logged.values())} served on {len(report.logged)} "
                  f"topics{lost}" + (f" (rejected: {rejected})" if rejected else ""), highlight=False)
    if converter.no_transforms:
        err.print(f"[yellow]no frame transforms:[/] {converter.no_transforms}", highlight=False)


# -- chorus data ---------------------------------------------------------------------------------------------

def _strategy(value: str | None) -> Any:
    """A strategy is a name, or a JSON object of named choices."""
    if value is None or not value.lstrip().startswith("{"):
        return value
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError as error:
        fail(f"--strategy looks like JSON but is not valid: {error}")
    if not isinstance(parsed, dict) or not all(isinstance(v, (str, int, float, bool)) for v in parsed.values()):
        fail("--strategy as JSON must be an object of strings, numbers or booleans")
    return parsed


@data_app.command("build")
def data_build(
    recording: Annotated[Path, typer.Argument(help="MCAP recording made by chorus record")],
    out: Annotated[Path, typer.Argument(help="dataset directory (created, or appended to)")],
    task: Annotated[Optional[str], typer.Option(help="task label (needed when the recording has no task events)")] = None,
    rate: Annotated[float, typer.Option(help="policy rate: steps per second")] = 20.0,
    strategy: Annotated[Optional[str], typer.Option(help="operator strategy: a name or a JSON object")] = None,
    cameras: Annotated[Optional[list[str]], typer.Option("--camera", help="camera to keep (repeatable; default all)")] = None,
    action_source: Annotated[Optional[str], typer.Option(help="cmd/upper or policy (default: what was recorded)")] = None,
    spec: SpecOption = None, json_output: JsonOption = False,
) -> None:
    """Build episodes from a recording, aligned by capture time at the policy rate."""
    from services.recording.build import build_dataset
    from services.recording.episodes import DatasetError
    from services.recording.mcap_log import RecordingError

    if action_source not in (None, "cmd/upper", "policy"):
        fail(f"--action-source must be cmd/upper or policy, got {action_source!r}")
    if not rate > 0:
        fail(f"--rate must be positive, got {rate}")
    try:
        report = build_dataset(recording, out, _spec(spec), rate, task, _strategy(strategy), cameras, action_source)
    except (RecordingError, DatasetError, ValueError) as error:
        fail(str(error))
    summary = {"output": str(out), "committed": report.assembly.committed, "dropped": report.assembly.dropped,
               "cameras": report.cameras, "action_source": report.action_source, "undecodable": report.undecodable}
    if json_output:
        print(json.dumps(summary))
        return
    console.print(f"{out}: {len(report.assembly.committed)} episodes added (cameras {', '.join(report.cameras) or 'none'}, "
                  f"actions from {report.action_source})")
    for reason in report.assembly.dropped:
        err.print(f"[yellow]dropped:[/] {reason}", highlight=False)
    if not report.assembly.committed:
        raise typer.Exit(1)


def _reader(directory: Path, spec_path: Path | None = None) -> Any:
    from services.recording.episodes import DatasetError, DatasetReader

    try:
        return DatasetReader(directory, _spec(spec_path) if spec_path is not None else None)
    except DatasetError as error:
        fail(str(error))


@data_app.command("info")
def data_info(
    directory: Annotated[Path, typer.Argument(help="dataset directory")],
    json_output: JsonOption = False,
) -> None:
    """Episodes, lengths, rates, strategies and success of a dataset."""
    from services.recording.episodes import DatasetError
    from services.recording.summary import dataset_summary

    try:
        summary = dataset_summary(_reader(directory))
    except DatasetError as error:
        fail(str(error))
    if json_output:
        print(json.dumps(summary))
        return
    rate = "-" if summary["success_rate"] is None else f"{summary['success_rate']:.0%} of {summary['success_known']}"
    console.print(f"{summary['path']}: {summary['episodes']} episodes, {summary['steps']} steps, "
                  f"{summary['duration_s']:.1f} s; robot {summary['robot']} ({summary['robot_spec_hash']}); "
                  f"success {rate}", highlight=False)
    if summary["partial_episodes"]:
        err.print(f"[yellow]{len(summary['partial_episodes'])} interrupted episode(s), not loaded:[/] "
                  f"{', '.join(summary['partial_episodes'])}", highlight=False)
    table = Table()
    for column in ("episode", "task", "steps", "seconds", "rate Hz", "new samples/s", "strategy", "stages", "success"):
        table.add_column(column)
    for e in summary["episode_list"]:
        streams = " ".join(f"{k} {v:g}" for k, v in e["stream_rates_hz"].items())
        table.add_row(str(e["index"]), e["task"], str(e["steps"]), f"{e['duration_s']:.2f}", f"{e['rate_hz']:g}",
                      streams, json.dumps(e["strategy"]) if isinstance(e["strategy"], dict) else str(e["strategy"]),
                      " > ".join(e["stages"]) or "-", str(e["success"]))
    console.print(table)
    histogram = Table(title="strategies")
    histogram.add_column("strategy")
    histogram.add_column("episodes")
    for name, count in sorted(summary["strategies"].items(), key=lambda item: -item[1]):
        histogram.add_row(name, f"{count} {'#' * count}")
    console.print(histogram)


@data_app.command("view")
def data_view(
    directory: Annotated[Path, typer.Argument(help="dataset directory")],
    episode: Annotated[int, typer.Option(help="episode index (see chorus data info)")],
    out: Annotated[Path, typer.Option(help="MP4 file to write")],
) -> None:
    """An MP4 of one episode: its cameras, with the actions, stage and outcome written underneath."""
    from services.recording.episodes import DatasetError
    from services.recording.view import render_episode

    if not out.parent.is_dir():
        fail(f"{out}: its directory {out.parent} does not exist")
    try:
        frames = render_episode(_reader(directory), episode, out)
    except DatasetError as error:
        fail(str(error))
    console.print(f"{out}: {frames} frames")


@data_app.command("export")
def data_export(
    directory: Annotated[Path, typer.Argument(help="dataset directory")],
    lerobot: Annotated[Path, typer.Option("--lerobot", help="write a LeRobotDataset v3.0 here (a new directory)")],
    vcodec: Annotated[str, typer.Option(help="video encoder: libsvtav1 (LeRobot's default) or libx264")] = "libsvtav1",
    json_output: JsonOption = False,
) -> None:
    """Export to the LeRobotDataset v3.0 layout (parquet, mp4 and meta)."""
    from services.recording.episodes import DatasetError
    from services.recording.lerobot import export_lerobot
    from services.recording.video import CODEC_NAMES

    if vcodec not in CODEC_NAMES:
        fail(f"--vcodec must be one of {', '.join(CODEC_NAMES)}, got {vcodec!r}")
    try:
        report = export_lerobot(_reader(directory), lerobot, vcodec)
    except (DatasetError, ValueError) as error:
        fail(str(error))
    if json_output:
        print(json.dumps(report.__dict__))
    else:
        console.print(f"{lerobot}: LeRobotDataset v3.0, {report.episodes} episodes, {report.frames} frames, "
                      f"videos {', '.join(report.videos) or 'none'}")


# -- chorus bench recorder / dataset -------------------------------------------------------------------------

def bench_recorder(
    duration: Annotated[float, typer.Option(help="seconds of publishing")] = 60.0,
    endpoint: Annotated[Optional[str], typer.Option(
        help="where the benchmark's own router listens (default: a free loopback port)")] = None,
    json_output: JsonOption = False,
) -> None:
    """The recorder against the full sensor load: state at 100 Hz and three 128x128 cameras at 20 Hz."""
    from services.recording.bench import run_recorder_benchmark

    try:
        result = run_recorder_benchmark(duration, endpoint)
    except EndpointInUse as error:
        fail(str(error))
    if json_output:
        print(json.dumps(result))
        return
    table = Table(title=f"recorder: {duration:g} s, source and recorder in separate processes through one router")
    for column in ("key", "sent", "recorded", "lost", "at start", "in between (gaps)", "at end", "rejected"):
        table.add_column(column)
    for r in result["rows"]:
        table.add_row(r["key"], str(r["sent"]), str(r["recorded"]), str(r["lost"]), str(r["lost_at_start"]),
                      str(r["sequence_gaps"]), str(r["lost_at_end"]), str(r["rejected"]))
    console.print(table)
    unwarmed = [r["key"] for r in result["rows"] if not r["warm_up_received"]]
    if unwarmed:
        console.print(f"warm-up message (sequence 0, not measured) lost on {', '.join(unwarmed)}", highlight=False)
    console.print(f"lost {result['lost']}, dropped by the recorder {result['dropped']}, queue peak "
                  f"{result['queue_peak_bytes'] / 2**20:.2f} MiB, file {result['file_mib']:.1f} MiB "
                  f"({result['mib_per_s']:.2f} MiB/s), recorder CPU {result['recorder_cpu_percent']:.0f}% of a core")


def bench_dataset(json_output: JsonOption = False) -> None:
    """Training-sample loading rate of the window sampler: memory-mapped episodes against arrays in memory."""
    from services.recording.bench import run_dataset_benchmark

    rows = run_dataset_benchmark()
    if json_output:
        print(json.dumps(rows))
        return
    first = rows[0]
    table = Table(title=f"window sampler: batch {first['batch']}, horizon {first['horizon']}, {first['steps']} steps, "
                        f"{first['cameras']} cameras {first['image']}")
    table.add_column("arrays")
    table.add_column("samples/s")
    for r in rows:
        table.add_row(r["arrays"], f"{r['samples_per_s']:.0f}")
    console.print(table)


def register(app: typer.Typer) -> None:
    """Add record, replay, export, data and the bench recorder/dataset commands to ``app``."""
    app.command("record")(record)
    app.command("replay")(replay)
    app.command("foxglove")(foxglove_live)
    app.add_typer(export_app, name="export")
    app.add_typer(data_app, name="data")
    bench = next((group.typer_instance for group in app.registered_groups if group.name == "bench"), None)
    if bench is None:
        raise RuntimeError("register() needs the app's bench group: call it after `app.add_typer(bench_app, name='bench')`")
    bench.command("recorder")(bench_recorder)
    bench.command("dataset")(bench_dataset)
