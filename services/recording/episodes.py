"""Episode datasets: one directory per episode holding one ``.npy`` file per array and a ``meta.json``.

    DATASET/dataset.json                       format, schema version, robot spec (name, hash, joints)
    DATASET/episode_000000/meta.json           task, strategy, success, rate, events, array shapes
    DATASET/episode_000000/action.npy          [T, 29] float32, one row per policy tick
    DATASET/episode_000000/observation.images.head_rgb.npy   [T, H, W, 3] uint8
    DATASET/.partial-episode_000001/           an episode being written (or interrupted by a crash)

An episode is written into a ``.partial-`` directory, frame by frame straight to its array files (no
whole episode in memory), and committed by writing the final ``.npy`` headers and ``meta.json``,
syncing, and renaming the directory: a crash at any point leaves every committed episode intact and
the one in progress marked by its name. Readers ignore partial directories (and report them); the next
writer removes those whose writer process is gone. Arrays are memory-mapped on load, so a window of T
steps costs a read of those rows only.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Literal, Mapping

import numpy as np
import psutil
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from schemas.arrays import WIRE_DTYPES
from schemas.config_files import problems_of
from schemas.codec import readable_versions
from schemas.messages import READABLE_SCHEMA_VERSIONS, SCHEMA_VERSION
from schemas.robot_spec import RobotSpec

DATASET_FORMAT = "chorus.dataset"
EPISODE_FORMAT = "chorus.episode"
FORMAT_VERSION = 1
DATASET_FILE = "dataset.json"
META_FILE = "meta.json"
EPISODE_PREFIX = "episode_"
PARTIAL_PREFIX = ".partial-"
TIMESTAMP = "timestamp_ns"  # tick times: real capture-clock times, ns
OWNER_FILE = "writer.pid"
# Room for the .npy header, written once the final length is known (a multiple of 64, as numpy aligns).
NPY_HEADER_BYTES = 128
NPY_MAGIC = b"\x93NUMPY\x01\x00"

Strategy = str | dict[str, str | int | float | bool] | None


class DatasetError(ValueError):
    """A dataset that cannot be read or written as asked: names the file, the field or array, and what
    was expected."""

    def __init__(self, path: str | Path, where: str, message: str) -> None:
        self.path = str(path)
        self.where = where
        super().__init__(f"{self.path}: {where}: {message}" if where else f"{self.path}: {message}")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RobotInfo(_Strict):
    name: str
    spec_hash: str
    upper_body_joints: list[str]
    upper_body_groups: dict[str, int] = Field(description="group -> joint count, in action order")


class DatasetMeta(_Strict):
    format: Literal["chorus.dataset"] = DATASET_FORMAT
    format_version: int
    schema_version: int
    robot: RobotInfo
    created_ns: int


class ArrayInfo(_Strict):
    dtype: str
    shape: list[int] = Field(description="full shape, steps first")


class EpisodeEvent(_Strict):
    stamp_ns: int
    kind: str
    stage: str | None = None
    success: bool | None = None
    detail: dict[str, str | int | float | bool] = {}


class EpisodeMeta(_Strict):
    format: Literal["chorus.episode"] = EPISODE_FORMAT
    format_version: int
    schema_version: int
    robot_spec_hash: str
    index: int = Field(ge=0)
    task: str
    strategy: Strategy = None
    success: bool | None = None
    rate_hz: float = Field(gt=0)
    num_steps: int = Field(gt=0)
    start_ns: int
    end_ns: int
    events: list[EpisodeEvent] = []
    arrays: dict[str, ArrayInfo]
    source: dict[str, str | int | float | bool | None] = {}
    created_ns: int


def robot_info(spec: RobotSpec) -> RobotInfo:
    names = spec.joint_names
    return RobotInfo(
        name=spec.name, spec_hash=spec.hash,
        upper_body_joints=[names[i] for i in spec.upper_body_indices],
        upper_body_groups={g: len(spec.groups[g]) for g in spec.upper_body_groups},
    )


def episode_dir_name(index: int) -> str:
    return f"{EPISODE_PREFIX}{index:06d}"


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_json_atomically(path: Path, data: dict[str, Any]) -> None:
    temporary = path.with_name(f".{path.name}.tmp")
    with open(temporary, "w") as file:
        json.dump(data, file, indent=1)
        file.flush()
        os.fsync(file.fileno())
    os.replace(temporary, path)


def _read_model(model: type[BaseModel], path: Path) -> Any:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(path, "", "missing") from None
    except OSError as error:
        raise DatasetError(path, "", f"cannot read: {error.strerror or error}") from None
    except json.JSONDecodeError as error:
        raise DatasetError(path, "", f"not valid JSON (truncated?): {error}") from None
    if not isinstance(data, dict):
        raise DatasetError(path, "", f"expected a JSON object, got {type(data).__name__}")
    version = data.get("schema_version")
    if type(version) is not int or version not in READABLE_SCHEMA_VERSIONS:
        raise DatasetError(path, "schema_version", f"written with schema version {version!r}; this build reads "
                                                   f"versions {readable_versions()}")
    if data.get("format_version") != FORMAT_VERSION:
        raise DatasetError(path, "format_version", f"format version {data.get('format_version')!r}; this build reads version {FORMAT_VERSION}")
    try:
        return model.model_validate(data)
    except ValidationError as error:
        field, message = problems_of(error)[0]
        raise DatasetError(path, field, message) from None


def _npy_header(dtype: np.dtype, shape: tuple[int, ...]) -> bytes:
    text = repr({"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": tuple(shape)})
    room = NPY_HEADER_BYTES - len(NPY_MAGIC) - 2
    if len(text) + 1 > room:
        raise ValueError(f"shape {shape} does not fit a {NPY_HEADER_BYTES}-byte .npy header")
    return NPY_MAGIC + struct.pack("<H", room) + (text.ljust(room - 1) + "\n").encode("latin1")


class _ArrayFile:
    """One array of an episode being written: rows appended as they come, header written at commit."""

    def __init__(self, path: Path, dtype: np.dtype, row_shape: tuple[int, ...]) -> None:
        self.path = path
        self.dtype = dtype
        self.row_shape = row_shape
        self.rows = 0
        self.file: IO[bytes] = open(path, "wb")
        self.file.write(bytes(NPY_HEADER_BYTES))

    def append(self, value: np.ndarray) -> None:
        self.file.write(np.ascontiguousarray(value).tobytes())
        self.rows += 1

    def finish(self) -> ArrayInfo:
        shape = (self.rows, *self.row_shape)
        self.file.seek(0)
        self.file.write(_npy_header(self.dtype, shape))
        self.file.flush()
        os.fsync(self.file.fileno())
        self.file.close()
        return ArrayInfo(dtype=str(self.dtype), shape=list(shape))

    def close(self) -> None:
        self.file.close()


class EpisodeWriter:
    """Appends steps of one episode; ``commit`` makes it part of the dataset, ``abort`` discards it. The
    first step fixes the set of arrays, their dtypes and shapes; every later step must match."""

    def __init__(self, root: Path, index: int, partial: Path, spec_hash: str, task: str, rate_hz: float,
                 strategy: Strategy, source: dict[str, str | int | float | bool | None]) -> None:
        self.root = root
        self.index = index
        self.partial = partial
        self._spec_hash = spec_hash
        self._task = task
        self._rate_hz = rate_hz
        self._strategy = strategy
        self._source = source
        self._files: dict[str, _ArrayFile] = {}
        self._events: list[EpisodeEvent] = []
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._closed = False

    @property
    def num_steps(self) -> int:
        return self._files[TIMESTAMP].rows if self._files else 0

    def append(self, timestamp_ns: int, arrays: Mapping[str, np.ndarray]) -> None:
        self._check_open()
        if self._last_ns is not None and timestamp_ns <= self._last_ns:
            raise ValueError(f"step times must increase: {timestamp_ns} after {self._last_ns}")
        row = {TIMESTAMP: np.int64(timestamp_ns), **{name: np.asarray(value) for name, value in arrays.items()}}
        if not self._files:
            for name, value in row.items():
                self._open_array(name, value)
        elif row.keys() != self._files.keys():
            missing, extra = sorted(self._files.keys() - row.keys()), sorted(row.keys() - self._files.keys())
            raise ValueError(f"step {self.num_steps} of episode {self.index}: arrays differ from the first step's "
                             f"(missing {missing}, unexpected {extra})")
        for name, value in row.items():
            target = self._files[name]
            if value.dtype != target.dtype or value.shape != target.row_shape:
                raise ValueError(f"step {self.num_steps} of episode {self.index}: {name} is {value.dtype} "
                                 f"{value.shape}; earlier steps were {target.dtype} {target.row_shape}")
        for name, value in row.items():
            self._files[name].append(value)
        self._first_ns = timestamp_ns if self._first_ns is None else self._first_ns
        self._last_ns = timestamp_ns

    def _open_array(self, name: str, value: np.ndarray) -> None:
        if not name or "/" in name or name.startswith(".") or name == "meta":
            raise ValueError(f"array name {name!r} cannot be a file name")
        if value.dtype.newbyteorder("<") not in WIRE_DTYPES.values():
            raise ValueError(f"array {name} has dtype {value.dtype}; allowed: {sorted(WIRE_DTYPES)}")
        self._files[name] = _ArrayFile(self.partial / f"{name}.npy", value.dtype, value.shape)

    def add_event(self, event: EpisodeEvent) -> None:
        self._check_open()
        self._events.append(event)

    def commit(self, success: bool | None) -> Path:
        """Finish the array files, write meta.json, and rename the episode into the dataset."""
        self._check_open()
        if not self.num_steps:
            self.abort()
            raise ValueError(f"episode {self.index} has no steps: nothing to commit")
        arrays = {name: f.finish() for name, f in self._files.items()}
        meta = EpisodeMeta(
            format_version=FORMAT_VERSION, schema_version=SCHEMA_VERSION, robot_spec_hash=self._spec_hash,
            index=self.index, task=self._task, strategy=self._strategy, success=success, rate_hz=self._rate_hz,
            num_steps=self.num_steps, start_ns=self._first_ns, end_ns=self._last_ns, events=self._events,
            arrays=arrays, source=self._source, created_ns=time.time_ns(),
        )
        _write_json_atomically(self.partial / META_FILE, meta.model_dump(mode="json"))
        (self.partial / OWNER_FILE).unlink(missing_ok=True)
        _fsync_dir(self.partial)
        final = self.root / episode_dir_name(self.index)
        os.rename(self.partial, final)
        _fsync_dir(self.root)
        self._closed = True
        return final

    def abort(self) -> None:
        if self._closed:
            return
        for array in self._files.values():
            array.close()
        shutil.rmtree(self.partial, ignore_errors=True)
        self._closed = True

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"episode {self.index} is already committed or aborted")

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.abort()  # a no-op after commit; an episode left uncommitted is discarded


class DatasetWriter:
    """Creates a dataset (or opens one of the same robot and schema) and starts episodes in it."""

    def __init__(self, root: str | Path, spec: RobotSpec) -> None:
        self.root = Path(root)
        self.spec = spec
        meta_path = self.root / DATASET_FILE
        if meta_path.exists():
            self.meta = _read_model(DatasetMeta, meta_path)
            _check_spec(meta_path, self.meta.robot.spec_hash, self.meta.robot.name, spec)
        else:
            if self.root.exists() and any(self.root.iterdir()):
                raise DatasetError(self.root, "", f"exists and is not a dataset (no {DATASET_FILE}); choose an empty or new directory")
            self.root.mkdir(parents=True, exist_ok=True)
            self.meta = DatasetMeta(format_version=FORMAT_VERSION, schema_version=SCHEMA_VERSION,
                                    robot=robot_info(spec), created_ns=time.time_ns())
            _write_json_atomically(meta_path, self.meta.model_dump(mode="json"))
        self.removed_partials = self._remove_stale_partials()

    def _remove_stale_partials(self) -> list[str]:
        """Partial episodes left by a writer that no longer runs: interrupted, never to be finished."""
        removed = []
        for path in sorted(self.root.glob(f"{PARTIAL_PREFIX}*")):
            try:
                pid = int((path / OWNER_FILE).read_text())
            except (OSError, ValueError):
                pid = None
            if pid is None or pid == os.getpid() or not psutil.pid_exists(pid):
                shutil.rmtree(path, ignore_errors=True)
                removed.append(path.name)
        return removed

    def begin_episode(self, task: str, rate_hz: float, strategy: Strategy = None,
                      source: dict[str, str | int | float | bool | None] | None = None) -> EpisodeWriter:
        taken = [int(p.name.rsplit("_", 1)[1]) for p in self.root.glob(f"*{EPISODE_PREFIX}*") if p.name.rsplit("_", 1)[1].isdigit()]
        index = max(taken, default=-1) + 1
        while True:
            partial = self.root / f"{PARTIAL_PREFIX}{episode_dir_name(index)}"
            try:
                partial.mkdir()  # atomic claim: two writers never share an index
                break
            except FileExistsError:
                index += 1
        (partial / OWNER_FILE).write_text(str(os.getpid()))
        return EpisodeWriter(self.root, index, partial, self.spec.hash, task, rate_hz, strategy, source or {})


def _check_spec(path: Path, got_hash: str, got_name: str, spec: RobotSpec) -> None:
    if got_hash != spec.hash:
        raise DatasetError(path, "robot_spec_hash", f"recorded for robot spec {got_name} {got_hash}; "
                                                    f"this build uses {spec.name} {spec.hash}")


@dataclass
class Episode:
    meta: EpisodeMeta
    path: Path
    arrays: dict[str, np.ndarray]  # memory-mapped unless loaded in memory; steps first

    def __len__(self) -> int:
        return self.meta.num_steps

    def stage_at(self, step: int) -> str | None:
        """The last stage reached at or before this step's time."""
        t = int(self.arrays[TIMESTAMP][step])
        stages = [e.stage for e in self.meta.events if e.kind == "stage" and e.stamp_ns <= t]
        return stages[-1] if stages else None


class DatasetReader:
    """Lists and loads the committed episodes of a dataset. With ``spec``, refuses a dataset recorded for
    another robot."""

    def __init__(self, root: str | Path, spec: RobotSpec | None = None) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(self.root, "", "not a directory")
        self.meta: DatasetMeta = _read_model(DatasetMeta, self.root / DATASET_FILE)
        if spec is not None:
            _check_spec(self.root / DATASET_FILE, self.meta.robot.spec_hash, self.meta.robot.name, spec)
        self._metas: dict[int, EpisodeMeta] = {}

    def episode_indices(self) -> list[int]:
        return sorted(int(p.name[len(EPISODE_PREFIX):]) for p in self.root.glob(f"{EPISODE_PREFIX}*")
                      if p.is_dir() and p.name[len(EPISODE_PREFIX):].isdigit())

    def partial_episodes(self) -> list[str]:
        """Episodes being written, or interrupted: never loaded."""
        return sorted(p.name for p in self.root.glob(f"{PARTIAL_PREFIX}*"))

    def episode_meta(self, index: int) -> EpisodeMeta:
        if index not in self._metas:
            path = self.root / episode_dir_name(index) / META_FILE
            if not path.parent.is_dir():
                raise DatasetError(self.root, f"episode {index}", f"no such episode; episodes are {self.episode_indices()}")
            meta = _read_model(EpisodeMeta, path)
            if meta.robot_spec_hash != self.meta.robot.spec_hash:
                raise DatasetError(path, "robot_spec_hash", f"{meta.robot_spec_hash} differs from the dataset's "
                                                            f"{self.meta.robot.spec_hash} ({self.meta.robot.name})")
            if meta.index != index:
                raise DatasetError(path, "index", f"says {meta.index}; its directory says {index}")
            self._metas[index] = meta
        return self._metas[index]

    def episodes(self) -> list[EpisodeMeta]:
        return [self.episode_meta(i) for i in self.episode_indices()]

    def load(self, index: int, in_memory: bool = False) -> Episode:
        meta = self.episode_meta(index)
        directory = self.root / episode_dir_name(index)
        arrays = {name: _open_array(directory / f"{name}.npy", name, info, meta.num_steps, in_memory)
                  for name, info in meta.arrays.items()}
        if TIMESTAMP not in arrays:
            raise DatasetError(directory / META_FILE, "arrays", f"has no {TIMESTAMP} array")
        return Episode(meta, directory, arrays)


def _open_array(path: Path, name: str, info: ArrayInfo, steps: int, in_memory: bool) -> np.ndarray:
    expected = f"{info.dtype} {tuple(info.shape)}"
    if info.shape[:1] != [steps]:
        raise DatasetError(path.parent / META_FILE, f"arrays.{name}.shape", f"{info.shape} does not start with num_steps {steps}")
    try:
        with open(path, "rb") as file:
            version = np.lib.format.read_magic(file)
            read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, fortran, dtype = read_header(file)
            offset = file.tell()
            size = os.fstat(file.fileno()).st_size
    except FileNotFoundError:
        raise DatasetError(path, "", f"missing array {name} (meta.json lists it as {expected})") from None
    except (OSError, ValueError) as error:
        raise DatasetError(path, "", f"array {name} has no valid .npy header ({error}); expected {expected}") from None
    if str(dtype) != info.dtype or list(shape) != info.shape or fortran:
        raise DatasetError(path, "", f"array {name} is {dtype} {shape}; meta.json says {expected}")
    needed = int(np.prod(shape)) * dtype.itemsize
    if size - offset < needed:
        raise DatasetError(path, "", f"array {name} is truncated: {size - offset} of {needed} data bytes ({expected})")
    array = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=tuple(shape))
    return np.array(array) if in_memory else array
