"""``chorus bench headset``: what it costs to show the robot's camera in the headset. For each frame size,
the JPEG encoding (time, bytes, and the raw frame's bytes beside them: the peer the encoding is for),
and the relay from ``offer_frame`` to a websocket client's receipt over TLS on loopback, frames offered
at the camera's 20 Hz. The frames are the simulated dishwasher scene's head camera."""

from __future__ import annotations

import ssl
import tempfile
import time
from pathlib import Path

import numpy as np

from teleop_service.webxr.camera import CameraImage, CameraLimits, encode_jpeg, parse_frame_packet

CAMERA_PERIOD_S = 1.0 / 20.0
DEFAULT_SIZES = ((128, 128), (640, 480))


def head_camera_images(sizes: tuple[tuple[int, int], ...]) -> dict[tuple[int, int], np.ndarray]:
    """The dishwasher scene from the robot's head camera, one picture per (width, height)."""
    import sim_service  # noqa: F401  (MUJOCO_GL before MuJoCo)
    from robots import DEFAULT_SPEC_PATH, default_spec
    from sim_service.simulation import Simulation
    from sim_service.tasks import TASKS

    spec = default_spec()
    camera = next(c for c in spec.cameras if c.name == "head_rgb").camera
    task = TASKS["dishwasher"](spec, False)
    sim = Simulation(spec, DEFAULT_SPEC_PATH, task.variant, task)
    try:
        sim.reset(0)
        return {size: sim.render_view(camera, *size) for size in sizes}
    finally:
        sim.close()


def relay_ms(image: np.ndarray, frames: int, limits: CameraLimits) -> list[float]:
    """Milliseconds from ``offer_frame`` to the frame's receipt, per frame, through a real server and a
    websocket client, one frame every camera period."""
    from websockets.sync.client import connect

    from teleop_service.webxr.certs import make_certificate
    from teleop_service.webxr.server import WebXRServer

    with tempfile.TemporaryDirectory() as certs:
        certfile, keyfile = make_certificate(Path(certs), [])
        server = WebXRServer(certfile, keyfile, host="127.0.0.1", port=0, camera_limits=limits)
        server.start()
        try:
            tls = ssl.create_default_context(cafile=str(certfile))
            url = f"wss://127.0.0.1:{server.port}/ws?pair={server.pairing_code}"
            latencies = []
            with connect(url, ssl=tls, origin=f"https://127.0.0.1:{server.port}") as ws:
                for seq in range(frames):
                    started = time.monotonic()
                    offered_ns = time.time_ns()
                    server.offer_frame(CameraImage("head_rgb", seq, seq, offered_ns, image))
                    while True:
                        packet = ws.recv(timeout=10)
                        if isinstance(packet, bytes) and parse_frame_packet(packet)[0]["seq"] == seq:
                            latencies.append((time.time_ns() - offered_ns) / 1e6)
                            break
                    time.sleep(max(0.0, CAMERA_PERIOD_S - (time.monotonic() - started)))
            return latencies
        finally:
            server.stop()


def run_benchmark(frames: int = 100, sizes: tuple[tuple[int, int], ...] = DEFAULT_SIZES) -> list[dict]:
    limits = CameraLimits(max_width=max(width for width, _ in sizes))  # each size as it is
    rows = []
    for (width, height), image in head_camera_images(sizes).items():
        encode_ms = []
        for _ in range(frames):
            started = time.perf_counter()
            jpeg, _, _ = encode_jpeg(image, limits)
            encode_ms.append((time.perf_counter() - started) * 1e3)
        relay = relay_ms(image, frames, limits)
        rows.append({"size": f"{width}x{height}", "encode_p50_ms": float(np.median(encode_ms)),
                     "jpeg_bytes": len(jpeg), "raw_bytes": image.nbytes, "raw_over_jpeg": image.nbytes / len(jpeg),
                     "relay_p50_ms": float(np.median(relay)), "relay_p95_ms": float(np.percentile(relay, 95))})
    return rows
