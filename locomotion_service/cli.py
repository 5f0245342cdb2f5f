"""``chorus locomotion``: train the walking policy (PPO on CPU MuJoCo), evaluate it, plot its learning curve."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

locomotion_app = typer.Typer(help="The RL locomotion policy: training, evaluation, learning curve.", no_args_is_help=True)


@locomotion_app.command()
def train(
    out: Annotated[Path, typer.Option("--out", help="the run directory (checkpoints, progress, policy/)")],
    config: Annotated[Optional[Path], typer.Option(help="JSON or YAML with TrainConfig fields to override (with "
                                                        "--resume: a new stage of the run from its last checkpoint)")] = None,
    minutes: Annotated[Optional[float], typer.Option(help="stop after this much wall time")] = None,
    iterations: Annotated[Optional[int], typer.Option(help="stop at this iteration (counted from the run's start)")] = None,
    seed: Annotated[Optional[int], typer.Option(help="the run's seed (a new run only)")] = None,
    resume: Annotated[bool, typer.Option(help="continue the run in --out from its last checkpoint")] = False,
) -> None:
    """Train (or resume) a run; writes a checkpoint every few iterations and policy/ for the service."""
    import sim_service  # noqa: F401  (MUJOCO_GL before MuJoCo)
    from locomotion_service.training.config import TrainConfig
    from locomotion_service.training.train import train as run_training

    from locomotion_service.training.config import read_overrides

    if resume and seed is not None:
        raise typer.BadParameter("--resume keeps the run's seed")
    cfg = TrainConfig.load(config) if config and not resume else TrainConfig()
    if seed is not None:
        cfg.seed = seed
    overrides = read_overrides(config) if config and resume else None
    try:
        run_training(out, None if resume else cfg, minutes=minutes, iterations=iterations, resume=resume,
                     overrides=overrides, log=typer.echo)
    except (FileExistsError, FileNotFoundError) as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(1)
    typer.echo(f"policy written to {out / 'policy'}")


@locomotion_app.command("eval")
def eval_command(
    run: Annotated[Path, typer.Argument(help="a run directory (its policy/) or an exported policy directory")],
    minutes: Annotated[float, typer.Option(help="robot-minutes of random commands for the falls count")] = 10.0,
    out: Annotated[Optional[Path], typer.Option(help="write the result as JSON here (default: RUN/eval.json)")] = None,
) -> None:
    """Tracking RMSE over a command grid, largest push, stand drift (training simulator, the 1 ms
    explicit-PD sim-to-sim check and the stack's own simulator), falls per minute over random commands,
    export against training."""
    import json

    import sim_service  # noqa: F401
    from locomotion_service.training.evaluate import evaluate
    from locomotion_service.training.report import format_evaluation

    policy_dir = run / "policy" if (run / "policy").is_dir() else run
    result = evaluate(policy_dir, run=run if policy_dir != run else None, minutes=minutes,
                      log=lambda line: typer.echo(line, err=True))
    typer.echo(format_evaluation(result))
    path = out or run / "eval.json"
    path.write_text(json.dumps(result, indent=1) + "\n")
    typer.echo(f"written to {path}")


@locomotion_app.command()
def plot(
    run: Annotated[Path, typer.Argument(help="a run directory (its progress.jsonl)")],
    out: Annotated[Optional[Path], typer.Option(help="the PNG to write (default: learning_curve.png in the run)")] = None,
) -> None:
    """The learning curve of a run (episode length and velocity tracking against training time and
    samples) as a PNG, and the run's throughput."""
    import numpy as np

    from locomotion_service.training.report import plot_learning_curve

    rows = plot_learning_curve(run / "progress.jsonl", out or run / "learning_curve.png")
    rate = np.array([r["samples_per_s"] for r in rows])
    last = rows[-1]
    typer.echo(f"{last['iteration']} iterations, {last['samples'] / 1e6:.2f} M samples in {last['time_s'] / 60:.1f} min "
               f"of training; whole-loop samples/s per iteration: median {np.median(rate):.0f}, "
               f"best {rate.max():.0f} (the machine's load varies)")
    typer.echo(f"written to {out}")


def bench_locomotion(
    policy: Annotated[Optional[Path], typer.Option(help="an exported policy (default: an untrained one of the "
                                                       "training configuration's size)")] = None,
    iterations: Annotated[int, typer.Option(help="training iterations timed (after one warm-up)")] = 5,
    json_output: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False,
) -> None:
    """Inference per 100 Hz tick (observation + policy, batch 1) and training samples/s (default config)."""
    import json
    import tempfile

    import sim_service  # noqa: F401
    from locomotion_service import bench
    from locomotion_service.policy import load_policy

    with tempfile.TemporaryDirectory() as scratch:
        net = load_policy(policy) if policy else bench.default_size_policy(Path(scratch))
        tick = bench.inference(net)
    training = bench.training_throughput(iterations)
    if json_output:
        typer.echo(json.dumps({"inference": tick, "training": training}))
        return
    typer.echo(f"inference per tick (observation + policy, numpy, batch 1, {tick['ticks']} ticks): "
               f"p50 {tick['p50_ms']:.3f} ms, p99 {tick['p99_ms']:.3f} ms (goal <= 0.3 ms)")
    typer.echo(f"training, {training['envs']} envs x {training['horizon']} steps, {training['epochs']} epochs x "
               f"{training['minibatches']} minibatches, {iterations} iterations: {training['samples_per_s']:.0f} "
               f"samples/s for the whole loop (rollout alone {training['rollout_samples_per_s']:.0f}, update alone "
               f"{training['update_samples_per_s']:.0f}); physics alone {training['physics_steps_per_s']:.0f} policy steps/s")


def register(app: typer.Typer, bench_app: typer.Typer) -> None:
    app.add_typer(locomotion_app, name="locomotion")
    bench_app.command("locomotion")(bench_locomotion)
