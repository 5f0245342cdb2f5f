"""The supervisor's restarts and warm standbys, with stand-in service processes that speak the runner's
protocol (tests/protocol_runner.py) and run nothing else; test_standby.py does it with real services."""

import os
import signal
import sys
from pathlib import Path

import psutil
import pytest

from services.manifest import load_manifest
from services.supervisor import MAX_STANDBY_FAILURES, Supervisor
from tests.conftest import free_port, wait_for, write_manifest

RUNNER = (sys.executable, str(Path(__file__).with_name("protocol_runner.py")))


def supervisor(tmp_path: Path, standby: bool | None, entry: dict | None = None) -> Supervisor:
    path = write_manifest(tmp_path / "m.yaml", f"tcp/127.0.0.1:{free_port()}",
                          [{"name": "svc", "kind": "signal_generator", **(entry or {})}])
    return Supervisor(load_manifest(path), "local", log_dir=tmp_path / "logs", standby=standby, runner=RUNNER)


def polled(sup: Supervisor, predicate, what: str):
    def check():
        sup.poll()
        return predicate(sup.children[0])
    return wait_for(check, 30, interval=0.02, what=what)


def gone(pid: int) -> bool:
    return not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE


def test_backoff_restarts_at_once_then_doubles(tmp_path):
    sup = supervisor(tmp_path, standby=False)
    assert [sup.backoff_s(n) for n in (1, 2, 3, 4, 10)] == [0.0, 0.5, 1.0, 2.0, 10.0]


def test_a_killed_service_without_standby_is_restarted_cold(tmp_path):
    sup = supervisor(tmp_path, standby=False)
    sup.start()
    try:
        child = sup.children[0]
        polled(sup, lambda c: c.live, "the service to be live")
        assert child.standby_state == "off" and child.standby is None
        first = child.pid
        os.kill(first, signal.SIGKILL)
        polled(sup, lambda c: c.live and c.pid != first, "the restarted service")
        assert (child.restarts, child.warm_restarts, child.last_exit_code) == (1, 0, -9)
        assert any("restarted (restart 1) cold" in e for e in child.events)
    finally:
        sup.stop()


def test_the_warm_standby_takes_over_and_another_starts_behind_it(tmp_path):
    sup = supervisor(tmp_path, standby=True)
    sup.start()
    try:
        child = sup.children[0]
        polled(sup, lambda c: c.standby_state == "ready", "the standby to be ready")
        active, standby = child.pid, child.standby.process.pid
        assert psutil.Process(standby).ppid() == os.getpid()
        os.kill(active, signal.SIGKILL)
        polled(sup, lambda c: c.pid != active, "the take-over")
        assert child.pid == standby  # the same process: imported already, it only had to open its session
        assert (child.restarts, child.warm_restarts) == (1, 1)
        polled(sup, lambda c: c.live and c.standby_state == "ready", "the taken-over service live, a new standby ready")
        assert child.standby.process.pid not in (active, standby)
        assert any("restarted (restart 1) by its warm standby" in e for e in child.events)
        behind = child.standby.process.pid
    finally:
        sup.stop()
    assert gone(standby) and gone(behind)  # the stop ends the standby too
    assert child.standby_state == "none" and child.state == "stopped"


def test_standbys_that_die_before_they_are_ready_are_replaced_then_given_up(tmp_path, monkeypatch):
    monkeypatch.setenv("CHORUS_TEST_STANDBY_EXIT", "3")
    sup = supervisor(tmp_path, standby=True)
    sup.start()
    try:
        lines = []

        def given_up(child):
            lines.extend(sup.poll())
            return child.standby_failures >= MAX_STANDBY_FAILURES and child.standby is None

        wait_for(lambda: given_up(sup.children[0]), 30, interval=0.02, what="the standbys to be given up")
        assert lines.count("svc standby exited with code 3; starting another") == MAX_STANDBY_FAILURES - 1
        assert lines[-1] == "svc standby exited with code 3; no more standbys for it (see its log)"
        for _ in range(20):
            sup.poll()
        assert sup.children[0].standby is None and sup.children[0].state == "running"
        # Without a standby a restart is cold, as before.
        active = sup.children[0].pid
        os.kill(active, signal.SIGKILL)
        polled(sup, lambda c: c.live and c.pid != active, "the cold restart")
        assert sup.children[0].warm_restarts == 0
    finally:
        sup.stop()


def test_a_service_that_is_not_restarted_takes_its_standby_with_it(tmp_path, monkeypatch):
    done = tmp_path / "done"
    monkeypatch.setenv("CHORUS_TEST_DONE", str(done))
    sup = supervisor(tmp_path, standby=True)  # restart on-failure: an exit with code 0 is the end
    sup.start()
    try:
        polled(sup, lambda c: c.standby_state == "ready", "the standby to be ready")
        standby = sup.children[0].standby.process.pid
        done.touch()
        polled(sup, lambda c: c.state == "exited", "the service to finish")
        assert gone(standby) and sup.children[0].standby is None
        assert sup.children[0].events[-1] == "svc exited with code 0; policy on-failure: not restarting"
    finally:
        sup.stop()


@pytest.mark.parametrize("entry, manifest_default, expected", [
    ({}, False, "off"), ({}, True, "none"), ({"standby": False}, True, "off"), ({"standby": True}, False, "none"),
    ({"standby": True, "restart": "never"}, True, "off"),  # never restarted: nothing to stand by for
])
def test_the_manifest_chooses_standbys_per_service(tmp_path, entry, manifest_default, expected):
    path = write_manifest(tmp_path / "m.yaml", "tcp/127.0.0.1:7447", [{"name": "svc", "kind": "signal_generator", **entry}])
    path.write_text(path.read_text() + f"standby: {str(manifest_default).lower()}\n")
    sup = Supervisor(load_manifest(path), "local", log_dir=tmp_path / "logs", runner=RUNNER)
    assert sup.children[0].standby_state == expected


@pytest.mark.parametrize("entry, override, expected", [
    ({"standby": False}, True, "none"), ({"standby": True}, False, "off"),
    ({"standby": True, "restart": "never"}, True, "off"),
])
def test_the_command_line_overrides_the_manifest_except_for_services_never_restarted(tmp_path, entry, override, expected):
    assert supervisor(tmp_path, override, entry).children[0].standby_state == expected
