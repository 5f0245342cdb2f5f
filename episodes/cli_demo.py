"""``chorus demo``: the stack doing a task on this machine, with a live status table and a video."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.live import Live

import policy_service

from services.cli_common import console, fail
from services.logs import setup_logging

# Trained with the project's own commands; policy_service/policies/<name>/README.md says how.
SHIPPED_POLICIES = {"dishwasher": Path(policy_service.__file__).resolve().parent / "policies" / "dishwasher_choice"}


def _policy_image_size(policy: Path) -> int:
    from pydantic import ValidationError

    from policy_service.checkpoint import PolicyMeta

    try:
        return PolicyMeta.model_validate_json((policy / "policy.json").read_text()).config.encoder.image_size
    except (OSError, ValidationError) as error:
        fail(f"--policy {policy}: not a policy directory (policy.json): {error}")


def demo_command(
    task: Annotated[str, typer.Option(help="dishwasher (wiping needs its scripted operator)")] = "dishwasher",
    policy: Annotated[Optional[Path], typer.Option(help="a trained policy (run or exported directory) that drives "
                                                        "the robot; default: the shipped Choice Policy of the "
                                                        "task, or the scripted operator where there is none")] = None,
    scripted: Annotated[bool, typer.Option(help="the scripted operator drives instead of a policy")] = False,
    episodes: Annotated[int, typer.Option(help="episodes to play")] = 1,
    seed: Annotated[int, typer.Option(help="seed of the first episode (3: the first of seeds 0-9 the shipped "
                                                 "policy completes over the bus)")] = 3,
    realtime: Annotated[bool, typer.Option("--realtime/--lockstep",
                                           help="wall-clock services as on a robot (needs a simulator that keeps "
                                                "up with the wall clock), or the simulator as the clock")] = False,
    hand_eye: Annotated[bool, typer.Option("--hand-eye/--no-hand-eye", help="head tracks the working hand")] = True,
    max_episode_s: Annotated[float, typer.Option(
        help="simulated seconds before an episode is cut (80: the scripted operator takes 45-55 s, a policy longer)")] = 80.0,
    resolution: Annotated[Optional[int], typer.Option(
        help="robot camera images are RESOLUTION x RESOLUTION (default: the driving policy's image size, as it "
             "was trained; 96 for the scripted operator)")] = None,
    out: Annotated[Path, typer.Option(help="where demo.mp4, the dataset and the logs go")] = Path("demo"),
    port: Annotated[int, typer.Option(help="local port of the stack's Zenoh router (0: a free one)")] = 0,
    view: Annotated[bool, typer.Option("--view", help="open the Rerun viewer on the stack beside it (chorus view; "
                                                      "its log in OUT/logs/view.log)")] = False,
    view_save: Annotated[Optional[Path], typer.Option(
        help="save the live view of the stack to this .rrd (beside --view, or without a display; "
             "`chorus view FILE.rrd --screenshot FILE.png` draws it)", show_default=False)] = None,
) -> None:
    """Run simulator, controller, driver and recorder; show their status live; write OUT/demo.mp4."""
    from episodes.conductor import conduct
    from episodes.demo import SideBySideVideo
    from episodes.stack import HOST, ROBOT, OperatorDriver, PolicyServiceDriver, StackConfig
    from schemas.topics import Topics
    from services.status import poll_stats, status_table, supervisor_rows

    setup_logging()
    if scripted and policy is not None:
        fail("--scripted and --policy both choose who drives: give one")
    if not scripted and policy is None and task in SHIPPED_POLICIES and SHIPPED_POLICIES[task].is_dir():
        policy = SHIPPED_POLICIES[task]  # else (no shipped policy for the task) the scripted operator drives
    if view_save is not None and (view_save.suffix != ".rrd" or view_save.exists() or not view_save.parent.is_dir()):
        fail(f"--view-save {view_save}: must be a new .rrd file in an existing directory")
    if resolution is None:
        resolution = _policy_image_size(policy) if policy is not None else 96
    try:
        config = StackConfig(task=task, episodes=episodes, out=out / "dataset", seed=seed, hand_eye=hand_eye,
                             driver=OperatorDriver() if policy is None else PolicyServiceDriver(policy),
                             keep_failures=True, max_episode_s=max_episode_s, port=port,
                             camera_resolution=(resolution, resolution),
                             timing="realtime" if realtime else "lockstep", views=["third_person"])
    except ValueError as error:
        fail(str(error))
    driver = ("the scripted operator" if policy is None else
              f"the shipped policy {policy.name}" if policy == SHIPPED_POLICIES.get(task) else f"policy {policy}")
    title = f"chorus demo: {task}, driven by {driver}, {'real time' if realtime else 'lockstep'}"
    console.print(f"{title}\nlogs in {out / 'logs'}; Ctrl-C stops everything", highlight=False)
    live = Live(console=console, auto_refresh=False)
    video: SideBySideVideo | None = None
    viewer = None

    def on_start(client, supervisor):
        nonlocal video, viewer
        video = SideBySideVideo(client, Topics(ROBOT), out / "demo.mp4", fps=20.0, height=240)
        if view or view_save is not None:
            from view.beside import start_view

            router = supervisor.manifest.hosts[HOST].zenoh.listen[0]  # the port drawn when --port is 0
            viewer = start_view(router, ROBOT, out / "logs" / "view.log", save=view_save, spawn=view)
        shown_at = 0.0

        def refresh() -> None:
            nonlocal shown_at
            if time.monotonic() - shown_at > 1.0:
                shown_at = time.monotonic()
                live.update(status_table(supervisor_rows(supervisor), poll_stats(client, HOST), title), refresh=True)

        return refresh

    def on_episode(outcome, report) -> None:
        live.console.print(outcome.line(), highlight=False)

    out.mkdir(parents=True, exist_ok=True)
    try:
        with live:
            report = conduct(config, out / "logs", on_episode, on_start)
    except RuntimeError as error:
        fail(str(error))
    except KeyboardInterrupt:
        fail("interrupted", code=130)
    finally:
        frames = video.close() if video else 0
        if viewer is not None:
            from view.beside import stop_view

            stop_view(viewer)
    summary = {"task": task, "driver": driver, "timing": config.timing, "episodes": len(report.outcomes),
               "successes": report.successes, "video_frames": frames,
               "outcomes": [{"seed": o.seed, "end": o.end, "stages": o.stages, "sim_s": round(o.sim_s, 2)}
                            for o in report.outcomes]}
    (out / "demo.json").write_text(json.dumps(summary, indent=2) + "\n")
    console.print(f"{report.successes}/{len(report.outcomes)} successful; video: {out / 'demo.mp4'} "
                  f"({frames} frames, head camera | third person); episodes: {out / 'dataset'}", highlight=False)


def register(app: typer.Typer) -> None:
    app.command("demo")(demo_command)
