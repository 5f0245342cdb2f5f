"""Transport-free helpers of the debugging verbs: printable summaries of messages (images and long
vectors summarised), a rate meter for ``chorus hz`` and a latency meter for ``chorus trace``."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel

from schemas.messages import TraceHop
from schemas.tracing import APPLIED, CAPTURE

MAX_LISTED_VALUES = 16


def summarize(value: Any) -> Any:
    """A JSON-able view of a message: short vectors listed, long arrays and images as statistics."""
    if isinstance(value, BaseModel):
        return {name: summarize(getattr(value, name)) for name in type(value).model_fields}
    if isinstance(value, np.ndarray):
        if value.size <= MAX_LISTED_VALUES and value.ndim <= 1:
            return [round(float(v), 4) if value.dtype.kind == "f" else v.item() for v in value]
        flat = value.astype(np.float64, copy=False)
        return {
            "array": f"{value.dtype}[{','.join(map(str, value.shape))}]",
            "min": round(float(flat.min()), 4) if value.size else None,
            "max": round(float(flat.max()), 4) if value.size else None,
            "mean": round(float(flat.mean()), 4) if value.size else None,
        }
    if isinstance(value, dict):
        return {k: summarize(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [summarize(v) for v in value]
    return value


@dataclass
class _Stream:
    arrivals_ns: list[int] = field(default_factory=list)
    sizes: list[int] = field(default_factory=list)
    last_seq: dict[str, int] = field(default_factory=dict)
    gaps: int = 0
    undecodable: int = 0


class RateMeter:
    """Per-key arrival statistics: rate, period jitter, sequence gaps and message size."""

    def __init__(self) -> None:
        self.streams: dict[str, _Stream] = defaultdict(_Stream)

    def add(self, key: str, arrival_ns: int, size: int, producer: str | None, seq: int | None) -> None:
        stream = self.streams[key]
        stream.arrivals_ns.append(arrival_ns)
        stream.sizes.append(size)
        if producer is None or seq is None:
            stream.undecodable += 1
            return
        last = stream.last_seq.get(producer)
        if last is not None and seq > last + 1:
            stream.gaps += seq - last - 1
        stream.last_seq[producer] = seq

    def report(self) -> list[dict[str, Any]]:
        rows = []
        for key in sorted(self.streams):
            stream = self.streams[key]
            arrivals = np.array(stream.arrivals_ns, dtype=np.float64)
            periods_ms = np.diff(arrivals) / 1e6
            span_s = (arrivals[-1] - arrivals[0]) / 1e9 if len(arrivals) > 1 else 0.0
            rows.append({
                "key": key,
                "count": len(arrivals),
                "rate_hz": (len(arrivals) - 1) / span_s if span_s > 0 else 0.0,
                "period_mean_ms": float(periods_ms.mean()) if periods_ms.size else None,
                "period_std_ms": float(periods_ms.std()) if periods_ms.size else None,
                "period_min_ms": float(periods_ms.min()) if periods_ms.size else None,
                "period_max_ms": float(periods_ms.max()) if periods_ms.size else None,
                "sequence_gaps": stream.gaps,
                "undecodable": stream.undecodable,
                "size_mean_bytes": float(np.mean(stream.sizes)),
                "bandwidth_kib_s": float(np.sum(stream.sizes)) / 1024 / span_s if span_s > 0 else 0.0,
            })
        return rows


TRACE_PERCENTILES = (50, 90, 99)


def _short_key(key: str) -> str:
    """A topic key without its ``chorus/<robot>/`` prefix (the robot is the same along a trace)."""
    parts = key.split("/", 2)
    return parts[2] if len(parts) == 3 and parts[0] == "chorus" else key


def _hop_id(hop: TraceHop) -> tuple:
    return hop.stage, hop.key, hop.seq, hop.wall_ns


class LatencyMeter:
    """Per-hop and end-to-end latencies from the traces of applied targets (``RobotState.upper_applied``).

    A robot state repeats the trace of the targets in force until new ones are applied, and a controller
    follows one policy command for several ticks, so each latency is taken at its first effect: a hop
    from stage A to stage B once per message at A, the first time one at B came from it (capture →
    policy input: when a frame was first used; policy command → controller: the first targets that
    followed it). End to end likewise: from the oldest input a chain's observation had to the first
    targets applied from it. The age of the applied targets is taken at every application: it grows
    along a chunk, executed steps after the observation it was planned from."""

    def __init__(self) -> None:
        self.latencies_ms: dict[tuple[str, str], list[float]] = {}  # (kind, hop) -> latencies, in first-seen order
        self._seen: set[tuple] = set()
        self.traces = 0

    def _add(self, kind: str, name: str, first: tuple, start: TraceHop, end: TraceHop) -> None:
        if (kind, name, first) in self._seen:
            return
        self._seen.add((kind, name, first))
        self.latencies_ms.setdefault((kind, name), []).append((end.wall_ns - start.wall_ns) / 1e6)

    def add(self, trace: tuple[TraceHop, ...]) -> None:
        """The trace of one robot state's applied targets; ignored unless it ends with their application."""
        if not trace or trace[-1].stage != APPLIED:
            return
        self.traces += 1
        captures = [hop for hop in trace if hop.stage == CAPTURE]
        stages = [hop for hop in trace if hop.stage != CAPTURE]
        for capture in captures:
            self._add("hop", f"{CAPTURE} {_short_key(capture.key)} → {stages[0].stage}", _hop_id(capture),
                      capture, stages[0])
        for start, end in zip(stages, stages[1:]):
            self._add("hop", f"{start.stage} → {end.stage}", _hop_id(start), start, end)
        if captures:
            oldest = min(captures, key=lambda hop: hop.wall_ns)
            name = f"{CAPTURE} {'+'.join(sorted(_short_key(hop.key) for hop in captures))} → {APPLIED}"
            self._add("end_to_end", name, tuple(map(_hop_id, captures)), oldest, trace[-1])
            self._add("age", name, _hop_id(trace[-1]), oldest, trace[-1])

    def report(self) -> list[dict[str, Any]]:
        """One row per hop, then end to end, then age: count and latency percentiles in milliseconds."""
        order = {"hop": 0, "end_to_end": 1, "age": 2}
        rows = []
        for (kind, name), values in sorted(self.latencies_ms.items(), key=lambda item: order[item[0][0]]):
            latencies = np.array(values)
            rows.append({"kind": kind, "hop": name, "count": len(values),
                         **{f"p{p}_ms": float(np.percentile(latencies, p)) for p in TRACE_PERCENTILES},
                         "max_ms": float(latencies.max())})
        return rows
