"""The WebXR headset: message model and button mapping, the server over a real websocket, and the real
path headless Chromium page → wss → server → WebXRDevice.poll(), including the page reconnecting; the
other way, the robot's camera and the operator's status to the page's panel (drawn as on the page and
as in VR), and the bench of that relay."""

from __future__ import annotations

import json
import math
import ssl
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import pytest
from cryptography import x509

from teleop_service.devices.base import ControllerState, DeviceState
from teleop_service.devices.webxr import WebXRDevice, fresh_state
from teleop_service.operator_status import OperatorStatusTracker
from teleop_service.webxr.camera import CameraImage, CameraLimits, encode_jpeg, frame_packet, parse_frame_packet
from teleop_service.webxr.certs import make_certificate
from teleop_service.webxr.protocol import parse_state, to_device_state
from teleop_service.webxr.screenshot import CHROMIUM, CHROMIUM_ARGS
from teleop_service.webxr.server import Snapshot



def controller(**over) -> dict:
    base = dict(connected=True, position=[0.1, 1.2, -0.3], orientation=[1.0, 0.0, 0.0, 0.0], trigger=0.0,
                grip=0.0, joystick=[0.0, 0.0], joystick_pressed=False, primary=False, secondary=False)
    return {**base, **over}


def message(left: dict | None = None, right: dict | None = None, **over) -> dict:
    return {"type": "state", "seq": 0, "t": 1.5, "left": left or controller(), "right": right or controller(),
            **over}


@pytest.fixture(scope="module")
def cert(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return make_certificate(tmp_path_factory.mktemp("certs"), ["192.168.1.20", "workstation.lan"])


def wait_for(condition: Callable[[], object], timeout: float = 5.0, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


# --- message model and mapping (no network) ---------------------------------------------------------


def test_valid_message_parses() -> None:
    msg = parse_state(json.dumps(message(left=controller(trigger=1, joystick=[-1, 0.5]))))
    assert msg.left.trigger == 1.0 and msg.left.joystick == (-1.0, 0.5)
    assert msg.right.orientation == (1.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("bad", [
    message(left=controller(trigger="1")),            # no string for a number
    message(left=controller(connected=1)),            # no int for a bool
    message(left=controller(trigger=1.5)),            # out of 0..1
    message(left=controller(joystick=[0, -1.01])),    # out of -1..1
    message(left=controller(joystick=[0, 0, 0])),     # wrong length
    message(left=controller(orientation=[1, 1, 0, 0])),  # not a unit quaternion
    message(left=controller(position=[0, 0, 1e6])),   # not a hand
    message(left=controller(extra=True)),             # unknown key: page and server disagree
    message(seq=-1),
    message(type="hello"),
    {k: v for k, v in message().items() if k != "right"},
])
def test_invalid_messages_are_rejected(bad: dict) -> None:
    with pytest.raises(ValueError):
        parse_state(json.dumps(bad))


def test_nan_is_rejected() -> None:
    with pytest.raises(ValueError):
        parse_state(json.dumps(message()).replace("1.2", "NaN"))


@pytest.mark.parametrize("x, y, a, b, expected", [
    (False, False, False, False, set()),
    (True, False, False, False, {"head_track_left"}),
    (False, False, True, False, {"head_track_right"}),
    (False, True, False, False, {"head_track_off"}),
    (False, False, False, True, {"head_track_off"}),
    (False, True, False, True, {"takeover"}),  # Y and B together: takeover, not head off
])
def test_button_mapping(x: bool, y: bool, a: bool, b: bool, expected: set[str]) -> None:
    msg = parse_state(json.dumps(message(left=controller(primary=x, secondary=y),
                                         right=controller(primary=a, secondary=b))))
    state = to_device_state(msg)
    flags = {n for n in ("head_track_left", "head_track_right", "head_track_off", "takeover") if getattr(state, n)}
    assert flags == expected


def test_controller_fields_carry_over() -> None:
    msg = parse_state(json.dumps(message(right=controller(connected=False, grip=0.25, joystick=[0.5, -0.5],
                                                          joystick_pressed=True))))
    right = to_device_state(msg).right
    assert not right.connected and right.grip == 0.25 and right.joystick_pressed
    np.testing.assert_allclose(right.joystick, [0.5, -0.5])
    np.testing.assert_allclose(right.position, [0.1, 1.2, -0.3])


def test_fresh_state_needs_a_client_and_a_recent_message() -> None:
    msg = parse_state(json.dumps(message()))
    assert fresh_state(Snapshot(msg, 10.0, clients=1, received=1, rejected=0), now=10.4) is not None
    assert fresh_state(Snapshot(msg, 10.0, clients=1, received=1, rejected=0), now=10.6) is None
    assert fresh_state(Snapshot(msg, 10.0, clients=0, received=1, rejected=0), now=10.1) is None
    assert fresh_state(Snapshot(None, float("-inf"), clients=1, received=0, rejected=0), now=10.1) is None


def test_certificate_names_and_key_mode(cert: tuple[Path, Path]) -> None:
    cert_path, key_path = cert
    parsed = x509.load_pem_x509_certificate(cert_path.read_bytes())
    san = parsed.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert set(san.get_values_for_type(x509.DNSName)) == {"localhost", "workstation.lan"}
    assert {str(a) for a in san.get_values_for_type(x509.IPAddress)} == {"127.0.0.1", "192.168.1.20"}
    assert key_path.stat().st_mode & 0o777 == 0o600


def solid(rgb: tuple[int, int, int], width: int = 64, height: int = 48) -> np.ndarray:
    return np.broadcast_to(np.array(rgb, np.uint8), (height, width, 3)).copy()


def camera_image(seq: int, rgb: tuple[int, int, int], width: int = 64, height: int = 48) -> CameraImage:
    return CameraImage("head_rgb", seq, stamp_ns=seq * 50_000_000, capture_wall_ns=time.time_ns(),
                       image=solid(rgb, width, height))


def test_frames_are_scaled_to_the_limit_and_packed_with_their_header() -> None:
    from io import BytesIO

    from PIL import Image

    limits = CameraLimits(max_width=320, jpeg_quality=80)
    jpeg, width, height = encode_jpeg(solid((200, 30, 40), 1280, 720), limits)
    assert (width, height) == (320, 180)  # aspect kept
    header, body = parse_frame_packet(frame_packet(camera_image(7, (0, 0, 0)), jpeg, width, height, age_ms=12.5))
    assert header == {"camera": "head_rgb", "seq": 7, "stamp_ns": 350_000_000, "width": 320, "height": 180,
                      "age_ms": 12.5}
    decoded = np.asarray(Image.open(BytesIO(body)))
    assert decoded.shape == (180, 320, 3) and np.abs(decoded.astype(int) - [200, 30, 40]).max() < 8
    assert encode_jpeg(solid((1, 2, 3), 200, 100), limits)[1:] == (200, 100)  # narrower: as it is
    with pytest.raises(ValueError, match="rgb8"):
        encode_jpeg(np.zeros((4, 4), np.float32), limits)
    with pytest.raises(ValueError, match="claims"):
        parse_frame_packet(b"\x00\x00\x01\x00{}")


def test_operator_status_follows_the_controllers_rules() -> None:
    tracker = OperatorStatusTracker()
    pressed = DeviceState(left=ControllerState(trigger=0.6), right=ControllerState(trigger=0.4), head_track_right=True)
    status = tracker.update(pressed)
    assert (status.left_clutch, status.right_clutch, status.head, status.walking) == (True, False, "right", False)
    # Held buttons act on their rising edge only: head off, pressed while right is still held, wins.
    status = tracker.update(DeviceState(head_track_right=True, head_track_off=True,
                                        left=ControllerState(joystick_pressed=True)))
    assert (status.head, status.walking, status.left_clutch) == ("off", True, False)
    status = tracker.update(DeviceState(left=ControllerState(connected=False, trigger=1.0)))
    assert not status.left_clutch and status.walking and status.head == "off"  # a lost controller engages nothing
    gone = tracker.update(None)
    assert not gone.connected and not gone.left_clutch and gone.walking
    assert gone.as_message() == {"type": "status", "left": {"clutch": False}, "right": {"clutch": False},
                                 "head": "off", "walking": True, "connected": False}


# --- the server over a real websocket (no browser) ------------------------------------------------


def test_server_serves_page_and_survives_bad_messages(cert: tuple[Path, Path]) -> None:
    import urllib.request

    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    cert_path, key_path = cert
    tls = ssl.create_default_context(cafile=str(cert_path))  # verifies the SAN for 127.0.0.1 too
    device = WebXRDevice(cert_path, key_path, host="127.0.0.1", port=0)
    try:
        base = f"https://127.0.0.1:{device.server.port}/"
        assert b"chorusTest" in urllib.request.urlopen(base + "app.js", context=tls).read()
        origin = f"https://127.0.0.1:{device.server.port}"
        wss = f"wss://127.0.0.1:{device.server.port}/ws"
        url = f"{wss}?pair={device.server.pairing_code}"
        assert device.url.endswith(f"/?pair={device.server.pairing_code}")  # what the terminal prints
        refusals = ((url, "https://evil.example", 403),  # another site's page may not drive the robot
                    (url, None, 403),  # nor a script without a page
                    (wss, origin, 403),  # nor a page without the pairing code
                    (f"{wss}?pair=guess", origin, 403))
        for address, sent_origin, status in refusals:
            with pytest.raises(InvalidStatus) as refused:
                connect(address, ssl=tls, origin=sent_origin).close()
            assert refused.value.response.status_code == status
        assert device.server.snapshot().refused == 4
        with connect(url, ssl=tls, origin=origin) as ws:
            with pytest.raises(InvalidStatus) as second:  # one operator at a time
                connect(url, ssl=tls, origin=origin).close()
            assert second.value.response.status_code == 409
            assert device.poll() is None  # connected, nothing received yet
            ws.send("{not json")
            assert json.loads(ws.recv())["type"] == "error"
            ws.send(json.dumps(message(left=controller(trigger=2.0))))
            assert "left.trigger" in json.loads(ws.recv())["reason"]
            ws.send(json.dumps(message(seq=7, left=controller(primary=True))))
            assert json.loads(ws.recv()) == {"type": "ack", "seq": 7, "t": 1.5}
            state = device.poll()
            assert state is not None and state.head_track_left
            snap = device.server.snapshot()
            assert (snap.received, snap.rejected, snap.clients, snap.refused) == (1, 2, 1, 5)
            time.sleep(0.6)
            assert device.poll() is None  # stale: the robot holds
        wait_for(lambda: device.server.snapshot().clients == 0, what="disconnect")
    finally:
        device.close()


def test_server_pushes_the_newest_frame_and_status(cert: tuple[Path, Path]) -> None:
    from websockets.sync.client import connect

    cert_path, key_path = cert
    tls = ssl.create_default_context(cafile=str(cert_path))
    device = WebXRDevice(cert_path, key_path, host="127.0.0.1", port=0, camera_limits=CameraLimits(max_fps=10))
    origin = f"https://127.0.0.1:{device.server.port}"
    try:
        device.server.offer_frame(camera_image(0, (255, 0, 0)))  # before the page: sent when it connects
        device.server.set_status({"type": "status", "head": "left"})
        with connect(f"wss://127.0.0.1:{device.server.port}/ws?pair={device.server.pairing_code}", ssl=tls,
                     origin=origin) as ws:
            received = [ws.recv(timeout=10), ws.recv(timeout=10)]
            assert json.loads(next(r for r in received if isinstance(r, str))) == {"type": "status", "head": "left"}
            header, _ = parse_frame_packet(next(r for r in received if isinstance(r, bytes)))
            assert header["seq"] == 0 and header["age_ms"] >= 0
            # Far faster than 10 a second: the page gets the newest, the ones between are skipped, not queued.
            for seq in range(1, 21):
                device.server.offer_frame(camera_image(seq, (0, 0, 255)))
            seqs = [0]
            while seqs[-1] != 20:
                packet = ws.recv(timeout=10)
                if isinstance(packet, bytes):
                    seqs.append(parse_frame_packet(packet)[0]["seq"])
            assert seqs == sorted(seqs) and len(seqs) < 21
            # counted once the socket took the frame, which may be just after the page has it
            snap = wait_for(lambda: (s := device.server.snapshot()).frames_sent == len(seqs) and s, what="the count")
            assert snap.frames_offered == 21 and snap.frames_sent + snap.frames_skipped == 21
    finally:
        device.close()


def test_two_headsets_connecting_at_once_get_one_slot(cert: tuple[Path, Path]) -> None:
    """The slot is taken at the handshake's check, so simultaneous handshakes cannot both pass it."""
    from concurrent.futures import ThreadPoolExecutor

    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    cert_path, key_path = cert
    tls = ssl.create_default_context(cafile=str(cert_path))
    device = WebXRDevice(cert_path, key_path, host="127.0.0.1", port=0)
    origin = f"https://127.0.0.1:{device.server.port}"
    url = f"wss://127.0.0.1:{device.server.port}/ws?pair={device.server.pairing_code}"

    def attempt(_: int) -> object:
        try:
            return connect(url, ssl=tls, origin=origin, open_timeout=30)
        except InvalidStatus as refused:
            return refused.response.status_code

    try:
        for _ in range(5):
            with ThreadPoolExecutor(4) as pool:
                outcomes = list(pool.map(attempt, range(4)))
            opened = [o for o in outcomes if not isinstance(o, int)]
            assert len(opened) == 1 and sorted(o for o in outcomes if isinstance(o, int)) == [409] * 3
            assert device.server.snapshot().clients == 1
            with opened[0]:  # leaving closes it
                pass
            wait_for(lambda: device.server.snapshot().clients == 0, what="disconnect")
    finally:
        device.close()


# --- the real path: headless Chromium → page → wss → server → Device.poll ---------------------------

# What the XR frame callback would pass: XRRigidTransform-like poses (quaternion x, y, z, w) and Gamepad-like
# buttons/axes in the xr-standard layout.
_S = math.sqrt(0.5)
LEFT = {"position": {"x": 0.2, "y": 1.1, "z": -0.4}, "orientation": {"x": 0.0, "y": _S, "z": 0.0, "w": _S},
        "buttons": [{"value": 0.9, "pressed": True}, {"value": 0.3, "pressed": False}, {"value": 0, "pressed": False},
                    {"value": 1, "pressed": True}, {"value": 1, "pressed": True}, {"value": 0, "pressed": False}],
        "axes": [0, 0, 0.25, -0.8]}  # stick pushed up (forward): WebXR axis 3 is negative
RIGHT = {"position": {"x": -0.2, "y": 1.0, "z": -0.5}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
         "buttons": [{"value": 0, "pressed": False}, {"value": 1.0, "pressed": True}, {"value": 0, "pressed": False},
                     {"value": 0, "pressed": False}, {"value": 0, "pressed": False}, {"value": 1, "pressed": True}],
         "axes": [0, 0, -0.5, 0.5]}

# Emulates the XR frame loop: sends window.chorusSnapshot every 15 ms through the page's own hook.
FRAME_LOOP = "s => { window.chorusSnapshot = s; setInterval(() => chorusTest.sendControllers(window.chorusSnapshot), 15); }"


@contextmanager
def headset_page(device: WebXRDevice) -> Iterator[tuple[object, list[str]]]:
    """The headset page in headless Chromium, opened at the address the terminal prints (with its pairing
    code) and connected; yields the page and the errors it raised."""
    if not CHROMIUM.exists():
        pytest.skip("needs Debian's chromium at /usr/bin/chromium: apt-get install chromium")
    playwright_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright (a pinned dependency)")
    with playwright_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_context(ignore_https_errors=True).new_page()
            errors: list[str] = []
            page.on("pageerror", lambda err: errors.append(str(err)))
            page.goto(device.url)
            page.wait_for_function("() => chorusTest.status().startsWith('connected')", timeout=10_000)
            yield page, errors
        finally:
            browser.close()


@pytest.mark.timeout(60)
def test_browser_to_device_and_reconnect(cert: tuple[Path, Path]) -> None:
    cert_path, key_path = cert
    device = WebXRDevice(cert_path, key_path, host="127.0.0.1", port=0)
    port = device.server.port
    try:
        with headset_page(device) as (page, errors):
            page.evaluate(FRAME_LOOP, {"left": LEFT, "right": RIGHT})

            state = wait_for(device.poll, what="the first state from the page")
            np.testing.assert_allclose(state.left.position, [0.2, 1.1, -0.4])
            np.testing.assert_allclose(state.left.orientation, [_S, 0.0, _S, 0.0])  # reordered to w, x, y, z
            np.testing.assert_allclose(state.right.orientation, [1.0, 0.0, 0.0, 0.0])
            assert state.left.trigger == pytest.approx(0.9) and state.left.grip == pytest.approx(0.3)
            np.testing.assert_allclose(state.left.joystick, [0.25, 0.8])  # y forward positive
            np.testing.assert_allclose(state.right.joystick, [-0.5, -0.5])
            assert state.left.joystick_pressed and not state.right.joystick_pressed
            assert state.right.grip == 1.0 and state.right.trigger == 0.0
            assert state.head_track_left and state.head_track_off  # left X; right B alone
            assert not state.head_track_right and not state.takeover
            page.wait_for_function("() => /^connected · ack \\d+ ms/.test(chorusTest.status())", timeout=5_000)

            # Kill the websocket: the page must notice and come back by itself to the same port.
            device.server.stop()
            assert device.poll() is None
            page.wait_for_function("() => chorusTest.status().startsWith('reconnecting')", timeout=5_000)
            device.server.start()  # same object, same port
            assert device.server.port == port
            left_y = dict(LEFT, buttons=[*LEFT["buttons"][:4], {"value": 0, "pressed": False},
                                         {"value": 1, "pressed": True}])
            page.evaluate("s => { window.chorusSnapshot = s; }", {"left": left_y, "right": None})
            state = wait_for(lambda: (s := device.poll()) is not None and not s.right.connected and s,
                             timeout=10.0, what="states after the reconnect")
            assert state.head_track_off and not state.head_track_left and not state.takeover
            assert state.left.connected and state.left.trigger == pytest.approx(0.9)
            page.wait_for_function("() => chorusTest.status().startsWith('connected')", timeout=5_000)
            assert errors == []
    finally:
        device.close()


@pytest.mark.timeout(60)
def test_browser_shows_the_camera_panel(cert: tuple[Path, Path]) -> None:
    """Frames offered to the server reach the page's panel (its pixels change with them), with a latency,
    and the operator's status arrives beside them."""
    cert_path, key_path = cert
    device = WebXRDevice(cert_path, key_path, host="127.0.0.1", port=0)
    try:
        with headset_page(device) as (page, errors):
            device.server.offer_frame(camera_image(3, (220, 20, 20), width=160, height=120))
            page.wait_for_function("() => chorusTest.camera().seq === 3", timeout=10_000)
            shown = page.evaluate("chorusTest.camera()")
            assert (shown["name"], shown["width"], shown["height"]) == ("head_rgb", 160, 120)
            assert shown["latencyMs"] >= 0 and shown["operator"] is None
            red = page.evaluate("chorusTest.panelPixel(0.5, 0.4)")
            assert red[0] > 180 and max(red[1:]) < 60, red

            device.show_status(OperatorStatusTracker().update(
                DeviceState(left=ControllerState(trigger=1.0), head_track_left=True)))
            page.wait_for_function("() => chorusTest.camera().operator !== null", timeout=10_000)
            assert page.evaluate("chorusTest.camera().operator") == {
                "type": "status", "left": {"clutch": True}, "right": {"clutch": False}, "head": "left",
                "walking": False, "connected": True}
            for seq in range(4, 12):  # a stream: the panel follows it and counts its rate
                device.server.offer_frame(camera_image(seq, (20, 20, 220), width=160, height=120))
                time.sleep(0.05)
            page.wait_for_function("() => chorusTest.camera().seq === 11", timeout=10_000)
            blue = page.evaluate("chorusTest.panelPixel(0.5, 0.4)")
            assert blue[2] > 180 and max(blue[:2]) < 60, blue
            shown = page.evaluate("chorusTest.camera()")
            assert shown["frames"] >= 2 and shown["fps"] > 0 and shown["latencyMs"] >= 0
            # As VR draws it (WebGL, the panel floating ahead): the picture above, the status bar below,
            # and the room around it.
            above, middle, below, outside = page.evaluate("chorusTest.renderPanelInGL(64, [0.68, 0.5, 0.26, 0.95])")
            for pixel in (above, middle):
                assert pixel[2] > 180 and max(pixel[:2]) < 60, (above, middle)
            assert not (below[2] > 180 and max(below[:2]) < 60), below
            assert outside == [18, 18, 26], outside  # the clear colour: the panel is not everywhere
            assert errors == []
    finally:
        device.close()


def test_bench_headset_measures_encoding_and_relay() -> None:
    from teleop_service.webxr.bench import run_benchmark

    (row,) = run_benchmark(frames=3, sizes=((64, 48),))
    assert row["size"] == "64x48" and row["raw_bytes"] == 64 * 48 * 3
    assert 0 < row["jpeg_bytes"] < row["raw_bytes"] and row["raw_over_jpeg"] > 1
    assert row["encode_p50_ms"] > 0 and row["relay_p95_ms"] >= row["relay_p50_ms"] > 0
