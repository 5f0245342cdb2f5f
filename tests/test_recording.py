"""Recordings without a bus: the MCAP layer (exact bytes, a file cut anywhere still reads, recovery),
the recorder core (validation, sequence gaps, drops), the Foxglove export and replay timing."""

import base64
import json
import threading
import time

import msgpack
import numpy as np
import pytest
from mcap.reader import make_reader

from robots import default_spec
from schemas.codec import decode, encode, encoding_of
from schemas.messages import SCHEMA_VERSION, CameraFrame, Header, Imu, Intrinsics, Pose, RobotState, TaskEvent
from schemas.self_description import message_schema
from services.recording.foxglove import export_foxglove
from services.recording.mcap_log import (RECORDING_METADATA, STATS_METADATA, RecordingError, RecordingReader,
                                         RecordingWriter, recover)
from services.recording.recorder import Recorder, recording_metadata
from services.recording.replay import Replayer

SPEC = default_spec()
IMU = Imu(angular_velocity=np.zeros(3), orientation=np.array([1.0, 0, 0, 0]), linear_acceleration=np.array([0, 0, 9.81]))
K = Intrinsics(width=8, height=6, fx=5.0, fy=5.0, cx=4.0, cy=3.0)


def header(seq: int, stamp_ns: int, producer: str = "test") -> Header:
    return Header(seq=seq, stamp_ns=stamp_ns, producer=producer, schema_version=SCHEMA_VERSION)


def state(seq: int, stamp_ns: int, producer: str = "test", spec_hash: str = SPEC.hash) -> RobotState:
    return RobotState(header=header(seq, stamp_ns, producer), robot_spec_hash=spec_hash,
                      position=SPEC.default_positions() + seq * 1e-3, velocity=np.zeros(44), effort=np.zeros(44),
                      imu=IMU, base_mode="fixed")


def rgb(seq: int, stamp_ns: int) -> CameraFrame:
    image = np.arange(6 * 8 * 3, dtype=np.uint8).reshape(6, 8, 3) + seq
    return CameraFrame(header=header(seq, stamp_ns), camera="head_rgb", encoding="rgb8", image=image, intrinsics=K,
                       world_T_camera=Pose.identity())


def depth(seq: int, stamp_ns: int) -> CameraFrame:
    return CameraFrame(header=header(seq, stamp_ns), camera="head_depth", encoding="depth16mm",
                       image=np.full((6, 8), 1500 + seq, np.uint16), intrinsics=K, world_T_camera=Pose.identity())


def metadata() -> dict[str, str]:
    return recording_metadata("sim0", SPEC, ["chorus/sim0/**"], "test")


def offer(recorder: Recorder, key: str, message) -> bytes:
    payload = encode(message)
    recorder.offer(key, encoding_of(type(message)), payload, time.time_ns())
    return payload


def test_messages_are_written_as_received_and_read_back_exactly(tmp_path):
    path = tmp_path / "a.mcap"
    writer = RecordingWriter(path, metadata())
    sent = []
    for i in range(20):
        message = state(i, 1_000 + i)
        payload = encode(message)
        writer.write("chorus/sim0/state", RobotState, payload, 5_000 + i, 1_000 + i, i)
        sent.append(payload)
    writer.close({"stats": "{}"})
    reader = RecordingReader(path)
    read = list(reader.messages())
    assert [m.payload for m in read] == sent and reader.complete is True
    assert [(m.log_time_ns, m.publish_time_ns, m.sequence) for m in read[:2]] == [(5000, 1000, 0), (5001, 1001, 1)]
    assert reader.channels["chorus/sim0/state"].encoding == encoding_of(RobotState)
    with open(path, "rb") as file:  # an indexed, valid MCAP for other tools
        summary = make_reader(file).get_summary()
    assert summary.statistics.message_count == 20
    [schema] = summary.schemas.values()
    assert schema.name == "RobotState" and schema.encoding == "jsonschema"
    assert json.loads(schema.data) == message_schema(RobotState)  # the msgpack form, as the bus answers it
    [channel] = summary.channels.values()
    assert channel.message_encoding == "msgpack" and channel.topic == "chorus/sim0/state"
    with pytest.raises(RecordingError, match="already exists"):
        RecordingWriter(path, metadata())


def test_a_file_cut_anywhere_reads_up_to_its_last_complete_record_and_recovers(tmp_path):
    path = tmp_path / "full.mcap"
    writer = RecordingWriter(path, metadata())
    payloads = []
    for i in range(60):
        message = rgb(i, 10 * i) if i % 3 == 0 else state(i, 10 * i)
        payloads.append(encode(message))
        writer.write("chorus/sim0/camera/head_rgb" if i % 3 == 0 else "chorus/sim0/state", type(message),
                     payloads[-1], 10 * i, 10 * i, i)
        if i % 10 == 9:
            writer.flush()  # what the recorder does every flush interval
    writer.close({})
    data = path.read_bytes()
    counts = []
    for cut in range(8, len(data), 97):
        cut_path = tmp_path / "cut.mcap"
        cut_path.write_bytes(data[:cut])
        reader = RecordingReader(cut_path)
        read = [m.payload for m in reader.messages()]
        assert read == payloads[:len(read)] and reader.complete is False  # a prefix, never a damaged message
        counts.append(len(read))
    assert counts == sorted(counts) and set(counts) >= {0, 10, 20, 30, 40, 50}
    cut_path.write_bytes(data[:int(len(data) * 0.8)])
    kept = len(list(RecordingReader(cut_path).messages()))
    report = recover(cut_path)
    assert report.recovered and report.messages == kept
    assert RecordingReader(cut_path).summary().complete
    with open(cut_path, "rb") as file:
        assert make_reader(file).get_summary().statistics.message_count == kept
    assert recover(cut_path).recovered is False  # complete already: left alone


def test_recorder_validates_counts_gaps_and_writes_stats(tmp_path):
    recorder = Recorder(tmp_path / "r.mcap", SPEC, metadata())
    kept = []
    for seq in (0, 1, 2, 5, 6):  # 3 and 4 are missing upstream
        kept.append(offer(recorder, "chorus/sim0/state", state(seq, seq * 10)))
    offer(recorder, "chorus/sim0/state", state(0, 100, producer="restarted"))  # another producer: its own stream
    offer(recorder, "chorus/sim0/state", state(7, 110, spec_hash="0" * 16))  # another robot
    recorder.offer("chorus/sim0/state", encoding_of(RobotState), b"\x93garbage", time.time_ns())
    recorder.offer("chorus/sim0/mystery", "text/plain", b"hello", time.time_ns())
    offer(recorder, "chorus/sim0/state", rgb(0, 120))  # a camera frame on the state key
    offer(recorder, "chorus/sim0/camera/head_rgb", rgb(0, 130))
    stats = recorder.close()
    assert stats.keys["chorus/sim0/state"].recorded == 6 and stats.keys["chorus/sim0/state"].sequence_gaps == 2
    assert stats.keys["chorus/sim0/state"].rejected == {"robot_spec": 1, "malformed": 1, "type_mismatch": 1}
    assert stats.keys["chorus/sim0/mystery"].rejected == {"unknown_type": 1}
    assert (stats.recorded, stats.sequence_gaps, stats.rejected, stats.dropped) == (7, 2, 4, 0)
    reader = RecordingReader(tmp_path / "r.mcap")
    summary = reader.check_usable()
    assert summary.counts == {"chorus/sim0/state": 6, "chorus/sim0/camera/head_rgb": 1}
    assert [m.payload for m in reader.messages({"chorus/sim0/state"})][:5] == kept
    written = json.loads(summary.metadata[STATS_METADATA]["stats"])
    assert written["keys"]["chorus/sim0/state"]["sequence_gaps"] == 2
    assert summary.metadata[RECORDING_METADATA]["robot_spec_hash"] == SPEC.hash


def test_a_full_queue_drops_and_counts_instead_of_blocking(tmp_path):
    recorder = Recorder(tmp_path / "q.mcap", SPEC, metadata(), max_queue_bytes=1)
    offer(recorder, "chorus/sim0/state", state(0, 0))
    assert recorder.close().dropped == 1


def test_unusable_files_get_clear_errors(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap at all")
    with pytest.raises(RecordingError, match="junk.mcap: not an MCAP file"):
        RecordingReader(junk)
    with pytest.raises(RecordingError, match="cannot read"):
        RecordingReader(tmp_path / "absent.mcap")
    other = tmp_path / "other.mcap"
    writer = RecordingWriter(other, {**metadata(), "schema_version": str(SCHEMA_VERSION + 1)})
    writer.close({})
    with pytest.raises(RecordingError, match=f"recorded with schema version {SCHEMA_VERSION + 1}; this build reads"):
        RecordingReader(other).check_usable()


def test_a_recording_of_schema_version_1_still_reads_and_decodes(tmp_path):
    """Version 1 messages lack only the header's wall time and trace, which default."""
    path = tmp_path / "v1.mcap"
    writer = RecordingWriter(path, {**metadata(), "schema_version": "1"})
    data = msgpack.unpackb(encode(state(3, 1_000)))
    data["header"] = {k: v for k, v in data["header"].items() if k not in ("wall_ns", "trace")} | {"schema_version": 1}
    data.pop("upper_applied")
    writer.write("chorus/sim0/state", RobotState, msgpack.packb(data), 5_000, 1_000, 3)
    writer.close({})
    reader = RecordingReader(path)
    reader.check_usable()
    [recorded] = list(reader.messages())
    message = decode(recorded.payload, RobotState, SPEC)
    assert message.header.schema_version == 1 and message.header.trace == () and message.upper_applied == ()


def test_foxglove_export_uses_raw_images_and_plain_json(tmp_path):
    recorder = Recorder(tmp_path / "in.mcap", SPEC, metadata())
    offer(recorder, "chorus/sim0/state", state(0, 1_500_000_000))
    offer(recorder, "chorus/sim0/camera/head_rgb", rgb(0, 2_000_000_001))
    offer(recorder, "chorus/sim0/camera/head_depth", depth(0, 2_000_000_002))
    recorder.close()
    report = export_foxglove(tmp_path / "in.mcap", tmp_path / "out.mcap")
    assert report.written == {"chorus/sim0/state": 1, "chorus/sim0/camera/head_rgb": 1, "chorus/sim0/camera/head_rgb/calibration": 1,
                              "chorus/sim0/camera/head_depth": 1, "chorus/sim0/camera/head_depth/calibration": 1,
                              "chorus/sim0/transforms": 1}
    with open(tmp_path / "out.mcap", "rb") as file:
        reader = make_reader(file)
        messages = {channel.topic: (schema, channel, json.loads(message.data))
                    for schema, channel, message in reader.iter_messages()}
    schema, channel, image = messages["chorus/sim0/camera/head_rgb"]
    assert (schema.name, schema.encoding, channel.message_encoding) == ("foxglove.RawImage", "jsonschema", "json")
    assert (image["encoding"], image["width"], image["height"], image["step"]) == ("rgb8", 8, 6, 24)
    assert image["timestamp"] == {"sec": 2, "nsec": 1} and image["frame_id"] == "head_rgb"
    assert base64.b64decode(image["data"]) == rgb(0, 0).image.tobytes()
    _, _, depth_image = messages["chorus/sim0/camera/head_depth"]
    assert (depth_image["encoding"], depth_image["step"]) == ("16UC1", 16)
    schema, _, calibration = messages["chorus/sim0/camera/head_rgb/calibration"]
    assert schema.name == "foxglove.CameraCalibration" and calibration["K"] == [5.0, 0, 4.0, 0, 5.0, 3.0, 0, 0, 1]
    schema, _, robot_state = messages["chorus/sim0/state"]
    assert schema.name == "chorus.RobotState" and len(robot_state["position"]) == 44
    assert json.loads(schema.data)["properties"]["position"]["type"] == "array"


def _matrix(transform: dict) -> np.ndarray:
    """A FrameTransform as read back from the JSON, as a 4x4 matrix."""
    from geometry.rotations import quat_to_matrix

    t, r = transform["translation"], transform["rotation"]
    matrix = np.eye(4)
    matrix[:3, :3] = quat_to_matrix(np.array([r["w"], r["x"], r["y"], r["z"]]))
    matrix[:3, 3] = [t["x"], t["y"], t["z"]]
    return matrix


def _pose_matrix(position, orientation) -> np.ndarray:
    from geometry.rotations import quat_to_matrix

    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = quat_to_matrix(np.asarray(orientation)), position
    return matrix


def test_foxglove_export_places_the_cameras_and_hands_where_the_simulator_has_them(tmp_path):
    """The transforms, read back from the MCAP, chained world -> base -> head_rgb, land on the pose at
    which MuJoCo's simulator renders its head camera (head turned), and -> left_hand on its hand site;
    a free base follows its ground truth, with the same upper body."""
    import mujoco

    from robots import DEFAULT_SPEC_PATH
    from schemas.messages import BaseGroundTruth
    from sim_service.simulation import Simulation

    sim = Simulation(SPEC, DEFAULT_SPEC_PATH, "shelf")
    try:
        sim.reset(0)
        position = SPEC.default_positions()
        position[SPEC.joint_names.index("head_yaw")] = 0.5
        position[SPEC.joint_names.index("left_elbow_pitch")] = -0.8
        sim.data.qpos[sim.qpos_ids] = position
        mujoco.mj_forward(sim.model, sim.data)
        rendered = sim.render("head_camera", 16, 16)
        world_T_hand = np.eye(4)
        hand = sim.model.site("left_hand_ee").id
        world_T_hand[:3, :3], world_T_hand[:3, 3] = sim.data.site_xmat[hand].reshape(3, 3), sim.data.site_xpos[hand]
    finally:
        sim.close()
    world_T_camera = _pose_matrix(rendered.world_position, rendered.world_orientation)
    turned = RobotState(header=header(0, 1_000_000_000), robot_spec_hash=SPEC.hash, position=position,
                        velocity=np.zeros(44), effort=np.zeros(44), imu=IMU, base_mode="fixed")
    truth = BaseGroundTruth(world_T_base=Pose(position=np.array([1.0, 2.0, 0.9]),
                                              orientation=np.array([np.cos(0.4), 0.0, 0.0, np.sin(0.4)])),
                            linear_velocity=np.zeros(3), angular_velocity=np.zeros(3))
    walking = turned.model_copy(update={"header": header(1, 1_010_000_000), "base_mode": "floating",
                                        "ground_truth": truth})
    recorder = Recorder(tmp_path / "in.mcap", SPEC, metadata())
    for message in (turned, walking, state(2, 1_020_000_000)):
        offer(recorder, "chorus/sim0/state", message)
    offer(recorder, "chorus/sim0/camera/head_rgb", rgb(0, 1_000_000_000))
    recorder.close()

    report = export_foxglove(tmp_path / "in.mcap", tmp_path / "out.mcap")
    assert report.written["chorus/sim0/transforms"] == 3 and report.no_transforms is None
    with open(tmp_path / "out.mcap", "rb") as file:
        read = [(schema.name, json.loads(message.data)) for schema, channel, message
                in make_reader(file).iter_messages(topics=["chorus/sim0/transforms"])]
    assert {name for name, _ in read} == {"foxglove.FrameTransforms"}
    first, second, _ = [{t["child_frame_id"]: t for t in body["transforms"]} for _, body in read]
    assert set(first) == {"base", "head_rgb", "head_depth", "left_wrist_rgb", "right_wrist_rgb", "left_hand", "right_hand"}
    assert {t["parent_frame_id"] for t in first.values()} == {"world", "base"} and first["base"]["parent_frame_id"] == "world"
    assert first["head_rgb"]["timestamp"] == {"sec": 1, "nsec": 0}  # the state's stamp, as its images have
    np.testing.assert_allclose(_matrix(first["base"]) @ _matrix(first["head_rgb"]), world_T_camera, atol=1e-9)
    np.testing.assert_allclose(_matrix(first["base"]) @ _matrix(first["left_hand"]), world_T_hand, atol=1e-9)
    # The free robot: the base where the ground truth says, the head camera on it as on the fixed robot.
    np.testing.assert_allclose(_matrix(second["base"]), _pose_matrix(truth.world_T_base.position,
                                                                      truth.world_T_base.orientation), atol=1e-9)
    np.testing.assert_allclose(_matrix(second["head_rgb"]), _matrix(first["head_rgb"]), atol=1e-9)

    other = RecordingWriter(tmp_path / "other.mcap", metadata())  # another robot's states, as its recorder wrote them
    other.write("chorus/sim0/state", RobotState, encode(state(0, 1, spec_hash="0123456789abcdef")), 1, 1, 0)
    other.close({})
    report = export_foxglove(tmp_path / "other.mcap", tmp_path / "other_out.mcap")
    assert "chorus/sim0/transforms" not in report.written and "0123456789abcdef" in report.no_transforms


def test_replay_keeps_order_and_timing_scaled_by_rate(tmp_path):
    path = tmp_path / "r.mcap"
    writer = RecordingWriter(path, metadata())
    for i in range(11):  # 0.4 s of log time
        message = state(i, i) if i % 2 else TaskEvent(header=header(i, i), episode=0, task="pick", kind="stage", stage=f"s{i}")
        writer.write("chorus/sim0/state" if i % 2 else "chorus/sim0/task/events", type(message), encode(message),
                     1_000_000_000 + i * 40_000_000, i, i)
    writer.close({})
    published = []
    replayer = Replayer(str(path), lambda key, cls, payload: published.append((time.monotonic(), key, cls, payload)), rate=2.0)
    started = time.monotonic()
    stats = replayer.run(threading.Event())
    assert stats.total == 11 and [p[1] for p in published[:2]] == ["chorus/sim0/task/events", "chorus/sim0/state"]
    assert published[1][2] is RobotState and published[1][3] == encode(state(1, 1))
    assert 0.18 < published[-1][0] - started < 0.5  # 0.4 s at twice the speed, with scheduling slack
    stop = threading.Event()
    looping = Replayer(str(path), lambda *_: None, rate=20.0, loop=True, topics=["chorus/sim0/state"])
    threading.Timer(0.25, stop.set).start()
    looped = looping.run(stop)
    assert looped.loops >= 2 and set(looped.published) == {"chorus/sim0/state"}
    with pytest.raises(RecordingError, match="holds nothing on"):
        Replayer(str(path), lambda *_: None, topics=["chorus/sim0/camera/*"])
