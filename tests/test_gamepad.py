"""The gamepad device: its mapping as a pure function of input snapshots, pygame events folded into the
snapshot, and the whole device path on SDL's dummy drivers — a virtual game controller attached through
SDL_JoystickAttachVirtual (SDL ≥ 2.0.14, reached through ctypes in pygame's own SDL), synthetic events
posted with pygame.event.post, and hot-plug."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest

from teleop_service.devices import gamepad as gp  # sets the dummy SDL drivers before pygame starts
from teleop_service.devices.gamepad import (CONTROLLER_AXES, CONTROLLER_BUTTONS, Gamepad, GamepadConfig,
                                            GamepadMapper, PadSnapshot, apply_event, shape_stick)

pygame = gp.pygame
DT = 0.05
SPEED = GamepadConfig().translation_speed


def snap(axes: dict[str, float] | None = None, *held: str) -> PadSnapshot:
    s = PadSnapshot()
    s.axes.update(axes or {})
    s.buttons.update({b: True for b in held})
    return s


# -- the mapping ---------------------------------------------------------------------------------------------
def test_rest_is_neutral() -> None:
    st = GamepadMapper().step(PadSnapshot(), DT)
    for c in (st.left, st.right):
        assert c.connected and c.trigger == 0.0 and c.grip == 0.0 and not c.joystick_pressed
        np.testing.assert_array_equal(c.joystick, [0.0, 0.0])
        np.testing.assert_array_equal(c.orientation, [1.0, 0.0, 0.0, 0.0])
    assert not (st.head_track_left or st.head_track_right or st.head_track_off or st.takeover)


def test_engaged_left_stick_integrates_the_left_position() -> None:
    m = GamepadMapper()
    start_l, start_r = m.position["left"].copy(), m.position["right"].copy()
    # full forward (SDL y is negative up) while LB is held, for 10 polls of 50 ms
    for _ in range(10):
        st = m.step(snap({"lefty": -1.0}, "leftshoulder"), DT)
    assert st.left.trigger == 1.0 and st.right.trigger == 0.0
    np.testing.assert_allclose(st.left.position - start_l, [10 * DT * SPEED, 0.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(st.right.position, start_r)
    np.testing.assert_array_equal(st.left.joystick, [0.0, 0.0])  # the stick drives the arm, not the thumb
    # stick right = −y (robot y is left), D-pad up = +z at the vertical speed
    st = m.step(snap({"leftx": 1.0}, "leftshoulder", "dpup"), DT)
    np.testing.assert_allclose(st.left.position - start_l,
                               [10 * DT * SPEED, -DT * SPEED, DT * GamepadConfig().vertical_speed], atol=1e-12)
    # released: the position holds whatever the stick does, and the stick is the thumb again
    held = st.left.position.copy()
    st = m.step(snap({"leftx": 1.0, "lefty": -1.0}), DT)
    assert st.left.trigger == 0.0
    np.testing.assert_array_equal(st.left.position, held)
    np.testing.assert_allclose(st.left.joystick, [1 / math.sqrt(2), 1 / math.sqrt(2)])  # clipped to unit length


def test_right_side_and_yaw() -> None:
    m = GamepadMapper()
    start = m.position["right"].copy()
    for _ in range(4):
        st = m.step(snap({"righty": 1.0}, "rightshoulder", "dpleft"), DT)  # backwards, yaw left
    np.testing.assert_allclose(st.right.position - start, [-4 * DT * SPEED, 0, 0], atol=1e-12)
    yaw = 4 * DT * GamepadConfig().yaw_rate
    np.testing.assert_allclose(st.right.orientation, [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    np.testing.assert_array_equal(st.left.orientation, [1, 0, 0, 0])  # the D-pad moves engaged sides only


def test_dead_zone_max_dt_and_workspace() -> None:
    assert shape_stick(0.1, 0.1, 0.15) == (0.0, 0.0)
    x, _ = shape_stick(0.575, 0.0, 0.15)
    assert x == pytest.approx(0.5)
    m = GamepadMapper()
    start = m.position["left"].copy()
    st = m.step(snap({"lefty": -0.1}, "leftshoulder"), DT)  # inside the dead zone: no drift
    np.testing.assert_array_equal(st.left.position, start)
    st = m.step(snap({"lefty": -1.0}, "leftshoulder"), 5.0)  # a stalled loop integrates max_dt at most
    assert st.left.position[0] - start[0] == pytest.approx(GamepadConfig().max_dt * SPEED)
    for _ in range(200):
        st = m.step(snap({"lefty": -1.0}, "leftshoulder"), 0.1)
    assert st.left.position[0] - start[0] == pytest.approx(GamepadConfig().workspace_m)


def test_thumb_grip_stick_press_and_buttons() -> None:
    m = GamepadMapper()
    st = m.step(snap({"rightx": -1.0, "lefttrigger": 1.0, "righttrigger": 0.525}, "leftstick", "x", "start"), DT)
    np.testing.assert_allclose(st.right.joystick, [-1.0, 0.0])
    assert st.left.grip == 1.0 and st.right.grip == pytest.approx(0.5)
    assert st.left.joystick_pressed and not st.right.joystick_pressed
    assert st.head_track_left and st.takeover and not st.head_track_right and not st.head_track_off
    st = m.step(snap({}, "b", "y"), DT)
    assert st.head_track_right and st.head_track_off and not st.head_track_left and not st.takeover
    # the stick press is suppressed while that side's arm is engaged
    st = m.step(snap({}, "leftstick", "leftshoulder", "rightstick"), DT)
    assert not st.left.joystick_pressed and st.right.joystick_pressed


def test_the_last_button_pressed_is_named_for_the_status_line() -> None:
    m = GamepadMapper()
    assert m.step(PadSnapshot(), DT).last_input is None
    assert m.step(snap({}, "leftshoulder"), DT).last_input == "button LB"
    assert m.step(snap({}, "leftshoulder"), DT).last_input == "button LB"  # held is one press
    m.step(PadSnapshot(), DT)
    assert m.step(snap({}, "leftshoulder"), DT).last_input == "button LB x2"
    assert m.step(snap({}, "leftshoulder", "x"), DT).last_input == "button X"


# -- events into the snapshot --------------------------------------------------------------------------------
def test_controller_and_raw_events_fold_into_the_snapshot() -> None:
    s = PadSnapshot()
    E = pygame.event.Event
    assert apply_event(s, E(pygame.CONTROLLERAXISMOTION, instance_id=0, axis=1, value=-32768), "controller")
    assert apply_event(s, E(pygame.CONTROLLERAXISMOTION, instance_id=0, axis=5, value=32767), "controller")
    assert apply_event(s, E(pygame.CONTROLLERBUTTONDOWN, instance_id=0, button=9), "controller")
    assert s.axes["lefty"] == -1.0 and s.axes["righttrigger"] == 1.0 and s.buttons["leftshoulder"]
    assert not apply_event(s, E(pygame.JOYAXISMOTION, instance_id=0, axis=0, value=1.0), "controller")
    assert apply_event(s, E(pygame.CONTROLLERBUTTONUP, instance_id=0, button=9), "controller")
    assert not s.buttons["leftshoulder"]
    r = PadSnapshot()
    assert apply_event(r, E(pygame.JOYAXISMOTION, instance_id=0, axis=2, value=-1.0), "joystick")  # LT at rest
    assert apply_event(r, E(pygame.JOYAXISMOTION, instance_id=0, axis=5, value=1.0), "joystick")  # RT full
    assert apply_event(r, E(pygame.JOYBUTTONDOWN, instance_id=0, button=4), "joystick")  # LB
    assert apply_event(r, E(pygame.JOYHATMOTION, instance_id=0, hat=0, value=(1, 1)), "joystick")
    assert r.axes["lefttrigger"] == 0.0 and r.axes["righttrigger"] == 1.0 and r.buttons["leftshoulder"]
    assert r.buttons["dpup"] and r.buttons["dpright"] and not r.buttons["dpdown"]


# -- the device, on a virtual pad ----------------------------------------------------------------------------
def _sdl() -> ctypes.CDLL:
    """pygame's own SDL (already loaded by pygame; dlopen gives the same library)."""
    with open("/proc/self/maps") as f:
        paths = {line.split()[-1] for line in f if "libSDL2-2" in line or "libSDL2.so" in line}
    paths = [p for p in paths if "SDL2_" not in p.rsplit("/", 1)[-1]]
    if not paths:
        pytest.skip("pygame's SDL library not found in this process")
    lib = ctypes.CDLL(sorted(paths)[0])
    if not hasattr(lib, "SDL_JoystickAttachVirtual"):
        pytest.skip("this SDL has no virtual joysticks")
    lib.SDL_JoystickAttachVirtual.restype = ctypes.c_int
    lib.SDL_JoystickAttachVirtual.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int]
    lib.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
    lib.SDL_JoystickOpen.restype = ctypes.c_void_p
    lib.SDL_JoystickOpen.argtypes = [ctypes.c_int]
    lib.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
    lib.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
    lib.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
    lib.SDL_JoystickSetVirtualHat.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
    return lib


class VirtualPad:
    """An SDL virtual game controller (SDL_JOYSTICK_TYPE_GAMECONTROLLER: the standard layout), or with
    ``raw`` a joystick SDL has no mapping for (6 axes, 11 buttons, 1 hat: read in the xpad layout)."""

    def __init__(self, lib: ctypes.CDLL, raw: bool = False) -> None:
        self.lib = lib
        self.index = (lib.SDL_JoystickAttachVirtual(0, 6, 11, 1) if raw else
                      lib.SDL_JoystickAttachVirtual(1, len(CONTROLLER_AXES), len(CONTROLLER_BUTTONS), 0))
        if self.index < 0:
            pytest.skip("SDL could not attach a virtual joystick")
        self.handle = lib.SDL_JoystickOpen(self.index)

    def axis(self, name: str, value: int) -> None:
        self.lib.SDL_JoystickSetVirtualAxis(self.handle, CONTROLLER_AXES.index(name), value)

    def button(self, name: str, down: bool) -> None:
        self.lib.SDL_JoystickSetVirtualButton(self.handle, CONTROLLER_BUTTONS.index(name), int(down))

    def raw_axis(self, index: int, value: int) -> None:
        self.lib.SDL_JoystickSetVirtualAxis(self.handle, index, value)

    def raw_button(self, index: int, down: bool) -> None:
        self.lib.SDL_JoystickSetVirtualButton(self.handle, index, int(down))

    def hat(self, value: int) -> None:  # SDL_HAT_UP 1, RIGHT 2, DOWN 4, LEFT 8
        self.lib.SDL_JoystickSetVirtualHat(self.handle, 0, value)

    def detach(self) -> None:
        if self.handle:
            self.lib.SDL_JoystickClose(self.handle)
            self.lib.SDL_JoystickDetachVirtual(self.index)
            self.handle = None


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def device():
    clock = FakeClock()
    dev = Gamepad(clock=clock)
    assert dev.poll() is None  # no pad: SDL's dummy drivers have none; also initialises pygame
    lib = _sdl()
    pads: list[VirtualPad] = []

    def attach(raw: bool = False) -> VirtualPad:
        pads.append(VirtualPad(lib, raw))
        return pads[-1]

    yield dev, clock, attach
    dev.close()
    for p in pads:
        p.detach()
    pygame.event.get()


def post(type_: int, **kw) -> None:
    pygame.event.post(pygame.event.Event(type_, **kw))


def test_device_synthetic_events(device) -> None:
    dev, clock, attach = device
    attach()
    st = dev.poll()  # hot-plugged: opened, nothing integrated on its first poll
    assert st is not None and dev.kind == "controller" and st.left.trigger == 0.0
    start = st.left.position.copy()
    iid = dev.instance_id
    LB, LY = CONTROLLER_BUTTONS.index("leftshoulder"), CONTROLLER_AXES.index("lefty")
    post(pygame.CONTROLLERBUTTONDOWN, instance_id=iid, button=LB)
    post(pygame.CONTROLLERAXISMOTION, instance_id=iid, axis=LY, value=-32767)
    post(pygame.CONTROLLERBUTTONDOWN, instance_id=iid + 1000, button=CONTROLLER_BUTTONS.index("x"))  # another pad
    for _ in range(8):
        clock.t += DT
        st = dev.poll()
    assert st.left.trigger == 1.0 and not st.head_track_left
    np.testing.assert_allclose(st.left.position - start, [8 * DT * SPEED, 0, 0], atol=1e-9)
    post(pygame.CONTROLLERBUTTONUP, instance_id=iid, button=LB)
    post(pygame.CONTROLLERAXISMOTION, instance_id=iid, axis=CONTROLLER_AXES.index("lefttrigger"), value=32767)
    post(pygame.CONTROLLERBUTTONDOWN, instance_id=iid, button=CONTROLLER_BUTTONS.index("leftstick"))
    post(pygame.CONTROLLERBUTTONDOWN, instance_id=iid, button=CONTROLLER_BUTTONS.index("b"))
    post(pygame.CONTROLLERBUTTONDOWN, instance_id=iid, button=CONTROLLER_BUTTONS.index("start"))
    clock.t += DT
    st = dev.poll()
    assert st.left.trigger == 0.0 and st.left.grip == 1.0 and st.left.joystick_pressed
    np.testing.assert_allclose(st.left.joystick, [0.0, 1.0])  # the stick, still forward, is the thumb now
    assert st.head_track_right and st.takeover and not st.head_track_off


def test_device_real_sdl_input_and_hot_plug(device) -> None:
    dev, clock, attach = device
    pad = attach()
    pad.button("rightshoulder", True)  # held before the device opens it: read at open
    st = dev.poll()
    assert st is not None and st.right.trigger == 1.0
    start = st.right.position.copy()
    pad.axis("rightx", 32767)  # SDL itself sends the events
    pad.button("y", True)
    for _ in range(4):
        clock.t += DT
        st = dev.poll()
    np.testing.assert_allclose(st.right.position - start, [0, -4 * DT * SPEED, 0], atol=1e-3)
    assert st.head_track_off
    pad.detach()  # unplugged: None, and the robot holds
    clock.t += DT
    assert dev.poll() is None and dev.kind is None
    pad2 = attach()  # plugged again: opened, with a fresh state
    clock.t += DT
    st = dev.poll()
    assert st is not None and st.right.trigger == 0.0 and not st.head_track_off
    pad2.axis("lefttrigger", 32767)
    clock.t += DT
    assert dev.poll().left.grip == 1.0


def test_device_raw_joystick_fallback(device) -> None:
    dev, clock, attach = device
    pad = attach(raw=True)
    st = dev.poll()
    assert st is not None and dev.kind == "joystick"
    assert st.left.grip == 0.0 and st.right.grip == 0.0  # raw triggers start released
    start = st.left.position.copy()
    pad.raw_button(4, True)  # LB
    pad.hat(1)  # D-pad up
    pad.raw_axis(5, 32767)  # RT full (raw triggers run −1..1)
    pad.raw_axis(3, -32768)  # right stick full left: the right thumb
    pad.raw_button(7, True)  # Start
    for _ in range(5):
        clock.t += DT
        st = dev.poll()
    assert st.left.trigger == 1.0 and st.right.grip == 1.0 and st.takeover
    np.testing.assert_allclose(st.right.joystick, [-1.0, 0.0])
    np.testing.assert_allclose(st.left.position - start, [0, 0, 5 * DT * GamepadConfig().vertical_speed], atol=1e-9)
