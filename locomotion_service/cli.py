"""``chorus locomotion``: train the walking policy (PPO on CPU MuJoCo) and evaluate a run."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

locomotion_app = typer.Typer(help="The RL locomotion policy: training and evaluation.", no_args_is_help=True)


@locomotion_app.command()
def train(
    out: Annotated[Path, typer.Option("--out", help="the run directory (checkpoints, progress, policy/)")],
    config: Annotated[Optional[Path], typer.Option(help="JSON or YAML with TrainConfig fields to override")] = None,
    minutes: Annotated[Optional[float], typer.Option(help="stop after this much wall time")] = None,
    seed: Annotated[Optional[int], typer.Option(help="the run's seed (a new run only)")] = None,
    resume: Annotated[bool, typer.Option(help="continue the run in --out from its last checkpoint")] = False,
) -> None:
    """Train (or resume) a run; writes a checkpoint every few iterations and policy/ for the service."""
    import sim_service  # noqa: F401  (MUJOCO_GL before MuJoCo)
    from locomotion_service.training.config import TrainConfig
    from locomotion_service.training.train import train as run_training

    if resume and (config is not None or seed is not None):
        raise typer.BadParameter("--resume uses the run's own config and seed")
    cfg = TrainConfig.load(config) if config else TrainConfig()
    if seed is not None:
        cfg.seed = seed
    try:
        run_training(out, None if resume else cfg, minutes=minutes, resume=resume, log=typer.echo)
    except (FileExistsError, FileNotFoundError) as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(1)
    typer.echo(f"policy written to {out / 'policy'}")


def evaluate(policy_dir: Path, seconds: float = 60.0, grid_seconds: float = 4.0, seed: int = 0) -> dict:
    """Tracking RMSE per command over a small grid (after 1 s of settling) and falls per minute over a
    random-command run, in the training environment without pushes, with the EXPORTED policy (numpy)."""
    import numpy as np

    from locomotion_service.policy import load_policy
    from locomotion_service.training.config import TrainConfig
    from locomotion_service.training.env import BatchedEnv

    policy = load_policy(policy_dir)
    cfg = TrainConfig()
    grid = [(0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 1.0), (-0.3, 0.0, 0.0, 1.0),
            (0.0, 0.2, 0.0, 1.0), (0.0, 0.0, 0.5, 1.0)]
    env_cfg = cfg.env
    env_cfg.num_envs, env_cfg.threads, env_cfg.push_force_n = len(grid), 1, 0.0
    env_cfg.command_resample_s, env_cfg.episode_s = 1e9, 1e9
    env_cfg.mass_scale_range, env_cfg.friction_range = (1.0, 1.0), (1.0, 1.0)
    env = BatchedEnv(env_cfg, cfg.reward, seed=seed)
    obs = env.reset()
    env.command[:] = np.array(grid)
    act = lambda o: np.stack([policy(x) for x in o])  # noqa: E731
    steps = int(grid_seconds / env_cfg.control_dt)
    errors = [[] for _ in grid]
    fell = np.zeros(len(grid), dtype=bool)
    for t in range(steps):
        obs, _, terminated, _, info = env.step(act(obs))
        env.command[:] = np.array(grid)  # a reset resamples: hold the grid
        fell |= terminated
        if t * env_cfg.control_dt >= 1.0:
            for i, (vx, vy, yaw, move) in enumerate(grid):
                errors[i].append([info["lin_vel"][i, 0] - vx * move, info["lin_vel"][i, 1] - vy * move,
                                  info["yaw_rate"][i] - yaw * move])
    rows = []
    for i, command in enumerate(grid):
        e = np.array(errors[i])
        rows.append({"command": command, "rmse_vx": float(np.sqrt(np.mean(e[:, 0] ** 2))),
                     "rmse_vy": float(np.sqrt(np.mean(e[:, 1] ** 2))), "rmse_yaw": float(np.sqrt(np.mean(e[:, 2] ** 2))),
                     "fell": bool(fell[i])})
    env.close()
    # random commands (resampled every 4 s, 10% stand) with the training pushes off
    cfg = TrainConfig()
    cfg.env.num_envs, cfg.env.threads, cfg.env.push_force_n = 4, 1, 0.0
    env = BatchedEnv(cfg.env, cfg.reward, seed=seed + 1)
    obs = env.reset()
    falls = 0
    steps = int(seconds / cfg.env.control_dt / cfg.env.num_envs)
    for _ in range(steps):
        obs, _, terminated, _, _ = env.step(act(obs))
        falls += int(terminated.sum())
    env.close()
    minutes = steps * cfg.env.num_envs * cfg.env.control_dt / 60
    return {"grid": rows, "falls": falls, "minutes": minutes, "falls_per_minute": falls / minutes}


@locomotion_app.command("eval")
def eval_command(
    run: Annotated[Path, typer.Argument(help="a run directory (its policy/) or an exported policy directory")],
    seconds: Annotated[float, typer.Option(help="robot-seconds of random commands for the falls count")] = 60.0,
) -> None:
    """Velocity-tracking RMSE over a command grid and falls per minute, as a table (see evaluate)."""
    import sim_service  # noqa: F401

    policy_dir = run / "policy" if (run / "policy").is_dir() else run
    result = evaluate(policy_dir, seconds=seconds)
    typer.echo(f"{'vx':>5} {'vy':>5} {'yaw':>5} {'move':>4} | {'rmse vx':>8} {'rmse vy':>8} {'rmse yaw':>8} | fell")
    for row in result["grid"]:
        vx, vy, yaw, move = row["command"]
        typer.echo(f"{vx:5.2f} {vy:5.2f} {yaw:5.2f} {int(move):4d} | {row['rmse_vx']:8.3f} {row['rmse_vy']:8.3f} "
                   f"{row['rmse_yaw']:8.3f} | {'yes' if row['fell'] else 'no'}")
    typer.echo(f"random commands: {result['falls']} falls in {result['minutes']:.1f} min "
               f"({result['falls_per_minute']:.2f} per minute)")
    typer.echo("not yet: largest push survived, stand drift, 1 ms explicit-PD sim-to-sim check")


def register(app: typer.Typer) -> None:
    app.add_typer(locomotion_app, name="locomotion")
