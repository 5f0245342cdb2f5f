"""What the operator's commands do to the robot, for the operator to see: each arm's clutch, the grips,
the head mode and walking. It reads the device states the teleop service sends with the whole-body
controller's own rules (the trigger threshold of its arm clutch, the rising edges of the head buttons,
its joystick toggle), so it says what the controller does with them while teleop drives."""

from __future__ import annotations

from dataclasses import dataclass

from teleop_service.devices.base import DeviceState
from wbc_service.arms import TRIGGER_ENGAGE
from wbc_service.hands import JoystickMode
from wbc_service.head import HEAD_BUTTONS, HeadMode


@dataclass(frozen=True)
class OperatorStatus:
    left_clutch: bool  # the left arm follows its controller
    right_clutch: bool
    head: HeadMode
    walking: bool  # the joysticks walk the robot instead of moving the thumbs
    connected: bool  # a device state arrived on the last tick
    left_grip: float = 0.0  # 0 open .. 1 closed: the four fingers (held while disconnected, as the hand is)
    right_grip: float = 0.0

    def as_message(self) -> dict:
        """The ``status`` message the headset page draws."""
        return {"type": "status", "left": {"clutch": self.left_clutch}, "right": {"clutch": self.right_clutch},
                "head": self.head, "walking": self.walking, "connected": self.connected}


class OperatorStatusTracker:
    def __init__(self) -> None:
        self.head: HeadMode = "off"
        self._held = {button: False for button, _ in HEAD_BUTTONS}
        self._joystick = JoystickMode()
        self._grips = (0.0, 0.0)

    def update(self, state: DeviceState | None) -> OperatorStatus:
        """Feed this tick's device state (None while disconnected: the arms hold, modes are kept)."""
        if state is None:
            return OperatorStatus(False, False, self.head, self._joystick.walking, connected=False,
                                  left_grip=self._grips[0], right_grip=self._grips[1])
        for button, mode in HEAD_BUTTONS:
            now = getattr(state, button)
            if now and not self._held[button]:
                self.head = mode
            self._held[button] = now
        self._joystick.update({"left": state.left.joystick_pressed, "right": state.right.joystick_pressed})
        self._grips = (state.left.grip, state.right.grip)
        return OperatorStatus(
            left_clutch=state.left.connected and state.left.trigger >= TRIGGER_ENGAGE,
            right_clutch=state.right.connected and state.right.trigger >= TRIGGER_ENGAGE,
            head=self.head, walking=self._joystick.walking, connected=True, left_grip=state.left.grip,
            right_grip=state.right.grip)
