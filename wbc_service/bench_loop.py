"""The controller's 100 Hz loop under load: the simulator and the controller as processes through a
router, an operator script moving both arms continuously (so IK runs every tick), then the controller's
own loop statistics."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from schemas.messages import ControllerInput, Pose, TeleopCommand
from schemas.service_info import ServiceStats
from schemas.topics import Topics
from services.bus import Bus, BusConfig, loopback_endpoint, open_router


def _controller(position: np.ndarray) -> ControllerInput:
    return ControllerInput(pose=Pose(position=position, orientation=np.array([1.0, 0.0, 0.0, 0.0])), trigger=1.0,
                           grip=0.5, joystick=np.zeros(2), joystick_pressed=False)


def run_benchmark(seconds: float = 20.0, endpoint: str | None = None) -> dict[str, Any]:
    endpoint = loopback_endpoint(endpoint)  # default: a free port
    with tempfile.TemporaryDirectory() as tmp:
        manifest = Path(tmp) / "bench_wbc.yaml"
        manifest.write_text(yaml.safe_dump({
            "robot": "bench", "hosts": {"local": {"zenoh": {"listen": [endpoint]}}},
            "services": [
                {"name": "sim", "kind": "sim", "host": "local", "params": {"task": "none", "cameras": []}},
                {"name": "wbc", "kind": "wbc", "host": "local", "params": {"device_frame": "robot"}},
            ]}))
        with open_router(BusConfig(mode="router", listen=[endpoint]), "bench-router", "--endpoint"):
            processes = [subprocess.Popen([sys.executable, "-m", "services.runner", str(manifest), name],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT) for name in ("sim", "wbc")]
            try:
                with Bus(BusConfig(mode="client", connect=[endpoint], listen=[]), producer="bench-operator") as bus:
                    teleop = bus.publisher(Topics("bench").teleop_command, TeleopCommand)
                    deadline = time.monotonic() + 120
                    while not bus.query("chorus/services/local/wbc/stats") and time.monotonic() < deadline:
                        time.sleep(0.2)
                    started = time.monotonic()
                    while (t := time.monotonic() - started) < seconds:
                        # Both hands trace 5 cm circles: a new IK target every command.
                        circle = 0.05 * np.array([0.0, np.cos(2 * np.pi * 0.5 * t), np.sin(2 * np.pi * 0.5 * t)])
                        teleop.publish(device="bench", left=_controller(circle), right=_controller(-circle))
                        time.sleep(0.05)
                    [(_, stats)] = bus.query("chorus/services/local/wbc/stats")
            finally:
                for process in processes:
                    process.terminate()
                    process.wait(timeout=20)
    assert isinstance(stats, ServiceStats)
    return {"seconds": seconds, **stats.loop.model_dump(), "watchdog_trips": stats.custom.get("watchdog_trips")}
