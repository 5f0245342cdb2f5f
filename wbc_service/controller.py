"""The whole-body controller's logic, transport-free: from the latest teleop command, the active
policy's command and the robot state, the upper-body joint targets and the base command of one 100 Hz
tick. The service shell (service.py) feeds it from the bus and publishes what it returns."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from geometry.rotations import matrix_to_quat, quat_to_matrix, slerp
from schemas.messages import BaseCommand, PolicyCommand, TeleopCommand
from schemas.robot_spec import RobotSpec
from services.watchdog import Watchdog
from wbc_service.arms import TRIGGER_ENGAGE, ArmClutch
from wbc_service.device_frames import known_device_frames
from wbc_service.hands import STAND, JoystickMode, WalkLimits, hand_targets, walk_command
from wbc_service.head import HEAD_BUTTONS, HeadTracker
from wbc_service.ik import ArmIK
from wbc_service.mux import TELEOP, SourceMux, parse_source
from wbc_service.safety import TargetLimiter

SIDES = ("left", "right")


@dataclass
class ControllerConfig:
    # Each teleop device's frame -> the robot's base frame, by the name a TeleopCommand carries in ``device``;
    # ``robot_R_device`` is the frame of any other device.
    device_frames: dict[str, np.ndarray] = field(default_factory=known_device_frames)
    robot_R_device: np.ndarray = field(default_factory=lambda: np.eye(3))
    arm_motion_scale: float = 1.0
    trigger_engage: float = TRIGGER_ENGAGE
    head_max_speed: float = 2.0  # rad/s
    blend_s: float = 0.5  # source switch
    watchdog_s: float = 0.2
    command_period_s: float = 0.05  # high-level commands arrive at 20 Hz: targets are interpolated over it
    joint_speed_scale: float = 0.5  # fraction of each joint's velocity limit a target may move at
    walk: WalkLimits = field(default_factory=WalkLimits)


@dataclass
class Output:
    upper_body: np.ndarray  # spec upper-body order
    base: BaseCommand
    events: list[str]
    # The command these targets follow (its trace goes on with them); None while holding (stale source).
    followed: TeleopCommand | PolicyCommand | None = None


def switch_refusal(requested: str, active: str, newest_command_age_s: float, fresh_s: float) -> str | None:
    """Why a switch from ``active`` to ``requested`` must not happen (a reason that names neither), or None
    when it may.

    A source that has sent no command within ``fresh_s`` (the watchdog's limit) would trip the watchdog
    on the first tick after the switch and put the robot in hold: a swap to a misspelt version, to one
    whose service is not running yet, or to a shadow that publishes nothing. Such a switch is refused and
    the active source keeps driving. ``newest_command_age_s`` is infinite when the source never sent one.
    Asking for the active source is never refused: nothing changes. Nor is a switch to teleop: it is how
    a person takes a policy off the robot, and with no operator sending the robot holds, the safe state."""
    parse_source(requested)
    if requested in (active, TELEOP):
        return None
    if math.isinf(newest_command_age_s):
        return "no command from it yet (is its service running and publishing? see `chorus list`)"
    if newest_command_age_s > fresh_s:
        return f"its newest command is {newest_command_age_s:.2f} s old; a source must have sent one within {fresh_s:g} s"
    return None


class PoseInterpolator:
    """Moves a pose target linearly (position) and by slerp (orientation) to each new goal over one
    command period, so 20 Hz goals become a smooth 100 Hz target."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.current: np.ndarray | None = None
        self._start: np.ndarray | None = None
        self._goal: np.ndarray | None = None
        self._elapsed = 0.0

    def set_goal(self, goal: np.ndarray) -> None:
        if self._goal is not None and np.array_equal(goal, self._goal):
            return
        self._start = goal if self.current is None else self.current
        self._goal = np.array(goal)
        self._elapsed = 0.0

    def step(self, dt: float) -> np.ndarray | None:
        if self._goal is None:
            return None
        self._elapsed = min(self.period_s, self._elapsed + dt)
        t = self._elapsed / self.period_s if self.period_s > 0 else 1.0
        pose = np.eye(4)
        pose[:3, 3] = (1 - t) * self._start[:3, 3] + t * self._goal[:3, 3]
        pose[:3, :3] = quat_to_matrix(slerp(matrix_to_quat(self._start[:3, :3]), matrix_to_quat(self._goal[:3, :3]), t))
        self.current = pose
        return pose


class WholeBodyController:
    def __init__(self, spec: RobotSpec, ik: ArmIK, config: ControllerConfig, initial_positions: np.ndarray,
                 source: str = TELEOP) -> None:
        self.spec, self.ik, self.config = spec, ik, config
        self.q = np.array(initial_positions, dtype=float)  # commanded positions, spec order (all joints)
        ik.set_fixed_joints(self.q)  # the waist and legs stay where they are: this controller moves neither
        self.idx = {g: spec.indices((g,)) for g in spec.groups}
        self.arm_idx = spec.indices(("left_arm", "right_arm"))
        self.upper_idx = spec.upper_body_indices
        lower, upper = spec.limits()
        speed = np.array([j.velocity_limit for j in spec.joints]) * config.joint_speed_scale
        self.lower, self.upper, self.default = lower, upper, spec.default_positions()
        self.limiter = TargetLimiter(lower[self.upper_idx], upper[self.upper_idx], speed[self.upper_idx],
                                     self.q[self.upper_idx])
        self.mux = SourceMux(source, config.blend_s)
        self.clutches = {s: ArmClutch(config.robot_R_device, config.arm_motion_scale, config.trigger_engage)
                         for s in SIDES}
        self.teleop_device: str | None = None  # the device of the teleop commands followed last
        self.hand_goals = {s: PoseInterpolator(config.command_period_s) for s in SIDES}
        head = self.idx["head"]
        self.head = HeadTracker(lower[head], upper[head], config.head_max_speed, self.q[head])
        self.joystick = JoystickMode()
        self.watchdog = Watchdog(config.watchdog_s)
        self._buttons = {"head_track_left": False, "head_track_right": False, "head_track_off": False, "takeover": False}
        self._policy_from: np.ndarray | None = None
        self._policy_to: np.ndarray | None = None
        self._policy_elapsed = 0.0
        self._last_policy: PolicyCommand | None = None

    # -- sources ------------------------------------------------------------------------------------------

    def switch_source(self, source: str) -> bool:
        """Switch at run time; the new source's targets blend in from the current ones."""
        switched = self.mux.switch(source, self.q[self.upper_idx])
        if switched:
            self._last_policy = None
        return switched

    @property
    def active_policy(self) -> tuple[str, str] | None:
        return parse_source(self.mux.active)

    @property
    def stale(self) -> bool:
        """No fresh command from the active source: the arms hold and the base stands."""
        return self.watchdog.stale

    @property
    def watchdog_trips(self) -> int:
        return self.watchdog.trips

    # -- one tick -----------------------------------------------------------------------------------------

    def step(self, dt: float, teleop: TeleopCommand | None, teleop_age_s: float,
             policy: PolicyCommand | None, policy_age_s: float) -> Output:
        events: list[str] = []
        if teleop is not None and teleop_age_s <= self.config.watchdog_s and self._pressed(teleop, "takeover"):
            if self.switch_source(TELEOP):
                events.append("source.takeover")
        from_teleop = self.mux.active == TELEOP
        command, age = (teleop, teleop_age_s) if from_teleop else (policy, policy_age_s)
        event = self.watchdog.update(age if command is not None else float("inf"))
        if event is not None:
            events.append(event)
        base = STAND
        if not self.stale:
            base = self._follow_teleop(teleop, dt, events) if from_teleop else self._follow_policy(policy, dt)
        if self.stale or not from_teleop:
            # The operator's controllers are not followed on this tick, so whatever they do now must not
            # move the arms later: with the trigger still held when they are followed again, the clutch
            # latches anew there, instead of adding all the motion made meanwhile in one jump.
            for clutch in self.clutches.values():
                clutch.release()
        wanted = self.mux.blend(self.q[self.upper_idx], dt)
        upper = self.limiter(wanted, dt)
        self.q[self.upper_idx] = upper
        return Output(upper_body=upper, base=base, events=events, followed=None if self.stale else command)

    def _pressed(self, command: TeleopCommand, button: str) -> bool:
        """Rising edge of a held button."""
        now = getattr(command.buttons, button)
        rising = now and not self._buttons[button]
        self._buttons[button] = now
        return rising

    def _use_device(self, device: str) -> None:
        """Follow the commands of ``device`` in its own frame. Another device's poses are unrelated to the
        last one's, so on a change each arm lets go and latches anew at its next held trigger."""
        if device == self.teleop_device:
            return
        frame = self.config.device_frames.get(device, self.config.robot_R_device)
        for clutch in self.clutches.values():
            clutch.use_frame(frame)
        self.teleop_device = device

    def _follow_teleop(self, command: TeleopCommand, dt: float, events: list[str]) -> BaseCommand:
        self._use_device(command.device)
        for button, mode in HEAD_BUTTONS:
            if self._pressed(command, button):
                self.head.mode = mode
                events.append(f"head.{mode}")
        if self.joystick.update({"left": command.left.joystick_pressed, "right": command.right.joystick_pressed}):
            events.append("joystick.walking" if self.joystick.walking else "joystick.thumb")
        frames = self.ik.forward(self.q)
        targets = {}
        for side in SIDES:
            controller = getattr(command, side)
            goal = self.clutches[side].update(controller.trigger, controller.pose.position, controller.pose.orientation,
                                              frames[f"{side}_hand"])
            if goal is not None:
                self.hand_goals[side].set_goal(goal)
                targets[f"{side}_hand"] = self.hand_goals[side].step(dt)
            hand = self.idx[f"{side}_hand"]
            if not self.joystick.walking:
                self.q[hand] = hand_targets(controller.grip, controller.joystick, self.lower[hand], self.upper[hand],
                                            self.default[hand])
            else:  # the thumb holds while its stick walks; the grip still works
                self.q[hand[:4]] = hand_targets(controller.grip, np.zeros(2), self.lower[hand], self.upper[hand],
                                                self.default[hand])[:4]
        if targets:
            result = self.ik.solve(self.q[self.arm_idx], targets, dt)
            self.q[self.arm_idx] = result.q_arms
        hands = {side: frames[f"{side}_hand"][:3, 3] for side in SIDES}
        self.q[self.idx["head"]] = self.head.update(dt, hands, frames[self.spec.head_frame][:3, 3])
        if self.joystick.walking:
            return walk_command(command.left.joystick, command.right.joystick, self.config.walk)
        return STAND

    def _follow_policy(self, command: PolicyCommand, dt: float) -> BaseCommand:
        """Linear interpolation from the previous policy target to the newest over one command period."""
        if command is not self._last_policy:
            self._policy_from = self.q[self.upper_idx].copy()
            self._policy_to = np.array(command.upper_body)
            self._policy_elapsed = 0.0
            self._last_policy = command
        self._policy_elapsed = min(self.config.command_period_s, self._policy_elapsed + dt)
        t = self._policy_elapsed / self.config.command_period_s
        self.q[self.upper_idx] = (1 - t) * self._policy_from + t * self._policy_to
        return command.base if command.base is not None else STAND
