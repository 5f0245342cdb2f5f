"""How fast the simulator runs on this machine: real-time factor (simulated seconds per wall second) of
physics alone, with state publishing, with the scene's poses as well (for a listener), and with the
cameras, running the service's own tick code without pacing."""

from __future__ import annotations

import time
from typing import Any

import sim_service  # noqa: F401  (MUJOCO_GL before MuJoCo)
from robots import DEFAULT_SPEC_PATH, default_spec
from schemas.messages import SceneState
from services.bus import Bus, BusConfig
from services.service import ServiceContext
from sim_service.service import SimService


def _service(task: str, cameras: list[str] | None, resolution: tuple[int, int]) -> SimService:
    spec = default_spec()
    context = ServiceContext(name="bench-sim", kind="sim", host="bench", robot="bench", spec=spec,
                             bus_config=BusConfig(listen=[]), spec_path=DEFAULT_SPEC_PATH,
                             params={"task": task, "cameras": cameras, "camera_resolution": list(resolution)})
    service = SimService(context)
    service.bus = Bus(context.bus_config, producer=context.name, clock_ns=service.now_ns)
    service.setup()
    return service


def real_time_factor(task: str, mode: str, seconds: float, resolution: tuple[int, int] = (128, 128)) -> float:
    """mode: 'physics' (stepping only), 'state' (+ RobotState at 100 Hz), 'scene' (+ the scene's poses at
    100 Hz, for a listener: a scripted operator or a recorder), 'cameras' (+ every camera of the spec at
    20 Hz; no scene)."""
    service = _service(task, None if mode == "cameras" else [], resolution)
    ticks = int(round(seconds * service.rates["loop"]))
    if mode == "scene":
        service.bus.subscriber(service.topics.sim_scene, SceneState)
        deadline = time.monotonic() + 5.0
        while not service.scene_pub.has_subscribers and time.monotonic() < deadline:
            time.sleep(0.01)
    try:
        started = time.perf_counter()
        for _ in range(ticks):
            if mode == "physics":
                service.sim.step()
            else:
                service.publish_outputs()
                service.advance()
        return seconds / (time.perf_counter() - started)
    finally:
        service.teardown()
        service.bus.close()


def run_benchmark(seconds: float = 10.0, tasks: tuple[str, ...] = ("dishwasher", "wiping")) -> list[dict[str, Any]]:
    rows = []
    for task in tasks:
        for mode in ("physics", "state", "scene", "cameras"):
            rows.append({"task": task, "mode": mode, "sim_seconds": seconds,
                         "real_time_factor": real_time_factor(task, mode, seconds)})
    return rows
