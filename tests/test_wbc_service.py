"""The whole-body controller as a process over Zenoh, driving the simulator."""

import json
import threading
import time
from contextlib import contextmanager
from typing import Iterator

import numpy as np
import pytest

from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from schemas.messages import (PolicyCommand, ResetRequest, RobotState, SourceState, SwitchSource, TeleopButtons,
                              TeleopCommand, UpperBodyTargets)
from schemas.topics import Topics
from tests.conftest import chorus, client, start_service, wait_for, write_manifest
from tests.test_codec import header
from tests.test_wbc_logic import controller_input
from wbc_service.head import look_at
from wbc_service.ik import ArmIK

pytestmark = pytest.mark.integration
SPEC = default_spec()
TOPICS = Topics("sim0")


@pytest.fixture
def stack(tmp_path, router):
    manifest = write_manifest(tmp_path / "wbc.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "none", "cameras": []}},
        {"name": "wbc", "kind": "wbc", "params": {"device_frame": "robot"}},
    ])
    processes = [start_service(manifest, "sim"), start_service(manifest, "wbc")]
    try:
        yield router
    finally:
        for process in processes:
            process.terminate()
            process.communicate(timeout=20)


def test_teleop_brings_the_simulated_hand_to_a_target_and_the_head_follows(stack):
    ik = ArmIK(SPEC, variant_path(DEFAULT_SPEC_PATH, SPEC, "shelf"))
    with client(stack, "operator") as bus:
        states = bus.subscriber(TOPICS.state, RobotState, spec=SPEC)
        targets = bus.subscriber(TOPICS.cmd_upper, UpperBodyTargets, spec=SPEC)
        wait_for(lambda: states.latest() and targets.latest(), 60, what="the controller's first targets")
        start_hand = ik.forward(states.latest().message.position)["left_hand"][:3, 3]
        teleop = bus.publisher(TOPICS.teleop_command, TeleopCommand)
        offset = np.array([0.06, 0.04, 0.08])

        def send_for(seconds: float, position, buttons=TeleopButtons()) -> None:
            for _ in range(int(seconds * 20)):
                teleop.publish(device="script", left=controller_input(position, trigger=1.0),
                               right=controller_input((0, 0, 0)), buttons=buttons)
                time.sleep(0.05)

        send_for(0.5, (0, 0, 0))  # engage: latch
        send_for(0.2, (0, 0, 0), TeleopButtons(head_track_left=True))
        for step in np.linspace(0, 1, 20):
            send_for(0.05, offset * step)
        send_for(2.0, offset)
        measured = states.latest().message.position
        frames = ik.forward(measured)
        hand = frames["left_hand"][:3, 3]
        assert np.linalg.norm(hand - (start_hand + offset)) < 0.02, hand - start_hand
        yaw, pitch, _ = look_at(hand, frames[SPEC.head_frame][:3, 3])
        head = measured[SPEC.indices(("head",))]
        assert abs(head[0] - yaw) < 0.05 and abs(head[1] - pitch) < 0.05

        time.sleep(0.5)  # the operator stops sending: the watchdog holds the arm where it is
        [(_, stats)] = bus.query("chorus/services/local/wbc/stats")
        trips = stats.custom["watchdog_trips"]
        assert stats.custom["stale"] is True and trips >= 1

        # A new episode starts the controller over; its trips still count in the service's stats.
        bus.request(TOPICS.sim_reset, ResetRequest(header=header(), seed=1))
        restarted = wait_for(lambda: [s for _, s in bus.query("chorus/services/local/wbc/stats")
                                      if s.custom["episode_restarts"] == 1], 30, what="the controller started over")
        assert restarted[0].custom["watchdog_trips"] == trips


def test_switching_to_a_policy_by_query_and_rejecting_its_bad_targets(stack):
    with client(stack, "operator") as bus:
        targets = bus.subscriber(TOPICS.cmd_upper, UpperBodyTargets, spec=SPEC, depth=10_000)
        wait_for(lambda: targets.latest(), 60, what="the controller's first targets")

        def switch() -> list:
            return bus.request("chorus/services/local/wbc/source", SwitchSource(header=header(), source="policy:bc@1"))

        [(_, refused)] = switch()  # bc@1 has sent nothing yet: the robot would go to hold
        assert refused.refused is not None and not refused.switched and refused.active == "teleop"
        policy = bus.publisher(TOPICS.policy_command("bc", "1"), PolicyCommand)
        goal = SPEC.default_positions()[SPEC.upper_body_indices].copy()
        pitch = [SPEC.joint_names[i] for i in SPEC.upper_body_indices].index("head_pitch")
        goal[pitch] = 0.8
        crazy = goal.copy()
        crazy[pitch] = 3.0
        policy.publish(robot_spec_hash=SPEC.hash, policy="bc", version="1", upper_body=crazy)
        time.sleep(0.05)
        [(_, refused)] = switch()  # a rejected command is no command
        assert refused.refused is not None and refused.active == "teleop"
        targets.drain()
        for i in range(40):
            policy.publish(robot_spec_hash=SPEC.hash, policy="bc", version="1", upper_body=goal)
            if i == 2:
                [(_, reply)] = switch()
                assert isinstance(reply, SourceState) and reply.switched and reply.previous == "teleop"
                assert reply.refused is None
            time.sleep(0.05)
        seen = [r.message for r in targets.drain()]
        assert all(m.source == "policy:bc@1" for m in seen[-10:])
        assert abs(seen[-1].position[pitch] - 0.8) < 1e-6
        steps = np.abs(np.diff([m.position for m in seen], axis=0)).max()
        assert steps < 0.05  # blended and rate-limited: no jump
        [(_, stats)] = bus.query("chorus/services/local/wbc/stats")
        assert stats.rejected[TOPICS.policy_command("bc", "1")] == {"out_of_range": 1}


@contextmanager
def publishing_policy(bus, name: str, version: str) -> Iterator[None]:
    """A policy version sending hold-still commands at 20 Hz, from a thread, for as long as the block runs."""
    publisher = bus.publisher(TOPICS.policy_command(name, version), PolicyCommand)
    hold = SPEC.default_positions()[SPEC.upper_body_indices]
    stop = threading.Event()

    def send() -> None:
        while not stop.wait(0.05):
            publisher.publish(robot_spec_hash=SPEC.hash, policy=name, version=version, upper_body=hold)

    thread = threading.Thread(target=send, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def test_chorus_swap_switches_the_controller_and_refuses_nonsense(stack):
    with client(stack, "operator") as bus:
        wait_for(lambda: bus.query("chorus/services/local/wbc/stats"), 60, what="the controller")
        with publishing_policy(bus, "choice", "v2"):
            result = chorus("swap", "policy:choice@v2", "--connect", stack, "--json")
            assert result.returncode == 0, result.stderr
            assert json.loads(result.stdout) == {"active": "policy:choice@v2", "previous": "teleop", "switched": True,
                                                 "refused": None}
            again = chorus("swap", "policy:choice@v2", "--connect", stack)
            assert again.returncode == 0 and "already on policy:choice@v2" in again.stdout
            missing = chorus("swap", "--to", "choice@v9", "--connect", stack)
            assert missing.returncode == 1 and missing.stdout == ""
            assert missing.stderr.strip().splitlines() == [
                "error: wbc: refused policy:choice@v9, still on policy:choice@v2: no command from it yet (is its "
                "service running and publishing? see `chorus list`)"]
            [(_, stats)] = bus.query("chorus/services/local/wbc/stats")
            assert stats.custom["active_source"] == "policy:choice@v2" and stats.custom["source_switches"] == 1
    bad = chorus("swap", "autopilot", "--connect", stack)
    assert bad.returncode == 2 and "neither 'teleop' nor 'policy:NAME@VERSION'" in bad.stderr
