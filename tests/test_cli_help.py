"""The CLI describes itself: every command and option has help, `chorus --version` says the package's
version, and output off a terminal is wide enough that keys and table headers are not cut."""

import os
import subprocess
import sys
from importlib.metadata import version

import typer

from cli.app import app
from tests.conftest import ROOT, chorus


def _undescribed(command, path: str) -> list[str]:
    if hasattr(command, "commands"):
        return [name for sub_name, sub in command.commands.items() for name in _undescribed(sub, f"{path} {sub_name}")]
    missing = [] if command.help else [f"{path} (the command)"]
    return missing + [f"{path} {p.opts[0]}" for p in command.params
                      if p.param_type_name == "option" and p.name != "help" and not p.help]


def test_every_command_and_option_has_help():
    assert _undescribed(typer.main.get_command(app), "chorus") == []


def test_version_is_the_packages():
    ran = chorus("--version")
    assert ran.returncode == 0 and ran.stdout.strip() == f"chorus {version('chorus')}"


def test_off_a_terminal_the_console_is_wide_unless_columns_says_otherwise():
    probe = [sys.executable, "-c", "from services.cli_common import console; print(console.width)"]
    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}
    piped = subprocess.run(probe, capture_output=True, text=True, cwd=ROOT, env=env)
    assert piped.stdout.strip() == "200", piped.stderr
    narrow = subprocess.run(probe, capture_output=True, text=True, cwd=ROOT, env={**env, "COLUMNS": "100"})
    assert narrow.stdout.strip() == "100", narrow.stderr
