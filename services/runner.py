"""Entry point of one service process: ``python -m services.runner MANIFEST NAME``.

The supervisor starts every service this way (a fresh interpreter per service: Zenoh must not be opened
in a forked child). With ``--parent-pid`` the service dies with its supervisor, so a killed supervisor
leaves no orphan running: on Linux the kernel sends it SIGTERM the moment the supervisor dies (even
while it is still importing, which can take many seconds), and everywhere a watcher stops it when its
parent is gone and ends it if that stop hangs.

With ``--niceness`` it sets its scheduling priority (services.priority) before anything else, so every
thread it starts later inherits it; where raising it is not permitted it logs so once and runs on.

With ``--status-fd`` it writes ``ready`` there once imported and ``live`` once the service has announced
itself. With ``--standby`` it is a warm standby (see services.supervisor): it imports everything the
service needs, then waits for ``take-over`` on its stdin before it opens a bus session; an end of its
stdin instead (the supervisor gone, or the standby dismissed) ends it.
"""

from __future__ import annotations

import argparse
import ctypes
import importlib
import logging
import os
import signal
import sys
import threading
import time
from typing import Callable

from services.priority import MAX_NICENESS, MIN_NICENESS, apply_niceness

PR_SET_PDEATHSIG = 1  # linux/prctl.h
STOP_GRACE_S = 3.0  # as long as the supervisor's own stop waits before it kills
READY, LIVE, TAKE_OVER = "ready", "live", "take-over"  # services.supervisor speaks the same words


def die_with_parent(parent_pid: int) -> None:
    """Ask the kernel (Linux) for SIGTERM when the parent dies: SIGTERM ends an interpreter that is still
    importing and stops a running service in order. Exits at once if the parent is already gone."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    # The parent may have died between our fork and the prctl: then no signal will come.
    if os.getppid() != parent_pid:
        sys.exit(1)


def _watch_parent(parent_pid: int, stop: threading.Event) -> None:
    """Stop when the parent is gone (where no parent-death signal exists), and exit if the stop hangs:
    a dead supervisor cannot escalate to SIGKILL as its own stop would."""
    while os.getppid() == parent_pid:
        time.sleep(0.2)
    stop.set()
    time.sleep(STOP_GRACE_S)
    os._exit(1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.runner")
    parser.add_argument("manifest")
    parser.add_argument("name")
    parser.add_argument("--host", default=None)
    parser.add_argument("--parent-pid", type=int, default=None)
    parser.add_argument("--log-level", default="INFO")
    parser.add_argument("--log-json", action="store_true")
    parser.add_argument("--status-fd", type=int, default=None, help="a pipe for the supervisor: ready, live")
    parser.add_argument("--standby", action="store_true", help="import, then wait for take-over on stdin")
    parser.add_argument("--niceness", type=int, default=None, choices=range(MIN_NICENESS, MAX_NICENESS + 1),
                        metavar=f"{{{MIN_NICENESS}..{MAX_NICENESS}}}", help="the scheduling priority to run at")
    args = parser.parse_args(argv)
    niceness = apply_niceness(args.niceness) if args.niceness is not None else None
    if args.parent_pid is not None:
        die_with_parent(args.parent_pid)
    # Imported only now, with the parent-death signal armed: on a loaded machine they take many seconds.
    from schemas.config_files import ConfigError
    from services.logs import get_logger, log_event, setup_logging
    from services.manifest import load_manifest
    from services.registry import service_class
    from services.service import ServiceContext

    setup_logging(args.log_level, args.log_json)
    try:
        manifest = load_manifest(args.manifest, check_services=[args.name])  # not every kind's imports
        entry = manifest.service(args.name)
    except (ConfigError, KeyError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    host = args.host or entry.host
    log = get_logger(f"{manifest.robot}.{entry.name}")
    if niceness is not None and niceness != args.niceness:
        log_event(log, logging.WARNING, "service.priority_refused", wanted=args.niceness, running_at=niceness,
                  reason="raising a priority needs root or CAP_SYS_NICE (or a RLIMIT_NICE that allows it)")
    cls = service_class(entry.kind)
    for module in cls.warm_imports:  # what its setup imports lazily: a standby has it ready too
        importlib.import_module(module)
    report = _reporter(args.status_fd)
    report(READY)
    if args.standby:
        log_event(log, logging.INFO, "service.standby", pid=os.getpid())
        if sys.stdin.readline().strip() != TAKE_OVER:
            return 0
    context = ServiceContext(
        name=entry.name, kind=entry.kind, host=host, robot=manifest.robot, spec=manifest.spec,
        spec_path=manifest.spec_path,
        bus_config=manifest.service_bus_config(host), version=entry.version, rates=entry.rates, params=entry.params,
        timing=manifest.timing.mode, control_hz=manifest.timing.control_hz,
        lockstep_timeout_s=manifest.timing.lockstep_timeout_s,
        # Only a lockstep clock waits for followers; finding them imports every kind of the manifest.
        lockstep_followers=manifest.lockstep_followers() if manifest.timing.mode == "lockstep" else {},
    )
    service = cls(context)
    if args.parent_pid is not None:
        threading.Thread(target=_watch_parent, args=(args.parent_pid, service.stop_event), daemon=True).start()
    service.run(on_live=lambda: report(LIVE))
    return 0


def _reporter(fd: int | None) -> Callable[[str], None]:
    """Writes a word of the supervisor's protocol to ``fd`` (nothing without one, or once it is gone)."""

    def report(word: str) -> None:
        if fd is None:
            return
        try:
            os.write(fd, f"{word}\n".encode())
        except OSError:  # the supervisor is gone: the parent-death signal ends this process
            pass

    return report


if __name__ == "__main__":
    sys.exit(main())
