"""``chorus eval GRID``: an evaluation grid (episodes/grid.py) played in a pool of processes or on a Ray
cluster, resumable, with a summary table in the paper's layout and rollout videos."""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.table import Table

from services.cli_common import console, fail, interrupt

RESULTS_DIR = Path("docs/results/grids")


def eval_command(
    grid_file: Annotated[Path, typer.Argument(help="a grid file (YAML): task, policies, conditions, seeds")],
    results: Annotated[Optional[Path], typer.Option(
        help="JSON-lines results file, appended to and resumed from (default: docs/results/grids/<grid>.jsonl)")] = None,
    workers: Annotated[int, typer.Option(min=1, help="episodes run in this many processes (with --ray local: "
                                                   "the local Ray instance's CPUs)")] = 1,
    ray: Annotated[Optional[str], typer.Option(
        "--ray", metavar="ADDRESS", help="run the episodes as tasks on a Ray cluster: ray://HOST:PORT, HOST:PORT "
                                         "(its GCS), auto (the cluster this machine belongs to), or local (a Ray "
                                         "instance started here); every node needs chorus installed")] = None,
    videos: Annotated[Optional[int], typer.Option(
        min=0, help="record the first N episodes of each cell as MP4s (head camera beside a third-person view) "
                    "into <results>_videos/ (default: the grid's videos)")] = None,
    summary_only: Annotated[bool, typer.Option("--summary-only", help="play nothing; the table of the results so far")] = False,
    json_output: Annotated[bool, typer.Option("--json", help="the summary as JSON")] = False,
    plot: Annotated[Optional[Path], typer.Option(
        help="also draw the results into this directory: stages.png (bars with 95 % intervals) and, per Choice "
             "cell that selects by score, the proposal executed at each re-plan of its first episode")] = None,
) -> None:
    """Play every policy x condition x seed of the grid not yet in its results file, then the summary:
    stages reached per cell, x / N with a 95 % interval."""
    from episodes.grid import GridConfig, cells, read_results, run, summarize
    from episodes.grid_ray import RayUnavailable
    from schemas.config_files import ConfigError, load_yaml_model

    try:
        grid = load_yaml_model(GridConfig, grid_file)
    except ConfigError as error:
        fail(str(error).replace("\n", "; "))
    try:
        grid_cells = cells(grid)
    except ValueError as error:
        fail(f"{grid_file}: {error}")
    results = results or RESULTS_DIR / f"{grid_file.stem}.jsonl"
    done, unreadable = read_results(results)
    if unreadable:
        console.print(f"{results}: {unreadable} unreadable lines ignored (cut by a kill?); those episodes play again",
                      highlight=False)
    if not summary_only:
        todo = grid.episodes * sum(c.config is not None for c in grid_cells)
        where = f"on Ray at {ray}" if ray is not None else f"{workers} workers"
        console.print(f"chorus eval: {grid_file} → {results}: {len(grid_cells)} cells, {len(done)} of {todo} episodes "
                      f"already played, {where}", highlight=False)
        signal.signal(signal.SIGTERM, interrupt)
        try:
            wall_s = run(grid, grid_cells, done, results, workers,
                         lambda cell, o: console.print(f"{cell.policy} / {cell.condition}: {o.line()}", highlight=False),
                         videos=videos, ray_address=ray)
        except RayUnavailable as error:
            fail(str(error))
        except KeyboardInterrupt:
            fail(f"interrupted; every episode that ended is in {results}, and the grid resumes from there", code=130)
        before, (done, _) = len(done), read_results(results)
        played = len(done) - before
        if played and wall_s:
            console.print(f"{played} episodes in {wall_s:.0f} s: {3600 * played / wall_s:.0f} episodes/hour", highlight=False)
    rows = summarize(grid, grid_cells, done)
    if plot is not None:
        from episodes.grid_plots import plot_grid

        try:
            written = plot_grid(grid_cells, rows, done, plot, f"{grid_file.stem}: stages reached")
        except ValueError as error:
            fail(f"--plot: {error}")
        console.print("drawn: " + ", ".join(str(p) for p in written), highlight=False)
    if json_output:
        print(json.dumps(rows))
        return
    console.print(summary_table(grid_file, rows))


def summary_table(grid_file: Path, rows: list[dict]) -> Table:
    from policy_service.cli import wilson_interval

    stages = list(rows[0]["stages"]) if rows else []
    table = Table(title=f"{grid_file.stem}: stages reached (x / N, 95 % interval)")
    for column in ("policy", "condition", *stages):
        table.add_column(column)
    for row in rows:
        if row["skipped"]:
            table.add_row(row["policy"], row["condition"], f"not applicable ({row['skipped']})", *[""] * (len(stages) - 1))
            continue
        n = row["episodes"]
        cells = []
        for stage in stages:
            low, high = wilson_interval(row["stages"][stage], n)
            cells.append(f"{row['stages'][stage]}/{n} ({low:.0%}-{high:.0%})" if n else "-")
        condition = row["condition"] + (f" (head {row['head']})" if row["head"] is not None and
                                        not row["condition"].endswith(str(row["head"])) else "")
        condition += "" if n == row["of"] else f" ({n} of {row['of']} played)"
        table.add_row(row["policy"], condition, *cells)
    return table


def figures_command(
    figures_file: Annotated[Path, typer.Argument(help="a figures file (YAML), e.g. docs/figures.yaml")],
    images: Annotated[Optional[Path], typer.Option(
        help="where the PNGs go (default: images/ beside the figures file)")] = None,
) -> None:
    """Draw the figures of committed evaluation reports (stage success with 95 % intervals, and the
    proposal executed at each re-plan of one episode), without playing any episode."""
    from episodes.figures import FiguresFile, draw
    from schemas.config_files import ConfigError, load_yaml_model

    try:
        figures = load_yaml_model(FiguresFile, figures_file)
    except ConfigError as error:
        fail(str(error).replace("\n", "; "))
    try:
        written = draw(figures, figures_file.parent, images or figures_file.parent / "images")
    except ValueError as error:
        fail(f"{figures_file}: {error}")
    console.print("drawn: " + ", ".join(str(p) for p in written), highlight=False)


def register(app: typer.Typer) -> None:
    app.command("eval")(eval_command)
    app.command("figures")(figures_command)
