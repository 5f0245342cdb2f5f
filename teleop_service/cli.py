"""``chorus teleop``: run a teleop device in this terminal, and make the headset page's certificate."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from services.cli_common import (ConnectOption, ManifestOption, RobotOption, check_screenshot_args, fail,
                                 router_endpoints)
from services.manifest import DEFAULT_ROUTER_ENDPOINT

teleop_app = typer.Typer(help="Teleoperation devices.", no_args_is_help=True)


@teleop_app.command()
def run(
    device: Annotated[str, typer.Option(help="webxr, gamepad or keyboard")] = "keyboard",
    robot: RobotOption = "sim0",
    connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT,
    manifest: ManifestOption = None,
    port: Annotated[int, typer.Option(help="the headset page's HTTPS port (webxr)")] = 8443,
    view: Annotated[bool, typer.Option("--view", help="open the Rerun viewer on the robot beside it (chorus view; "
                                                      "its log in .chorus/view-ROBOT.log)")] = False,
) -> None:
    """Run the teleop service here, in the foreground (the keyboard needs this terminal). With the keyboard
    or the gamepad a status line says what the robot does with it (redrawn in place on a terminal, a line
    per change otherwise)."""
    import sys

    from robots import default_spec
    from services.bus import BusConfig
    from services.logs import setup_logging
    from services.service import ServiceContext
    from teleop_service.service import TeleopService
    from teleop_service.status_line import StatusLine

    if device not in ("webxr", "gamepad", "keyboard"):
        fail(f"unknown device {device!r}; choose webxr, gamepad or keyboard")
    if device == "keyboard":
        from teleop_service.devices import keyboard

        typer.echo(keyboard.__doc__)
    status_line = StatusLine(sys.stdout, device) if device in ("keyboard", "gamepad") else None
    setup_logging(stream=status_line.log_stream(sys.stderr) if status_line is not None else None)
    endpoints = router_endpoints(connect, manifest)
    context = ServiceContext(name="teleop", kind="teleop", host="cli", robot=robot, spec=default_spec(),
                             bus_config=BusConfig(mode="client", connect=endpoints, listen=[]),
                             params={"device": device, "webxr_port": port})
    viewer = None
    if view:
        from view.beside import start_view

        # Its output goes to a file: the keyboard device owns this terminal.
        log = Path(".chorus") / f"view-{robot}.log"
        log.parent.mkdir(exist_ok=True)
        viewer = start_view(endpoints[0], robot, log)
    try:
        TeleopService(context, status_line).run()
    except RuntimeError as error:  # e.g. no terminal for the keyboard
        fail(str(error))
    finally:
        if status_line is not None:
            status_line.close()
        if viewer is not None:
            from view.beside import stop_view

            stop_view(viewer)


@teleop_app.command()
def cert(
    directory: Annotated[Path, typer.Option("--dir", help="where cert.pem and key.pem go")] = Path(".chorus/certs"),
    host: Annotated[Optional[list[str]], typer.Option(help="extra host name or IP the headset will use (repeatable)")] = None,
) -> None:
    """Make the self-signed certificate of the headset page (see README: trusting it on a Quest)."""
    from teleop_service.webxr.certs import lan_addresses, make_certificate

    certfile, keyfile = make_certificate(directory, [*lan_addresses(), *(host or [])])
    typer.echo(f"wrote {certfile} and {keyfile}")


@teleop_app.command()
def screenshot(
    out: Annotated[Path, typer.Argument(help="the .png to write (docs/images/headset_camera.png in the README)")],
    task: Annotated[str, typer.Option(help="the scene the head camera looks at: dishwasher, wiping or reach")] = "dishwasher",
    seed: Annotated[int, typer.Option(help="the scene's seed")] = 0,
    width: Annotated[Optional[int], typer.Option(min=16, max=4096, help="camera width (default: the head_rgb stream's)")] = None,
    height: Annotated[Optional[int], typer.Option(min=16, max=4096, help="camera height (default: the head_rgb stream's)")] = None,
    chromium: Annotated[Path, typer.Option(help="the Chromium to drive, headless")] = Path("/usr/bin/chromium"),
) -> None:
    """Screenshot the headset page with the robot's head camera on its panel (simulated scene, headless Chromium)."""
    check_screenshot_args(out, chromium)
    if (width is None) != (height is None):
        fail("--width and --height go together")
    from sim_service.tasks import TASKS
    from teleop_service.webxr.screenshot import headset_screenshot

    if task not in TASKS:
        fail(f"--task: unknown task {task!r}; choose from {', '.join(TASKS)}")

    shot = headset_screenshot(out, task, seed, size=None if width is None else (width, height), chromium=chromium)
    typer.echo(f"wrote {out}: the page drew {shot.frames} frames at {shot.fps:.1f} fps, "
               f"latency {shot.latency_ms:.0f} ms")


@teleop_app.command("scripted-eval")
def scripted_eval(
    task: Annotated[str, typer.Option(help="a task with a scripted operator")] = "dishwasher",
    episodes: Annotated[int, typer.Option(min=1, help="episodes to play")] = 50,
    seed: Annotated[int, typer.Option(help="the first episode's seed; the others follow")] = 0,
    max_seconds: Annotated[float, typer.Option(help="simulated seconds an episode may last")] = 90.0,
    workers: Annotated[int, typer.Option(min=1, help="episodes run in this many processes")] = 1,
    base: Annotated[str, typer.Option(help="a free-standing robot's base: 'kinematic' (it follows the walking "
                                           "command) or a locomotion policy (a shipped name or a directory)")] = "kinematic",
) -> None:
    """Run the scripted operator in process (simulator and controllers, no bus) and print how often each
    stage is reached, episodes per minute and the strategies drawn."""
    from locomotion_service.policy import PolicyLoadError, load_policy
    from locomotion_service.service import resolve_policy
    from sim_service.tasks import TASKS
    from teleop_service.scripted.evaluate import evaluate
    from teleop_service.scripted.harness import KINEMATIC, OPERATORS

    if task not in OPERATORS:
        fail(f"no scripted operator for task {task!r}; there are: {', '.join(OPERATORS)}")
    if base != KINEMATIC:
        if TASKS[task].variant != "free":
            fail(f"--base: the {task} robot stands fixed; a base applies to a free-standing task")
        try:
            load_policy(resolve_policy(base))
        except (PolicyLoadError, OSError) as error:
            fail(f"--base {base!r}: not a locomotion policy: {error}")
    typer.echo(evaluate(task, episodes, seed, max_seconds, workers, base).table())


def bench_headset(
    frames: Annotated[int, typer.Option(min=1, help="frames per size (encoded, then relayed at 20 Hz)")] = 100,
    json_output: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False,
) -> None:
    """The head camera in the headset: JPEG time and size against the raw frame's, and the relay's latency over wss."""
    import json

    from rich.table import Table

    from services.cli_common import console
    from teleop_service.webxr.bench import run_benchmark

    rows = run_benchmark(frames=frames)
    if json_output:
        print(json.dumps(rows))
        return
    table = Table(title=f"Head camera to the headset page, {frames} frames a size (dishwasher scene, JPEG quality 80)")
    for column in ("size", "encode p50 ms", "JPEG KB", "raw KB", "raw / JPEG", "relay p50 ms", "relay p95 ms"):
        table.add_column(column)
    for row in rows:
        table.add_row(row["size"], f"{row['encode_p50_ms']:.2f}", f"{row['jpeg_bytes'] / 1024:.1f}",
                      f"{row['raw_bytes'] / 1024:.1f}", f"{row['raw_over_jpeg']:.1f}", f"{row['relay_p50_ms']:.2f}",
                      f"{row['relay_p95_ms']:.2f}")
    console.print(table)
    console.print("relay: offer_frame → a websocket client's receipt (encode, TLS, loopback), one frame per 50 ms")


def register(app: typer.Typer, bench_app: typer.Typer) -> None:
    app.add_typer(teleop_app, name="teleop")
    bench_app.command("headset")(bench_headset)
