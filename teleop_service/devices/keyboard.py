"""The keyboard, for a user with nothing else: a terminal that reads single keys.

A terminal reports key presses but not releases, so engagement is a toggle and the sticks are impulses
that fade out. Mapping (shown by ``chorus teleop run --device keyboard`` at start):

| key | primitive |
|---|---|
| 1 / 2 | engage or release the left / right arm (trigger) |
| w s, a d, r f | move the engaged controller(s) forward/back, left/right, up/down by 1 cm |
| [ ] | left grip open / close by 0.25 |
| { } | right grip open / close by 0.25 |
| i k j l | left stick up / down / left / right (the thumb, or walking), for 0.3 s |
| space | press the left stick (thumb ↔ walking) |
| , . / | head tracks the left hand / the right hand / holds |
| t | takeover: teleop drives the robot |

Below the map a status line says what the controller does with them: the arms engaged, the grips, the
head, thumbs or walking, and the last key.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import threading
import time
import tty
from typing import Callable

import numpy as np

from teleop_service.devices.base import ControllerState, DeviceState, LastInput

STEP_M = 0.01
GRIP_STEP = 0.25
STICK_HOLD_S = 0.3
MOVES = {"w": (0, 1.0), "s": (0, -1.0), "a": (1, 1.0), "d": (1, -1.0), "r": (2, 1.0), "f": (2, -1.0)}
STICK = {"i": (1, 1.0), "k": (1, -1.0), "j": (0, -1.0), "l": (0, 1.0)}
BUTTON_HOLD_S = 0.2  # a key press stands for a button held this long
MAPPED = set("12[]{} ,./t") | set(MOVES) | set(STICK)


def key_name(key: str) -> str:
    """A key as the status line shows it: printable ones as themselves, a key with no action flagged."""
    name = "space" if key == " " else key if key.isprintable() else repr(key)
    return name if key in MAPPED else f"{name} (no action)"


class KeyboardMapper:
    """Key presses in, DeviceState out; no terminal here, so it is easy to test."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.controllers = {"left": ControllerState(), "right": ControllerState()}
        self.engaged = {"left": False, "right": False}
        self._stick_until = 0.0
        self._stick = np.zeros(2)
        self._held_until: dict[str, float] = {}
        self.last_key = LastInput("key")

    def feed(self, key: str) -> None:
        now = self.clock()
        self.last_key.press(key_name(key))
        if key in ("1", "2"):
            side = "left" if key == "1" else "right"
            self.engaged[side] = not self.engaged[side]
        elif key in MOVES:
            axis, sign = MOVES[key]
            for side, engaged in self.engaged.items():
                if engaged:
                    self.controllers[side].position[axis] += sign * STEP_M
        elif key in "[]{}":
            side = "left" if key in "[]" else "right"
            delta = GRIP_STEP if key in "]}" else -GRIP_STEP
            controller = self.controllers[side]
            controller.grip = float(np.clip(controller.grip + delta, 0.0, 1.0))
        elif key in STICK:
            axis, sign = STICK[key]
            self._stick = np.zeros(2)
            self._stick[axis] = sign
            self._stick_until = now + STICK_HOLD_S
        elif key in " ,./t":
            self._held_until[key] = now + BUTTON_HOLD_S

    def state(self) -> DeviceState:
        now = self.clock()
        held = {key for key, until in self._held_until.items() if now < until}
        left, right = (self.controllers[s] for s in ("left", "right"))
        for side, controller in self.controllers.items():
            controller.trigger = 1.0 if self.engaged[side] else 0.0
        left.joystick = self._stick.copy() if now < self._stick_until else np.zeros(2)
        left.joystick_pressed = " " in held
        return DeviceState(
            left=ControllerState(**vars(left)), right=ControllerState(**vars(right)),
            head_track_left="," in held, head_track_right="." in held, head_track_off="/" in held,
            takeover="t" in held, last_input=self.last_key.describe())


class Keyboard:
    """Reads keys from a terminal (stdin by default) in a thread, without echo or line buffering."""

    name = "keyboard"

    def __init__(self, fd: int | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.fd = sys.stdin.fileno() if fd is None else fd
        if not os.isatty(self.fd):
            raise RuntimeError("the keyboard device needs a terminal on stdin (run `chorus teleop run --device keyboard` in one)")
        self.mapper = KeyboardMapper(clock)
        self._lock = threading.Lock()
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.fd], [], [], 0.1)
            if ready:
                data = os.read(self.fd, 32).decode(errors="ignore")
                with self._lock:
                    for key in data:
                        self.mapper.feed(key)

    def poll(self) -> DeviceState | None:
        with self._lock:
            return self.mapper.state()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
