"""The ``chorus`` command: the runtime's verbs (``services.cli``, ``services.cli_data``) and each domain's
(simulator, controller, teleop, locomotion, policies, episodes, the Rerun view), each added by its module's ``register``."""

from __future__ import annotations

from typing import Annotated, Optional

import typer

from episodes.cli_collect import register as register_collect
from episodes.cli_demo import register as register_demo
from episodes.cli_eval import register as register_eval
from locomotion_service.cli import register as register_locomotion
from policy_service.cli import register as register_policy
from services.cli import register as register_runtime
from services.cli_data import register as register_data
from sim_service.cli import register as register_sim
from teleop_service.cli import register as register_teleop
from view.cli import register as register_view
from wbc_service.cli import register as register_wbc

app = typer.Typer(help="``chorus``: start services across machines, look at what runs, and debug streams.",
                  no_args_is_help=True, add_completion=False)
bench_app = typer.Typer(help="Benchmarks; each prints a table, with the ratio against its peer where there is one.")
app.add_typer(bench_app, name="bench")


def _version(shown: bool) -> None:
    if shown:
        from importlib.metadata import version

        typer.echo(f"chorus {version('chorus')}")
        raise typer.Exit()


@app.callback()
def main(version: Annotated[Optional[bool], typer.Option(
        "--version", callback=_version, is_eager=True, help="print the version and exit")] = None) -> None:
    pass


# The order of the help's commands.
register_runtime(app, bench_app)
register_sim(app, bench_app)
register_wbc(bench_app)
register_teleop(app, bench_app)
register_collect(app)
register_demo(app)
register_locomotion(app, bench_app)
register_policy(app, bench_app)
register_eval(app)
register_view(app)
register_data(app)  # record, replay, export, data; bench recorder/dataset
