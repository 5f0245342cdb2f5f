"""The scripted operator's body: two hand controllers and the head buttons, worked the way a person
works them. A task plan (a generator, see dishwasher.py) says where it wants each hand; this class turns
that into device states through the arm clutch's semantics only:

- to move a hand it holds the trigger and moves the controller by the offset it wants the hand to move
  (device frame = robot frame); released, the hand holds and the controller may be put back to a
  comfortable place (clutching);
- grip closes the four fingers, the joystick moves the thumb;
- a head button press makes the head track a hand.

Human-likeness comes from a seeded rng: smooth few-mm wobble on the controller positions, speeds and
reaction pauses that vary per episode and per move.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from geometry.rotations import matrix_to_quat, pose_matrix, quat_to_matrix, slerp
from teleop_service.devices.base import ControllerState, DeviceState

SIDES = ("left", "right")
RATE_HZ = 20.0
DT = 1.0 / RATE_HZ
# Where a person holds a controller when it is not driving the arm (the device's own frame).
REST = {"left": np.array([0.25, 0.2, 1.0]), "right": np.array([0.25, -0.2, 1.0])}


@dataclass
class Observation:
    """Ground truth for one operator tick, all in the robot base frame."""

    time: float
    joint_positions: np.ndarray
    hands: dict[str, np.ndarray]  # "left"/"right" -> base_T_hand (4x4), from forward kinematics
    scene: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (position, quat wxyz)
    world_T_base: np.ndarray = field(default_factory=lambda: np.eye(4))  # where the robot stands (4x4)
    base_mode: str = "fixed"  # RobotState.base_mode: "floating" is a robot on its own legs


class Wobble:
    """Smooth low-frequency hand tremor/drift: a sum of sinusoids per axis (0.2-1.5 Hz), a few mm."""

    def __init__(self, rng: np.random.Generator, amplitude_m: float) -> None:
        self.freq = rng.uniform(0.2, 1.5, size=(3, 3))
        self.phase = rng.uniform(0, 2 * np.pi, size=(3, 3))
        weights = rng.uniform(0.5, 1.0, size=(3, 3))
        self.weights = amplitude_m * weights / weights.sum(axis=1, keepdims=True)

    def __call__(self, t: float) -> np.ndarray:
        return (self.weights * np.sin(2 * np.pi * self.freq * t + self.phase)).sum(axis=1)


@dataclass
class Arm:
    """One controller and the operator's knowledge of the clutch it drives."""

    state: ControllerState = field(default_factory=ControllerState)
    engaged: bool = False
    controller_0: np.ndarray | None = None  # device_T_controller when the trigger was pressed
    hand_0: np.ndarray | None = None  # the hand target latched then
    target: np.ndarray | None = None  # what the clutch makes of the current controller pose
    goal: np.ndarray | None = None  # the hand pose the operator is steering the clutch to now
    precision: float = 1.0  # scales the wobble: careful near contacts


def min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s * s)


class ScriptedOperator:
    """Called at 20 Hz with an Observation, returns the DeviceState a person's device would report.

    ``plan`` builds the task's generator from the operator (it drives the operator's primitives and
    yields once per tick); ``strategy`` is what was drawn for this episode (stored with it).
    """

    def __init__(self, plan: Callable[["ScriptedOperator"], Iterator[None]], rng: np.random.Generator,
                 strategy: dict, wobble_m: float = 0.003) -> None:
        self.rng = rng
        self.strategy = strategy
        self.arms = {s: Arm(state=ControllerState(position=REST[s].copy())) for s in SIDES}
        self.wobble = {s: Wobble(rng, wobble_m) for s in SIDES}
        self.obs: Observation | None = None
        self.phase = "start"
        self.done = False
        # base_T_hand of each hand where the episode began, for a plan that starts mid-episode (a takeover
        # from a policy): its hands park there rather than wherever they were handed over. None: the plan's
        # first observation is the episode's start.
        self.home_hands: dict[str, np.ndarray] | None = None
        self._buttons: dict[str, int] = {}
        self._plan = plan(self)

    # -- the 20 Hz call -------------------------------------------------------------------------------

    def __call__(self, obs: Observation) -> DeviceState:
        self.obs = obs
        if not self.done:
            try:
                next(self._plan)
            except StopIteration:
                self.done = True
        for side in SIDES:
            self._apply_clutch(side)
        state = DeviceState(left=self._copy(self.arms["left"].state), right=self._copy(self.arms["right"].state))
        for button in list(self._buttons):
            setattr(state, button, True)
            self._buttons[button] -= 1
            if self._buttons[button] <= 0:
                del self._buttons[button]
        return state

    @staticmethod
    def _copy(c: ControllerState) -> ControllerState:
        return ControllerState(connected=c.connected, position=c.position.copy(), orientation=c.orientation.copy(),
                               trigger=c.trigger, grip=c.grip, joystick=c.joystick.copy(),
                               joystick_pressed=c.joystick_pressed)

    def _apply_clutch(self, side: str) -> None:
        """Mirror of the arm clutch (DESIGN §5): what target the controller pose gives while engaged."""
        arm = self.arms[side]
        if arm.engaged:
            c0, c = arm.controller_0, pose_matrix(arm.state.position, arm.state.orientation)
            target = np.eye(4)
            target[:3, :3] = c[:3, :3] @ c0[:3, :3].T @ arm.hand_0[:3, :3]
            target[:3, 3] = arm.hand_0[:3, 3] + c[:3, 3] - c0[:3, 3]
            arm.target = target

    # -- primitives (used by plans) -------------------------------------------------------------------

    def press(self, button: str, ticks: int = 2) -> None:
        """A button held for a couple of ticks (the controller acts on the press)."""
        self._buttons[button] = ticks

    def hand_target(self, side: str) -> np.ndarray:
        """Where the hand is commanded to be: the clutch's target, or the measured hand before the
        first engagement."""
        arm = self.arms[side]
        return arm.target if arm.target is not None else self.obs.hands[side]

    def engage(self, side: str) -> None:
        arm = self.arms[side]
        if not arm.engaged:
            arm.controller_0 = pose_matrix(arm.state.position, arm.state.orientation)
            arm.hand_0 = self.hand_target(side).copy()
            arm.state.trigger = 1.0
            arm.engaged = True

    def release(self, side: str) -> None:
        arm = self.arms[side]
        arm.state.trigger = 0.0
        arm.engaged = False

    def _controller_for(self, side: str, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Controller pose that makes the engaged clutch's target ``goal``."""
        arm = self.arms[side]
        c0, h0 = arm.controller_0, arm.hand_0
        position = c0[:3, 3] + goal[:3, 3] - h0[:3, 3]
        rotation = goal[:3, :3] @ h0[:3, :3].T @ c0[:3, :3]
        return position, matrix_to_quat(rotation)

    def wait(self, seconds: float) -> Iterator[None]:
        for _ in range(max(1, int(round(seconds / DT)))):
            self._hold_wobble()
            yield

    def pause(self, low: float = 0.15, high: float = 0.45) -> Iterator[None]:
        """A reaction-time pause between actions."""
        yield from self.wait(float(self.rng.uniform(low, high)))

    def _hold_wobble(self) -> None:
        # An engaged controller is never perfectly still.
        for side, arm in self.arms.items():
            if arm.engaged and arm.goal is not None:
                position, quat = self._controller_for(side, arm.goal)
                arm.state.position = position + arm.precision * self.wobble[side](self.obs.time)
                arm.state.orientation = quat

    def move(self, goals: dict[str, np.ndarray], speed: float = 0.2, min_seconds: float = 0.4,
             precision: float | dict[str, float] = 1.0, hands: dict[str, tuple[float, float, float]] | None = None,
             ) -> Iterator[None]:
        """Move hands (engaging their triggers) to ``base_T_hand`` goals along a smooth path, at
        ``speed`` m/s (drawn a little slower or faster each time); optionally ramp (grip, stick x, stick y)."""
        starts = {}
        for side in goals:
            self.engage(side)
            starts[side] = self.hand_target(side).copy()
            self.arms[side].precision = precision[side] if isinstance(precision, dict) else precision
        distance = max(np.linalg.norm(goals[s][:3, 3] - starts[s][:3, 3]) for s in goals)
        angle = max(np.arccos(np.clip((np.trace(goals[s][:3, :3] @ starts[s][:3, :3].T) - 1) / 2, -1, 1)) for s in goals)
        seconds = max(min_seconds, distance / speed, angle / 1.2) * float(self.rng.uniform(0.85, 1.2))
        hand_start = {s: (self.arms[s].state.grip, *self.arms[s].state.joystick) for s in (hands or {})}
        steps = max(1, int(round(seconds / DT)))
        for k in range(1, steps + 1):
            s = min_jerk(k / steps)
            for side, goal in goals.items():
                start = starts[side]
                via = np.eye(4)
                via[:3, 3] = start[:3, 3] + s * (goal[:3, 3] - start[:3, 3])
                via[:3, :3] = quat_to_matrix(slerp(matrix_to_quat(start[:3, :3]), matrix_to_quat(goal[:3, :3]), s))
                self.arms[side].goal = via
            for side, (g, x, y) in (hands or {}).items():
                g0, x0, y0 = hand_start[side]
                self.set_hand(side, g0 + s * (g - g0), x0 + s * (x - x0), y0 + s * (y - y0))
            self._hold_wobble()
            yield

    def track(self, side: str, goal: Callable[[], np.ndarray], speed: float, until: Callable[[], bool],
              timeout: float, precision: float = 1.0, angular_speed: float = 0.8) -> Iterator[None]:
        """Steer a hand toward ``goal()`` (re-read every tick, so it can follow what the operator sees)
        at most ``speed`` m/s, until ``until()`` holds or ``timeout`` s pass: what a person does while
        watching an object move under the hand."""
        self.engage(side)
        arm = self.arms[side]
        arm.precision = precision
        if arm.goal is None:
            arm.goal = self.hand_target(side).copy()
        speed *= float(self.rng.uniform(0.85, 1.15))
        for _ in range(max(1, int(round(timeout / DT)))):
            if until():
                return
            wanted, current = goal(), arm.goal
            step = wanted[:3, 3] - current[:3, 3]
            distance = float(np.linalg.norm(step))
            via = np.eye(4)
            via[:3, 3] = current[:3, 3] + step * min(1.0, speed * DT / max(distance, 1e-9))
            q0, q1 = matrix_to_quat(current[:3, :3]), matrix_to_quat(wanted[:3, :3])
            angle = 2 * np.arccos(min(1.0, abs(float(np.dot(q0, q1)))))
            via[:3, :3] = quat_to_matrix(slerp(q0, q1, min(1.0, angular_speed * DT / max(angle, 1e-9))))
            arm.goal = via
            self._hold_wobble()
            yield

    def set_hand(self, side: str, grip: float, stick_x: float, stick_y: float) -> None:
        state = self.arms[side].state
        state.grip = float(np.clip(grip, 0, 1))
        state.joystick = np.clip([stick_x, stick_y], -1, 1).astype(float)

    def shape_hand(self, side: str, grip: float, stick_x: float, stick_y: float, seconds: float = 0.4) -> Iterator[None]:
        g0, x0, y0 = self.arms[side].state.grip, *self.arms[side].state.joystick
        steps = max(1, int(round(seconds / DT)))
        for k in range(1, steps + 1):
            s = min_jerk(k / steps)
            self.set_hand(side, g0 + s * (grip - g0), x0 + s * (stick_x - x0), y0 + s * (stick_y - y0))
            self._hold_wobble()
            yield

    def reposition(self, side: str, seconds: float = 0.5) -> Iterator[None]:
        """Clutch: let go of the trigger and bring the controller back to a comfortable place; the
        hand holds meanwhile."""
        self.release(side)
        arm = self.arms[side]
        arm.goal = None
        start = arm.state.position.copy()
        rest = REST[side] + self.rng.normal(0, 0.02, 3)
        steps = max(1, int(round(seconds / DT)))
        for k in range(1, steps + 1):
            arm.state.position = start + min_jerk(k / steps) * (rest - start)
            arm.state.orientation = slerp(arm.state.orientation, np.array([1.0, 0, 0, 0]), min_jerk(k / steps))
            self._hold_wobble()
            yield
