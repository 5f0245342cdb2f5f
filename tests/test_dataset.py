"""Episode datasets without a bus: writing, committing and aborting, loading with clear errors, window
sampling, and the capture-time assembler."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from robots import default_spec, load_spec
from robots import ROBOTS_DIR
from schemas.messages import (SCHEMA_VERSION, BaseCommand, BaseVelocity, CameraFrame, Header, Imu, Intrinsics, Pose,
                              RobotState, TaskEvent, UpperBodyTargets)
from services.recording.assembler import EpisodeAssembler
from services.recording.episodes import (PARTIAL_PREFIX, DatasetError, DatasetReader, DatasetWriter, EpisodeEvent)
from services.recording.sampler import WindowSampler

SPEC = default_spec()
MS = 1_000_000


def write_episode(dataset: DatasetWriter, steps: int, task: str = "pick", offset: float = 0.0, success=True,
                  strategy="left_first"):
    episode = dataset.begin_episode(task, 20.0, strategy)
    for t in range(steps):
        episode.append(1_000 * MS + t * 50 * MS, {
            "observation.state": np.full(29, offset + t, np.float32),
            "observation.images.head_rgb": np.full((4, 6, 3), t % 256, np.uint8),
            "action": np.full(29, offset + 100 + t, np.float32),
        })
    episode.add_event(EpisodeEvent(stamp_ns=1_000 * MS + 100 * MS, kind="stage", stage="grasp"))
    return episode.commit(success)


@pytest.fixture
def dataset(tmp_path):
    writer = DatasetWriter(tmp_path / "ds", SPEC)
    write_episode(writer, 10)
    write_episode(writer, 4, offset=1000, success=False, strategy={"hand": "right"})
    return tmp_path / "ds"


def test_committed_episodes_load_memory_mapped_with_their_metadata(dataset):
    reader = DatasetReader(dataset, SPEC)
    assert reader.episode_indices() == [0, 1] and reader.partial_episodes() == []
    episode = reader.load(0)
    assert isinstance(episode.arrays["action"], np.memmap)
    assert episode.arrays["observation.images.head_rgb"].shape == (10, 4, 6, 3)
    assert episode.arrays["observation.state"][3, 0] == 3.0 and episode.arrays["action"][9, 28] == 109.0
    assert np.all(np.diff(episode.arrays["timestamp_ns"]) == 50 * MS)
    assert episode.stage_at(1) is None and episode.stage_at(2) == "grasp"
    meta = reader.episode_meta(1)
    assert (meta.num_steps, meta.success, meta.strategy, meta.rate_hz, meta.task) == (4, False, {"hand": "right"}, 20.0, "pick")
    assert meta.schema_version == SCHEMA_VERSION and meta.robot_spec_hash == SPEC.hash
    assert np.load(dataset / "episode_000001" / "action.npy")[0, 0] == 1100.0  # plain .npy files
    assert not isinstance(reader.load(1, in_memory=True).arrays["action"], np.memmap)


def test_an_episode_is_invisible_until_committed_and_gone_when_aborted(tmp_path):
    writer = DatasetWriter(tmp_path / "ds", SPEC)
    episode = writer.begin_episode("pick", 20.0)
    episode.append(0, {"action": np.zeros(29, np.float32)})
    reader = DatasetReader(tmp_path / "ds")
    assert reader.episode_indices() == [] and reader.partial_episodes() == [f"{PARTIAL_PREFIX}episode_000000"]
    episode.abort()
    assert reader.partial_episodes() == []
    with writer.begin_episode("pick", 20.0) as empty:
        with pytest.raises(ValueError, match="no steps"):
            empty.commit(None)
    with pytest.raises(ValueError, match="differ from the first step"):
        with writer.begin_episode("pick", 20.0) as bad:
            bad.append(0, {"action": np.zeros(29, np.float32)})
            bad.append(1, {"action": np.zeros(29, np.float32), "extra": np.zeros(1)})
    assert reader.episode_indices() == [] and reader.partial_episodes() == []


def test_a_new_writer_removes_the_partial_episode_of_a_dead_writer(tmp_path):
    root = tmp_path / "ds"
    DatasetWriter(root, SPEC)
    script = (f"import numpy as np, os; from robots import default_spec; from services.recording.episodes import DatasetWriter\n"
              f"e = DatasetWriter({str(root)!r}, default_spec()).begin_episode('pick', 20.0)\n"
              f"e.append(0, {{'action': np.zeros(29, np.float32)}}); os._exit(0)")
    subprocess.run([sys.executable, "-c", script], check=True, cwd=ROBOTS_DIR.parent)
    assert DatasetReader(root).partial_episodes() == [f"{PARTIAL_PREFIX}episode_000000"]
    writer = DatasetWriter(root, SPEC)
    assert writer.removed_partials == [f"{PARTIAL_PREFIX}episode_000000"]
    assert write_episode(writer, 2).name == "episode_000000"


def test_another_schema_version_or_robot_spec_is_refused_naming_file_and_field(dataset):
    tiny = load_spec(ROBOTS_DIR / "tiny_arm" / "spec.yaml")
    with pytest.raises(DatasetError, match=r"dataset\.json: robot_spec_hash: recorded for robot spec chorus_humanoid"):
        DatasetReader(dataset, tiny)
    with pytest.raises(DatasetError, match="robot_spec_hash"):
        DatasetWriter(dataset, tiny)
    meta_path = dataset / "episode_000001" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "schema_version": SCHEMA_VERSION + 1}))
    with pytest.raises(DatasetError, match=rf"episode_000001/meta.json: schema_version: written with schema version "
                                           rf"{SCHEMA_VERSION + 1}; this build reads versions 1, 2"):
        DatasetReader(dataset).load(1)
    info_path = dataset / "dataset.json"
    info_path.write_text(json.dumps({**json.loads(info_path.read_text()), "schema_version": 0}))
    with pytest.raises(DatasetError, match="dataset.json: schema_version"):
        DatasetReader(dataset)


def test_a_dataset_written_with_schema_version_1_still_loads(dataset):
    """Version 2 added message fields only (traces): a dataset's arrays are the same."""
    for path in (dataset / "dataset.json", dataset / "episode_000000" / "meta.json"):
        path.write_text(json.dumps({**json.loads(path.read_text()), "schema_version": 1}))
    reader = DatasetReader(dataset, SPEC)
    assert reader.episode_meta(0).schema_version == 1 and reader.load(0).arrays["action"][9, 28] == 109.0


def test_truncated_or_missing_arrays_and_broken_metadata_get_clear_errors(dataset):
    episode = dataset / "episode_000000"
    action = episode / "action.npy"
    action.write_bytes(action.read_bytes()[:-100])
    with pytest.raises(DatasetError, match=r"action.npy: array action is truncated: \d+ of 1160 data bytes \(float32 \(10, 29\)\)"):
        DatasetReader(dataset).load(0)
    (episode / "observation.images.head_rgb.npy").unlink()
    action.unlink()
    with pytest.raises(DatasetError, match=r"missing array (action|observation.images.head_rgb) \(meta.json lists it as"):
        DatasetReader(dataset).load(0)
    meta = dataset / "episode_000001" / "meta.json"
    meta.write_text(meta.read_text()[:40])
    with pytest.raises(DatasetError, match="meta.json: not valid JSON"):
        DatasetReader(dataset).load(1)
    with pytest.raises(DatasetError, match="no such episode"):
        DatasetReader(dataset).load(7)
    with pytest.raises(DatasetError, match="not a directory"):
        DatasetReader(dataset / "nowhere")


def test_window_sampler_gives_observation_at_t_and_padded_actions(dataset):
    sampler = WindowSampler(DatasetReader(dataset), horizon=6)
    assert len(sampler) == 14 and sampler.observation_keys == ["observation.images.head_rgb", "observation.state"]
    item = sampler[2]
    assert item["observation.state"][0] == 2.0 and item["observation.images.head_rgb"][0, 0, 0] == 2
    assert item["action"][:, 0].tolist() == [102, 103, 104, 105, 106, 107] and not item["action_is_pad"].any()
    end = sampler[8]  # step 8 of 10: two real actions, then the last one repeated
    assert end["action"][:, 0].tolist() == [108, 109, 109, 109, 109, 109]
    assert end["action_is_pad"].tolist() == [False, False, True, True, True, True]
    second = sampler[11]  # the next episode starts at 10
    assert sampler.locate(11) == (1, 1) and second["episode_index"] == 1 and second["frame_index"] == 1
    assert second["action"][:, 0].tolist() == [1101, 1102, 1103, 1103, 1103, 1103]
    batch = sampler.batch([0, 9, 13])
    assert batch["action"].shape == (3, 6, 29) and batch["observation.images.head_rgb"].shape == (3, 4, 6, 3)
    assert batch["action_is_pad"].sum() == 5 + 5
    with pytest.raises(IndexError):
        sampler[14]
    with pytest.raises(DatasetError, match="has no \\['observation.depth'\\]"):
        WindowSampler(DatasetReader(dataset), 4, observation_keys=["observation.depth"])


# -- the assembler ------------------------------------------------------------------------------------------

K = Intrinsics(width=6, height=4, fx=5.0, fy=5.0, cx=3.0, cy=2.0)
IMU = Imu(angular_velocity=np.zeros(3), orientation=np.array([1.0, 0, 0, 0]), linear_acceleration=np.zeros(3))


def header(stamp_ms: float, seq: int = 0) -> Header:
    return Header(seq=seq, stamp_ns=int(stamp_ms * MS), producer="test", schema_version=SCHEMA_VERSION)


def state(stamp_ms: float, value: float) -> RobotState:
    position = SPEC.default_positions().copy()
    position[SPEC.upper_body_indices] = float(value)
    return RobotState(header=header(stamp_ms), robot_spec_hash=SPEC.hash, position=position, velocity=np.zeros(44),
                      effort=np.zeros(44), imu=IMU, base_mode="fixed")


def frame(stamp_ms: float, value: int) -> CameraFrame:
    return CameraFrame(header=header(stamp_ms), camera="head_rgb", encoding="rgb8", image=np.full((4, 6, 3), value, np.uint8),
                       intrinsics=K, world_T_camera=Pose.identity())


def targets(stamp_ms: float, value: float) -> UpperBodyTargets:
    return UpperBodyTargets(header=header(stamp_ms), robot_spec_hash=SPEC.hash, source="teleop",
                            position=np.full(29, float(value)))


def event(stamp_ms: float, kind: str, episode: int = 0, **fields) -> TaskEvent:
    return TaskEvent(header=header(stamp_ms), episode=episode, task="pick", kind=kind, **fields)


def test_assembler_takes_the_latest_sample_at_or_before_each_tick_by_capture_time(tmp_path):
    dataset = DatasetWriter(tmp_path / "ds", SPEC)
    assembler = EpisodeAssembler(dataset, 20.0, ["head_rgb"], reorder_s=0.2)
    messages = [event(0, "episode_start", strategy={"spread": "wide"})]
    for ms in range(0, 1000, 10):
        messages.append(state(ms, ms))
        if ms % 50 == 20:
            messages.append(frame(ms, ms // 10))
        if ms % 20 == 0:
            messages.append(targets(ms + 5, ms))
    messages += [event(400, "stage", stage="grasp"), event(900, "success"), event(950, "episode_end")]
    messages.sort(key=lambda m: m.header.stamp_ns)
    # Cameras arrive late (after states stamped 60 ms later), as rendering does: order by capture time wins.
    arrival = sorted(messages, key=lambda m: m.header.stamp_ns + (60 * MS if isinstance(m, CameraFrame) else 0))
    for message in arrival:
        assembler.add(message)
    report = assembler.finish()
    assert report.committed == [0] and report.dropped == []
    episode = DatasetReader(tmp_path / "ds").load(0)
    ticks = episode.arrays["timestamp_ns"] // MS
    # The first tick is when the last required stream (the camera, at 20 ms) first has a sample.
    assert ticks[0] == 20 and np.all(np.diff(ticks) == 50) and ticks[-1] == 920
    assert np.array_equal(episode.arrays["capture_ns.state"] // MS, ticks)
    assert np.array_equal(episode.arrays["observation.state"][:, 0], ticks.astype(np.float32))
    assert np.array_equal(episode.arrays["capture_ns.camera.head_rgb"] // MS, ticks)  # frames at 20, 70, ...
    assert np.array_equal(episode.arrays["observation.images.head_rgb"][:, 0, 0, 0], ticks // 10)
    # Targets are stamped 5 ms after even multiples of 20 ms: the latest at or before tick t.
    expected_action = (ticks - 5) // 20 * 20 + 5
    assert np.array_equal(episode.arrays["capture_ns.action"] // MS, expected_action)
    assert np.all(episode.arrays["capture_ns.action.base"] == -1) and not episode.arrays["action.base"].any()
    meta = episode.meta
    assert (meta.success, meta.strategy, meta.source["source_episode"]) == (True, {"spread": "wide"}, 0)
    assert [e.kind for e in meta.events] == ["episode_start", "stage", "success", "episode_end"]
    assert episode.stage_at(len(episode) - 1) == "grasp"


def test_assembler_segments_episodes_and_drops_the_unfinished_ones(tmp_path):
    dataset = DatasetWriter(tmp_path / "ds", SPEC)
    assembler = EpisodeAssembler(dataset, 10.0, [], reorder_s=0.0)
    stream = [event(0, "episode_start", 1)]
    for ms in range(0, 3000, 20):
        stream += [state(ms, 0.0), targets(ms, 1.0)]
        if ms == 500:
            stream.append(BaseVelocity(header=header(ms), source="teleop",
                                       command=BaseCommand(vx=0.5, vy=0.0, yaw_rate=0.1, move=True)))
        if ms == 1000:
            stream += [event(ms, "failure", 1), event(ms, "episode_end", 1)]
        if ms == 1500:
            stream.append(event(ms, "episode_start", 2))
        if ms == 2000:
            stream.append(event(ms, "episode_start", 3))  # 2 never ended
    for message in stream:
        assembler.add(message)
    assembler.add(state(100, 5.0))  # far older than the samples in use: it can no longer count
    report = assembler.finish()
    assert report.committed == [0] and report.late_messages == 1
    assert report.dropped == ["episode 2 of pick was interrupted by the start of episode 3",
                              "episode 3 of pick has no episode_end before the input ended"]
    episode = DatasetReader(tmp_path / "ds").load(0)
    assert len(episode) == 10 and episode.meta.success is False
    base = episode.arrays["action.base"]
    assert base[4].tolist() == [0, 0, 0, 0] and base[6].tolist() == pytest.approx([0.5, 0.0, 0.1, 1.0])


def test_the_whole_input_is_one_episode_when_there_are_no_task_events(tmp_path):
    dataset = DatasetWriter(tmp_path / "ds", SPEC)
    with pytest.raises(ValueError, match="task name is needed"):
        EpisodeAssembler(dataset, 20.0, [], whole_input=True)
    assembler = EpisodeAssembler(dataset, 20.0, [], task="wave", whole_input=True, strategy="slow")
    for ms in range(0, 500, 10):
        assembler.add(state(ms, 0.0))
        assembler.add(targets(ms, 0.0))
    assert assembler.finish().committed == [0]
    meta = DatasetReader(tmp_path / "ds").episode_meta(0)
    assert (meta.task, meta.strategy, meta.num_steps, meta.success) == ("wave", "slow", 10, None)


def test_a_directory_that_is_not_a_dataset_is_not_written_into(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="is not a dataset"):
        DatasetWriter(tmp_path, SPEC)
    assert os.listdir(tmp_path) == ["notes.txt"]


def test_streams_on_different_clocks_drop_the_episode_instead_of_filling_the_disk(tmp_path):
    """The simulator's sim-time stamps beside a controller's wall-clock ones: without a common clock the
    ticks in between would be written, millions of them."""
    dataset = DatasetWriter(tmp_path / "ds", SPEC)
    assembler = EpisodeAssembler(dataset, 20.0, [], reorder_s=0.0)
    for message in (event(0, "episode_start"), state(0, 0.0), targets(0, 1.0), state(20, 0.0),
                    targets(1.7e12, 1.0)):  # a wall-clock stamp, 54 years after sim time 0
        assembler.add(message)
    report = assembler.finish()
    assert report.committed == [] and len(report.dropped) == 1
    assert "streams stamped by different clocks" in report.dropped[0]
    assert DatasetReader(tmp_path / "ds").episodes() == []

