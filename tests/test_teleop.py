"""The teleop service: keyboard mapping, the command it builds, and the service as a process over Zenoh
with the keyboard (through a pseudo-terminal) and with the headset page in a real headless Chromium
(controllers to the bus; the robot's head camera and the operator's status back to the page)."""

import fcntl
import io
import os
import pty
import struct
import subprocess
import sys
import termios
import threading
import time

import numpy as np
import pytest

from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from schemas.messages import CameraFrame, Intrinsics, Pose, RobotState, TeleopCommand
from schemas.topics import Topics
from teleop_service.devices.base import ControllerState, DeviceState
from teleop_service.devices.keyboard import KeyboardMapper
from teleop_service.operator_status import OperatorStatusTracker
from teleop_service.service import command_fields
from teleop_service.status_line import CLEAR_LINE, StatusLine
from tests.conftest import ROOT, client, free_port, services_running, start_service, wait_for, write_manifest
from tests.test_webxr import CHROMIUM, CHROMIUM_ARGS, FRAME_LOOP, LEFT, RIGHT

from wbc_service.ik import ArmIK

TOPICS = Topics("sim0")
SPEC = default_spec()


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_keyboard_engages_moves_grips_and_presses_buttons():
    clock = Clock()
    keys = KeyboardMapper(clock)
    for key in "1wwr]]":  # engage the left arm, 2 cm forward, 1 cm up, grip half
        keys.feed(key)
    state = keys.state()
    assert state.left.trigger == 1.0 and state.right.trigger == 0.0
    assert np.allclose(state.left.position, [0.02, 0.0, 0.01]) and state.left.grip == 0.5
    keys.feed("1")
    keys.feed("w")  # released: the controller no longer moves
    assert keys.state().left.trigger == 0.0 and np.allclose(keys.state().left.position, [0.02, 0.0, 0.01])
    keys.feed("i")
    keys.feed(",")
    state = keys.state()
    assert np.allclose(state.left.joystick, [0.0, 1.0]) and state.head_track_left
    clock.now = 0.5  # impulses fade: a terminal reports no key releases
    state = keys.state()
    assert np.allclose(state.left.joystick, [0.0, 0.0]) and not state.head_track_left


def test_the_status_line_says_what_the_keys_did_a_line_per_change_off_a_terminal():
    keys, tracker = KeyboardMapper(Clock()), OperatorStatusTracker()
    out = io.StringIO()
    line = StatusLine(out, "keyboard")
    assert not line.in_place  # a buffer is no terminal

    def press(sequence: str) -> list[str]:
        before = len(out.getvalue().splitlines())
        for key in sequence:
            keys.feed(key)
            state = keys.state()
            line.show(tracker.update(state), state.last_input)
        return out.getvalue().splitlines()[before:]

    shown = press("t1" + "w" * 8 + "r" * 4)  # the new user's session: take over, engage left, forward, up
    assert len(shown) == 14  # every key changed the line: a repeated key shows its count
    assert shown[0] == "keyboard connected | engaged: none | grips L0.00 R0.00 | head fixed | sticks: thumbs | last key t"
    assert shown[1].startswith("keyboard connected | engaged: left | ") and shown[1].endswith("last key 1")
    assert shown[9].endswith("last key w x8") and shown[-1].endswith("last key r x4")
    assert press("2]]}.")[-1] == ("keyboard connected | engaged: left+right | grips L0.50 R0.25 | head on right hand | "
                                  "sticks: thumbs | last key .")
    assert press(" ")[-1].endswith("| sticks: WALK | last key space")
    assert press("q")[-1].endswith("last key q (no action)")
    state = keys.state()
    line.show(tracker.update(state), state.last_input)  # nothing changed: no line
    assert len(out.getvalue().splitlines()) == 21
    line.show(tracker.update(None), None)  # the device is gone: the robot holds, the modes are kept
    assert out.getvalue().splitlines()[-1] == ("keyboard DISCONNECTED: the robot holds | grips L0.50 R0.25 | "
                                               "head on right hand | sticks: WALK | last key q (no action)")


def test_on_a_terminal_the_status_line_is_redrawn_in_place_below_the_log():
    keys, tracker = KeyboardMapper(Clock()), OperatorStatusTracker()
    out, log = io.StringIO(), io.StringIO()
    line = StatusLine(out, "keyboard", in_place=True)
    keys.feed("1")
    line.show(tracker.update(keys.state()), keys.state().last_input)
    first = out.getvalue()
    assert first.startswith(CLEAR_LINE) and "engaged: left" in first and "\n" not in first
    line.log_stream(log).write("device.connected\n")  # a log line: the status line is cleared, then drawn again
    assert log.getvalue() == "device.connected\n" and out.getvalue() == first + CLEAR_LINE + first
    line.close()
    assert out.getvalue().endswith("\n")  # the shell's prompt comes on a line of its own


def test_a_status_line_wider_than_its_terminal_is_cut_to_fit():
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 40, 0, 0))  # 24 rows, 40 columns
    with os.fdopen(slave, "w") as terminal:
        line = StatusLine(terminal, "keyboard")
        assert line.in_place
        line.show(OperatorStatusTracker().update(DeviceState()), "key w")
    drawn = os.read(master, 4096).decode()
    os.close(master)
    assert drawn == CLEAR_LINE + "keyboard connected | engaged: none | g~"  # 39 columns: it never wraps


def test_the_whole_body_controller_knows_every_device_by_the_name_its_commands_carry():
    from teleop_service.devices.gamepad import Gamepad
    from teleop_service.devices.keyboard import Keyboard
    from teleop_service.devices.scripted import ScriptedDevice
    from teleop_service.devices.webxr import WebXRDevice
    from wbc_service.device_frames import DEVICE_FRAMES

    assert {device.name for device in (Gamepad, Keyboard, ScriptedDevice, WebXRDevice)} == set(DEVICE_FRAMES)


def test_commands_are_clipped_into_range_and_normalised():
    wild = ControllerState(orientation=np.array([2.0, 0.0, 0.0, 0.0]), trigger=1.2, grip=-0.1,
                           joystick=np.array([1.5, -2.0]))
    command = TeleopCommand(header=_header(), **command_fields(DeviceState(left=wild), "test"))
    assert command.left.trigger == 1.0 and command.left.grip == 0.0
    assert np.allclose(command.left.joystick, [1.0, -1.0]) and np.allclose(command.left.pose.orientation, [1, 0, 0, 0])


def _header():
    from tests.test_codec import header

    return header()


@pytest.mark.integration
@pytest.mark.integration
def test_chorus_teleop_run_with_the_keyboard_moves_the_simulated_hand_and_says_so(tmp_path, router):
    """What a user does: a stack (the simulator, and the controller with its default device frame), then
    `chorus teleop run --device keyboard` on a terminal; t, 1, w x8 and r x4 take the left hand 8 cm forward
    and 4 cm up, and the status line on that terminal says the left arm is engaged."""
    manifest = write_manifest(tmp_path / "stack.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "none", "cameras": []}},
        {"name": "wbc", "kind": "wbc", "params": {"source": "teleop", "variant": "shelf"}},
    ])
    ik = ArmIK(SPEC, variant_path(DEFAULT_SPEC_PATH, SPEC, "shelf"))
    with client(router) as bus, services_running(manifest, ("sim", "wbc")):
        states = bus.subscriber(TOPICS.state, RobotState, spec=SPEC)
        wait_for(lambda: states.latest(), 60, what="the simulator's state")

        def left_hand() -> np.ndarray:
            return ik.forward(states.latest().message.position)["left_hand"][:3, 3]

        start_hand = left_hand()
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 200, 0, 0))
        teleop = subprocess.Popen([sys.executable, "-m", "cli", "teleop", "run", "--device", "keyboard",
                                   "--connect", router], cwd=ROOT, stdin=slave, stdout=slave, stderr=slave)
        os.close(slave)
        shown = bytearray()

        def read_terminal() -> None:
            while True:
                try:
                    chunk = os.read(master, 4096)
                except OSError:  # the terminal's other end closed
                    return
                if not chunk:
                    return
                shown.extend(chunk)

        reader = threading.Thread(target=read_terminal, daemon=True)
        reader.start()
        try:
            wait_for(lambda: b"keyboard connected" in shown, 60, what="the status line")
            for key in "t1" + "w" * 8 + "r" * 4:
                os.write(master, key.encode())
                time.sleep(0.05)
            target = start_hand + np.array([0.08, 0.0, 0.04])
            wait_for(lambda: np.linalg.norm(left_hand() - target) < 0.015, 20,
                     what="the left hand 8 cm forward and 4 cm up")
            wait_for(lambda: b"engaged: left |" in shown and b"last key r" in shown, 10,
                     what="the status line saying the left arm is engaged")
        finally:
            teleop.terminate()
            teleop.wait(timeout=30)
            os.close(master)
            reader.join(timeout=5)


def test_keyboard_teleop_service_publishes_commands(tmp_path, router):
    manifest = write_manifest(tmp_path / "teleop.yaml", router,
                              [{"name": "teleop", "kind": "teleop", "params": {"device": "keyboard"}}])
    master, slave = pty.openpty()
    with client(router, "robot") as bus:
        commands = bus.subscriber(TOPICS.teleop_command, TeleopCommand)
        teleop = start_service(manifest, "teleop", stdin=slave)
        os.close(slave)
        try:
            wait_for(lambda: commands.latest(), 30, what="the first command")
            os.write(master, b"2ddd")  # engage the right arm, 3 cm to the right
            wait_for(lambda: commands.latest().message.right.trigger == 1.0
                     and np.allclose(commands.latest().message.right.pose.position, [0, -0.03, 0]), 10,
                     what="the engaged, moved right controller")
            assert commands.latest().message.device == "keyboard"
        finally:
            teleop.terminate()
            teleop.communicate(timeout=20)
            os.close(master)


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_headset_page_to_bus(tmp_path, router):
    if not CHROMIUM.exists():
        pytest.skip("needs Debian's chromium at /usr/bin/chromium: apt-get install chromium")
    from playwright.sync_api import sync_playwright

    port = free_port()
    manifest = write_manifest(tmp_path / "teleop.yaml", router, [{"name": "teleop", "kind": "teleop", "params": {
        "device": "webxr", "webxr_host": "127.0.0.1", "webxr_port": port, "certificate_dir": str(tmp_path / "certs"),
        "webxr_pairing_code": "test-pairing-code"}}])
    with client(router, "robot") as bus:
        commands = bus.subscriber(TOPICS.teleop_command, TeleopCommand)
        head_camera = bus.publisher(TOPICS.camera("head_rgb"), CameraFrame)
        depth_camera = bus.publisher(TOPICS.camera("head_rgb"), CameraFrame)  # misnamed: the headset refuses it
        green = np.broadcast_to(np.array([30, 200, 40], np.uint8), (96, 128, 3)).copy()
        intrinsics = Intrinsics(width=128, height=96, fx=100.0, fy=100.0, cx=64.0, cy=48.0)
        teleop = start_service(manifest, "teleop")
        try:
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
                try:
                    page = browser.new_context(ignore_https_errors=True).new_page()
                    deadline = time.monotonic() + 30
                    while True:  # the service is still starting: its page appears when it is up
                        try:
                            page.goto(f"https://127.0.0.1:{port}/?pair=test-pairing-code")
                            break
                        except Exception:
                            if time.monotonic() > deadline:
                                raise
                            time.sleep(0.5)
                    page.wait_for_function("() => chorusTest.status().startsWith('connected')", timeout=10_000)
                    assert commands.latest() is None  # nothing is sent before the headset sends
                    page.evaluate(FRAME_LOOP, {"left": LEFT, "right": RIGHT})
                    wait_for(lambda: commands.latest(), 10, what="a command from the page")
                    # The robot's head camera, at 20 Hz, reaches the page's panel through the service.
                    depth_camera.publish(camera="head_rgb", encoding="depth32f", image=np.ones((96, 128), np.float32),
                                         intrinsics=intrinsics, world_T_camera=Pose.identity())
                    for _ in range(10):
                        head_camera.publish(camera="head_rgb", encoding="rgb8", image=green, intrinsics=intrinsics,
                                            world_T_camera=Pose.identity())
                        time.sleep(0.05)
                    page.wait_for_function("() => chorusTest.camera().seq === 9", timeout=10_000)
                    shown = page.evaluate("chorusTest.camera()")
                    assert (shown["name"], shown["width"], shown["height"]) == ("head_rgb", 128, 96)
                    assert shown["frames"] >= 2 and shown["latencyMs"] > 0
                    pixel = page.evaluate("chorusTest.panelPixel(0.5, 0.4)")
                    assert pixel[1] > 160 and max(pixel[0], pixel[2]) < 80, pixel
                    # LEFT holds its trigger: the left arm's clutch is engaged. LEFT's X and RIGHT's B rose
                    # on the same tick: as in the controller, "off" is applied after "left".
                    operator = shown["operator"]
                    assert operator["left"]["clutch"] and not operator["right"]["clutch"]
                    assert operator["head"] == "off" and operator["connected"]
                finally:
                    browser.close()
            command = commands.latest().message
            assert command.device == "webxr" and command.left.trigger == pytest.approx(0.9)
            assert np.allclose(command.left.joystick, [0.25, 0.8]) and command.buttons.head_track_left
            time.sleep(1.0)  # the browser is gone: the service stops publishing (the robot's watchdog holds)
            last = commands.latest().message.header.seq
            time.sleep(0.5)
            assert commands.latest().message.header.seq == last
        finally:
            teleop.terminate()
            out, _ = teleop.communicate(timeout=20)
    assert "device.disconnected" in out
    assert "wrong_encoding" in out  # the depth frame: refused and logged, the service went on


@pytest.mark.parametrize("args, says", [
    (["shot.jpg"], "the screenshot is a .png"),
    (["missing/shot.png"], "no such directory missing"),
    (["shot.png", "--chromium", "/nonexistent/chromium"], "--chromium /nonexistent/chromium: not found"),
    (["shot.png", "--task", "juggling", "--chromium", "/bin/sh"], "unknown task 'juggling'"),
])
def test_screenshot_refuses_bad_arguments(tmp_path, monkeypatch, args, says):
    from typer.testing import CliRunner

    from teleop_service.cli import teleop_app

    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(teleop_app, ["screenshot", *args])
    assert result.exit_code == 2 and says in " ".join(result.output.split()), result.output
    assert not list(tmp_path.iterdir())
