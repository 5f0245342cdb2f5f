"""Joystick walking end to end: a scripted operator's joystick goes through the whole-body controller
(walking mode, BaseVelocity), the locomotion service runs the shipped policy, and the simulated free robot
walks toward a target on the floor (until within REACHED_M), steered by the operator from the robot's
ground-truth pose."""

import time

import numpy as np
import pytest

from locomotion_service.service import SHIPPED_POLICIES
from robots import default_spec
from schemas.messages import BaseVelocity, RobotState, TeleopCommand
from schemas.topics import Topics
from tests.conftest import client, start_service, stop_service, wait_for, write_manifest
from tests.test_wbc_logic import controller_input

pytestmark = pytest.mark.integration
SPEC = default_spec()
TOPICS = Topics("sim0")
POLICY = "walk"
TARGET_AHEAD_M = 1.0
REACHED_M = 0.3
# The shipped policy falls about 1.6 times a minute and wobbles in yaw (BENCHMARKS.md), so the test asks
# for progress made while upright, not for arrival: at least 0.4 m of the 1 m, before any fall.
PROGRESS_M = 0.4


def yaw_of(quaternion) -> float:
    w, x, y, z = quaternion
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def test_the_joystick_walks_the_free_robot_toward_a_target(tmp_path, router):
    assert (SHIPPED_POLICIES / POLICY / "policy.json").is_file()
    manifest = write_manifest(tmp_path / "walk.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "none", "variant": "free", "cameras": []}},
        {"name": "wbc", "kind": "wbc", "params": {"variant": "free", "device_frame": "robot"}},
        {"name": "locomotion", "kind": "locomotion", "params": {"policy": POLICY}},
    ])
    # lockstep: the simulator waits for the controller and the policy every tick, so a loaded machine
    # slows the walk down instead of changing it
    manifest.write_text(manifest.read_text() + "timing: {mode: lockstep, control_hz: 100}\n")
    with client(router, "operator") as bus:
        states = bus.subscriber(TOPICS.state, RobotState, spec=SPEC)
        base = bus.subscriber(TOPICS.cmd_base_velocity, BaseVelocity)
        teleop = bus.publisher(TOPICS.teleop_command, TeleopCommand)
        processes = [start_service(manifest, name) for name in ("locomotion", "wbc", "sim")]

        def send(stick=(0.0, 0.0), turn=0.0, pressed=False) -> None:
            teleop.publish(device="script", left=controller_input((0, 0, 0), joystick=stick, pressed=pressed),
                           right=controller_input((0, 0, 0), joystick=(turn, 0.0)))
            time.sleep(0.05)

        try:
            wait_for(lambda: states.latest() and base.latest(), 60, what="state and the controller's base command")
            for _ in range(20):  # 1 s of standing with the policy's stand command
                send()
            for pressed in (True, False):  # a press of the stick: thumb -> walking
                send(pressed=pressed)
            pose = states.latest().message.ground_truth.world_T_base
            start, heading = np.array(pose.position[:2]), yaw_of(pose.orientation)
            target = start + TARGET_AHEAD_M * np.array([np.cos(heading), np.sin(heading)])
            # 30 s of simulated time (a loaded machine runs the simulator slower than real time)
            started_ns, closest, upright = states.latest().message.header.stamp_ns, TARGET_AHEAD_M, 1.0
            wall_deadline = time.monotonic() + 180.0
            while (states.latest().message.header.stamp_ns - started_ns < 30e9
                   and time.monotonic() < wall_deadline):
                pose = states.latest().message.ground_truth.world_T_base
                offset = target - np.array(pose.position[:2])
                w, x, y, z = pose.orientation
                upright = min(upright, 1 - 2 * (x * x + y * y))  # z of the base's z axis
                if upright < 0.9:
                    break  # fallen: what counts is the progress before
                closest = min(closest, float(np.linalg.norm(offset)))
                if closest < REACHED_M:
                    break
                error = np.angle(np.exp(1j * (np.arctan2(offset[1], offset[0]) - yaw_of(pose.orientation))))
                # right stick x to the right turns clockwise; forward unless facing away, slower when close
                forward = (0.8 if np.linalg.norm(offset) > 0.6 else 0.5) if abs(error) < 0.6 else 0.0
                send(stick=(0.0, forward), turn=float(np.clip(-1.0 * error, -1, 1)))
            send()  # sticks released: the policy's stand command
            [(_, stats)] = bus.query("chorus/services/local/locomotion/stats")
        finally:
            outputs = [stop_service(p) for p in processes]
    assert TARGET_AHEAD_M - closest >= PROGRESS_M, f"got within {closest:.2f} m of a target {TARGET_AHEAD_M} m ahead"
    assert stats.custom["policy_loaded"] is True and stats.custom["controller"] == "policy"
    assert any(key.endswith("->policy:ok") for key in stats.custom if key.startswith("switch."))
    assert "locomotion.switch" in outputs[0]
