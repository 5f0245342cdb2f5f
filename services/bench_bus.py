"""Bus benchmark: one-way latency and throughput of typed messages against raw Zenoh bytes of the same
size, in the same run, through the same router, between separate processes.

Typed: the publisher builds the pydantic message from numpy arrays, encodes and puts it; the subscriber
decodes and validates it (dtype, shape, finiteness, spec hash). Raw: the same number of bytes, put and
received as they are. The timestamp is taken before building (typed) or before the put (raw) and after
decoding (typed) or receiving (raw), on the shared monotonic clock.

Then the codec alone, in this process without the network: the CPU time of each side's work per message,
typed against the raw peer's, and of each step of the typed work, to tell codec from transport.
"""

from __future__ import annotations

import argparse
import json
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from robots import default_spec
from schemas.codec import check_against_spec, convert_arrays, decode, encode, unpack, validate_fields
from schemas.messages import SCHEMA_VERSION, CameraFrame, Header, Imu, Intrinsics, Pose, RobotState
from services.bus import Bus, BusConfig, loopback_endpoint, open_router

KEY = "chorus/bench/bus"
STAMP = struct.Struct("<qq")  # (send time ns, index) at the front of a raw payload


@dataclass(frozen=True)
class Case:
    payload: str  # "state" | "image"
    typed: bool
    latency_count: int
    latency_rate_hz: float
    burst_count: int

    @property
    def name(self) -> str:
        return f"{self.payload}/{'typed' if self.typed else 'raw'}"


def _state_builder() -> Any:
    spec = default_spec()
    position, velocity, effort = spec.default_positions(), np.zeros(spec.num_joints), np.zeros(spec.num_joints)
    imu = Imu(angular_velocity=np.zeros(3), orientation=np.array([1.0, 0.0, 0.0, 0.0]),
              linear_acceleration=np.array([0.0, 0.0, 9.81]))
    return RobotState, spec, lambda: dict(robot_spec_hash=spec.hash, position=position, velocity=velocity,
                                          effort=effort, imu=imu, base_mode="fixed")


def _image_builder() -> Any:
    image = np.random.default_rng(0).integers(0, 256, (224, 224, 3), dtype=np.uint8)
    intrinsics = Intrinsics(width=224, height=224, fx=160.0, fy=160.0, cx=112.0, cy=112.0)
    pose = Pose.identity()
    return CameraFrame, None, lambda: dict(camera="head_rgb", encoding="rgb8", image=image,
                                           intrinsics=intrinsics, world_T_camera=pose)


BUILDERS = {"state": _state_builder, "image": _image_builder}


def _sample_message(payload: str) -> Any:
    cls, _, fields = BUILDERS[payload]()
    return cls(header=Header(seq=0, stamp_ns=0, producer="bench", schema_version=SCHEMA_VERSION), **fields())


def _payload_size(payload: str) -> int:
    return len(encode(_sample_message(payload)))


def _typed_round_trip(payload: str) -> tuple[Any, Any]:
    """(build + encode, decode + validate) of one message, as a typed publisher and subscriber do them."""
    cls, spec, fields = BUILDERS[payload]()
    sent = [b""]

    def build_encode(index: int) -> None:
        header = Header(seq=index, stamp_ns=time.monotonic_ns(), producer="bench", schema_version=SCHEMA_VERSION,
                        wall_ns=time.time_ns())
        sent[0] = encode(cls(header=header, **fields()))

    return build_encode, lambda index: decode(sent[0], cls, spec)


def _raw_round_trip(payload: str) -> tuple[Any, Any]:
    """(stamp + copy, read the stamp) of one payload, as the raw publisher and subscriber do them."""
    buffer = bytearray(_payload_size(payload))
    sent = [b""]

    def stamp(index: int) -> None:
        STAMP.pack_into(buffer, 0, time.monotonic_ns(), index)
        sent[0] = bytes(buffer)

    return stamp, lambda index: STAMP.unpack_from(sent[0], 0)


def _cpu_us(send: Any, receive: Any, count: int, period_s: float) -> tuple[float, float]:
    """Median CPU time (µs) of ``send`` and of ``receive`` over ``count`` messages, ``period_s`` apart
    (0: back to back). CPU time of this thread, so that other work on the machine is not counted."""
    clock = time.thread_time_ns
    send_ns, receive_ns = np.empty(count), np.empty(count)
    for index in range(count):
        if period_s:
            time.sleep(period_s)
        start = clock()
        send(index)
        middle = clock()
        receive(index)
        send_ns[index], receive_ns[index] = middle - start, clock() - middle
    return float(np.median(send_ns)) / 1e3, float(np.median(receive_ns)) / 1e3


def codec_costs(quick: bool = False) -> list[dict[str, Any]]:
    """The per-message work of each side without the network, typed against raw in the same run: paced
    as the latency phase is (500 Hz; caches gone cold between messages) and back to back as in the burst."""
    count = 100 if quick else 500
    rows = []
    for payload in ("state", "image"):
        row: dict[str, Any] = {"payload": payload}
        for pacing, period_s in (("paced", 1 / 500), ("hot", 0.0)):
            typed_send, typed_receive = _cpu_us(*_typed_round_trip(payload), count, period_s)
            raw_send, raw_receive = _cpu_us(*_raw_round_trip(payload), count, period_s)
            row[pacing] = {"typed_encode_us": typed_send, "typed_decode_us": typed_receive,
                           "raw_us": raw_send + raw_receive, "typed_us": typed_send + typed_receive,
                           "typed_minus_raw_us": typed_send + typed_receive - raw_send - raw_receive,
                           "ratio": (typed_send + typed_receive) / (raw_send + raw_receive)}
        rows.append(row)
    return rows


STAGES = {
    "header": "Header built (sequence number, stamps, producer)",
    "message": "message validated from its fields (each array's dtype, shape, finiteness; model validators)",
    "encode": "msgpack packing, straight from the message's fields",
    "unpack": "msgpack unpacking, size and schema version checked",
    "arrays": "array maps converted to numpy and checked (keys, dtype, shape, bytes, finiteness)",
    "fields": "the rest validated in one pydantic-core call (types, bounds, model validators)",
    "spec": "robot spec hash and joint-vector lengths",
}


def codec_stages(quick: bool = False) -> list[dict[str, Any]]:
    """Where a typed message's time goes: the CPU time (µs, median) of each step of building, encoding
    and decoding it, paced as the latency phase is, beside the raw peer's whole work in the same loop."""
    count = 100 if quick else 500
    clock = time.thread_time_ns
    rows = []
    for payload in ("state", "image"):
        cls, spec, fields = BUILDERS[payload]()
        raw_send, raw_receive = _raw_round_trip(payload)
        spent = {name: np.empty(count) for name in (*STAGES, "raw")}
        for index in range(count):
            time.sleep(1 / 500)
            marks = [clock()]
            header = Header(seq=index, stamp_ns=time.monotonic_ns(), producer="bench", schema_version=SCHEMA_VERSION,
                            wall_ns=time.time_ns())
            marks.append(clock())
            message = cls(header=header, **fields())
            marks.append(clock())
            sent = encode(message)
            marks.append(clock())
            data = unpack(sent, cls)
            marks.append(clock())
            convert_arrays(data, cls)
            marks.append(clock())
            received = validate_fields(data, cls)
            marks.append(clock())
            if spec is not None:
                check_against_spec(received, spec)
            marks.append(clock())
            raw_send(index)
            raw_receive(index)
            marks.append(clock())
            for name, start, end in zip(spent, marks, marks[1:]):
                spent[name][index] = end - start
        medians = {name: float(np.median(values)) / 1e3 for name, values in spent.items()}
        rows.append({"payload": payload, **{f"{name}_us": value for name, value in medians.items()},
                     "typed_us": sum(medians[name] for name in STAGES)})
    return rows


def run_publisher(case: Case, connect: str) -> None:
    with Bus(BusConfig(connect=[connect]), producer="bench", clock_ns=time.monotonic_ns) as bus:
        time.sleep(1.0)  # let the subscriber's interest reach this session through the router
        if case.typed:
            cls, _, fields = BUILDERS[case.payload]()
            publisher = bus.publisher(KEY, cls)
            send = lambda index: publisher.publish(stamp_ns=time.monotonic_ns(), **fields())  # noqa: E731
        else:
            buffer = bytearray(_payload_size(case.payload))
            raw = bus.session.declare_publisher(KEY, congestion_control=zenoh.CongestionControl.DROP, express=True)

            def send(index: int) -> None:
                STAMP.pack_into(buffer, 0, time.monotonic_ns(), index)
                raw.put(bytes(buffer))
        period = 1.0 / case.latency_rate_hz
        start = time.perf_counter()
        for index in range(case.latency_count):
            delay = start + index * period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            send(index)
        time.sleep(0.5)
        for index in range(case.latency_count, case.latency_count + case.burst_count):
            send(index)
        time.sleep(0.5)


def run_subscriber(case: Case, connect: str) -> dict[str, Any]:
    latencies: list[int] = []
    burst: list[int] = []  # receive times of the burst phase
    lock = threading.Lock()
    last_arrival = [time.monotonic()]

    def record(index: int, sent_ns: int) -> None:
        now = time.monotonic_ns()
        with lock:
            (latencies if index < case.latency_count else burst).append(now - sent_ns if index < case.latency_count else now)
            last_arrival[0] = time.monotonic()

    with Bus(BusConfig(connect=[connect]), producer="bench-sub") as bus:
        if case.typed:
            cls, spec, _ = BUILDERS[case.payload]()
            bus.subscriber(KEY, cls, spec=spec, callback=lambda r: record(r.message.header.seq, r.message.header.stamp_ns))
        else:
            def on_sample(sample: zenoh.Sample) -> None:
                data = sample.payload.to_bytes()
                sent_ns, index = STAMP.unpack_from(data, 0)
                record(index, sent_ns)
            bus.raw_subscriber(KEY, on_sample)
        print("ready", flush=True)
        total = case.latency_count + case.burst_count
        while True:
            time.sleep(0.05)
            with lock:
                done = len(latencies) + len(burst) >= total
                idle = time.monotonic() - last_arrival[0]
            if done or (idle > 3.0 and (latencies or burst)) or idle > 15.0:
                break
    lat_us = np.array(latencies, dtype=np.float64) / 1e3
    span = (burst[-1] - burst[0]) / 1e9 if len(burst) > 1 else float("nan")
    return {
        "case": case.name,
        "bytes": _payload_size(case.payload),
        "latency_received": len(latencies),
        "latency_sent": case.latency_count,
        "p50_us": float(np.percentile(lat_us, 50)) if lat_us.size else float("nan"),
        "p99_us": float(np.percentile(lat_us, 99)) if lat_us.size else float("nan"),
        "burst_received": len(burst),
        "burst_sent": case.burst_count,
        "throughput_msg_s": (len(burst) - 1) / span if len(burst) > 1 else float("nan"),
    }


def _case_args(case: Case) -> list[str]:
    return [case.payload, "--typed" if case.typed else "--raw", "--latency-count", str(case.latency_count),
            "--latency-rate", str(case.latency_rate_hz), "--burst-count", str(case.burst_count)]


def run_case(case: Case, endpoint: str) -> dict[str, Any]:
    module = [sys.executable, "-m", "services.bench_bus"]
    sub = subprocess.Popen(module + ["sub", "--connect", endpoint] + _case_args(case), stdout=subprocess.PIPE, text=True)
    try:
        if sub.stdout.readline().strip() != "ready":
            raise RuntimeError(f"bench subscriber for {case.name} did not start (exit {sub.poll()})")
        subprocess.run(module + ["pub", "--connect", endpoint] + _case_args(case), check=True, timeout=300)
        out, _ = sub.communicate(timeout=60)
    finally:
        if sub.poll() is None:
            sub.kill()
    return json.loads(out.strip().splitlines()[-1])


def run_benchmark(quick: bool = False, endpoint: str | None = None) -> list[dict[str, Any]]:
    """All four cases through a router started here (``endpoint``, default a free port); one row per case."""
    endpoint = loopback_endpoint(endpoint)
    scale = 0.1 if quick else 1.0
    cases = []
    for payload, rate, burst in (("state", 500.0, 20000), ("image", 200.0, 3000)):
        for typed in (False, True):
            cases.append(Case(payload, typed, max(20, int(1000 * scale)), rate, max(50, int(burst * scale))))
    with open_router(BusConfig(mode="router", listen=[endpoint]), "bench-router", "--endpoint"):
        return [run_case(case, endpoint) for case in cases]


def ratios(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    by_case = {r["case"]: r for r in rows}
    out = []
    for payload in ("state", "image"):
        raw, typed = by_case.get(f"{payload}/raw"), by_case.get(f"{payload}/typed")
        if raw and typed:
            out.append({
                "payload": payload,
                "p50_ratio": typed["p50_us"] / raw["p50_us"],
                "p99_ratio": typed["p99_us"] / raw["p99_us"],
                "throughput_ratio": typed["throughput_msg_s"] / raw["throughput_msg_s"],
            })
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.bench_bus")
    parser.add_argument("role", choices=["pub", "sub"])
    parser.add_argument("payload", choices=sorted(BUILDERS))
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--typed", action="store_true")
    group.add_argument("--raw", action="store_true")
    parser.add_argument("--connect", required=True)
    parser.add_argument("--latency-count", type=int, required=True)
    parser.add_argument("--latency-rate", type=float, required=True)
    parser.add_argument("--burst-count", type=int, required=True)
    args = parser.parse_args(argv)
    case = Case(args.payload, args.typed, args.latency_count, args.latency_rate, args.burst_count)
    if args.role == "pub":
        run_publisher(case, args.connect)
    else:
        print(json.dumps(run_subscriber(case, args.connect)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
