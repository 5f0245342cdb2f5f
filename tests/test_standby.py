"""A supervised service killed with SIGKILL comes back through its warm standby: real service
processes (services.runner), a real router, the stream watched on the bus."""

import os
import signal
import time

import psutil
import pytest

from schemas.messages import RobotState
from services.manifest import load_manifest
from services.supervisor import Supervisor
from tests.conftest import client, wait_for, write_manifest

pytestmark = pytest.mark.integration


def test_a_killed_service_is_taken_over_by_its_standby_and_its_stream_resumes(tmp_path, router):
    path = write_manifest(tmp_path / "m.yaml", router, [
        {"name": "signal", "kind": "signal_generator", "rates": {"loop": 50}, "standby": True}])
    sup = Supervisor(load_manifest(path), "local", log_dir=tmp_path / "logs")
    bus = client(router)
    states = bus.subscriber("chorus/sim0/state", RobotState, depth=10_000)
    sup.start()
    child = sup.children[0]
    try:
        def polled(predicate, what: str):
            return wait_for(lambda: (sup.poll(), predicate())[1], 60, interval=0.05, what=what)

        polled(lambda: child.standby_state == "ready" and states.latest() is not None, "the stream and a ready standby")
        active, standby = child.pid, child.standby.process.pid
        os.kill(active, signal.SIGKILL)
        killed_ns = time.time_ns()
        polled(lambda: child.pid == standby and child.live, "the standby to take over and announce itself")
        states.drain()
        after = polled(lambda: [r for r in states.drain() if r.received_ns > killed_ns], "the stream to resume")
        assert after[0].message.header.producer == "signal"
        assert (child.restarts, child.warm_restarts, child.last_exit_code) == (1, 1, -9)
        polled(lambda: child.standby_state == "ready", "a new standby behind the taken-over service")
        assert child.standby.process.pid not in (active, standby)
        log = (tmp_path / "logs" / "signal.log").read_text()
        assert log.count("service.standby") >= 2 and log.count("service.started") == 2
    finally:
        sup.stop()
        bus.close()
    assert not any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE for p in (active, standby))
