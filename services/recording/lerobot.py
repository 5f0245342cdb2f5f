"""``chorus data export --lerobot``: a dataset in the LeRobotDataset v3.0 layout.

    meta/info.json                               codebase_version v3.0, fps, features, paths
    meta/stats.json                              min, max, mean, std, count of every feature
    meta/tasks.parquet                           task (the index) -> task_index
    meta/episodes/chunk-000/file-000.parquet     one row per episode: length, frame range, video range, stats
    data/chunk-000/file-000.parquet              one row per step, every non-video feature
    videos/<camera key>/chunk-000/file-000.mp4   every episode's frames of one RGB camera, back to back

RGB cameras become videos (``observation.images.<camera>``); depth images, which a LeRobot video does
not carry losslessly, become array features ``observation.depth.<camera>`` [H, W]. ``timestamp`` is the
step's capture-clock time since the episode's start (the steps are on the policy-rate grid); the
capture time of every sample used is kept as ``capture_ns.<stream>``. Everything goes into chunk 0,
file 0: the size limits in info.json are LeRobot's writing policy, not something its reader needs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from services.recording.assembler import BASE_FIELDS
from services.recording.episodes import TIMESTAMP, DatasetError, DatasetReader, Episode, EpisodeMeta
from services.recording.video import CODEC_NAMES, Mp4Writer

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
IMAGE_PREFIX = "observation.images."
DEFAULT_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")
VECTOR_NAMES = {
    "action.base": list(BASE_FIELDS),
    "observation.imu.orientation": ["w", "x", "y", "z"],
    "observation.imu.angular_velocity": ["x", "y", "z"],
    "observation.imu.linear_acceleration": ["x", "y", "z"],
    "observation.ground_truth.base_pose": ["x", "y", "z", "qw", "qx", "qy", "qz"],
    "observation.ground_truth.base_velocity": ["vx", "vy", "vz", "wx", "wy", "wz"],
}


@dataclass(frozen=True)
class Column:
    """How one array of our episodes becomes one LeRobot feature."""

    array: str
    feature: str
    kind: str  # "video", "array" (a parquet column) or "scalar"
    dtype: np.dtype
    row_shape: tuple[int, ...]


@dataclass
class LeRobotReport:
    episodes: int
    frames: int
    videos: list[str]
    features: list[str]


def _columns(first: EpisodeMeta) -> list[Column]:
    columns = []
    for name, info in sorted(first.arrays.items()):
        if name == TIMESTAMP:
            continue
        dtype, row = np.dtype(info.dtype), tuple(info.shape[1:])
        if name.startswith(IMAGE_PREFIX) and len(row) == 3:
            if dtype != np.uint8 or row[2] != 3 or row[0] % 2 or row[1] % 2:
                raise ValueError(f"camera {name} is {dtype} {row}: a video needs uint8 [even H, even W, 3]")
            columns.append(Column(name, name, "video", dtype, row))
        elif name.startswith(IMAGE_PREFIX):
            columns.append(Column(name, "observation.depth." + name[len(IMAGE_PREFIX):], "array", dtype, row))
        else:
            columns.append(Column(name, name, "scalar" if not row else "array", dtype, row))
    return columns


def _check_alike(dataset: DatasetReader, metas: list[EpisodeMeta]) -> None:
    first = metas[0]
    shapes = {name: (info.dtype, info.shape[1:]) for name, info in first.arrays.items()}
    for meta in metas[1:]:
        other = {name: (info.dtype, info.shape[1:]) for name, info in meta.arrays.items()}
        differ = sorted(name for name in shapes.keys() | other.keys() if shapes.get(name) != other.get(name))
        if differ:
            raise DatasetError(dataset.root, f"episode {meta.index}", f"arrays {differ} differ from episode "
                                                                      f"{first.index}'s; a LeRobot dataset has one set")
        if meta.rate_hz != first.rate_hz:
            raise DatasetError(dataset.root, f"episode {meta.index}", f"rate {meta.rate_hz} Hz differs from episode "
                                                                      f"{first.index}'s {first.rate_hz} Hz")
    if first.rate_hz != int(first.rate_hz):
        raise DatasetError(dataset.root, "rate_hz", f"{first.rate_hz} Hz: LeRobot needs a whole number of frames per second")


def _feature(column: Column, dataset: DatasetReader, fps: int, codec: str) -> dict[str, Any]:
    if column.kind == "video":
        height, width, channels = column.row_shape
        return {"dtype": "video", "shape": [height, width, channels], "names": ["height", "width", "channels"],
                "info": {"video.height": height, "video.width": width, "video.codec": CODEC_NAMES[codec],
                         "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": fps,
                         "video.channels": channels, "has_audio": False}}
    if column.kind == "scalar":
        return {"dtype": str(column.dtype), "shape": [1], "names": None}
    if len(column.row_shape) == 2:
        names: list[str] | None = ["height", "width"]
    elif column.array in ("observation.state", "action"):
        names = list(dataset.meta.robot.upper_body_joints)
    else:
        names = VECTOR_NAMES.get(column.array)
    return {"dtype": str(column.dtype), "shape": list(column.row_shape), "names": names}


def _arrow(values: np.ndarray) -> pa.Array:
    """Steps first, as LeRobot's Hugging Face features expect them: a [1] row as a plain value, a vector
    as a fixed-size list (``Sequence(length=n)``), an n-d row as nested lists (``Array2D`` and up)."""
    if values.shape[1:] == (1,):
        values = values[:, 0]
    array: pa.Array = pa.array(np.ascontiguousarray(values).reshape(-1))
    if values.ndim == 2:
        return pa.FixedSizeListArray.from_arrays(array, values.shape[1])
    for size in reversed(values.shape[1:]):
        offsets = np.arange(0, len(array) + 1, size, dtype=np.int32)
        array = pa.ListArray.from_arrays(pa.array(offsets), array)
    return array


def _stats(values: np.ndarray) -> dict[str, np.ndarray]:
    data = values.astype(np.float64).reshape(len(values), -1) if values.ndim > 1 else values.astype(np.float64)[:, None]
    shape = values.shape[1:] or (1,)
    return {"min": data.min(0).reshape(shape), "max": data.max(0).reshape(shape), "mean": data.mean(0).reshape(shape),
            "std": data.std(0).reshape(shape), "count": np.array([len(values)])}


def _image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per channel over all pixels of all frames, in [0, 1], shaped [3, 1, 1] as LeRobot keeps them."""
    pixels = frames.reshape(-1, 3).astype(np.float64) / 255.0
    return {"min": pixels.min(0).reshape(3, 1, 1), "max": pixels.max(0).reshape(3, 1, 1),
            "mean": pixels.mean(0).reshape(3, 1, 1), "std": pixels.std(0).reshape(3, 1, 1),
            "count": np.array([len(frames)])}


def _merge(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    counts = np.array([p["count"][0] for p in parts], dtype=np.float64)
    weights = (counts / counts.sum()).reshape(-1, *([1] * parts[0]["mean"].ndim))
    means = np.stack([p["mean"] for p in parts])
    mean = (weights * means).sum(0)
    variance = (weights * (np.stack([p["std"] for p in parts]) ** 2 + (means - mean) ** 2)).sum(0)
    return {"min": np.min([p["min"] for p in parts], axis=0), "max": np.max([p["max"] for p in parts], axis=0),
            "mean": mean, "std": np.sqrt(variance), "count": np.array([int(counts.sum())])}


def _listed(stats: dict[str, np.ndarray]) -> dict[str, Any]:
    return {name: value.tolist() for name, value in stats.items()}


def _tasks_table(tasks: list[str]) -> pa.Table:
    """tasks.parquet as pandas writes it: LeRobot reads it with pandas and looks tasks up by the index."""
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks, pa.string())})
    pandas_metadata = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_metadata).encode()})


def export_lerobot(dataset: DatasetReader, out: str | Path, codec: str = "libsvtav1") -> LeRobotReport:
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise DatasetError(out, "", "exists and is not empty; choose a new directory")
    metas = dataset.episodes()
    if not metas:
        raise DatasetError(dataset.root, "", "has no committed episodes to export")
    _check_alike(dataset, metas)
    fps = int(metas[0].rate_hz)
    columns = _columns(metas[0])
    tasks = list(dict.fromkeys(m.task for m in metas))
    video_columns = [c for c in columns if c.kind == "video"]
    (out / "meta").mkdir(parents=True, exist_ok=True)
    videos = {}
    for column in video_columns:
        path = out / VIDEO_PATH.format(video_key=column.feature, chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        height, width, _ = column.row_shape
        videos[column.feature] = Mp4Writer(path, fps, width, height, codec=codec, gop=2)
    data_path = out / DATA_PATH.format(chunk_index=0, file_index=0)
    data_path.parent.mkdir(parents=True, exist_ok=True)
    data_writer: pq.ParquetWriter | None = None
    episode_rows: list[dict[str, Any]] = []
    episode_stats: list[dict[str, dict[str, np.ndarray]]] = []
    frames_before = 0
    try:
        for position, meta in enumerate(metas):
            episode = dataset.load(meta.index)
            table, stats = _episode_table(episode, position, frames_before, tasks.index(meta.task), columns)
            data_writer = data_writer or pq.ParquetWriter(data_path, table.schema)
            data_writer.write_table(table)
            row: dict[str, Any] = {
                "episode_index": position, "tasks": [meta.task], "length": len(episode),
                "data/chunk_index": 0, "data/file_index": 0,
                "dataset_from_index": frames_before, "dataset_to_index": frames_before + len(episode),
            }
            for column in video_columns:
                video = videos[column.feature]
                row[f"videos/{column.feature}/chunk_index"] = 0
                row[f"videos/{column.feature}/file_index"] = 0
                row[f"videos/{column.feature}/from_timestamp"] = video.frames / fps
                frames = episode.arrays[column.array]
                for step in range(len(episode)):
                    video.write(np.asarray(frames[step]))
                row[f"videos/{column.feature}/to_timestamp"] = video.frames / fps
                stats[column.feature] = _image_stats(np.asarray(frames))
            row["meta/episodes/chunk_index"] = 0
            row["meta/episodes/file_index"] = 0
            row["chorus/source_index"] = meta.index
            row["chorus/success"] = meta.success
            row["chorus/strategy"] = json.dumps(meta.strategy)
            for feature, values in stats.items():
                for name, value in values.items():
                    row[f"stats/{feature}/{name}"] = value.tolist()
            episode_rows.append(row)
            episode_stats.append(stats)
            frames_before += len(episode)
    finally:
        for video in videos.values():
            video.close()
        if data_writer is not None:
            data_writer.close()
    episodes_path = out / EPISODES_PATH
    episodes_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(episode_rows), episodes_path)
    pq.write_table(_tasks_table(tasks), out / "meta" / "tasks.parquet")
    features = {c.feature: _feature(c, dataset, fps, codec) for c in columns}
    features.update({name: {"dtype": "float32" if name == "timestamp" else "int64", "shape": [1], "names": None}
                     for name in DEFAULT_FEATURES})
    stats = {feature: _listed(_merge([s[feature] for s in episode_stats])) for feature in episode_stats[0]}
    (out / "meta" / "stats.json").write_text(json.dumps(stats, indent=1))
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": dataset.meta.robot.name,
        "total_episodes": len(metas), "total_frames": frames_before, "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB, "fps": fps, "splits": {"train": f"0:{len(metas)}"},
        "data_path": DATA_PATH, "video_path": VIDEO_PATH if video_columns else None, "features": features,
    }
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    return LeRobotReport(len(metas), frames_before, sorted(videos), sorted(features))


def _episode_table(episode: Episode, position: int, frames_before: int, task_index: int,
                   columns: list[Column]) -> tuple[pa.Table, dict[str, dict[str, np.ndarray]]]:
    steps = len(episode)
    timestamps = ((np.asarray(episode.arrays[TIMESTAMP]) - episode.meta.start_ns) / 1e9).astype(np.float32)
    values: dict[str, np.ndarray] = {}
    for column in columns:
        if column.kind != "video":
            values[column.feature] = np.asarray(episode.arrays[column.array])
    values.update({
        "timestamp": timestamps, "frame_index": np.arange(steps, dtype=np.int64),
        "episode_index": np.full(steps, position, dtype=np.int64),
        "index": np.arange(frames_before, frames_before + steps, dtype=np.int64),
        "task_index": np.full(steps, task_index, dtype=np.int64),
    })
    table = pa.table({name: _arrow(array) for name, array in values.items()})
    return table, {name: _stats(array) for name, array in values.items()}
