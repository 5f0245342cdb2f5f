"""``chorus teleop screenshot``: the headset page with its camera panel, as the operator sees it before
entering VR, taken in headless Chromium.

The simulator renders the robot's head camera (the task's scene, at its seed, at the size of the spec's
``head_rgb`` stream unless told otherwise) at 20 Hz into a real headset server, which encodes and sends
it to the page as it does in a session; the status shows the left arm engaged and the head tracking the
left hand. WebXR itself cannot run headless: in the headset
the same panel floats in front of the operator.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--ignore-certificate-errors", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
STREAM = "head_rgb"
FRAME_RATE_HZ = 20.0
VIEWPORT = {"width": 720, "height": 1100}


@dataclass(frozen=True)
class PanelShot:
    frames: int  # frames the page drew
    fps: float  # the rate the page measured
    latency_ms: float  # the latency it showed last


def headset_screenshot(out: Path, task: str = "dishwasher", seed: int = 0, frames: int = 30,
                       size: tuple[int, int] | None = None, chromium: Path = CHROMIUM) -> PanelShot:
    """Write the screenshot to ``out`` (a .png) and return what the page measured. ``size``: (width,
    height) of the rendered camera; default the spec's head_rgb stream's."""
    import sim_service  # noqa: F401  (MUJOCO_GL before MuJoCo)
    from playwright.sync_api import sync_playwright

    from robots import DEFAULT_SPEC_PATH, default_spec
    from sim_service.simulation import Simulation
    from sim_service.tasks import TASKS
    from teleop_service.devices.base import ControllerState, DeviceState
    from teleop_service.operator_status import OperatorStatusTracker
    from teleop_service.webxr.camera import CameraImage
    from teleop_service.webxr.certs import make_certificate
    from teleop_service.webxr.server import WebXRServer

    spec = default_spec()
    stream = next(c for c in spec.cameras if c.name == STREAM)
    width, height = size or (stream.width, stream.height)
    scene = TASKS[task](spec, False)
    sim = Simulation(spec, DEFAULT_SPEC_PATH, scene.variant, scene)
    sim.reset(seed)
    ticks_per_frame = max(1, round(1.0 / (FRAME_RATE_HZ * sim.control_dt)))
    with tempfile.TemporaryDirectory() as certs:
        certfile, keyfile = make_certificate(Path(certs), [])
        server = WebXRServer(certfile, keyfile, host="127.0.0.1", port=0)
        server.start()
        try:
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=str(chromium), args=CHROMIUM_ARGS, headless=True)
                try:
                    page = browser.new_context(ignore_https_errors=True, viewport=VIEWPORT).new_page()
                    page.goto(server.url)
                    page.wait_for_function("() => chorusTest.status().startsWith('connected')", timeout=20_000)
                    status = OperatorStatusTracker().update(
                        DeviceState(left=ControllerState(trigger=1.0), head_track_left=True))
                    server.set_status(status.as_message())
                    for seq in range(frames):
                        started = time.monotonic()
                        image = sim.render_view(stream.camera, width, height)
                        server.offer_frame(CameraImage(STREAM, seq, sim.time_ns, time.time_ns(), image))
                        for _ in range(ticks_per_frame):
                            sim.step()
                        time.sleep(max(0.0, 1.0 / FRAME_RATE_HZ - (time.monotonic() - started)))
                    page.wait_for_function(f"() => chorusTest.camera().seq === {frames - 1}", timeout=20_000)
                    shown = page.evaluate("chorusTest.camera()")
                    box = page.locator("#panel").bounding_box()  # the page down to the panel's bottom
                    page.screenshot(path=str(out), clip={"x": 0, "y": 0, "width": VIEWPORT["width"],
                                                         "height": box["y"] + box["height"] + 20})
                finally:
                    browser.close()
        finally:
            server.stop()
            sim.close()
    return PanelShot(frames=shown["frames"], fps=shown["fps"], latency_ms=shown["latencyMs"])
