"""Benchmarks of recording and loading.

``recorder``: a source process publishes the full stack's sensor load (a 44-joint RobotState at 100 Hz
and three 128x128 RGB cameras at 20 Hz) through a router to ``chorus record`` in another process, for
a given duration; the figures are messages sent against messages in the file, per key, plus sequence
gaps, drops and the recorder's CPU use.

``dataset``: samples per second of the window sampler over memory-mapped episodes, against the same
sampler over the same arrays loaded in memory.

Run the source alone as ``python -m services.recording.bench ENDPOINT DURATION``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import psutil

from robots import default_spec
from schemas.messages import CameraFrame, Imu, Intrinsics, Pose, RobotState
from schemas.topics import Topics
from services.bus import Bus, BusConfig, loopback_endpoint, open_router
from services.rate_loop import RateLoop
from services.recording.episodes import DatasetReader, DatasetWriter
from services.recording.mcap_log import RecordingReader
from services.recording.sampler import WindowSampler

CAMERAS = ("head_rgb", "left_wrist_rgb", "right_wrist_rgb")
STATE_HZ, CAMERA_EVERY = 100.0, 5  # cameras at 20 Hz
IMAGE_SIZE = 128
ROOT = Path(__file__).resolve().parents[2]


def _source(endpoint: str, duration_s: float) -> dict[str, int]:
    """Publish state and cameras for ``duration_s``; returns the count sent per key. One warm-up message
    per key (sequence number 0) goes first, a second ahead: it is not part of the measurement."""
    spec = default_spec()
    topics = Topics()
    with Bus(BusConfig(mode="peer", connect=[endpoint]), producer="bench-source") as bus:
        state = bus.publisher(topics.state, RobotState)
        cameras = {name: bus.publisher(topics.camera(name), CameraFrame) for name in CAMERAS}
        n = spec.num_joints
        imu = Imu(angular_velocity=np.zeros(3), orientation=np.array([1.0, 0, 0, 0]), linear_acceleration=np.zeros(3))
        intrinsics = Intrinsics(width=IMAGE_SIZE, height=IMAGE_SIZE, fx=100.0, fy=100.0, cx=64.0, cy=64.0)
        rng = np.random.default_rng(0)  # noise: incompressible, the worst case for the file's size
        zeros = np.zeros(n)

        def publish_state(index: int) -> None:
            position = spec.default_positions() + 0.01 * np.sin(index / 100.0)
            state.publish(robot_spec_hash=spec.hash, position=position, velocity=zeros, effort=zeros, imu=imu,
                          base_mode="fixed")

        def publish_frame(name: str) -> None:
            image = rng.integers(0, 256, (IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8)
            cameras[name].publish(camera=name, encoding="rgb8", image=image, intrinsics=intrinsics,
                                  world_T_camera=Pose.identity())

        time.sleep(0.5)
        publish_state(0)
        for name in CAMERAS:
            publish_frame(name)
        time.sleep(1.0)

        def step(tick: Any) -> None:
            publish_state(tick.index)
            for phase, name in enumerate(CAMERAS):
                if tick.index % CAMERA_EVERY == phase:  # staggered over the ticks, as the simulator does
                    publish_frame(name)

        stop = threading.Event()
        threading.Timer(duration_s, stop.set).start()
        RateLoop(STATE_HZ).run(step, stop)
        time.sleep(0.5)  # the last samples leave before the session closes
        return dict(bus.stats.published)


def run_recorder_benchmark(duration_s: float, endpoint: str | None = None) -> dict[str, Any]:
    endpoint = loopback_endpoint(endpoint)  # default: a free port
    with tempfile.TemporaryDirectory(prefix="chorus-bench-") as directory, \
            open_router(BusConfig(mode="router", listen=[endpoint]), "bench-router", "--endpoint") as router:
        out = Path(directory) / "bench.mcap"
        recorder = subprocess.Popen([sys.executable, "-m", "cli", "record", str(out), "--connect", endpoint,
                                     "--json"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 30
            while not router.alive("chorus/services/**", timeout=0.5):
                if time.monotonic() > deadline or recorder.poll() is not None:
                    raise RuntimeError(f"the recorder did not start: {recorder.stderr.read() if recorder.poll() is not None else 'timeout'}")
            process = psutil.Process(recorder.pid)
            cpu_before, started = process.cpu_times(), time.monotonic()
            source = subprocess.run([sys.executable, "-m", "services.recording.bench", endpoint, str(duration_s)],
                                    cwd=ROOT, capture_output=True, text=True, timeout=duration_s + 60)
            if source.returncode != 0:
                raise RuntimeError(f"the source failed: {source.stderr[-2000:]}")
            sent = json.loads(source.stdout.strip().splitlines()[-1])
            time.sleep(1.0)
            cpu_after, elapsed = process.cpu_times(), time.monotonic() - started
            recorder.send_signal(signal.SIGINT)
            stdout, stderr = recorder.communicate(timeout=60)
        finally:
            if recorder.poll() is None:
                recorder.kill()
        if recorder.returncode != 0:
            raise RuntimeError(f"the recorder failed ({recorder.returncode}): {stderr[-2000:]}")
        stats = json.loads(stdout)
        reader = RecordingReader(out)
        seqs: dict[str, list[int]] = {}
        for message in reader.messages():  # where any loss happened: at the start, in between, at the end
            seqs.setdefault(message.key, []).append(msgpack.unpackb(message.payload)["header"]["seq"])
        complete = reader.complete
        size = out.stat().st_size
    rows = []
    for key in sorted(sent):
        got = [seq for seq in seqs.get(key, []) if seq > 0]  # 0: the warm-up message
        measured = sent[key] - 1
        key_stats = stats["keys"].get(key, {})
        rows.append({"key": key, "sent": measured, "recorded": len(got), "lost": measured - len(got),
                     "lost_at_start": got[0] - 1 if got else measured, "lost_at_end": measured - got[-1] if got else 0,
                     "sequence_gaps": key_stats.get("sequence_gaps", 0), "warm_up_received": 0 in seqs.get(key, []),
                     "rejected": sum(key_stats.get("rejected", {}).values())})
    return {
        "duration_s": duration_s, "rows": rows, "lost": sum(r["lost"] for r in rows), "dropped": stats["dropped"],
        "queue_peak_bytes": stats["queue_peak_bytes"], "file_mib": size / 2**20, "mib_per_s": size / 2**20 / duration_s,
        "recorder_cpu_percent": 100.0 * (cpu_after.user + cpu_after.system - cpu_before.user - cpu_before.system) / elapsed,
        "complete": complete,
    }


def _synthetic_dataset(root: Path, episodes: int, steps: int) -> None:
    spec = default_spec()
    rng = np.random.default_rng(0)
    writer = DatasetWriter(root, spec)
    frames = rng.integers(0, 255, (16, IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8)
    for _ in range(episodes):
        episode = writer.begin_episode("bench", 20.0)
        for step in range(steps):
            arrays = {f"observation.images.{c}": frames[(step + i) % 16] for i, c in enumerate(CAMERAS)}
            arrays["observation.state"] = rng.standard_normal(spec.num_upper_body).astype(np.float32)
            arrays["action"] = rng.standard_normal(spec.num_upper_body).astype(np.float32)
            episode.append(step * 50_000_000, arrays)
        episode.commit(True)


def run_dataset_benchmark(episodes: int = 10, steps: int = 300, horizon: int = 16, batch: int = 64,
                          batches: int = 100) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="chorus-bench-") as directory:
        _synthetic_dataset(Path(directory), episodes, steps)
        dataset = DatasetReader(directory)
        for in_memory in (False, True):
            sampler = WindowSampler(dataset, horizon, in_memory=in_memory)
            rng = np.random.default_rng(1)
            sampler.random_batch(batch, rng)  # warm: page cache and first-touch costs out of the timing
            started = time.perf_counter()
            for _ in range(batches):
                sampler.random_batch(batch, rng)
            elapsed = time.perf_counter() - started
            rows.append({"arrays": "in memory" if in_memory else "memory-mapped", "samples_per_s": batch * batches / elapsed,
                         "batch": batch, "horizon": horizon, "episodes": episodes, "steps": episodes * steps,
                         "cameras": len(CAMERAS), "image": f"{IMAGE_SIZE}x{IMAGE_SIZE}"})
    return rows


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python -m services.recording.bench ENDPOINT DURATION_S")
    print(json.dumps(_source(sys.argv[1], float(sys.argv[2]))), flush=True)
