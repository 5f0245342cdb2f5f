"""Transport-free helpers of the debugging verbs: printable summaries of messages (images and long
vectors summarised) and a rate meter for ``chorus hz``."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel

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
