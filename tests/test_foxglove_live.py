"""``chorus foxglove`` as a process: a live stack's messages over Zenoh served on a Foxglove WebSocket
server, read back by a client speaking Foxglove's protocol (advertise, subscribe, binary messages)."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import threading

import numpy as np
import pytest

from robots import default_spec
from schemas.messages import CameraFrame, Imu, Intrinsics, Pose, RobotState
from schemas.topics import Topics
from tests.conftest import ROOT, client, free_port

SPEC = default_spec()
TOPICS = Topics("sim0")
PROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # binary opcode: subscription id (u32), log time (u64), payload; little-endian


def publish_until(stop: threading.Event, bus) -> None:
    """A robot at 20 Hz: its state (head turned) and its head camera."""
    state = bus.publisher(TOPICS.state, RobotState)
    camera = bus.publisher(TOPICS.camera("head_rgb"), CameraFrame)
    position = SPEC.default_positions()
    position[SPEC.joint_names.index("head_yaw")] = 0.5
    imu = Imu(angular_velocity=np.zeros(3), orientation=np.array([1.0, 0, 0, 0]), linear_acceleration=np.zeros(3))
    image = np.full((6, 8, 3), 200, np.uint8)
    intrinsics = Intrinsics(width=8, height=6, fx=5.0, fy=5.0, cx=4.0, cy=3.0)
    while not stop.wait(0.05):
        state.publish(robot_spec_hash=SPEC.hash, position=position, velocity=np.zeros(44), effort=np.zeros(44),
                      imu=imu, base_mode="fixed")
        camera.publish(camera="head_rgb", encoding="rgb8", image=image, intrinsics=intrinsics,
                       world_T_camera=Pose.identity())


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_the_live_stack_in_foxglove(router):
    from websockets.sync.client import connect

    port = free_port()
    stop = threading.Event()
    with client(router, "robot") as bus:
        robot = threading.Thread(target=publish_until, args=(stop, bus), daemon=True)
        robot.start()
        bridge = subprocess.Popen([sys.executable, "-m", "cli", "foxglove", "--connect", router, "--port", str(port),
                                   "--duration", "60"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True)
        try:
            ws = None
            for _ in range(120):  # the command is still importing: its server appears when it is up
                try:
                    ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[PROTOCOL], open_timeout=5)
                    break
                except OSError:
                    stop.wait(0.5)
            assert ws is not None, "no Foxglove server came up"
            with ws:
                channels: dict[str, dict] = {}
                wanted = {TOPICS.frame_transforms, TOPICS.camera("head_rgb"), TOPICS.state}
                while not wanted <= set(channels):
                    reply = ws.recv(timeout=30)
                    if isinstance(reply, str) and json.loads(reply)["op"] == "advertise":
                        channels |= {c["topic"]: c for c in json.loads(reply)["channels"]}
                assert channels[TOPICS.frame_transforms]["schemaName"] == "foxglove.FrameTransforms"
                assert channels[TOPICS.camera("head_rgb")]["schemaName"] == "foxglove.RawImage"
                subscriptions = {1: TOPICS.frame_transforms, 2: TOPICS.camera("head_rgb")}
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": sub, "channelId": channels[topic]["id"]} for sub, topic in subscriptions.items()]}))
                got: dict[str, dict] = {}
                while len(got) < 2:
                    reply = ws.recv(timeout=30)
                    if isinstance(reply, bytes) and reply[0] == MESSAGE_DATA:
                        subscription, _log_time = struct.unpack_from("<IQ", reply, 1)
                        got[subscriptions[subscription]] = json.loads(reply[13:])
        finally:
            stop.set()
            bridge.terminate()
            out, _ = bridge.communicate(timeout=30)
            robot.join(timeout=5)
    transforms = {t["child_frame_id"]: t for t in got[TOPICS.frame_transforms]["transforms"]}
    assert transforms["base"]["parent_frame_id"] == "world" and transforms["head_rgb"]["parent_frame_id"] == "base"
    assert {"left_hand", "right_hand", "head_depth"} <= set(transforms)
    # The head is turned 0.5 rad to the left: its camera looks (optical +z) to the robot's front left.
    r = transforms["head_rgb"]["rotation"]
    w, x, y, z = r["w"], r["x"], r["y"], r["z"]
    optical_z = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    assert optical_z[0] > 0.5 and optical_z[1] > 0.2, optical_z
    image = got[TOPICS.camera("head_rgb")]
    assert (image["width"], image["height"], image["encoding"], image["frame_id"]) == (8, 6, "rgb8", "head_rgb")
    assert "served on" in out and "Traceback" not in out, out
