"""``chorus bench wbc``: the controller's IK cost per tick and its 100 Hz loop under load."""

from __future__ import annotations

import json
from typing import Annotated, Optional

import typer
from rich.table import Table


def bench_wbc(
    samples: Annotated[int, typer.Option(help="IK ticks per case")] = 500,
    seconds: Annotated[float, typer.Option(help="how long the controller loop runs against the simulator")] = 20.0,
    endpoint: Annotated[Optional[str], typer.Option(
        help="where the loop benchmark's own router listens (default: a free loopback port)")] = None,
    json_output: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False,
) -> None:
    """IK time per tick for both arms (p50/p99), and the controller loop's period error, tracking moving targets."""
    from services.bus import EndpointInUse
    from services.cli_common import console, fail
    from wbc_service.bench_ik import run_benchmark as bench_ik
    from wbc_service.bench_loop import run_benchmark as bench_loop

    ik_rows = bench_ik(samples=samples)
    try:
        loop = bench_loop(seconds=seconds, endpoint=endpoint)
    except EndpointInUse as error:
        fail(str(error))
    if json_output:
        print(json.dumps({"ik": ik_rows, "loop": loop}))
        return
    table = Table(title=f"IK per control tick, both arms, {samples} ticks a case (goal: p99 < 2 ms)")
    for column in ("case", "p50 ms", "p99 ms", "max ms", "mean pink steps"):
        table.add_column(column)
    for row in ik_rows:
        table.add_row(row["case"], f"{row['p50_ms']:.2f}", f"{row['p99_ms']:.2f}", f"{row['max_ms']:.2f}",
                      f"{row['mean_iterations']:.2f}")
    console.print(table)
    table = Table(title=f"controller loop at {loop['target_hz']:g} Hz, {seconds:g} s against the simulator, arms tracking")
    for column in ("measured Hz", "period error mean µs", "p99 µs", "overruns", "missed ticks", "work mean µs", "work max µs"):
        table.add_column(column)
    table.add_row(f"{loop['measured_hz']:.1f}", f"{loop['period_error_mean_us']:.0f}", f"{loop['period_error_p99_us']:.0f}",
                  str(loop["overruns"]), str(loop["missed_ticks"]), f"{loop['work_mean_us']:.0f}", f"{loop['work_max_us']:.0f}")
    console.print(table)


def register(bench_app: typer.Typer) -> None:
    bench_app.command("wbc")(bench_wbc)
