"""What the headset page sends, validated strictly, and its mapping onto the modular primitives.

The page sends one JSON ``state`` message per XR frame::

    {"type": "state", "seq": 17, "t": 12345.6,            # page clock (ms), echoed back in the ack
     "left":  {"connected": true, "position": [x, y, z], "orientation": [w, x, y, z],
               "trigger": 0.0, "grip": 0.0, "joystick": [x, y], "joystick_pressed": false,
               "primary": false, "secondary": false},
     "right": {...}}

Conventions (the page converts; the server checks):

- position in metres, orientation a unit quaternion **w, x, y, z** (WebXR's ``DOMPointReadOnly`` is
  x, y, z, w; the page reorders), both of the grip space in the page's reference space (``local-floor``);
- trigger = ``buttons[0].value``, grip = ``buttons[1].value`` (squeeze), joystick = (``axes[2]``,
  ``-axes[3]``): x right, **y forward positive** (WebXR's axis 3 is positive down, the page negates),
  joystick_pressed = ``buttons[3].pressed``, primary = ``buttons[4]`` (A right / X left),
  secondary = ``buttons[5]`` (B right / Y left) — the WebXR Gamepads ``xr-standard`` mapping;
- a controller that is absent or has lost tracking is sent with ``connected: false`` and rest values.

Button mapping (``to_device_state``), levels held while the buttons are:

========================  =======================================================
left X                    head tracks the left hand (``head_track_left``)
right A                   head tracks the right hand (``head_track_right``)
left Y or right B         head stops tracking (``head_track_off``)
left Y and right B        takeover: teleop takes the robot back (``takeover``);
                          it does not also count as head off
trigger / grip / stick    per hand: arm activation / four fingers / thumb or walking
stick press               toggles thumb and walking (the service edge-detects it)
========================  =======================================================

The server answers each valid state with ``{"type": "ack", "seq": ..., "t": ...}`` (``t`` echoed, so the
page measures the round trip) and each invalid one with ``{"type": "error", "reason": ...}``.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from teleop_service.devices.base import ControllerState, DeviceState

# A pose beyond this is garbage, not a hand (metres from the reference space origin).
MAX_POSITION_M = 100.0
# WebXR quaternions are normalised in float32; this allows for that and no more.
UNIT_TOLERANCE = 1e-3

Coordinate = Annotated[float, Field(ge=-MAX_POSITION_M, le=MAX_POSITION_M)]
Axis = Annotated[float, Field(ge=-1.0, le=1.0)]
Unit = Annotated[float, Field(ge=0.0, le=1.0)]


class _Strict(BaseModel):
    # strict: no "1" for 1 or 1 for true; NaN/inf rejected; unknown keys rejected (a page/server mismatch).
    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False)


class ControllerMessage(_Strict):
    connected: bool
    position: tuple[Coordinate, Coordinate, Coordinate]
    orientation: tuple[float, float, float, float]  # w, x, y, z
    trigger: Unit
    grip: Unit
    joystick: tuple[Axis, Axis]  # x right, y forward
    joystick_pressed: bool
    primary: bool  # A / X
    secondary: bool  # B / Y

    @field_validator("orientation")
    @classmethod
    def _unit(cls, q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        norm = math.sqrt(sum(c * c for c in q))
        if abs(norm - 1.0) > UNIT_TOLERANCE:
            raise ValueError(f"orientation is not a unit quaternion (norm {norm:.4f})")
        return q


class StateMessage(_Strict):
    type: Literal["state"]
    seq: Annotated[int, Field(ge=0)]
    t: float  # the page's performance.now() in ms, only echoed
    left: ControllerMessage
    right: ControllerMessage


def parse_state(text: str | bytes) -> StateMessage:
    """Validate one message; raises pydantic.ValidationError (or ValueError) with the reason."""
    return StateMessage.model_validate_json(text, strict=True)


def _controller(c: ControllerMessage) -> ControllerState:
    return ControllerState(connected=c.connected, position=np.array(c.position, dtype=float),
                           orientation=np.array(c.orientation, dtype=float), trigger=c.trigger, grip=c.grip,
                           joystick=np.array(c.joystick, dtype=float), joystick_pressed=c.joystick_pressed)


def to_device_state(msg: StateMessage) -> DeviceState:
    """Map the page's buttons onto the primitives (table in the module docstring)."""
    takeover = msg.left.secondary and msg.right.secondary
    return DeviceState(
        left=_controller(msg.left),
        right=_controller(msg.right),
        head_track_left=msg.left.primary,
        head_track_right=msg.right.primary,
        head_track_off=(msg.left.secondary or msg.right.secondary) and not takeover,
        takeover=takeover,
    )
