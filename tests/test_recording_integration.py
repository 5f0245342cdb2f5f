"""Recording, replay and episode datasets over real Zenoh sessions, with real processes.

One run (the module fixture) starts a router, the signal generator (RobotState at 100 Hz), the live
episode recorder and `chorus record`, then publishes cameras, whole-body targets, base commands and task
events from this process: two complete episodes and a third during which the episode recorder is
killed with SIGKILL. The tests then look at what that run left behind.
"""

import json
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from mcap.reader import make_reader

from robots import default_spec
from schemas.codec import decode
from schemas.messages import (MESSAGE_TYPES, BaseCommand, BaseVelocity, CameraFrame, Intrinsics, Pose, ResetRequest,
                              RobotState, TaskEvent, UpperBodyTargets)
from schemas.topics import Topics
from services.bus import Bus, BusConfig, sequence_gap
from services.recording.episodes import PARTIAL_PREFIX, DatasetReader, DatasetWriter
from services.recording.mcap_log import STATS_METADATA, RecordingReader
from tests.conftest import ROOT, chorus, client, free_port, services_running, wait_for, write_manifest
from tests.test_codec import header
from tests.test_recording import state

pytestmark = pytest.mark.integration
SPEC = default_spec()
TOPICS = Topics()
K = Intrinsics(width=32, height=32, fx=30.0, fy=30.0, cx=16.0, cy=16.0)
IMAGE_KEYS = ("observation.images.head_rgb", "observation.images.head_depth")


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def record(path, endpoint: str, *args: str) -> subprocess.Popen:
    return start("-m", "cli", "record", str(path), "--connect", endpoint, "--json", *args)


def wait_alive(bus: Bus, name: str, process: subprocess.Popen) -> None:
    def alive() -> bool:
        if process.poll() is not None:
            raise AssertionError(f"{name} exited: {process.stderr.read()}")
        return any(f"/{name}/" in key for key in bus.alive("chorus/services/**", timeout=0.3))

    wait_for(alive, 30, what=f"{name} to declare its liveliness token")


def stop(process: subprocess.Popen, sig: int = signal.SIGINT) -> str:
    process.send_signal(sig)
    out, err = process.communicate(timeout=30)
    assert process.returncode == 0, err
    return out


class Stage:
    """Publishes the sensors and commands a teleoperated robot would, with a scripted episode timeline."""

    def __init__(self, bus: Bus) -> None:
        self.cameras = {name: bus.publisher(TOPICS.camera(name), CameraFrame) for name in ("head_rgb", "head_depth")}
        self.upper = bus.publisher(TOPICS.cmd_upper, UpperBodyTargets)
        self.base = bus.publisher(TOPICS.cmd_base_velocity, BaseVelocity)
        self.events = bus.publisher(TOPICS.task_events, TaskEvent)
        self.stop = threading.Event()
        self.tick = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self.stop.wait(0.02):  # 50 Hz targets, 25 Hz cameras, 10 Hz base commands
            tick = self.tick
            self.upper.publish(robot_spec_hash=SPEC.hash, source="teleop", position=np.full(29, tick * 1e-3))
            if tick % 2 == 0:
                value = (tick // 2) % 256
                self.cameras["head_rgb"].publish(camera="head_rgb", encoding="rgb8", intrinsics=K, world_T_camera=Pose.identity(),
                                                 image=np.full((32, 32, 3), value, np.uint8))
                self.cameras["head_depth"].publish(camera="head_depth", encoding="depth32f", intrinsics=K,
                                                   world_T_camera=Pose.identity(), image=np.full((32, 32), 1.0 + value / 256, np.float32))
            if tick % 5 == 0:
                self.base.publish(source="teleop", command=BaseCommand(vx=0.2, vy=0.0, yaw_rate=0.0, move=tick % 10 == 0))
            self.tick += 1

    def event(self, episode: int, kind: str, **fields) -> None:
        self.events.publish(episode=episode, task="stack_cups", kind=kind, **fields)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    directory = tmp_path_factory.mktemp("run")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = Bus(BusConfig(mode="router", listen=[endpoint]), producer="test-router")
    manifest = write_manifest(directory / "m.yaml", endpoint, [
        {"name": "signal", "kind": "signal_generator", "rates": {"loop": 100}},
        {"name": "episodes", "kind": "episode_recorder",
         "params": {"output": str(directory / "live"), "cameras": ["head_rgb", "head_depth"]}},
    ])
    processes = {name: start("-m", "services.runner", str(manifest), name) for name in ("signal", "episodes")}
    recorder = record(directory / "a.mcap", endpoint)
    bus = client(endpoint)
    try:
        for name in ("signal", "episodes"):
            wait_alive(bus, name, processes[name])
        wait_alive(bus, f"record-{recorder.pid}", recorder)
        stage = Stage(bus)
        stage.thread.start()
        time.sleep(0.3)
        stage.event(1, "episode_start", strategy={"first": "left"})
        time.sleep(0.5)
        stage.event(1, "stage", stage="reach")
        time.sleep(0.5)
        stage.event(1, "success")
        time.sleep(0.2)
        stage.event(1, "episode_end")
        time.sleep(0.2)
        stage.event(2, "episode_start", strategy={"first": "right"})
        time.sleep(0.6)
        stage.event(2, "failure")
        time.sleep(0.4)
        stage.event(2, "episode_end")
        time.sleep(0.5)  # past the recorder's reorder window: episode 2 is committed
        stage.event(3, "episode_start", strategy={"first": "left"})
        time.sleep(0.6)
        processes["episodes"].kill()  # SIGKILL mid-episode
        processes["episodes"].wait()
        time.sleep(0.2)
        stage.stop.set()
        stage.thread.join()
        stop(processes["signal"], signal.SIGTERM)
        time.sleep(0.3)
        recorded = json.loads(stop(recorder))
    finally:
        for process in (*processes.values(), recorder):
            if process.poll() is None:
                process.kill()
                process.wait()
        bus.close()
    try:
        yield {"dir": directory, "endpoint": endpoint, "live": directory / "live", "mcap": directory / "a.mcap",
               "recorded": recorded}
    finally:
        router.close()


def test_killing_the_episode_recorder_mid_episode_leaves_the_earlier_episodes_whole(run, tmp_path):
    dataset = DatasetReader(run["live"], SPEC)
    assert dataset.episode_indices() == [0, 1]
    assert dataset.partial_episodes() == [f"{PARTIAL_PREFIX}episode_000002"]  # marked, never loaded
    first, second = dataset.load(0), dataset.load(1)
    assert (first.meta.task, first.meta.strategy, first.meta.success) == ("stack_cups", {"first": "left"}, True)
    assert (second.meta.strategy, second.meta.success) == ({"first": "right"}, False)
    assert [e.kind for e in first.meta.events] == ["episode_start", "stage", "success", "episode_end"]
    for episode in (first, second):
        ticks = episode.arrays["timestamp_ns"]
        assert 0.9 < len(episode) / 20.0 / ((episode.meta.events[-1].stamp_ns - episode.meta.events[0].stamp_ns) / 1e9) < 1.1
        assert np.all(np.diff(ticks) == 50_000_000)  # the policy-rate grid, in capture time
        for stream in ("state", "camera.head_rgb", "action"):
            age = ticks - episode.arrays[f"capture_ns.{stream}"]
            assert np.all(age >= 0) and np.all(age < 200_000_000), stream  # real capture times, at or before the tick
        assert episode.arrays["observation.state"].shape == (len(episode), 29)
        assert episode.arrays["observation.images.head_rgb"].shape == (len(episode), 32, 32, 3)
        assert episode.arrays["action.base"][:, 0].max() == pytest.approx(0.2)
    assert np.unique(first.arrays["capture_ns.state"]).size > 0.9 * len(first)  # a fresh 100 Hz state at (nearly) every tick
    copy = tmp_path / "live"
    shutil.copytree(run["live"], copy)
    writer = DatasetWriter(copy, SPEC)  # the next writer removes the episode its killed predecessor left
    assert writer.removed_partials == [f"{PARTIAL_PREFIX}episode_000002"]
    assert DatasetReader(copy).partial_episodes() == []


def test_building_from_the_recording_gives_the_live_episodes(run, tmp_path):
    result = chorus("data", "build", str(run["mcap"]), str(tmp_path / "built"), "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["committed"] == [0, 1] and report["action_source"] == "cmd/upper"
    assert report["dropped"] == ["episode 3 of stack_cups has no episode_end before the input ended"]
    live, built = DatasetReader(run["live"]), DatasetReader(tmp_path / "built")
    for index in (0, 1):
        a, b = live.load(index), built.load(index)
        assert a.arrays.keys() == b.arrays.keys()
        for name in a.arrays:
            assert np.array_equal(a.arrays[name], b.arrays[name]), name
        assert (a.meta.success, a.meta.strategy, a.meta.events) == (b.meta.success, b.meta.strategy, b.meta.events)


def test_data_info_view_and_lerobot_export_of_the_live_dataset(run, tmp_path):
    result = chorus("data", "info", str(run["live"]), "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert (info["episodes"], info["success_rate"], info["partial_episodes"]) == (2, 0.5, [f"{PARTIAL_PREFIX}episode_000002"])
    assert info["strategies"] == {'{"first": "left"}': 1, '{"first": "right"}': 1} and info["tasks"] == {"stack_cups": 2}
    first = info["episode_list"][0]
    assert first["rate_hz"] == 20.0 and first["stages"] == ["reach"] and first["success"] is True
    assert 18 < first["stream_rates_hz"]["state"] <= 20.5 and 15 < first["stream_rates_hz"]["camera.head_rgb"] <= 20.5
    text = chorus("data", "info", str(run["live"]))
    assert text.returncode == 0 and '"first": "left"' in text.stdout and "interrupted episode" in text.stderr

    video = tmp_path / "episode0.mp4"
    result = chorus("data", "view", str(run["live"]), "--episode", "0", "--out", str(video))
    assert result.returncode == 0, result.stderr
    import av
    with av.open(str(video)) as container:
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(frames) == info["episode_list"][0]["steps"] and frames[0].shape[0] > 200
    missing = chorus("data", "view", str(run["live"]), "--episode", "2", "--out", str(tmp_path / "x.mp4"))
    assert missing.returncode == 2 and "no such episode" in missing.stderr

    out = tmp_path / "lerobot"
    result = chorus("data", "export", str(run["live"]), "--lerobot", str(out), "--vcodec", "libx264")
    assert result.returncode == 0, result.stderr
    check_lerobot_v3(out, DatasetReader(run["live"]))


def check_lerobot_v3(root, dataset: DatasetReader) -> None:
    """Every file and key of the LeRobotDataset v3.0 layout, checked against our own episodes."""
    import av
    import pyarrow.parquet as pq

    info = json.loads((root / "meta/info.json").read_text())
    required = {"codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks", "chunks_size",
                "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits", "data_path", "video_path", "features"}
    assert required <= info.keys() and info["codebase_version"] == "v3.0"
    metas = dataset.episodes()
    frames = sum(m.num_steps for m in metas)
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"], info["fps"]) == (len(metas), frames, 1, 20)
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    assert info["splits"] == {"train": f"0:{len(metas)}"}
    features = info["features"]
    for name in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert features[name]["shape"] == [1]
    assert features["observation.state"] == {"dtype": "float32", "shape": [29], "names": list(dataset.meta.robot.upper_body_joints)}
    assert features["action"]["shape"] == [29] and features["action.base"]["names"] == ["vx", "vy", "yaw_rate", "move"]
    video = features["observation.images.head_rgb"]
    assert video["dtype"] == "video" and video["shape"] == [32, 32, 3] and video["names"] == ["height", "width", "channels"]
    assert {"video.height", "video.width", "video.codec", "video.pix_fmt", "video.is_depth_map", "video.fps",
            "video.channels", "has_audio"} <= video["info"].keys() and video["info"]["video.codec"] == "h264"
    assert features["observation.depth.head_depth"]["shape"] == [32, 32]

    data = pq.read_table(root / "data/chunk-000/file-000.parquet")
    assert set(data.column_names) == {k for k, f in features.items() if f["dtype"] != "video"}
    assert data.num_rows == frames and data["index"].to_pylist() == list(range(frames))
    assert data.schema.field("observation.state").type.list_size == 29
    tasks = pq.read_table(root / "meta/tasks.parquet")
    assert tasks.to_pydict() == {"task_index": [0], "task": ["stack_cups"]}
    assert tasks.schema.pandas_metadata["index_columns"] == ["task"]  # LeRobot looks tasks up by this index
    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in episodes] == list(range(len(metas)))
    stats = json.loads((root / "meta/stats.json").read_text())
    start = 0
    with av.open(str(root / "videos/observation.images.head_rgb/chunk-000/file-000.mp4")) as container:
        stream = container.streams.video[0]
        decoded = [(float(f.pts * stream.time_base), f.to_ndarray(format="rgb24")) for f in container.decode(stream)]
    assert len(decoded) == frames
    for row, meta in zip(episodes, metas):
        assert (row["length"], row["dataset_from_index"], row["dataset_to_index"]) == (meta.num_steps, start, start + meta.num_steps)
        assert row["tasks"] == ["stack_cups"] and row["data/chunk_index"] == 0 and row["data/file_index"] == 0
        assert row["meta/episodes/chunk_index"] == 0 and row["meta/episodes/file_index"] == 0
        assert row["videos/observation.images.head_rgb/from_timestamp"] == pytest.approx(start / 20)
        assert row["videos/observation.images.head_rgb/to_timestamp"] == pytest.approx((start + meta.num_steps) / 20)
        for feature in ("observation.state", "action", "observation.images.head_rgb"):
            assert {"min", "max", "mean", "std", "count"} <= {k.split("/")[-1] for k in row if k.startswith(f"stats/{feature}/")}
        # LeRobot decodes frame t of an episode at from_timestamp + timestamp[t], within 1e-4 s.
        t = 3
        timestamp = data["timestamp"][start + t].as_py() + row["videos/observation.images.head_rgb/from_timestamp"]
        pts, image = min(decoded, key=lambda item: abs(item[0] - timestamp))
        assert abs(pts - timestamp) < 1e-4
        original = dataset.load(meta.index).arrays["observation.images.head_rgb"][t]
        assert np.abs(image.astype(int) - original).mean() < 8  # lossy, but the same picture
        start += meta.num_steps
    for feature, values in stats.items():
        assert {"min", "max", "mean", "std", "count"} <= values.keys(), feature
    assert np.array(stats["observation.images.head_rgb"]["mean"]).shape == (3, 1, 1)
    assert stats["action"]["count"] == [frames]


def test_record_replay_record_yields_the_same_messages(run, tmp_path):
    endpoint = run["endpoint"]
    again = tmp_path / "b.mcap"
    recorder = record(again, endpoint)
    with client(endpoint) as bus:
        wait_alive(bus, f"record-{recorder.pid}", recorder)
    result = chorus("replay", str(run["mcap"]), "--connect", endpoint, "--json", timeout=120)
    assert result.returncode == 0, result.stderr
    time.sleep(0.5)
    stop(recorder)
    original, replayed = RecordingReader(run["mcap"]), RecordingReader(again)
    keys = original.summary().counts.keys()
    assert replayed.summary().counts.keys() == keys
    first_a = first_b = None
    for key in keys:
        a, b = list(original.messages({key})), list(replayed.messages({key}))
        assert [m.payload for m in b] == [m.payload for m in a], key  # same bytes, same order
        assert [m.publish_time_ns for m in b] == [m.publish_time_ns for m in a]
        first_a = min(first_a or a[0].log_time_ns, a[0].log_time_ns)
        first_b = min(first_b or b[0].log_time_ns, b[0].log_time_ns)
    # Original timing: every message arrives at its original offset from the start, give or take scheduling.
    offsets_a = np.array([m.log_time_ns - first_a for m in original.messages()])
    offsets_b = np.array([m.log_time_ns - first_b for m in replayed.messages()])
    assert np.abs(np.sort(offsets_b) - np.sort(offsets_a)).max() < 0.25e9
    assert json.loads(result.stdout)["published"] == dict(original.summary().counts)


def publish_states(endpoint: str, seqs, period_s: float = 0.01) -> None:
    with Bus(BusConfig(mode="client", connect=[endpoint], listen=[]), producer="gappy") as bus:
        publisher = bus.publisher(TOPICS.state, RobotState)
        time.sleep(0.3)
        for seq in seqs:
            publisher.send(state(seq, time.time_ns(), producer="gappy"))
            time.sleep(period_s)
        time.sleep(0.2)


def test_sequence_gaps_are_counted_and_reported(run, tmp_path):
    out = tmp_path / "gaps.mcap"
    recorder = record(out, run["endpoint"])
    with client(run["endpoint"]) as bus:
        wait_alive(bus, f"record-{recorder.pid}", recorder)
    seqs = [s for s in range(60) if s not in (10, 11, 12, 13, 14, 30)]  # 6 lost upstream
    publish_states(run["endpoint"], seqs)
    report = json.loads(stop(recorder))
    assert report["keys"]["chorus/sim0/state"] == {"recorded": 54, "bytes": report["keys"]["chorus/sim0/state"]["bytes"],
                                                   "sequence_gaps": 6, "rejected": {}}
    assert (report["sequence_gaps"], report["dropped"]) == (6, 0)
    summary = RecordingReader(out).summary()
    assert json.loads(summary.metadata[STATS_METADATA]["stats"])["sequence_gaps"] == 6
    # The live run publishes over DROP congestion control, so a loaded machine may lose a sample on the
    # way; whatever was lost, the recorder's count agrees with the numbers missing from its file, and it
    # dropped nothing itself.
    assert run["recorded"]["sequence_gaps"] == gaps_in(run["mcap"]) and run["recorded"]["dropped"] == 0


def gaps_in(path) -> int:
    """Sequence numbers missing from a recording, per key and producer."""
    last: dict[tuple[str, str], int] = {}
    gaps = 0
    for m in RecordingReader(path).messages():
        header = decode(m.payload, MESSAGE_TYPES[m.type_name], SPEC).header
        stream = (m.key, header.producer)
        gaps += sequence_gap(last.get(stream), header.seq)
        last[stream] = header.seq
    return gaps


def test_a_recorder_killed_with_sigkill_leaves_a_file_whose_messages_all_load(run, tmp_path):
    out = tmp_path / "killed.mcap"
    recorder = record(out, run["endpoint"], "--flush-interval", "0.2")
    with client(run["endpoint"]) as bus:
        wait_alive(bus, f"record-{recorder.pid}", recorder)
    publisher = threading.Thread(target=publish_states, args=(run["endpoint"], range(300)))
    publisher.start()
    time.sleep(2.0)
    recorder.kill()
    recorder.wait()
    publisher.join()
    reader = RecordingReader(out)
    messages = list(reader.messages())
    assert reader.complete is False and len(messages) > 50
    seqs = [decode(m.payload, MESSAGE_TYPES[m.type_name], SPEC).header.seq for m in messages]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # every message up to the cut, none damaged
    result = chorus("record", str(out), "--recover", "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout) == {"output": str(out), "recovered": True, "messages": len(messages)}
    with open(out, "rb") as file:
        assert make_reader(file).get_summary().statistics.message_count == len(messages)


def test_cli_input_errors_are_clear(run, tmp_path):
    existing = tmp_path / "exists.mcap"
    existing.write_bytes(b"x")
    result = chorus("record", str(existing), "--connect", run["endpoint"])
    assert result.returncode == 2 and "already exists" in result.stderr
    result = chorus("record", str(tmp_path / "new.mcap"), "--topics", "state/**/**/[", "--connect", run["endpoint"])
    assert result.returncode == 2 and "not a valid key expression" in result.stderr
    result = chorus("replay", str(existing), "--connect", run["endpoint"])
    assert result.returncode == 2 and "not an MCAP file" in result.stderr
    result = chorus("data", "build", str(run["mcap"]), str(tmp_path / "ds"), "--camera", "left_wrist_rgb")
    assert result.returncode == 2 and "no camera channel for ['left_wrist_rgb']" in result.stderr
    result = chorus("data", "info", str(tmp_path))
    assert result.returncode == 2 and "dataset.json: missing" in result.stderr


def test_a_real_time_simulated_stack_records_its_episodes(router, tmp_path):
    """The simulator, the controller and the episode recorder in real time: every stream is stamped with
    the wall clock (the simulator's too), so the recorder lines them up into a whole episode."""
    manifest = write_manifest(tmp_path / "m.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "dishwasher", "cameras": ["head_rgb"],
                                                  "camera_resolution": [32, 32]}},
        {"name": "wbc", "kind": "wbc", "params": {"source": "teleop", "variant": "shelf"}},
        {"name": "episodes", "kind": "episode_recorder",
         "params": {"output": str(tmp_path / "live"), "cameras": ["head_rgb"]}},
    ])
    with client(router) as bus, services_running(manifest, ("episodes", "wbc", "sim")):
        states = bus.subscriber(TOPICS.state, RobotState, spec=SPEC)
        wait_for(lambda: states.latest(), 60, what="the simulator's state")
        assert abs(states.latest().message.header.stamp_ns - time.time_ns()) < 5e9  # the wall clock
        [(_, started)] = wait_for(lambda: bus.request(TOPICS.sim_reset, ResetRequest(header=header(), seed=4)), 30,
                                  what="a reset answered")
        time.sleep(3.0)
        [(_, ended)] = bus.request(TOPICS.sim_reset, ResetRequest(header=header(), seed=0, end_only=True))
        assert (started.kind, ended.kind, ended.episode) == ("episode_start", "episode_end", started.episode)
        wait_for(lambda: DatasetReader(tmp_path / "live", SPEC).episode_indices(), 30, what="the episode committed")
    episode = DatasetReader(tmp_path / "live", SPEC).load(0)
    seconds = (ended.header.stamp_ns - started.header.stamp_ns) / 1e9
    assert 0.9 < len(episode) / 20.0 / seconds < 1.1  # every tick of the episode, none in between
    assert episode.arrays["observation.images.head_rgb"].shape == (len(episode), 32, 32, 3)
    for stream in ("state", "camera.head_rgb", "action"):
        age = episode.arrays["timestamp_ns"] - episode.arrays[f"capture_ns.{stream}"]
        assert np.all(age >= 0) and np.all(age < 500_000_000), stream
