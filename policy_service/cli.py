"""``chorus train`` (Choice Policy, BC, Diffusion Policy from an episode dataset), ``chorus policy report``
(the validation table of runs) and ``chorus bench policy`` (inference latency and training time)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.table import Table

from policy_service.cli_rollout import register as register_rollout
from services.cli_common import console

PolicyArgument = Annotated[Path, typer.Argument(help="a run directory or an exported policy")]
DataOption = Annotated[Path, typer.Option(help="an episode dataset with the inputs the policy reads")]

policy_app = typer.Typer(help="Trained policies: validation metrics, closed-loop evaluation, open-loop fit, curves, export, "
                                "roll-outs (deploy, rollback, versions).",
                         no_args_is_help=True)


def train_command(
    data: Annotated[Path, typer.Option(help="episode dataset directory (chorus collect / record)")],
    out: Annotated[Path, typer.Option(help="run directory: checkpoints, policy, metrics.jsonl")],
    policy: Annotated[str, typer.Option(help="choice, bc or diffusion")] = "choice",
    config: Annotated[Optional[Path], typer.Option(help="YAML/JSON with PolicyConfig fields to change")] = None,
    epochs: Annotated[Optional[int], typer.Option(help="train this many epochs in all (extends a resumed run)")] = None,
    seed: Annotated[Optional[int], typer.Option(help="seed of a new run (default: the config's)")] = None,
    resume: Annotated[bool, typer.Option(help="continue the run in --out from its last checkpoint")] = False,
    threads: Annotated[Optional[int], typer.Option(min=1, help="torch threads (default: the config's; a resumed run "
                                                               "may use other)")] = None,
    progress: Annotated[bool, typer.Option(help="progress bars")] = True,
    device: Annotated[str, typer.Option(help="cpu, cuda, cuda:N, or auto (cuda where torch sees a GPU, else cpu); "
                                             "checkpoints load on any machine")] = "cpu",
) -> None:
    """Train a policy; validates on held-out episodes after each epoch and checkpoints every epoch."""
    from policy_service.config import PolicyConfig
    from policy_service.train import train
    from schemas.config_files import ConfigError
    from services.recording.episodes import DatasetError

    if policy not in ("choice", "bc", "diffusion"):
        raise typer.BadParameter(f"{policy!r}: choose choice, bc or diffusion", param_hint="--policy")
    try:
        settings = PolicyConfig.load(config) if config else PolicyConfig()
    except ConfigError as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(2)
    update: dict[str, Any] = {"policy": policy}
    train_update = {k: v for k, v in (("seed", seed), ("threads", threads)) if v is not None}
    if train_update:
        update["train"] = settings.train.model_copy(update=train_update)
    settings = settings.model_copy(update=update)
    if resume and (config is not None or seed is not None):
        raise typer.BadParameter("--resume continues with the run's own config and seed")
    try:
        result = train(data, out, None if resume else settings, resume=resume, epochs=epochs, log=typer.echo,
                       progress=progress, device=device, threads=threads)
    except (DatasetError, FileExistsError, FileNotFoundError, ValueError) as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(1)
    typer.echo(f"{result.epochs} epochs; policy in {out / 'policy.safetensors'} (+ policy.json)")


def _last_metrics(run: Path) -> dict[str, Any]:
    lines = (run / "metrics.jsonl").read_text().splitlines()
    return json.loads(lines[-1])


@policy_app.command("report")
def report(
    runs: Annotated[list[Path], typer.Argument(help="run directories")],
    json_output: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False,
) -> None:
    """The last epoch's validation metrics of each run, side by side (MSE in normalised action units)."""
    rows = []
    for run in runs:
        meta = json.loads((run / "policy.json").read_text())
        rows.append({"run": str(run), "policy": meta["config"]["policy"], **_last_metrics(run)})
    if json_output:
        print(json.dumps(rows))
        return
    table = Table(title="held-out episodes, last epoch (MSE in normalised action units, [-1, 1] per dimension)")
    for column in ("run", "policy", "epoch", "val MSE", "best of K", "random", "mean of K", "heads best/worst",
                   "score MAE", "score corr", "picks best", "wins per head", "s/epoch"):
        table.add_column(column)
    fmt = lambda row, key: f"{row[key]:.4f}" if key in row else "-"  # noqa: E731
    for r in rows:
        wins = " ".join(f"{w:.2f}" for w in r["val_win_rate"]) if "val_win_rate" in r else "-"
        heads = r.get("val_per_proposal_mse")
        single = f"{min(heads):.4f}/{max(heads):.4f}" if heads else "-"
        table.add_row(r["run"], r["policy"], str(r["epoch"]), fmt(r, "val_mse"), fmt(r, "val_best_of_k_mse"),
                      fmt(r, "val_random_choice_mse"), fmt(r, "val_mean_choice_mse"), single, fmt(r, "val_score_mae"),
                      fmt(r, "val_score_corr"), fmt(r, "val_score_picks_best"), wins, f"{r['train_seconds']:.1f}")
    console.print(table)


@policy_app.command("modes")
def modes(
    run: Annotated[Path, typer.Argument(help="a Choice Policy run or exported policy")],
    data: Annotated[Path, typer.Option(help="an episode dataset whose episodes record their strategy")],
    key: Annotated[str, typer.Option(help="the strategy field to split the episodes by ('strategy' where "
                                          "episodes record a plain name)")] = "slide_hand",
    windows: Annotated[int, typer.Option(help="windows evaluated for each value, evenly spaced")] = 256,
    json_output: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False,
) -> None:
    """Per value of a strategy field: how often each proposal is the best one and how often it is executed."""
    from policy_service.checkpoint import CheckpointError
    from policy_service.modes import proposals_by_strategy
    from services.recording.episodes import DatasetError

    try:
        rows = proposals_by_strategy(run, data, key, windows)
    except (CheckpointError, DatasetError, ValueError) as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(1)
    if json_output:
        print(json.dumps(rows))
        return
    table = Table(title=f"{run}: proposals by strategy {key!r} over {data} (share of windows per proposal)")
    for column in (key, "episodes", "windows", "best proposal", "executed proposal"):
        table.add_column(column)
    for value, row in rows.items():
        table.add_row(value, str(row["episodes"]), str(row["windows"]), " ".join(f"{w:.2f}" for w in row["wins"]),
                      " ".join(f"{w:.2f}" for w in row["executed"]))
    console.print(table)


@policy_app.command("looks")
def looks(
    run: PolicyArgument,
    data: DataOption,
    pairs: Annotated[int, typer.Option(min=1, help="pairs of consecutive episodes to swap inputs between")] = 8,
    steps: Annotated[int, typer.Option(min=1, help="evenly spaced frames of each pair")] = 8,
    json_output: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False,
) -> None:
    """How far the executed chunk moves when the images (or the proprioception) come from another episode."""
    from policy_service.checkpoint import CheckpointError
    from policy_service.looks import input_sensitivity
    from services.recording.episodes import DatasetError

    try:
        result = input_sensitivity(run, data, pairs, steps)
    except (CheckpointError, DatasetError, ValueError) as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(1)
    if json_output:
        print(json.dumps(result))
        return
    table = Table(title=f"{run}: change of the executed chunk (rad) with inputs from another episode")
    for column in ("swapped", "mean", "max"):
        table.add_column(column)
    for name in ("images", "state"):
        if f"{name}_mean_rad" in result:
            table.add_row(name, f"{result[f'{name}_mean_rad']:.4f}", f"{result[f'{name}_max_rad']:.4f}")
    console.print(table)


@policy_app.command("plot")
def plot(
    runs: Annotated[list[Path], typer.Argument(help="run directories (chorus train --out)")],
    out: Annotated[Optional[Path], typer.Option(help="the PNG to write (default: training.png in the first run)")] = None,
) -> None:
    """Training loss and validation MSE per epoch of each run, and each Choice run's head win shares, as a PNG."""
    from policy_service.plots import plot_runs
    from services.cli_common import fail

    try:
        written = plot_runs(runs, out or runs[0] / "training.png")
    except ValueError as error:
        fail(str(error))
    console.print(f"written to {written}", highlight=False)


@policy_app.command("fit")
def fit(
    run: PolicyArgument,
    data: DataOption,
    episodes: Annotated[int, typer.Option(min=1, help="the dataset's first this many episodes")] = 20,
    stride: Annotated[int, typer.Option(min=1, help="every this many steps of an episode, one chunk")] = 10,
    held_out: Annotated[bool, typer.Option("--held-out", help="only the episodes the run held out for validation "
                                                              "(--data must be the dataset it trained on)")] = False,
    json_output: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False,
) -> None:
    """Open loop, in metres: how far the predicted hands are from the demonstrated ones at each step of a
    chunk, and whether each episode's first chunk moves the demonstrated hand furthest."""
    from policy_service.checkpoint import CheckpointError
    from policy_service.fit import hand_fit
    from services.cli_common import fail
    from services.recording.episodes import DatasetError

    try:
        result = hand_fit(run, data, episodes, stride, held_out)
    except (CheckpointError, DatasetError, ValueError) as error:
        fail(f"{run} on {data}: {error}")
    if json_output:
        print(json.dumps(result))
        return
    table = Table(title=f"{run} on {data}: hand position error by chunk step ({result['windows']} chunks of "
                        f"{result['episodes']} episodes, both hands)")
    for column in ("chunk step", "median (cm)", "90th percentile (cm)"):
        table.add_column(column)
    for step in sorted({0, result["execute_steps"] - 1, result["horizon"] - 1}):
        table.add_row(str(step + 1), f"{100 * result['median_m'][step]:.2f}", f"{100 * result['p90_m'][step]:.2f}")
    console.print(table)
    console.print(f"the first chunk moves the demonstrated hand furthest in {result['first_move_agrees']}/"
                  f"{result['episodes']} episodes", highlight=False)
    if "auxiliary" in result:
        aux = result["auxiliary"]
        console.print(f"the cameras place {aux['key']} {100 * aux['median_m']:.1f} cm off (median; 90th percentile "
                      f"{100 * aux['p90_m']:.1f} cm; per axis x y z " +
                      " ".join(f"{100 * v:.1f}" for v in aux["axis_median_m"]) + " cm)", highlight=False)


@policy_app.command("export")
def export(
    run: Annotated[Path, typer.Argument(help="a run directory (chorus train --out)")],
    out: Annotated[Path, typer.Option(help="directory for the shipped policy.safetensors + policy.json")],
    half: Annotated[bool, typer.Option(help="store the learned weights as float16 (half the size)")] = False,
    dataset: Annotated[Optional[str], typer.Option(help="portable name of the training data, recorded in "
                                                        "policy.json instead of the run's absolute path")] = None,
    check_data: Annotated[Optional[Path], typer.Option(help="dataset whose first episode the export is compared "
                                                            "on (largest action difference, robot units)")] = None,
    execute_steps: Annotated[Optional[int], typer.Option(help="steps of each chunk the copy executes (default: "
                                                                 "the run's)")] = None,
) -> None:
    """Copy a run's policy for shipping, optionally in float16, and say how far the copy's actions move."""
    from policy_service.checkpoint import CheckpointError, export_policy
    from policy_service.policy import Policy

    try:
        export_policy(run, out, half=half, dataset=dataset, execute_steps=execute_steps)
    except CheckpointError as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(1)
    size = (out / "policy.safetensors").stat().st_size
    typer.echo(f"{out}: policy.safetensors {size / 1e6:.1f} MB{' (float16 weights)' if half else ''} + policy.json")
    if check_data is not None:
        difference = _largest_action_difference(Policy.load(run), Policy.load(out), check_data)
        typer.echo(f"largest difference of an executed action over {check_data}'s first episode: {difference:.2e}")


def _largest_action_difference(reference: Any, candidate: Any, data: Path, frames: int = 40) -> float:
    """Both policies (score selection) on evenly spaced frames of the dataset's first episode."""
    import numpy as np

    from policy_service.dataset import observation_keys
    from policy_service.derived import episode_inputs
    from services.recording.episodes import DatasetReader

    reader = DatasetReader(data)
    episode = reader.load(reader.episode_indices()[0])
    keys = observation_keys(reference.config)
    arrays = episode_inputs(episode, keys)
    largest = 0.0
    for step in np.linspace(0, len(episode) - 1, frames).astype(int):
        observation = {key: np.asarray(arrays[key][step]) for key in keys}
        a, b = reference.predict(observation).chunk, candidate.predict(observation).chunk
        largest = max(largest, float(np.abs(a - b).max()))
    return largest


@policy_app.command("eval")
def evaluate(
    run: PolicyArgument,
    task: Annotated[str, typer.Option(help="the simulated task")] = "dishwasher",
    episodes: Annotated[int, typer.Option(help="episodes to play")] = 5,
    seed: Annotated[int, typer.Option(help="seed of the first episode (pick seeds the training data did not use)")] = 5000,
    max_episode_s: Annotated[float, typer.Option(
        help="simulated seconds before an episode is cut (80: the scripted operator takes 45-55 s, a policy longer)")] = 80.0,
    selection: Annotated[str, typer.Option(help="Choice: score, or an ablation (random, mean, head)")] = "score",
    head: Annotated[int, typer.Option(help="the proposal --selection head executes")] = 0,
    port: Annotated[int, typer.Option(help="local port of the stack's Zenoh router (0: a free one)")] = 0,
    report: Annotated[Optional[Path], typer.Option(help="also write the summary here as JSON")] = None,
    in_process: Annotated[bool, typer.Option(
        "--in-process", help="simulator, controller and policy in one process per worker, no bus: the same "
                             "controller and chunking, several times faster")] = False,
    workers: Annotated[int, typer.Option(min=1, help="--in-process: episodes run in this many processes")] = 1,
    ood: Annotated[Optional[str], typer.Option(help="--in-process: out of distribution, 'colour' (a green plate) "
                                                    "or 'position' (just outside the training range)")] = None,
    execute_steps: Annotated[Optional[int], typer.Option(min=1, help="--in-process: N executed steps of each chunk "
                                                                     "(default: the policy's)")] = None,
    temporal_ensemble: Annotated[Optional[float], typer.Option(min=0, help="--in-process: ensemble every tick's "
                                                                           "chunk with weights exp(-m i)")] = None,
    inference: Annotated[str, typer.Option(help="the policy service's inference: sync (in its tick) or async (the "
                                                "next chunk predicted while the current one executes)")] = "sync",
    inference_latency_steps: Annotated[int, typer.Option(min=1, help="--inference async in lockstep: the policy "
                                                                     "ticks of sim time each prediction is taken "
                                                                     "to last")] = 1,
    realtime: Annotated[bool, typer.Option("--realtime/--lockstep", help="every service on its own wall clock, as "
                                                                         "on a robot (inference takes the time it "
                                                                         "takes; needs a simulator that keeps up), "
                                                                         "or the simulator as the clock")] = False,
) -> None:
    """Closed loop: the policy drives the simulated robot through the whole stack in lockstep (or in real
    time, or in process); success and the stages reached per episode."""
    import tempfile

    if in_process and (inference != "sync" or realtime):
        typer.echo("error: --in-process runs the policy in its own loop: --inference and --realtime are the "
                   "policy service's", err=True)
        raise typer.Exit(2)
    if in_process:
        _evaluate_in_process(run, task, episodes, seed, max_episode_s, selection, head, workers, ood, report,
                             execute_steps, temporal_ensemble)
        return
    if workers > 1 or ood or execute_steps or temporal_ensemble is not None:
        typer.echo("error: --workers, --ood, --execute-steps and --temporal-ensemble need --in-process", err=True)
        raise typer.Exit(2)
    if inference not in ("sync", "async"):
        typer.echo(f"error: --inference {inference!r}: choose sync or async", err=True)
        raise typer.Exit(2)

    from pydantic import ValidationError

    from episodes.cli_collect import summary_table
    from episodes.conductor import conduct
    from episodes.stack import PolicyServiceDriver, StackConfig
    from policy_service.checkpoint import PolicyMeta
    from policy_service.choice import SELECTIONS
    from services.cli_common import fail
    from sim_service.tasks import TASKS

    try:
        meta = PolicyMeta.model_validate_json((run / "policy.json").read_text())
    except (OSError, ValidationError) as error:
        fail(f"{run}: not a policy directory (policy.json): {error}")
    size, cameras = meta.config.encoder.image_size, list(meta.config.encoder.cameras)
    if selection not in SELECTIONS:
        fail(f"--selection {selection!r}: choose from {', '.join(SELECTIONS)}")
    if selection != "score" and meta.config.policy != "choice":
        fail(f"--selection {selection} is an ablation of the Choice Policy; {run} is {meta.config.policy}")
    scratch = Path(tempfile.mkdtemp(prefix="chorus-eval-"))  # each service's log, and the successful episodes
    try:
        params = {"selection": selection, "head": head, "inference": inference}
        if inference == "async" and not realtime:
            params["lockstep_latency_steps"] = inference_latency_steps
        driver = PolicyServiceDriver(run, params=params)
        config = StackConfig(task=task, episodes=episodes, out=scratch / "successes", seed=seed, driver=driver,
                             max_episode_s=max_episode_s, port=port, camera_resolution=(size, size), cameras=cameras,
                             timing="realtime" if realtime else "lockstep")
    except ValueError as error:
        fail(str(error))
    console.print(f"chorus policy eval: {run} on {episodes} {task} episodes from seed {seed}, "
                  f"inference {inference}, {config.timing} (logs in {scratch})", highlight=False)
    try:
        result = conduct(config, scratch / "logs", lambda outcome, _: console.print(outcome.line(), highlight=False))
    except RuntimeError as error:
        fail(str(error))
    summary = result.summary(TASKS[task].stages)
    summary.update(task=task, seed=seed, hand_eye=True, policy=str(run), epoch=meta.epoch, selection=selection,
                   inference=inference, timing=config.timing)
    console.print(summary_table(summary))
    if report is not None:
        report.write_text(json.dumps(summary, indent=2) + "\n")


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5 / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _evaluate_in_process(run: Path, task: str, episodes: int, seed: int, max_episode_s: float, selection: str,
                         head: int, workers: int, ood: str | None, report: Optional[Path],
                         execute_steps: int | None = None, temporal_ensemble: float | None = None) -> None:
    from functools import partial

    from episodes.batch import EvalConfig, evaluate_policy_episode, run_pool, summarize, timed
    from policy_service.checkpoint import CheckpointError
    from policy_service.policy import Policy
    from services.cli_common import fail
    from sim_service.tasks import TASKS

    if task not in TASKS:
        fail(f"--task {task!r}: choose from {', '.join(TASKS)}")
    if ood not in (None, "colour", "position"):
        fail(f"--ood {ood!r}: choose colour or position")
    try:
        policy = Policy.load(run, selection=selection, head=head)
    except (CheckpointError, OSError, ValueError) as error:
        fail(f"{run}: {error}")
    if execute_steps is not None and execute_steps > policy.config.horizon:
        fail(f"--execute-steps {execute_steps} exceeds the policy's horizon {policy.config.horizon}")
    config = EvalConfig(task=task, policy=run, selection=selection, head=head, max_episode_s=max_episode_s,
                        out_of_distribution=ood is not None, ood_kind=ood, execute_steps=execute_steps,
                        temporal_ensemble=temporal_ensemble)
    console.print(f"chorus policy eval --in-process: {run} ({policy.config.policy}, epoch {policy.meta.epoch}"
                  f"{', PRIVILEGED inputs' if policy.config.encoder.privileged else ''}) on {episodes} {task} episodes "
                  f"from seed {seed}, selection {selection}, {workers} workers", highlight=False)
    outcomes, wall_s = timed(lambda: run_pool(partial(evaluate_policy_episode, config), range(seed, seed + episodes),
                                              workers, lambda o: console.print(o.line(), highlight=False)))
    summary = summarize(outcomes, TASKS[task].stages, wall_s)
    summary.update(task=task, seed=seed, policy=str(run), kind=policy.config.policy, epoch=policy.meta.epoch,
                   selection=selection, head=head, ood=ood or "none", privileged=policy.config.encoder.privileged,
                   engine="in-process", execute_steps=execute_steps or policy.config.execute_steps,
                   temporal_ensemble=temporal_ensemble, max_episode_s=max_episode_s)
    table = Table(title=f"{run}: {episodes} {task} episodes from seed {seed} ({selection}; "
                        f"{summary['episodes_per_hour']:.0f} episodes/hour)")
    for column in ("stage", "reached", "rate", "95 % interval"):
        table.add_column(column)
    for stage, count in summary["stages"].items():
        low, high = wilson_interval(count, episodes)
        table.add_row(stage, f"{count}/{episodes}", f"{count / episodes:.0%}", f"{low:.0%}-{high:.0%}")
    console.print(table)
    if summary["measures_median"]:
        console.print("median over the episodes: " + ", ".join(f"{k} {v:.3f}" for k, v in summary["measures_median"].items()),
                      highlight=False)
    if report is not None:
        report.write_text(json.dumps(summary, indent=2) + "\n")


def bench_policy(
    iterations: Annotated[int, typer.Option(help="rounds: one prediction of each case a round (DDPM-100 every tenth)")] = 50,
    training: Annotated[bool, typer.Option(help="also time a training epoch of each policy")] = True,
    threads: Annotated[int, typer.Option(help="torch threads (the service uses 1)")] = 1,
    config: Annotated[Optional[Path], typer.Option(help="PolicyConfig file (default: the defaults)")] = None,
    json_output: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False,
) -> None:
    """Inference latency at batch 1 (Choice, BC, DP-DDPM100, DP-DDIM10) on one encoder, with ratios;
    training seconds per epoch (Choice vs BC vs DP)."""
    import torch

    from policy_service import bench
    from policy_service.config import PolicyConfig
    from robots import default_spec

    torch.set_num_threads(threads)
    settings = PolicyConfig.load(config) if config else PolicyConfig()
    spec = default_spec()
    rows = bench.latency(spec, settings, iterations=iterations)
    train_rows = bench.training_time(spec, settings) if training else []
    if json_output:
        print(json.dumps({"latency": rows, "training": train_rows}))
        return
    cameras = ", ".join(f"{n} ({k})" for n, k in settings.encoder.cameras.items()) or "none"
    encoder = settings.encoder
    trunk = (f"conv trunk {'-'.join(map(str, encoder.conv_channels))} (strides {'-'.join(map(str, encoder.conv_strides))})"
             if encoder.trunk == "conv" else f"ResNet-18-GN width {encoder.resnet_width}")
    table = Table(title=f"policy inference, batch 1, {threads} torch threads; cameras {cameras} at "
                        f"{encoder.image_size}px, {trunk}; T={settings.horizon}, "
                        f"K={settings.choice.num_proposals} (goal: Choice <= 1.2x BC and <= 1/30 of DP-DDPM100)")
    for column in ("case", "p50 ms", "p90 ms", "x BC", "/ DP-DDPM100", "runs"):
        table.add_column(column)
    for r in rows:
        table.add_row(r["case"], f"{r['p50_ms']:.2f}", f"{r['p90_ms']:.2f}", f"{r['vs_bc']:.2f}",
                      f"1/{1 / r['vs_ddpm100']:.0f}", str(r["iterations"]))
    console.print(table)
    if train_rows:
        table = Table(title=f"training, seconds per epoch of {train_rows[0]['windows']} windows, "
                            f"batch {train_rows[0]['batch_size']} (synthetic data, the robot's camera size)")
        for column in ("policy", "s / epoch", "x BC"):
            table.add_column(column)
        for r in train_rows:
            table.add_row(r["policy"], f"{r['seconds_per_epoch']:.2f}", f"{r['vs_bc']:.2f}")
        console.print(table)


def bench_policy_async(
    policy: Annotated[Optional[Path], typer.Option(help="a policy run or exported directory (default: the shipped "
                                                        "dishwasher Choice Policy)")] = None,
    task: Annotated[str, typer.Option(help="the simulated task whose observations are replayed")] = "dishwasher",
    seed: Annotated[int, typer.Option(help="seed of the episode the observations come from")] = 5000,
    seconds: Annotated[float, typer.Option(min=1.0, help="seconds of observations (20 per second)")] = 20.0,
    driver: Annotated[str, typer.Option(help="who drives the episode the observations come from: 'operator' (the "
                                             "task's scripted operator, as in a demonstration dataset) or 'policy' "
                                             "(the policy itself, synchronously: its replay then favours sync, "
                                             "which re-plans at the very ticks the recording did)")] = "operator",
    rounds: Annotated[int, typer.Option(min=1, help="passes of each mode, taking turns")] = 2,
    lead_steps: Annotated[int, typer.Option(min=1, help="async: ticks ahead that the next chunk is requested")] = 2,
    blend_steps: Annotated[int, typer.Option(min=0, help="async: ticks a splice is blended over")] = 3,
    threads: Annotated[int, typer.Option(min=1, help="torch threads (the service uses 1)")] = 1,
    json_output: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False,
) -> None:
    """Inference in the tick (sync) against inference that overlaps execution (async), on the same
    observations replayed in real time with real inference: the largest joint-target step at chunk
    boundaries, and how late each step goes out after the time it was planned for."""
    import torch

    from episodes.cli_demo import SHIPPED_POLICIES
    from episodes.policy_driver import episode_observations
    from policy_service import bench
    from policy_service.checkpoint import CheckpointError
    from policy_service.policy import Policy
    from robots import default_spec
    from services.cli_common import fail
    from sim_service.tasks import TASKS

    torch.set_num_threads(threads)
    if task not in TASKS:
        fail(f"--task {task!r}: choose from {', '.join(TASKS)}")
    if driver not in ("operator", "policy"):
        fail(f"--driver {driver!r}: choose operator or policy")
    run = policy or SHIPPED_POLICIES.get(task)
    if run is None:
        fail(f"--policy: no shipped policy for {task}; name one")
    try:
        loaded = Policy.load(run)
    except (CheckpointError, OSError, ValueError) as error:
        fail(f"--policy {run}: {error}")
    if loaded.config.temporal_ensemble is not None:
        fail(f"--policy {run} ensembles every tick's chunk: it has nothing to overlap")
    observations = episode_observations(loaded, task, seed, seconds, driven_by_policy=driver == "policy")
    rows = bench.overlap(loaded, default_spec(), observations, lead_steps=lead_steps, blend_steps=blend_steps,
                         rounds=rounds)
    if json_output:
        print(json.dumps(rows))
        return
    config = loaded.config
    table = Table(title=f"{run.name}: {len(observations)} observations of {task} seed {seed} (driven by the {driver}) "
                        f"replayed at 20 Hz, "
                        f"{rounds} passes per mode; T={config.horizon}, N={config.execute_steps}; async: lead "
                        f"{lead_steps}, blend {blend_steps}; step: largest joint-target change in a tick; kink: largest "
                        f"change of that change (the jump between plans); async boundary: the splice and its blend")
    for column in ("inference", "chunks", "boundary ticks", "max step at boundary mrad", "p50 at boundary mrad",
                   "x sync", "max kink at boundary mrad", "x sync ", "max step inside chunks mrad", "step lateness p50 / p90 ms", "inference p50 ms",
                   "overruns", "missed ticks", "late chunks dropped", "held ticks"):
        table.add_column(column)
    for r in rows:
        table.add_row(r["mode"], str(r["chunks"]), str(r["boundary_ticks"]), f"{r['boundary_step_max_rad'] * 1e3:.1f}",
                      f"{r['boundary_step_p50_rad'] * 1e3:.1f}", f"{r['boundary_max_vs_sync']:.2f}",
                      f"{r['boundary_kink_max_rad'] * 1e3:.1f}", f"{r['boundary_kink_vs_sync']:.2f}",
                      f"{r['inside_step_max_rad'] * 1e3:.1f}", f"{r['lag_p50_ms']:.0f} / {r['lag_p90_ms']:.0f}",
                      f"{r['inference_p50_ms']:.1f}", str(r["overruns"]), str(r["missed_ticks"]),
                      str(r["dropped_late"]), str(r["held_ticks"]))
    console.print(table)


def bench_choice_heads(
    proposals: Annotated[int, typer.Option(help="K")] = 5,
    min_win_share: Annotated[float, typer.Option(help="heads that won less than this share count as dead")] = 0.05,
    threads: Annotated[int, typer.Option(help="torch threads")] = 1,
    json_output: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False,
) -> None:
    """Hard against relaxed winner-takes-all on two equally likely modes: dead heads, mode coverage, and
    where the executed chunk lands with every head selectable and with dead heads masked."""
    import torch

    from policy_service import bench
    from robots import default_spec

    torch.set_num_threads(threads)
    rows = bench.head_usage(default_spec(), proposals=proposals, min_win_share=min_win_share)
    if json_output:
        print(json.dumps(rows))
        return
    table = Table(title=f"Choice, K={proposals}, two equally likely modes +-d (synthetic, proprioception only); "
                        f"distances RMS in units of d; dead: won < {min_win_share:g} of the last epoch")
    for column in ("WTA epsilon", "win share per head", "dead heads", "best proposal to the farther mode",
                   "executed to nearest mode", "executed on a mode", "dead masked: to mode", "dead masked: on a mode"):
        table.add_column(column)
    for r in rows:
        table.add_row(f"{r['wta_epsilon']:g}", " ".join(f"{w:.2f}" for w in r["win_share"]), str(r["dead_heads"]),
                      f"{r['worst_mode_coverage_d']:.2f}", f"{r['executed_to_mode_d']:.2f}",
                      f"{r['executed_on_a_mode']:.0%}", f"{r['masked_executed_to_mode_d']:.2f}",
                      f"{r['masked_executed_on_a_mode']:.0%}")
    console.print(table)


def register(app: typer.Typer, bench_app: typer.Typer) -> None:
    app.command("train")(train_command)
    register_rollout(policy_app)
    app.add_typer(policy_app, name="policy")
    bench_app.command("policy")(bench_policy)
    bench_app.command("policy-async")(bench_policy_async)
    bench_app.command("choice-heads")(bench_choice_heads)
