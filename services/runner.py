"""Entry point of one service process: ``python -m services.runner MANIFEST NAME``.

The supervisor starts every service this way (a fresh interpreter per service: Zenoh must not be opened
in a forked child). With ``--parent-pid`` the service also stops when its supervisor disappears, so a
killed supervisor leaves no orphan running.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading

from schemas.config_files import ConfigError
from services.logs import setup_logging
from services.manifest import load_manifest
from services.registry import service_class
from services.service import ServiceContext


def _watch_parent(parent_pid: int, stop: threading.Event) -> None:
    while not stop.wait(0.2):
        if os.getppid() != parent_pid:
            stop.set()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.runner")
    parser.add_argument("manifest")
    parser.add_argument("name")
    parser.add_argument("--host", default=None)
    parser.add_argument("--parent-pid", type=int, default=None)
    parser.add_argument("--log-level", default="INFO")
    parser.add_argument("--log-json", action="store_true")
    args = parser.parse_args(argv)
    setup_logging(args.log_level, args.log_json)
    try:
        manifest = load_manifest(args.manifest)
        entry = manifest.service(args.name)
    except (ConfigError, KeyError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    host = args.host or entry.host
    context = ServiceContext(
        name=entry.name, kind=entry.kind, host=host, robot=manifest.robot, spec=manifest.spec,
        spec_path=manifest.spec_path,
        bus_config=manifest.service_bus_config(host), version=entry.version, rates=entry.rates, params=entry.params,
        timing=manifest.timing.mode, control_hz=manifest.timing.control_hz,
        lockstep_timeout_s=manifest.timing.lockstep_timeout_s, lockstep_followers=manifest.lockstep_followers(),
    )
    service = service_class(entry.kind)(context)
    if args.parent_pid is not None:
        threading.Thread(target=_watch_parent, args=(args.parent_pid, service.stop_event), daemon=True).start()
    service.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
