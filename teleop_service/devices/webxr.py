"""The headset (a Meta Quest, or any WebXR browser) as a teleop device.

The device serves the WebXR page over HTTPS and receives the controllers' state over a websocket
(``teleop_service.webxr``: the message, its conventions and the button mapping are documented in
``teleop_service/webxr/protocol.py``; the certificate and how to trust it on a Quest in ``certs.py``).

``poll()`` returns the newest state, or None while no page is connected or the newest state is older than
``max_age_s`` (0.5 s: the headset is off, asleep, or out of the XR session), so the robot holds.
``show_camera`` and ``show_status`` send the robot's camera and the operator's status to the page.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from teleop_service.devices.base import DeviceState
from teleop_service.operator_status import OperatorStatus
from teleop_service.webxr.camera import CameraImage, CameraLimits
from teleop_service.webxr.protocol import to_device_state
from teleop_service.webxr.server import DEFAULT_PORT, Snapshot, WebXRServer

MAX_AGE_S = 0.5


def fresh_state(snap: Snapshot, now: float, max_age_s: float = MAX_AGE_S) -> DeviceState | None:
    """The state of a server snapshot, if a page is connected and the state is recent enough."""
    if snap.clients == 0 or snap.message is None or now - snap.received_at > max_age_s:
        return None
    return to_device_state(snap.message)


class WebXRDevice:
    name = "webxr"

    def __init__(self, certfile: Path, keyfile: Path, host: str = "0.0.0.0", port: int = DEFAULT_PORT,
                 max_age_s: float = MAX_AGE_S, clock: Callable[[], float] = time.monotonic,
                 pairing_code: str | None = None, camera_limits: CameraLimits = CameraLimits()) -> None:
        self.max_age_s = max_age_s
        self._clock = clock  # must be the server's clock (monotonic); replaceable for tests
        self.server = WebXRServer(certfile, keyfile, host=host, port=port, pairing_code=pairing_code,
                                  camera_limits=camera_limits)
        self.server.start()

    @property
    def url(self) -> str:
        return self.server.url

    def poll(self) -> DeviceState | None:
        return fresh_state(self.server.snapshot(), self._clock(), self.max_age_s)

    def show_camera(self, frame: CameraImage) -> None:
        self.server.offer_frame(frame)

    def show_status(self, status: OperatorStatus) -> None:
        self.server.set_status(status.as_message())

    def close(self) -> None:
        self.server.stop()
