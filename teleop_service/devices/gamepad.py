"""A standard Xbox-style gamepad (through pygame/SDL) as a teleop device.

A pad has no 6-DoF pose, so each hand controller's pose is *virtual*: the device keeps a position and a
yaw per side and integrates the sticks into them (velocity × dt) while that side's arm is engaged. The
whole-body controller only uses the pose's change since engagement (DESIGN.md §5), so where the virtual
pose starts does not matter. Poses are in the robot's base frame convention — x forward, y left, z up —
which the whole-body controller knows this device's commands (``device: gamepad``) to be in.

Mapping (SDL game-controller names; A, Back/View and Guide are unused):

=====================  ==========================================================================
LB held                left arm engaged: ``left.trigger = 1.0`` (released: 0.0, the arm holds)
RB held                right arm engaged: ``right.trigger = 1.0``
left stick, LB held    left virtual position: stick forward = +x, stick right = −y, at
                       ``translation_speed`` (0.25 m/s) at full deflection
right stick, RB held   the same for the right virtual position
D-pad up / down        +z / −z at ``vertical_speed`` (0.15 m/s), for every engaged side
D-pad left / right     yaw (about z) +/− at ``yaw_rate`` (90°/s), for every engaged side;
                       the orientation is otherwise identity
left stick, LB free    ``left.joystick`` = (stick right, stick forward): the thumb, or walking
                       once the controller has toggled it (each axis −1..1)
right stick, RB free   ``right.joystick``, the same
L3 / R3 (stick press)  ``left/right.joystick_pressed`` (the walking toggle is edge-detected
                       downstream); suppressed while that side is engaged, so pressing the stick
                       while moving the arm cannot toggle walking
LT / RT (analog)       ``left/right.grip`` 0..1: the four fingers
X                      ``head_track_left``  (levels, held while the button is)
B                      ``head_track_right``
Y                      ``head_track_off``
Start / Menu           ``takeover``
=====================  ==========================================================================

Shaping: the sticks have a radial dead zone (``stick_dead_zone`` 0.15 of full deflection), rescaled so
the output rises continuously from 0 at its edge to 1 at full deflection; the triggers a dead zone of
``trigger_dead_zone`` (0.05), rescaled the same way. The virtual positions stay within
``workspace_m`` (1 m) of their start on each axis (motion past it is dropped, not wrapped), and a poll
integrates at most ``max_dt`` (0.1 s), so a stalled loop cannot make an arm jump.

Input: a pad SDL recognises as a game controller (its mapping database covers Xbox, PlayStation,
Switch Pro and most clones) is read through SDL's game-controller API, whose layout is the same on every
platform. Any other joystick is read through the raw joystick API with the Linux ``xpad`` layout of an
Xbox pad (axes 0 left x, 1 left y, 2 LT, 3 right x, 4 right y, 5 RT; buttons 0 A, 1 B, 2 X, 3 Y,
4 LB, 5 RB, 6 Back, 7 Start, 8 Guide, 9 L3, 10 R3; hat 0 the D-pad).

The state is kept from pygame's events (``apply_event``; the pad's state is read once when it is
opened), and mapped by a pure class (``GamepadMapper``) that consumes a normalised snapshot, so both are
testable without a pad. ``poll()`` returns None while no pad is connected: a pad that disappears gives
None, one that appears is opened (hot-plug), and its first poll integrates nothing.

Headless: the module sets ``SDL_VIDEODRIVER=dummy`` and ``SDL_AUDIODRIVER=dummy`` (unless set) and lets
SDL deliver joystick events without a focused window. The device owns the pygame event queue of its
process (``poll`` drains it) and must be polled from one thread; it initialises pygame's display (dummy),
joystick and controller modules on first poll and leaves them initialised at ``close()``.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame  # noqa: E402

try:  # pygame 2's (experimental, but stable since 2.0) binding of SDL's game-controller API
    from pygame._sdl2 import controller as sdl_controller
except ImportError:  # pragma: no cover - a pygame without it reads every pad as a raw joystick
    sdl_controller = None

from geometry.rotations import yaw_quat  # noqa: E402
from teleop_service.devices.base import ControllerState, DeviceState, LastInput  # noqa: E402

STICK_AXES = ("leftx", "lefty", "rightx", "righty")  # −1..1; SDL's y is positive *down*
TRIGGER_AXES = ("lefttrigger", "righttrigger")  # 0..1
BUTTONS = ("a", "b", "x", "y", "back", "guide", "start", "leftstick", "rightstick", "leftshoulder",
           "rightshoulder", "dpup", "dpdown", "dpleft", "dpright")

# SDL_GameControllerAxis / SDL_GameControllerButton values, in SDL's order.
CONTROLLER_AXES = ("leftx", "lefty", "rightx", "righty", "lefttrigger", "righttrigger")
CONTROLLER_BUTTONS = BUTTONS
# The raw layout of an Xbox pad under Linux's xpad driver (the fallback for unrecognised pads).
RAW_AXES = ("leftx", "lefty", "lefttrigger", "rightx", "righty", "righttrigger")
RAW_BUTTONS = ("a", "b", "x", "y", "leftshoulder", "rightshoulder", "back", "start", "guide", "leftstick",
               "rightstick")
AXIS_MAX = 32767.0  # game-controller axes are int16; triggers 0..32767

SIDES = ("left", "right")
# The buttons as printed on an Xbox pad, for the status line.
BUTTON_LABELS = {"a": "A", "b": "B", "x": "X", "y": "Y", "back": "Back", "guide": "Guide", "start": "Start",
                 "leftstick": "L3", "rightstick": "R3", "leftshoulder": "LB", "rightshoulder": "RB",
                 "dpup": "D-pad up", "dpdown": "D-pad down", "dpleft": "D-pad left", "dpright": "D-pad right"}


@dataclass
class PadSnapshot:
    """A pad's inputs, normalised: sticks −1..1 (y positive down, as SDL), triggers 0..1, buttons held."""

    axes: dict[str, float] = field(default_factory=lambda: {a: 0.0 for a in STICK_AXES + TRIGGER_AXES})
    buttons: dict[str, bool] = field(default_factory=lambda: {b: False for b in BUTTONS})

    def set_hat(self, x: int, y: int) -> None:
        """A hat (x right, y up, each −1/0/1) as the four D-pad buttons."""
        self.buttons.update(dpleft=x < 0, dpright=x > 0, dpdown=y < 0, dpup=y > 0)


@dataclass
class GamepadConfig:
    translation_speed: float = 0.25  # m/s at full stick
    vertical_speed: float = 0.15  # m/s, D-pad up/down
    yaw_rate: float = math.pi / 2  # rad/s, D-pad left/right
    stick_dead_zone: float = 0.15
    trigger_dead_zone: float = 0.05
    workspace_m: float = 1.0  # the virtual positions stay within this of their start, per axis
    max_dt: float = 0.1  # s integrated per poll at most
    start_positions: dict[str, tuple[float, float, float]] = field(
        default_factory=lambda: {"left": (0.0, 0.2, 0.0), "right": (0.0, -0.2, 0.0)})


def shape_stick(x: float, y: float, dead_zone: float) -> tuple[float, float]:
    """A radial dead zone, rescaled so the magnitude rises from 0 at its edge to 1 at full deflection."""
    m = math.hypot(x, y)
    if m <= dead_zone or m == 0.0:
        return 0.0, 0.0
    scale = min(1.0, (m - dead_zone) / (1.0 - dead_zone)) / m
    return x * scale, y * scale


def shape_trigger(t: float, dead_zone: float) -> float:
    t = min(max(t, 0.0), 1.0)
    return 0.0 if t <= dead_zone else (t - dead_zone) / (1.0 - dead_zone)


class GamepadMapper:
    """The mapping of the module docstring: snapshots in, DeviceState out; keeps the virtual poses."""

    def __init__(self, config: GamepadConfig | None = None) -> None:
        self.config = config or GamepadConfig()
        self.reset_poses()
        self.last_button = LastInput("button")
        self._held: set[str] = set()

    def reset_poses(self) -> None:
        self.start = {s: np.array(self.config.start_positions[s], float) for s in SIDES}
        self.position = {s: self.start[s].copy() for s in SIDES}
        self.yaw = {s: 0.0 for s in SIDES}

    def step(self, snap: PadSnapshot, dt: float) -> DeviceState:
        c = self.config
        dt = min(max(dt, 0.0), c.max_dt)
        b = snap.buttons
        held = {name for name, down in b.items() if down}
        for name in sorted(held - self._held):
            self.last_button.press(BUTTON_LABELS[name])
        self._held = held
        dz = (1.0 if b["dpup"] else 0.0) - (1.0 if b["dpdown"] else 0.0)
        dyaw = (1.0 if b["dpleft"] else 0.0) - (1.0 if b["dpright"] else 0.0)
        sides = {}
        for side in SIDES:
            engaged = b[f"{side}shoulder"]
            sx, sy = shape_stick(snap.axes[f"{side}x"], snap.axes[f"{side}y"], c.stick_dead_zone)
            forward, right = -sy, sx  # SDL's stick y is positive down
            if engaged:
                velocity = np.array([forward * c.translation_speed, -right * c.translation_speed,
                                     dz * c.vertical_speed])
                self.position[side] = np.clip(self.position[side] + velocity * dt,
                                              self.start[side] - c.workspace_m, self.start[side] + c.workspace_m)
                self.yaw[side] += dyaw * c.yaw_rate * dt
            sides[side] = ControllerState(
                connected=True, position=self.position[side].copy(), orientation=yaw_quat(self.yaw[side]),
                trigger=1.0 if engaged else 0.0,
                grip=shape_trigger(snap.axes[f"{side}trigger"], c.trigger_dead_zone),
                joystick=np.zeros(2) if engaged else np.array([right, forward]),
                joystick_pressed=bool(b[f"{side}stick"]) and not engaged)
        return DeviceState(left=sides["left"], right=sides["right"], head_track_left=b["x"],
                           head_track_right=b["b"], head_track_off=b["y"], takeover=b["start"],
                           last_input=self.last_button.describe())


def apply_event(snap: PadSnapshot, event: Any, kind: str) -> bool:
    """Fold one pygame event from the open pad into the snapshot. ``kind`` is "controller" (SDL's
    game-controller API: CONTROLLER* events) or "joystick" (raw JOY* events, the xpad layout); events of
    the other API (SDL sends both for a game controller) are ignored. True when the snapshot changed."""
    t = event.type
    if kind == "controller":
        if t == pygame.CONTROLLERAXISMOTION and 0 <= event.axis < len(CONTROLLER_AXES):
            name = CONTROLLER_AXES[event.axis]
            lo = 0.0 if name in TRIGGER_AXES else -1.0
            snap.axes[name] = min(max(event.value / AXIS_MAX, lo), 1.0)
            return True
        if t in (pygame.CONTROLLERBUTTONDOWN, pygame.CONTROLLERBUTTONUP) and 0 <= event.button < len(CONTROLLER_BUTTONS):
            snap.buttons[CONTROLLER_BUTTONS[event.button]] = t == pygame.CONTROLLERBUTTONDOWN
            return True
        return False
    if t == pygame.JOYAXISMOTION and 0 <= event.axis < len(RAW_AXES):
        name = RAW_AXES[event.axis]
        v = min(max(float(event.value), -1.0), 1.0)
        snap.axes[name] = (v + 1.0) / 2.0 if name in TRIGGER_AXES else v  # raw triggers rest at −1
        return True
    if t in (pygame.JOYBUTTONDOWN, pygame.JOYBUTTONUP) and 0 <= event.button < len(RAW_BUTTONS):
        snap.buttons[RAW_BUTTONS[event.button]] = t == pygame.JOYBUTTONDOWN
        return True
    if t == pygame.JOYHATMOTION and event.hat == 0:
        snap.set_hat(*event.value)
        return True
    return False


class Gamepad:
    name = "gamepad"

    def __init__(self, config: GamepadConfig | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.mapper = GamepadMapper(config)
        self._clock = clock
        self._initialised = False
        self._pad: Any = None  # a pygame._sdl2.controller.Controller or a pygame.joystick.Joystick
        self.kind: str | None = None  # "controller" | "joystick" while a pad is open
        self.instance_id: int | None = None
        self.pad_name: str | None = None
        self.snapshot = PadSnapshot()
        self._last: float | None = None

    # -- pygame/SDL ---------------------------------------------------------------------------------------
    def _init(self) -> None:
        if self._initialised:
            return
        if not pygame.display.get_init():
            pygame.display.init()  # the event queue needs the (dummy) video subsystem
        if not pygame.joystick.get_init():
            pygame.joystick.init()
        if sdl_controller is not None and not sdl_controller.get_init():
            sdl_controller.init()
        self._initialised = True

    def _open_any(self) -> None:
        for index in range(pygame.joystick.get_count()):
            try:
                self._open(index)
                return
            except pygame.error:
                continue

    def _open(self, index: int) -> None:
        snap = PadSnapshot()
        if sdl_controller is not None and sdl_controller.is_controller(index):
            pad = sdl_controller.Controller(index)
            for i, name in enumerate(CONTROLLER_AXES):
                lo = 0.0 if name in TRIGGER_AXES else -1.0
                snap.axes[name] = min(max(pad.get_axis(i) / AXIS_MAX, lo), 1.0)
            for i, name in enumerate(CONTROLLER_BUTTONS):
                snap.buttons[name] = bool(pad.get_button(i))
            self.kind, self.instance_id, self.pad_name = "controller", pad.as_joystick().get_instance_id(), pad.name
        else:
            pad = pygame.joystick.Joystick(index)
            pad.init()
            # Raw triggers often read 0 (half pressed) until first moved: they start released instead.
            for i, name in enumerate(RAW_AXES[:pad.get_numaxes()]):
                if name not in TRIGGER_AXES:
                    snap.axes[name] = min(max(pad.get_axis(i), -1.0), 1.0)
            for i, name in enumerate(RAW_BUTTONS[:pad.get_numbuttons()]):
                snap.buttons[name] = bool(pad.get_button(i))
            if pad.get_numhats() > 0:
                snap.set_hat(*pad.get_hat(0))
            self.kind, self.instance_id, self.pad_name = "joystick", pad.get_instance_id(), pad.get_name()
        self._pad, self.snapshot, self._last = pad, snap, None

    def _drop(self) -> None:
        if self._pad is not None:
            try:
                self._pad.quit()
            except pygame.error:
                pass
        self._pad = self.kind = self.instance_id = self.pad_name = None
        self.snapshot, self._last = PadSnapshot(), None

    def _attached(self) -> bool:
        try:
            if self.kind == "controller":
                return bool(self._pad.attached())
            return bool(self._pad.get_init())
        except pygame.error:
            return False

    # -- Device ------------------------------------------------------------------------------------------
    def poll(self) -> DeviceState | None:
        self._init()
        for event in pygame.event.get():
            if event.type in (pygame.JOYDEVICEREMOVED, pygame.CONTROLLERDEVICEREMOVED):
                if self._pad is not None and event.instance_id == self.instance_id:
                    self._drop()
            elif self._pad is not None and getattr(event, "instance_id", None) == self.instance_id:
                apply_event(self.snapshot, event, self.kind)
        if self._pad is not None and not self._attached():
            self._drop()
        if self._pad is None:
            self._open_any()  # also covers JOYDEVICEADDED: SDL's device list is current after the pump
        if self._pad is None:
            return None
        now = self._clock()
        dt = 0.0 if self._last is None else now - self._last
        self._last = now
        return self.mapper.step(self.snapshot, dt)

    def close(self) -> None:
        self._drop()
