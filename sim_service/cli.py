"""``chorus sim``: pictures and videos of the simulated scenes, and MuJoCo's viewer."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

import sim_service  # noqa: F401  (MUJOCO_GL before MuJoCo)

sim_app = typer.Typer(help="The simulator: render scenes, open the viewer, measure its speed.", no_args_is_help=True)
TASK_CHOICES = ("dishwasher", "wiping", "reach", "none")


def _simulation(task: str, seed: int, out_of_distribution: bool, kinematic_base: bool = False):
    from robots import DEFAULT_SPEC_PATH, default_spec
    from sim_service.simulation import Simulation
    from sim_service.tasks import TASKS

    if task not in TASK_CHOICES:
        raise typer.BadParameter(f"unknown task {task!r}; choose from {', '.join(TASK_CHOICES)}", param_hint="--task")
    spec = default_spec()
    task_object = TASKS[task](spec, out_of_distribution) if task != "none" else None
    variant = task_object.variant if task_object else "shelf"
    sim = Simulation(spec, DEFAULT_SPEC_PATH, variant, task_object, kinematic_base=kinematic_base)
    sim.reset(seed)
    return sim


@sim_app.command()
def render(
    out: Annotated[Path, typer.Argument(help="a .png picture, or a .mp4 video with --seconds")],
    task: Annotated[str, typer.Option(help="dishwasher, wiping or none")] = "dishwasher",
    camera: Annotated[str, typer.Option(help="overview, third_person, head_camera, left_wrist_camera, ...")] = "overview",
    width: Annotated[int, typer.Option(help="image width (pixels, 16-4096)")] = 640,
    height: Annotated[int, typer.Option(help="image height (pixels, 16-4096)")] = 480,
    seed: Annotated[int, typer.Option(help="the scene's seed (where the plate, eraser or ink are)")] = 0,
    seconds: Annotated[float, typer.Option(help="simulate this long (the robot holds its default pose)")] = 0.0,
    fps: Annotated[int, typer.Option(min=1, max=120, help="--seconds: video frames per second")] = 20,
    ood: Annotated[bool, typer.Option(help="out-of-distribution scene variation")] = False,
) -> None:
    """Write a picture or a video of a scene from any camera."""
    from sim_service.media import write_mp4, write_png

    suffix = out.suffix.lower()
    if suffix not in (".png", ".mp4"):
        raise typer.BadParameter(f"{out}: write a .png or an .mp4", param_hint="OUT")
    if suffix == ".mp4" and seconds <= 0:
        raise typer.BadParameter("a video needs --seconds > 0", param_hint="--seconds")
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise typer.BadParameter(f"{width}x{height}: each side must be within 16..4096", param_hint="--width/--height")
    sim = _simulation(task, seed, ood)
    try:
        if suffix == ".png":
            for _ in range(int(round(seconds / sim.control_dt))):
                sim.step()
            write_png(out, sim.render_view(camera, width, height))
        else:
            every = max(1, int(round(1.0 / (fps * sim.control_dt))))
            frames = []
            for tick in range(int(round(seconds / sim.control_dt))):
                if tick % every == 0:
                    frames.append(sim.render_view(camera, width, height))
                sim.step()
            write_mp4(out, frames, fps)
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="--camera") from None
    finally:
        sim.close()
    typer.echo(f"wrote {out}")


@sim_app.command()
def view(task: Annotated[str, typer.Option(help="dishwasher, wiping or none")] = "dishwasher",
         seed: Annotated[int, typer.Option(help="the scene's seed")] = 0) -> None:
    """MuJoCo's interactive viewer on a scene (needs a display)."""
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        typer.echo("error: no display (DISPLAY is unset); use `chorus sim render` for pictures and videos", err=True)
        raise typer.Exit(2)
    import mujoco.viewer

    sim = _simulation(task, seed, False)
    mujoco.viewer.launch(sim.model, sim.data)


def bench_sim(
    seconds: Annotated[float, typer.Option(help="simulated seconds per measurement")] = 10.0,
    json_output: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False,
) -> None:
    """Real-time factor of physics alone, with state publishing, and with the cameras (128x128, 20 Hz)."""
    import json

    from rich.table import Table

    from services.cli_common import console
    from sim_service.bench import run_benchmark

    rows = run_benchmark(seconds)
    if json_output:
        print(json.dumps(rows))
        return
    table = Table(title=f"simulator speed, {seconds:g} simulated seconds each (>= 1.0 keeps up with real time)")
    for column in ("task", "what runs", "real-time factor"):
        table.add_column(column)
    what = {"physics": "physics (500 Hz)", "state": "+ RobotState at 100 Hz",
            "scene": "+ the scene's poses at 100 Hz (a listener on sim/scene)",
            "cameras": "+ head RGB-D and 2 wrist RGB, 128x128 at 20 Hz (no scene)"}
    for row in rows:
        table.add_row(row["task"], what[row["mode"]], f"{row['real_time_factor']:.2f}")
    console.print(table)


def register(app: typer.Typer, bench_app: typer.Typer) -> None:
    app.add_typer(sim_app, name="sim")
    bench_app.command("sim")(bench_sim)
