"""The whole-body controller's pieces without the bus: head tracking, hands and joystick, the arm
clutch, the source mux, the safety limiter, and the controller with the real IK."""

import numpy as np
import pytest

from geometry.rotations import matrix_to_quat, rotation_about
from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from schemas.messages import (BaseCommand, ControllerInput, PolicyCommand, Pose, TeleopButtons, TeleopCommand)
from tests.test_codec import header
from wbc_service.arms import ArmClutch
from wbc_service.controller import ControllerConfig, WholeBodyController, switch_refusal
from wbc_service.device_frames import FRAMES
from wbc_service.hands import STAND, JoystickMode, WalkLimits, hand_targets, walk_command
from wbc_service.head import HeadTracker, look_at
from wbc_service.ik import ArmIK
from wbc_service.mux import SourceMux, parse_source
from wbc_service.safety import TargetLimiter

SPEC = default_spec()


# -- head ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("hand, head, yaw, pitch", [
    ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0),                      # straight ahead
    ((1.0, 1.0, 0.0), (0.0, 0.0, 0.0), np.pi / 4, 0.0),                # to the left
    ((1.0, 0.0, -1.0), (0.0, 0.0, 0.0), 0.0, np.pi / 4),               # below: positive pitch looks down
    ((0.5, -0.5, 0.2), (0.1, 0.0, 0.6), np.arctan2(-0.5, 0.4), np.arctan2(0.4, np.hypot(0.4, 0.5))),
])
def test_head_formula_against_hand_computed_cases(hand, head, yaw, pitch):
    got = look_at(np.array(hand), np.array(head))
    assert np.allclose(got, (yaw, pitch, 0.0))


def test_head_angles_are_clipped_and_rate_limited():
    tracker = HeadTracker(lower=np.array([-1.2, -0.5, -0.35]), upper=np.array([1.2, 0.9, 0.35]), max_speed=2.0,
                          initial=np.zeros(3))
    behind_left = {"left": np.array([-1.0, 1.0, -3.0]), "right": np.zeros(3)}
    assert np.array_equal(tracker.update(0.01, behind_left, np.zeros(3)), np.zeros(3))  # mode off: holds
    tracker.mode = "left"
    first = tracker.update(0.01, behind_left, np.zeros(3))
    assert np.allclose(first, [0.02, 0.02, 0.0])  # 2 rad/s for 10 ms on each axis
    for _ in range(200):
        last = tracker.update(0.01, behind_left, np.zeros(3))
    assert np.allclose(last, [1.2, 0.9, 0.0])  # yaw 3π/4 and pitch ~65° clipped to the limits


# -- hands and joystick ------------------------------------------------------------------------------------

def test_grip_closes_the_four_fingers_together_and_the_stick_moves_the_thumb():
    hand = SPEC.indices(("left_hand",))
    lower, upper = SPEC.limits()
    lo, hi, default = lower[hand], upper[hand], SPEC.default_positions()[hand]
    open_hand = hand_targets(0.0, np.zeros(2), lo, hi, default)
    assert np.allclose(open_hand[:4], lo[:4]) and np.allclose(open_hand[4:], default[4:])
    half = hand_targets(0.5, np.zeros(2), lo, hi, default)
    assert np.allclose(half[:4], (lo[:4] + hi[:4]) / 2)
    thumb = hand_targets(0.0, np.array([1.0, 1.0]), lo, hi, default)
    assert np.isclose(thumb[4], lo[4]) and np.isclose(thumb[5], hi[5])  # full deflection reaches the limits
    assert np.isclose(hand_targets(0.0, np.array([0.5, 0.0]), lo, hi, default)[4], default[4] + 0.5 * (lo[4] - default[4]))


def test_pressing_either_stick_toggles_walking_and_release_stands():
    mode = JoystickMode()
    assert not mode.update({"left": False, "right": False})
    assert mode.update({"left": True, "right": False}) and mode.walking
    assert not mode.update({"left": True, "right": False}) and mode.walking  # held: no second toggle
    assert not mode.update({"left": False, "right": False})
    assert mode.update({"left": False, "right": True}) and not mode.walking
    limits = WalkLimits(dead_zone=0.1, max_vx=0.6, max_vy=0.3, max_yaw_rate=0.6)
    assert walk_command(np.array([0.05, 0.05]), np.array([-0.05, 0.0]), limits) == STAND
    command = walk_command(np.array([1.0, 1.0]), np.array([1.0, 0.0]), limits)
    assert command == BaseCommand(vx=0.6, vy=-0.3, yaw_rate=-0.6, move=True)
    assert walk_command(np.array([0.0, -1.0]), np.zeros(2), limits).vx == pytest.approx(-0.3)  # backward at half


# -- arm clutch ---------------------------------------------------------------------------------------------

def test_the_clutch_moves_the_target_only_while_held_and_in_the_robot_frame():
    robot_R_device = rotation_about("z", np.pi / 2)  # device x is robot y
    clutch = ArmClutch(robot_R_device)
    hand = np.eye(4)
    hand[:3, 3] = [0.3, 0.2, 0.1]
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    assert clutch.update(0.0, np.zeros(3), identity, hand) is None
    clutch.update(1.0, np.array([5.0, 5.0, 5.0]), identity, hand)  # latch: the absolute pose is irrelevant
    moved = clutch.update(1.0, np.array([5.1, 5.0, 5.0]), identity, hand)
    assert np.allclose(moved[:3, 3], [0.3, 0.3, 0.1])  # +10 cm along device x = +10 cm along robot y
    held = clutch.update(0.0, np.array([9.0, 9.0, 9.0]), identity, hand)
    assert np.allclose(held[:3, 3], [0.3, 0.3, 0.1])  # released: the controller's motion is ignored
    clutch.update(1.0, np.array([9.0, 9.0, 9.0]), identity, hand)  # re-engage: latch again, from the held target
    turned = clutch.update(1.0, np.array([9.0, 9.0, 9.2]), matrix_to_quat(rotation_about("x", 0.3)), hand)
    assert np.allclose(turned[:3, 3], [0.3, 0.3, 0.3])
    assert np.allclose(turned[:3, :3], rotation_about("y", 0.3))  # device x axis is robot y
    clutch.release()  # an input outage: no falling edge is ever seen
    relatched = clutch.update(1.0, np.array([1.0, 2.0, 3.0]), identity, hand)  # held, wherever it is now
    assert np.allclose(relatched, turned)


# -- mux and safety -----------------------------------------------------------------------------------------

def test_sources_are_parsed_strictly():
    assert parse_source("teleop") is None and parse_source("policy:choice@v2") == ("choice", "v2")
    for bad in ("policy:choice", "pilot", "policy:a b@1"):
        with pytest.raises(ValueError, match="neither"):
            parse_source(bad)


def test_a_switch_blends_without_a_jump():
    mux = SourceMux("teleop", blend_s=0.5)
    current, new = np.zeros(3), np.ones(3)
    assert mux.switch("policy:choice@v1", current) and not mux.switch("policy:choice@v1", current)
    outputs = [mux.blend(new, 0.01) for _ in range(60)]
    steps = np.abs(np.diff([current] + outputs, axis=0)).max()
    assert steps <= 0.02 + 1e-12 and np.allclose(outputs[-1], new) and not mux.blending


def test_a_switch_to_a_source_without_fresh_commands_is_refused():
    never = switch_refusal("policy:choice@v9", "policy:choice@v1", float("inf"), fresh_s=0.2)
    assert never is not None and "no command from it yet" in never
    stale = switch_refusal("policy:choice@v2", "policy:choice@v1", 3.25, fresh_s=0.2)
    assert stale is not None and "3.25 s old" in stale and "within 0.2 s" in stale
    # Taking the robot back from a policy always works; with no operator sending, the robot holds.
    assert switch_refusal("teleop", "policy:choice@v1", float("inf"), fresh_s=0.2) is None
    assert switch_refusal("policy:choice@v2", "policy:choice@v1", 0.05, fresh_s=0.2) is None
    assert switch_refusal("policy:choice@v2", "policy:choice@v1", 0.2, fresh_s=0.2) is None  # the limit itself
    # The active source asked for again changes nothing, fresh or not.
    assert switch_refusal("policy:choice@v1", "policy:choice@v1", float("inf"), fresh_s=0.2) is None
    with pytest.raises(ValueError, match="neither"):
        switch_refusal("autopilot", "teleop", 0.0, fresh_s=0.2)


def test_the_limiter_clamps_and_rate_limits():
    limiter = TargetLimiter(lower=np.array([-1.0, -1.0]), upper=np.array([1.0, 1.0]), max_speed=np.array([1.0, 10.0]),
                            initial=np.zeros(2))
    out = limiter(np.array([5.0, 5.0]), 0.01)
    assert np.allclose(out, [0.01, 0.1]) and limiter.clamped == 1 and limiter.rate_limited == 1


# -- the controller with the real IK --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ik():
    return ArmIK(SPEC, variant_path(DEFAULT_SPEC_PATH, SPEC, "shelf"))


def controller_input(position, trigger=0.0, grip=0.0, joystick=(0.0, 0.0), pressed=False) -> ControllerInput:
    return ControllerInput(pose=Pose(position=np.array(position, float), orientation=np.array([1.0, 0, 0, 0])),
                           trigger=trigger, grip=grip, joystick=np.array(joystick, float), joystick_pressed=pressed)


def teleop(left: ControllerInput, right: ControllerInput | None = None, device: str = "test",
           **buttons) -> TeleopCommand:
    return TeleopCommand(header=header(), device=device, left=left, right=right or controller_input((0, 0, 0)),
                         buttons=TeleopButtons(**buttons))


def run(controller, command, ticks, age=0.0, policy=None, policy_age=float("inf")):
    out = None
    for _ in range(ticks):
        out = controller.step(0.01, command, age, policy, policy_age)
    return out


def test_holding_the_trigger_moves_the_hand_and_releasing_holds_it(ik):
    controller = WholeBodyController(SPEC, ik, ControllerConfig(robot_R_device=np.eye(3)), SPEC.default_positions())
    start = ik.forward(controller.q)["left_hand"][:3, 3]
    run(controller, teleop(controller_input((0, 0, 0), trigger=1.0)), 5)
    run(controller, teleop(controller_input((0.05, 0.05, 0.05), trigger=1.0)), 150)
    moved = ik.forward(controller.q)["left_hand"][:3, 3]
    assert np.allclose(moved - start, [0.05, 0.05, 0.05], atol=0.005)
    run(controller, teleop(controller_input((0.30, -0.2, 0.1), trigger=0.0)), 100)  # released, controller moves on
    assert np.allclose(ik.forward(controller.q)["left_hand"][:3, 3], moved, atol=1e-3)
    right = ik.forward(controller.q)["right_hand"][:3, 3]
    assert np.allclose(right, ik.forward(SPEC.default_positions())["right_hand"][:3, 3], atol=1e-6)


def test_a_keyboard_and_a_headset_meaning_the_same_move_the_hand_the_same_way(ik):
    """Each command's device names its frame: 5 cm forward and 3 cm up from the keyboard (the robot's
    frame) and from the headset (WebXR's: forward is -z, up is +y) move the hand alike, under one
    configuration."""
    moved = {}
    for device, delta in (("keyboard", (0.05, 0.0, 0.03)), ("webxr", (0.0, 0.03, -0.05))):
        controller = WholeBodyController(SPEC, ik, ControllerConfig(), SPEC.default_positions())
        start = ik.forward(controller.q)["left_hand"][:3, 3]
        run(controller, teleop(controller_input((0, 0, 0), trigger=1.0), device=device), 5)
        run(controller, teleop(controller_input(delta, trigger=1.0), device=device), 150)
        moved[device] = ik.forward(controller.q)["left_hand"][:3, 3] - start
        assert controller.teleop_device == device
    assert np.allclose(moved["keyboard"], [0.05, 0.0, 0.03], atol=0.005)
    assert np.allclose(moved["webxr"], moved["keyboard"], atol=1e-9)


def test_a_device_unknown_by_name_uses_the_configured_frame_and_a_new_device_latches_anew(ik):
    config = ControllerConfig(robot_R_device=FRAMES["webxr"])  # what the wbc's param device_frame: webxr gives
    controller = WholeBodyController(SPEC, ik, config, SPEC.default_positions())
    start = ik.forward(controller.q)["left_hand"][:3, 3]
    run(controller, teleop(controller_input((0, 0, 0), trigger=1.0), device="quest"), 5)
    run(controller, teleop(controller_input((0, 0, -0.05), trigger=1.0), device="quest"), 150)  # forward in WebXR
    held = ik.forward(controller.q)["left_hand"][:3, 3]
    assert np.allclose(held - start, [0.05, 0.0, 0.0], atol=0.005)
    # The keyboard takes over with its trigger held at a pose unrelated to the headset's: nothing jumps,
    # and its own motion then counts in its own (the robot's) frame.
    run(controller, teleop(controller_input((0.4, -0.3, 0.2), trigger=1.0), device="keyboard"), 150)
    assert np.allclose(ik.forward(controller.q)["left_hand"][:3, 3], held, atol=1e-3)
    run(controller, teleop(controller_input((0.4, -0.3, 0.23), trigger=1.0), device="keyboard"), 150)
    assert np.allclose(ik.forward(controller.q)["left_hand"][:3, 3] - held, [0.0, 0.0, 0.03], atol=0.005)


def test_the_head_follows_the_hand_it_was_told_to(ik):
    controller = WholeBodyController(SPEC, ik, ControllerConfig(robot_R_device=np.eye(3)), SPEC.default_positions())
    run(controller, teleop(controller_input((0, 0, 0)), head_track_right=True), 200)
    frames = ik.forward(controller.q)
    yaw, pitch, _ = look_at(frames["right_hand"][:3, 3], frames[SPEC.head_frame][:3, 3])
    head = controller.q[SPEC.indices(("head",))]
    assert controller.head.mode == "right" and np.allclose(head[:2], [yaw, pitch], atol=0.02) and head[2] == 0.0


def test_watchdog_holds_arms_and_stands_after_200_ms(ik):
    controller = WholeBodyController(SPEC, ik, ControllerConfig(robot_R_device=np.eye(3)), SPEC.default_positions())
    walking = teleop(controller_input((0, 0, 0), trigger=1.0, joystick=(0.0, 1.0), pressed=True))
    assert run(controller, walking, 1).base.move  # pressed: walking, stick forward
    before = controller.q.copy()
    fresh = controller.step(0.01, walking, 0.19, None, float("inf"))
    assert not controller.stale and fresh.base.move
    stale = controller.step(0.01, teleop(controller_input((0.3, 0, 0), trigger=1.0)), 0.21, None, float("inf"))
    assert controller.stale and stale.base == STAND and "watchdog.tripped" in stale.events
    assert np.allclose(controller.q[SPEC.upper_body_indices], before[SPEC.upper_body_indices], atol=1e-9)


def test_after_an_outage_with_the_trigger_held_the_arm_latches_again_instead_of_jumping(ik):
    """The operator's commands stop arriving (the headset slept, the link broke) while the trigger stays
    held and the controller moves on: when they come back, the arm does not catch up with that motion."""
    controller = WholeBodyController(SPEC, ik, ControllerConfig(robot_R_device=np.eye(3)), SPEC.default_positions())
    run(controller, teleop(controller_input((0, 0, 0), trigger=1.0)), 5)
    run(controller, teleop(controller_input((0.05, 0, 0), trigger=1.0)), 150)
    held = ik.forward(controller.q)["left_hand"][:3, 3]
    away = teleop(controller_input((0.25, 0.15, -0.1), trigger=1.0))  # where the controller went meanwhile
    out = run(controller, away, 30, age=0.5)
    assert controller.stale and controller.watchdog_trips == 1 and out.base == STAND
    run(controller, away, 150)  # fresh again, trigger still held: latched anew, nothing moves
    assert not controller.stale
    assert np.allclose(ik.forward(controller.q)["left_hand"][:3, 3], held, atol=1e-3)
    run(controller, teleop(controller_input((0.25, 0.15, -0.07), trigger=1.0)), 150)  # and it follows from there
    assert np.allclose(ik.forward(controller.q)["left_hand"][:3, 3] - held, [0.0, 0.0, 0.03], atol=0.005)


def test_policy_commands_are_interpolated_and_a_takeover_returns_to_teleop(ik):
    controller = WholeBodyController(SPEC, ik, ControllerConfig(robot_R_device=np.eye(3), blend_s=0.2),
                                     SPEC.default_positions(), source="policy:bc@1")
    lower, upper = (limit[SPEC.upper_body_indices] for limit in SPEC.limits())
    goal = np.clip(SPEC.default_positions()[SPEC.upper_body_indices] + 0.05, lower, upper)
    command = PolicyCommand(header=header(), robot_spec_hash=SPEC.hash, policy="bc", version="1", upper_body=goal,
                            base=BaseCommand(vx=0.2, vy=0, yaw_rate=0, move=True))
    outputs = [controller.step(0.01, None, float("inf"), command, 0.0) for _ in range(10)]
    assert np.allclose(outputs[-1].upper_body, goal) and outputs[-1].base.vx == 0.2
    assert np.abs(np.diff([o.upper_body for o in outputs], axis=0)).max() <= 0.0101  # 0.05 over 5 ticks
    out = controller.step(0.01, teleop(controller_input((0, 0, 0)), takeover=True), 0.0, command, 0.0)
    assert controller.mux.active == "teleop" and "source.takeover" in out.events
