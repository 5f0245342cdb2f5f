"""``chorus view``: a live stack, an MCAP recording or an episode of a dataset in the Rerun viewer, or
saved as an .rrd file. ``register(app)`` adds it to the main CLI; rerun is imported only when it runs."""

from __future__ import annotations

import os
import signal
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Optional

import typer

from robots import DEFAULT_SPEC_PATH
from services.cli_common import (ConnectOption, ManifestOption, RobotOption, check_screenshot_args, console, fail,
                                 interrupt)
from services.manifest import DEFAULT_ROUTER_ENDPOINT
from view.screenshot import CHROMIUM

if TYPE_CHECKING:
    import rerun as rr

    from schemas.robot_spec import RobotSpec
    from robots.kinematics import RobotModel

APPLICATION_ID = "chorus"
EYE_POSITION, EYE_TARGET = (1.8, 1.4, 1.7), (0.3, -0.25, 0.95)  # world metres: the robot stands at the origin


def _robot(spec_path: Path, variant: str | None) -> tuple[RobotSpec, RobotModel]:
    from robots import load_spec, variant_path
    from schemas.config_files import ConfigError
    from robots.kinematics import RobotModel

    try:
        spec = load_spec(spec_path)
        mjcf = variant_path(spec_path, spec, variant or next(iter(spec.variants)))
    except ConfigError as error:
        fail(str(error).replace("\n", "; "))
    try:
        return spec, RobotModel(spec, mjcf)
    except ValueError as error:  # MuJoCo's own parse errors are ValueErrors too
        fail(f"--variant {variant or next(iter(spec.variants))}: {error}")


def _blueprint(spec: RobotSpec, cameras: list[str]) -> rr.blueprint.Blueprint:
    """Robot and scene in 3D with the events below; the cameras; the joints by group, positions beside
    targets, and the base command."""
    import rerun.blueprint as rrb

    from view import entities

    series = [rrb.TimeSeriesView(name=group, origin=entities.JOINTS,
                                 contents=[f"{entities.JOINTS}/{name}/**" for name in names])
              for group, names in spec.groups.items()]
    series.append(rrb.TimeSeriesView(name="base command", origin=entities.BASE_COMMAND))
    # The arms in front: they are what manipulation moves (the legs stand still on the shelf).
    arms = [index for index, group in enumerate(spec.groups) if group.endswith("arm")]
    # The eye starts front left of the robot, on it and on the table in front of it
    # (not framing everything: a depth camera's points reach the floor metres away).
    eye = rrb.EyeControls3D(position=EYE_POSITION, look_target=EYE_TARGET, eye_up=(0.0, 0.0, 1.0))
    left = rrb.Vertical(rrb.Spatial3DView(name="robot", origin=entities.WORLD, eye_controls=eye),
                        rrb.TextLogView(name="events", origin=entities.EVENTS), row_shares=[4, 1])
    views = [left]
    if cameras:
        views.append(rrb.Vertical(*[rrb.Spatial2DView(name=name, origin=entities.camera(name)) for name in cameras]))
    views.append(rrb.Tabs(*series, active_tab=arms[0] if arms else None))
    return rrb.Blueprint(rrb.Horizontal(*views), collapse_panels=False)


def _recording(save: Path | None, spawn: bool, blueprint: rr.blueprint.Blueprint, name: str) -> rr.RecordingStream:
    import rerun as rr

    rec = rr.RecordingStream(APPLICATION_ID)
    # Every row carries the view's own timelines; Rerun's would be the time of this process's calls.
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    sinks = []
    if save is not None:
        sinks.append(rr.FileSink(str(save)))
    if spawn:
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            fail("cannot open the Rerun viewer: no display (DISPLAY and WAYLAND_DISPLAY are unset); --save FILE.rrd "
                 "and open it where there is one")
        # The viewer is the `rerun` script beside this interpreter, found even when its environment's bin/
        # is not on PATH (the interpreter run by its path, as the tests and the supervisor do).
        beside = Path(sys.executable).parent / "rerun"
        try:
            rr.spawn(connect=False, executable_path=str(beside) if beside.is_file() else None, recording=rec)
        except Exception as error:  # no viewer binary, or it did not start
            fail(f"cannot start the Rerun viewer: {str(error).strip().splitlines()[0]}")
        sinks.append(rr.GrpcSink())
    rec.set_sinks(*sinks, default_blueprint=blueprint)
    rec.send_recording_name(name)
    return rec


def view_command(
    source: Annotated[Optional[Path], typer.Argument(
        help="an episode dataset (directory), an MCAP recording made by chorus record, or (with --screenshot) a "
             "view saved with --save; none: the live stack at --connect", show_default=False)] = None,
    episode: Annotated[Optional[int], typer.Option(help="episode of the dataset (default: its first)")] = None,
    save: Annotated[Optional[Path], typer.Option(help="write what is shown to this .rrd file (open it with `rerun "
                                                      "FILE.rrd`)")] = None,
    spawn: Annotated[Optional[bool], typer.Option(
        "--spawn/--no-spawn", help="open the Rerun viewer (default: unless --save)", show_default=False)] = None,
    duration: Annotated[Optional[float], typer.Option(min=0.0, help="live: stop after this many seconds")] = None,
    policy: Annotated[Optional[Path], typer.Option(
        help="dataset: a trained policy (run or exported directory) run open loop over the episode: its chunks "
             "and, for a Choice Policy, its proposals, scores and selected head")] = None,
    policy_every: Annotated[Optional[int], typer.Option(
        min=1, help="steps between two predictions (default: the policy's execute_steps, as in closed loop)")] = None,
    spec_path: Annotated[Optional[Path], typer.Option(
        "--spec", help="robot spec.yaml (default: the built-in humanoid)")] = None,
    variant: Annotated[Optional[str], typer.Option(help="MJCF variant of the spec drawn in 3D (default: its "
                                                        "first)")] = None,
    screenshot: Annotated[Optional[Path], typer.Option(
        help="write a PNG of the view as Rerun's web viewer draws it, in headless Chromium (no display needed)",
        show_default=False)] = None,
    chromium: Annotated[Path, typer.Option(help="the Chromium that draws --screenshot")] = CHROMIUM,
    robot: RobotOption = "sim0", connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT, manifest: ManifestOption = None,
) -> None:
    """Show cameras (depth in colour), the robot in 3D, joint positions beside their targets, the base pose
    and the task's events in Rerun, from a live stack, a recording or a dataset."""
    spawn = save is None and screenshot is None if spawn is None else spawn
    spec_path = spec_path or DEFAULT_SPEC_PATH
    if not spawn and save is None and screenshot is None:
        fail("nothing to show: give --save FILE.rrd or --screenshot FILE.png, or leave --spawn on")
    if save is not None:
        if save.suffix != ".rrd":
            fail(f"--save {save}: the file name must end in .rrd")
        if save.exists():
            fail(f"--save {save}: already exists; remove it or choose another name")
        if not save.parent.is_dir():
            fail(f"--save {save}: no directory {save.parent}")
    if screenshot is not None:
        check_screenshot_args(screenshot, chromium, "--screenshot")
    if source is not None and not source.exists():
        fail(f"{source}: no such file or directory")
    if source is None or not source.is_dir():
        for given, option in ((episode, "--episode"), (policy, "--policy"), (policy_every, "--policy-every")):
            if given is not None:
                fail(f"{option} is for an episode of a dataset; {'the live stack' if source is None else source} "
                     "is not one")
    if source is not None and duration is not None:
        fail("--duration is for the live stack; a dataset or a recording is shown whole")
    if source is not None and source.suffix == ".rrd":
        if screenshot is None:
            fail(f"{source}: a saved view; give --screenshot FILE.png, or open it with `rerun {source}`")
        if save is not None or spawn:
            fail(f"{source}: a saved view is only screenshotted here (no --save, no --spawn)")
        _screenshot(source, screenshot, chromium)
        return
    with tempfile.TemporaryDirectory() as directory:
        rrd = save or (Path(directory) / "view.rrd" if screenshot is not None else None)  # the screenshot's source
        _show(source, episode, policy, policy_every, duration, rrd, spawn, spec_path, variant, robot, connect, manifest)
        if screenshot is not None:
            _screenshot(rrd, screenshot, chromium)


def _show(source: Path | None, episode: int | None, policy: Path | None, policy_every: int | None,
          duration: float | None, save: Path | None, spawn: bool, spec_path: Path, variant: str | None,
          robot: str, connect: str, manifest: Path | None) -> None:
    if source is None:
        _view_live(robot, connect, manifest, duration, save, spawn, spec_path, variant)
    elif source.is_dir():
        _view_dataset(source, episode, policy, policy_every, save, spawn, spec_path, variant)
    else:
        _view_recording(source, save, spawn, spec_path, variant)


def _screenshot(rrd: Path, out: Path, chromium: Path) -> None:
    from view.screenshot import ScreenshotError, view_screenshot

    try:
        shot = view_screenshot(rrd, out, chromium=chromium)
    except ScreenshotError as error:
        fail(str(error))
    console.print(f"{out}: Rerun's web viewer, {'settled' if shot.settled else 'still changing'} after "
                  f"{shot.seconds:.0f} s", highlight=False)


def _close(rec: rr.RecordingStream) -> None:
    """Send everything and close the sinks (an .rrd file is complete only then)."""
    try:
        rec.flush()
    except RuntimeError as error:  # the viewer was closed, or never came up
        rec.disconnect()
        fail(f"the Rerun viewer could not take everything: {str(error).strip().splitlines()[0]}")
    rec.disconnect()


def _done(logger_counts: dict[str, int], what: str, save: Path | None) -> None:
    shown = ", ".join(f"{kind} {count}" for kind, count in sorted(logger_counts.items())) or "nothing"
    console.print(f"{what}: {shown}" + (f" → {save}" if save is not None else ""), highlight=False)


def _view_dataset(root: Path, episode: int | None, policy_path: Path | None, policy_every: int | None,
                  save: Path | None, spawn: bool, spec_path: Path, variant: str | None) -> None:
    from services.recording.episodes import DATASET_FILE, DatasetError, DatasetReader
    from view.dataset_source import IMAGE_PREFIX, replay_episode
    from view.logger import ViewLogger

    if not (root / DATASET_FILE).is_file():
        fail(f"{root}: not an episode dataset (no {DATASET_FILE})")
    spec, model = _robot(spec_path, variant)
    try:
        dataset = DatasetReader(root, spec)
        indices = dataset.episode_indices()
        if not indices:
            fail(f"{root}: the dataset has no committed episodes")
        index = indices[0] if episode is None else episode
        loaded = dataset.load(index)
    except DatasetError as error:
        fail(str(error))
    upper_body_joints = dataset.meta.robot.upper_body_joints
    if policy_path is not None:
        from view.policy_proposals import PolicyError, load_policy, policy_inputs

        try:
            policy = load_policy(policy_path)
            inputs = policy_inputs(policy, loaded)
        except PolicyError as error:
            fail(str(error))
    cameras = sorted(name[len(IMAGE_PREFIX):] for name in loaded.arrays if name.startswith(IMAGE_PREFIX))
    rec = _recording(save, spawn, _blueprint(spec, cameras), f"{root.name} episode {index} ({loaded.meta.task})")
    logger = ViewLogger(rec, spec, model)
    logger.log_static()
    proposals = None
    if policy_path is not None:
        from view.policy_proposals import ProposalLogger

        proposals = ProposalLogger(logger, policy, upper_body_joints, inputs,
                                   policy_every or policy.config.execute_steps)
        proposals.log_static()
    steps = replay_episode(logger, loaded, upper_body_joints, proposals)
    if proposals is not None:
        logger.logged["policy predictions"] = proposals.logged
    _close(rec)
    _done(logger.logged, f"{root} episode {index}: {steps} steps", save)


def _view_recording(path: Path, save: Path | None, spawn: bool, spec_path: Path, variant: str | None) -> None:
    from services.recording.mcap_log import RecordingError
    from view.logger import ViewLogger
    from view.recording_source import open_recording, replay_recording

    spec, model = _robot(spec_path, variant)
    try:
        reader = open_recording(path, spec)
    except RecordingError as error:
        fail(str(error))
    rec = _recording(save, spawn, _blueprint(spec, [c.name for c in spec.cameras]), path.name)
    logger = ViewLogger(rec, spec, model)
    logger.log_static()
    report = replay_recording(logger, reader)
    _close(rec)
    rejected = "; ".join(f"{where} {count}" for where, count in report.rejected.most_common(5))
    _done(logger.logged, f"{path}: {report.shown} of {report.messages} messages shown"
                         + (f" (rejected: {rejected})" if rejected else ""), save)


def _view_live(robot: str, connect: str, manifest: Path | None, duration: float | None, save: Path | None,
               spawn: bool, spec_path: Path, variant: str | None) -> None:
    from schemas.topics import Topics
    from services.cli_common import router_endpoints, tool_bus
    from view.live_source import LiveSource
    from view.logger import ViewLogger

    try:
        topics = Topics(robot)
    except ValueError as error:
        fail(f"--robot: {error}")
    spec, model = _robot(spec_path, variant)
    endpoints = router_endpoints(connect, manifest)
    with tool_bus(endpoints, producer="chorus-view") as bus:
        rec = _recording(save, spawn, _blueprint(spec, [c.name for c in spec.cameras]), f"live {topics.prefix}")
        logger = ViewLogger(rec, spec, model)
        logger.log_static()
        live = LiveSource(bus, topics)
        signal.signal(signal.SIGTERM, interrupt)
        try:
            report = live.run(logger, duration)
        except KeyboardInterrupt:
            report = live.report
        _close(rec)
    lost = f", {report.dropped} dropped (the view fell behind)" if report.dropped else ""
    rejected = "; ".join(f"{where} {count}" for where, count in report.rejected.most_common(5))
    _done(logger.logged, f"{topics.all} through {', '.join(endpoints)}: {report.shown} of {report.received} "
                         f"messages shown{lost}" + (f" (rejected: {rejected})" if rejected else ""), save)


def register(app: typer.Typer) -> None:
    app.command("view")(view_command)
