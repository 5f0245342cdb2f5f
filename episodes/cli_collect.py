"""``chorus collect``: record scripted demonstrations with the whole stack in lockstep."""

from __future__ import annotations

import json
import signal
import tempfile
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from services.cli_common import console, fail, interrupt
from services.logs import setup_logging

SUMMARY_FILE = "collect.json"


def collect_command(
    task: Annotated[str, typer.Option(help="dishwasher or wiping")] = "dishwasher",
    episodes: Annotated[int, typer.Option(help="episodes to play")] = 10,
    out: Annotated[Path, typer.Option(help="dataset directory (created, or appended to)")] = Path("data/dishwasher"),
    seed: Annotated[int, typer.Option(help="seed of the first episode; episode i plays seed + i")] = 0,
    hand_eye: Annotated[bool, typer.Option("--hand-eye/--no-hand-eye",
                                           help="--no-hand-eye: the head stays fixed (the paper's ablation)")] = True,
    keep_failures: Annotated[bool, typer.Option(help="also keep episodes that did not succeed")] = False,
    kinematic_base: Annotated[bool, typer.Option(help="wiping: the base follows the walking command "
                                                      "instead of walking on the locomotion policy")] = False,
    max_episode_s: Annotated[Optional[float], typer.Option(
        help="simulated seconds before an episode is cut (default: 60 dishwasher, 90 wiping on the kinematic "
             "base, 150 wiping on the walking policy)")] = None,
    cameras: Annotated[Optional[str], typer.Option(
        help="comma-separated cameras to record (default: all; 'none': no images, e.g. for a privileged policy)")] = None,
    resolution: Annotated[int, typer.Option(help="camera images are RESOLUTION x RESOLUTION")] = 128,
    port: Annotated[int, typer.Option(help="local port of the stack's Zenoh router (0: a free one)")] = 0,
    log_dir: Annotated[Optional[Path], typer.Option(help="where the manifest and each service's log go")] = None,
    in_process: Annotated[bool, typer.Option(
        "--in-process", help="simulator, controller and operator in one process per worker, no bus (several times "
                             "faster; also records the simulator's object poses as observation.scene.*)")] = False,
    noise: Annotated[float, typer.Option(
        help="--in-process: execution noise (rad, std of a smooth offset on the arm joints); the clean targets are "
             "recorded as the action (DART)")] = 0.0,
    noise_tau: Annotated[float, typer.Option(help="correlation time of the execution noise (s)")] = 0.5,
    workers: Annotated[int, typer.Option(min=1, help="--in-process: episodes run in this many processes")] = 1,
    strategy: Annotated[Optional[list[str]], typer.Option(
        help="--in-process: KEY=VALUE pins one of the operator's per-episode strategy draws (repeatable), e.g. "
             "slide_hand=right")] = None,
    strategy_file: Annotated[Optional[Path], typer.Option(
        help="--in-process: a YAML mapping of strategy draws to pin (--strategy overrides it), e.g. "
             "teleop_service/scripted/dishwasher_pinned.yaml")] = None,
    takeover_from: Annotated[Optional[Path], typer.Option(
        help="--in-process: a policy (run directory or export) drives each episode first; the operator takes over "
             "at a time drawn from --takeover-window and only its part is recorded (corrections, DAgger-style)")] = None,
    takeover_window: Annotated[str, typer.Option(
        help="--takeover-from: START:END, the simulated seconds the takeover time is drawn from")] = "2:18",
    seeds_from: Annotated[Optional[Path], typer.Option(
        help="--in-process: instead of --seed/--episodes, play the seeds that succeeded in an earlier collection's "
             "report (collect_seed*.json) and are not yet in --out, e.g. to record with cameras the episodes a "
             "camera-less collection found good")] = None,
    where: Annotated[Optional[list[str]], typer.Option(
        help="--in-process: play only seeds (from --seed on, --episodes of them) whose scene draw meets KEY OP VALUE "
             "(repeatable, all must hold), e.g. plate_y<-0.09 for plates at the right edge")] = None,
) -> None:
    """Run simulator, whole-body controller, scripted operator and recorder in lockstep; record N episodes."""
    from episodes.conductor import conduct
    from episodes.stack import StackConfig
    from sim_service.tasks import TASKS

    setup_logging()
    if in_process:
        _collect_in_process(task, episodes, out, seed, hand_eye, keep_failures, max_episode_s, cameras, resolution,
                            noise, noise_tau, workers, strategy or [], strategy_file, takeover_from,
                            _seconds_window(takeover_window), seeds_from, where or [])
        return
    if noise or workers > 1 or strategy or strategy_file or takeover_from or seeds_from or where:
        fail("--noise, --workers, --strategy, --takeover-from, --seeds-from and --where need --in-process (the "
             "lockstep stack records one episode at a time, clean, with drawn strategies, from the operator alone)")
    try:
        config = StackConfig(task=task, episodes=episodes, out=out, seed=seed, hand_eye=hand_eye,
                             keep_failures=keep_failures, kinematic_base=kinematic_base, max_episode_s=max_episode_s,
                             cameras=cameras.split(",") if cameras else None,
                             camera_resolution=(resolution, resolution), port=port)
    except ValueError as error:
        fail(str(error))
    logs = log_dir or Path(tempfile.mkdtemp(prefix="chorus-collect-"))
    console.print(f"chorus collect: {episodes} {task} episodes → {out} (logs in {logs})", highlight=False)
    progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                        console=console)
    bar = progress.add_task("success rate –", total=episodes)

    def on_episode(outcome, report) -> None:
        rate = report.successes / len(report.outcomes)
        progress.update(bar, advance=1, description=f"success rate {rate:.0%} ({report.successes}/{len(report.outcomes)})")
        progress.console.print(outcome.line(), highlight=False)

    try:
        with progress:
            report = conduct(config, logs, on_episode)
    except RuntimeError as error:
        fail(str(error))
    except KeyboardInterrupt:
        fail("interrupted; the episodes committed so far are intact", code=130)
    summary = report.summary(TASKS[task].stages)
    summary.update(task=task, seed=seed, hand_eye=hand_eye, out=str(out))
    out.mkdir(parents=True, exist_ok=True)
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2) + "\n")
    console.print(summary_table(summary))


def _collect_in_process(task: str, episodes: int, out: Path, seed: int, hand_eye: bool, keep_failures: bool,
                        max_episode_s: float | None, cameras: str | None, resolution: int, noise: float,
                        noise_tau: float, workers: int, strategy: list[str], strategy_file: Path | None,
                        takeover_from: Path | None, takeover_window: tuple[float, float],
                        seeds_from: Path | None, where: list[str]) -> None:
    from functools import partial

    from pydantic import ValidationError

    from episodes.batch import DemoConfig, code_commit, record_demonstration, run_pool, summarize, timed
    from episodes.inprocess import camera_specs
    from episodes.noise import NoiseConfig
    from episodes.scene_filter import matching_seeds, parse_condition
    from robots import default_spec
    from services.recording.episodes import DatasetError, DatasetWriter
    from sim_service.tasks import TASKS

    if episodes < 1:
        fail(f"--episodes must be at least 1, got {episodes}")
    if seeds_from and where:
        fail("--seeds-from and --where both choose the seeds; give one")
    pinned = _strategy_file(strategy_file) if strategy_file else {}
    for item in strategy:
        key, equals, value = item.partition("=")
        if not equals or not key:
            fail(f"--strategy {item!r}: expected KEY=VALUE, e.g. slide_hand=right")
        pinned[key.strip()] = value.strip()
    if cameras == "none":
        names = []
    else:
        names = cameras.split(",") if cameras else [c.name for c in default_spec().cameras]
    try:
        config = DemoConfig(task=task, out=out, resolution=resolution, hand_eye=hand_eye, keep_failures=keep_failures,
                            max_episode_s=max_episode_s, noise=NoiseConfig(sigma_rad=noise, tau_s=noise_tau),
                            cameras=names, strategy=pinned, takeover_from=takeover_from,
                            takeover_window_s=takeover_window)
        camera_specs(default_spec(), config.cameras, resolution)
        if takeover_from is not None:
            _check_takeover_policy(takeover_from, config.cameras, resolution)
        DatasetWriter(out, default_spec())  # creates the dataset, or checks that it is one of this robot
        if seeds_from:
            seeds = _successful_seeds(seeds_from, out)
        elif where:
            seeds = matching_seeds(task, seed, episodes, [parse_condition(text) for text in where])
        else:
            seeds = list(range(seed, seed + episodes))
    except (ValueError, ValidationError, DatasetError) as error:
        fail(str(error).replace("\n", "; "))
    if not seeds:
        console.print(f"chorus collect: every successful seed of {seeds_from} is already in {out}", highlight=False)
        return
    episodes, seed = len(seeds), seeds[0]
    takeover = (f", {takeover_from} drives until the takeover at {takeover_window[0]:g}-{takeover_window[1]:g} s"
                if takeover_from else "")
    console.print(f"chorus collect --in-process: {episodes} {task} episodes → {out} ({workers} workers, "
                  f"noise {noise:g} rad{takeover})", highlight=False)
    signal.signal(signal.SIGTERM, interrupt)  # kill stops it the way Ctrl-C does
    try:
        outcomes, wall_s = timed(lambda: run_pool(partial(record_demonstration, config), seeds,
                                                  workers, lambda o: console.print(o.line(), highlight=False)))
    except KeyboardInterrupt:
        fail(f"interrupted; every episode committed to {out} so far is intact", code=130)
    summary = summarize(outcomes, TASKS[task].stages, wall_s)
    summary.update(task=task, seed=seed, hand_eye=hand_eye, out=str(out), engine="in-process", commit=code_commit(),
                   noise_sigma_rad=noise, noise_tau_s=noise_tau, committed=sum(o.committed for o in outcomes),
                   cameras=config.cameras, resolution=resolution, strategy=config.strategy,
                   takeover_from=str(takeover_from) if takeover_from else None,
                   takeover_window_s=list(takeover_window) if takeover_from else None,
                   seeds_from=str(seeds_from) if seeds_from else None, where=where or None)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"collect_seed{seed}.json").write_text(json.dumps(summary, indent=2) + "\n")
    console.print(f"success {summary['successes']}/{episodes}; stages "
                  + ", ".join(f"{k} {v}" for k, v in summary["stages"].items())
                  + f"; {summary['committed']} committed; {summary['episodes_per_hour']:.0f} episodes/hour",
                  highlight=False)


def _successful_seeds(report_path: Path, out: Path) -> list[int]:
    """The seeds of the successful episodes in a collection report, less those already recorded in ``out``."""
    from services.recording.episodes import DatasetReader

    try:
        report = json.loads(report_path.read_text())
        outcomes = report["outcomes"]
        successful = sorted({int(o["seed"]) for o in outcomes if o["success"] is True})
    except OSError as error:
        raise ValueError(f"--seeds-from {report_path}: {error.strerror}") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
        raise ValueError(f"--seeds-from {report_path}: not a collection report (collect_seed*.json), whose "
                         f"'outcomes' list each seed and its success ({type(error).__name__}: {error})") from None
    recorded = {meta.source.get("seed") for meta in DatasetReader(out).episodes()}
    return [seed for seed in successful if seed not in recorded]


def _seconds_window(text: str) -> tuple[float, float]:
    """--takeover-window START:END as two floats."""
    start, colon, end = text.partition(":")
    try:
        if not colon:
            raise ValueError
        return float(start), float(end)
    except ValueError:
        fail(f"--takeover-window {text!r}: expected START:END in seconds, e.g. 2:18")


def _check_takeover_policy(run: Path, cameras: list[str], resolution: int) -> None:
    """The policy that drives before the takeover sees what is recorded: its cameras at its image size."""
    from policy_service.checkpoint import CheckpointError
    from policy_service.policy import Policy

    try:
        encoder = Policy.load(run).config.encoder
    except (CheckpointError, OSError, ValueError) as error:
        fail(f"--takeover-from {run}: {error}")
    missing = sorted(set(encoder.cameras) - set(cameras))
    if missing:
        fail(f"--takeover-from {run}: the policy sees cameras {missing} that are not recorded; add them to --cameras")
    if encoder.cameras and encoder.image_size != resolution:
        fail(f"--takeover-from {run}: the policy's images are {encoder.image_size} px; record with --resolution "
             f"{encoder.image_size}")


def _strategy_file(path: Path) -> dict:
    """The pinned strategy draws of a YAML file: a mapping of names to values."""
    import yaml

    try:
        loaded = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        fail(f"--strategy-file {path}: {str(error).splitlines()[0]}")
    if not isinstance(loaded, dict) or not all(isinstance(k, str) for k in loaded):
        fail(f"--strategy-file {path}: expected a mapping of strategy names to values, got {type(loaded).__name__}")
    return loaded


def summary_table(summary: dict) -> Table:
    table = Table(title=f"{summary['task']}: {summary['episodes']} episodes (seed {summary['seed']}, "
                        f"hand-eye {'on' if summary['hand_eye'] else 'off'})")
    table.add_column("measure")
    table.add_column("value", justify="right")
    table.add_row("success", f"{summary['successes']}/{summary['episodes']} ({summary['success_rate']:.0%})")
    for stage, count in summary["stages"].items():
        table.add_row(f"stage {stage}", f"{count}/{summary['episodes']}")
    table.add_row("episodes committed", str(summary["committed"]))
    table.add_row("episodes per minute", f"{summary['episodes_per_minute']:.2f}")
    table.add_row("real-time factor (lockstep)", f"{summary['real_time_factor']:.2f}")
    for key, values in summary["strategies"].items():
        table.add_row(f"strategy {key}", ", ".join(f"{v}: {n}" for v, n in values.items()))
    return table


def register(app: typer.Typer) -> None:
    app.command("collect")(collect_command)
