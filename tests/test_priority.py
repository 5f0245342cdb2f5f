"""Scheduling priorities: the manifest's ``priority`` (by kind when absent), validated; the supervisor's
children run at it (read back from their pids), stand-in processes and a real service's runner alike;
where raising a priority is not permitted the runner says so and runs on."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from schemas.config_files import ConfigError
from services.manifest import load_manifest
from services.priority import NICENESS_OFFSET, niceness_for
from services.registry import KIND_PRIORITY, SERVICE_KINDS
from services.supervisor import Supervisor
from tests.conftest import ROOT, free_port, wait_for, write_manifest
from tests.test_supervisor import RUNNER


def own_niceness() -> int:
    return os.getpriority(os.PRIO_PROCESS, 0)


def test_levels_are_offsets_from_the_supervisor_clamped_to_what_the_kernel_allows():
    assert [niceness_for(level, 0) for level in ("control", "command", "normal", "tool")] == [-10, -5, 0, 10]
    assert niceness_for("control", -15) == -20 and niceness_for("tool", 15) == 19


def test_every_kind_has_a_priority_and_the_manifest_may_override_it(tmp_path):
    assert set(KIND_PRIORITY) == set(SERVICE_KINDS) and set(KIND_PRIORITY.values()) <= set(NICENESS_OFFSET)
    path = write_manifest(tmp_path / "m.yaml", "tcp/127.0.0.1:7447", [
        {"name": "sim", "kind": "sim"}, {"name": "wbc", "kind": "wbc"},
        {"name": "operator", "kind": "scripted_teleop"}, {"name": "monitor", "kind": "stream_monitor"},
        {"name": "quiet_wbc", "kind": "wbc", "priority": "normal"}])
    manifest = load_manifest(path, check_services=[])
    assert {s.name: s.scheduling for s in manifest.services} == {
        "sim": "control", "wbc": "control", "operator": "command", "monitor": "tool", "quiet_wbc": "normal"}


@pytest.mark.parametrize("value", ["high", -5, None])
def test_a_bad_priority_is_an_error_naming_the_service_and_the_allowed_levels(tmp_path, value):
    entries = [{"name": "monitor", "kind": "stream_monitor"}, {"name": "wbc", "kind": "wbc", "priority": value}]
    path = write_manifest(tmp_path / "m.yaml", "tcp/127.0.0.1:7447", entries)
    if value is None:  # null is the kind's own
        assert load_manifest(path, check_services=[]).services[1].scheduling == "control"
        return
    with pytest.raises(ConfigError) as raised:
        load_manifest(path, check_services=[])
    assert "services[1].priority: Input should be 'control', 'command', 'normal' or 'tool'" in str(raised.value)


def test_the_supervisor_starts_each_child_and_its_standby_at_its_priority(tmp_path):
    path = write_manifest(tmp_path / "m.yaml", f"tcp/127.0.0.1:{free_port()}", [
        {"name": "driver", "kind": "signal_generator"},
        {"name": "monitor", "kind": "stream_monitor", "standby": True}])
    sup = Supervisor(load_manifest(path), "local", log_dir=tmp_path / "logs", runner=RUNNER)
    sup.start()
    try:
        def ready() -> bool:
            sup.poll()
            return all(c.live for c in sup.children) and sup.children[1].standby_state == "ready"

        wait_for(ready, 30, interval=0.02, what="both services live, the monitor's standby ready")
        driver, monitor = sup.children
        base = own_niceness()
        assert os.getpriority(os.PRIO_PROCESS, driver.pid) == niceness_for("control", base)
        assert os.getpriority(os.PRIO_PROCESS, monitor.pid) == niceness_for("tool", base)
        assert os.getpriority(os.PRIO_PROCESS, monitor.standby.process.pid) == niceness_for("tool", base)
    finally:
        sup.stop()


def test_a_real_service_process_runs_at_its_priority(tmp_path, router):
    """The runner itself (services.runner) as a standby: it imports its service and waits, so its niceness
    can be read without a bus session."""
    path = write_manifest(tmp_path / "m.yaml", router, [
        {"name": "monitor", "kind": "stream_monitor", "params": {"topic": "state"}, "priority": "command",
         "standby": True}])
    sup = Supervisor(load_manifest(path), "local", log_dir=tmp_path / "logs")
    sup.start()
    try:
        child = sup.children[0]
        wait_for(lambda: (sup.poll(), child.standby_state == "ready")[1], 60, interval=0.05,
                 what="the service live and its standby ready")
        expected = niceness_for("command", own_niceness())
        assert os.getpriority(os.PRIO_PROCESS, child.pid) == expected
        assert os.getpriority(os.PRIO_PROCESS, child.standby.process.pid) == expected
        # Every thread of the live service inherited it (Zenoh's among them): none was started before.
        threads = Path(f"/proc/{child.pid}/task").iterdir()
        assert {os.getpriority(os.PRIO_PROCESS, int(t.name)) for t in threads} == {expected}
    finally:
        sup.stop()


def test_where_raising_a_priority_is_refused_the_runner_says_so_and_runs_on(tmp_path):
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("root without setpriv: cannot run a process that may not raise its priority")
        unprivileged = ["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice"]
    else:
        unprivileged = []
    path = write_manifest(tmp_path / "m.yaml", "tcp/127.0.0.1:7447", [
        {"name": "monitor", "kind": "stream_monitor", "params": {"topic": "state"}}])
    base = own_niceness()
    wanted = max(-20, base - 5)
    # As a standby it imports, says it is ready, and ends at the end of its stdin: no bus needed.
    ran = subprocess.run([*unprivileged, sys.executable, "-m", "services.runner", str(path), "monitor", "--standby",
                          "--niceness", str(wanted)], cwd=ROOT, stdin=subprocess.DEVNULL, capture_output=True,
                         text=True, timeout=60)
    out = ran.stdout + ran.stderr
    assert ran.returncode == 0, out
    assert out.count("service.priority_refused") == 1 and f"running_at={base}" in out, out
    assert "service.standby" in out, out


def test_a_niceness_out_of_range_is_refused_by_the_runner(tmp_path):
    ran = subprocess.run([sys.executable, "-m", "services.runner", "m.yaml", "svc", "--niceness", "25"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert ran.returncode == 2 and "--niceness" in ran.stderr and "-20..19" in ran.stderr, ran.stderr
