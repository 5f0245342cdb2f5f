"""``chorus data info``: what a dataset holds, episode by episode and in total."""

from __future__ import annotations

import json
from collections import Counter
from typing import Any

import numpy as np

from services.recording.episodes import TIMESTAMP, DatasetReader

CAPTURE_PREFIX = "capture_ns."


def strategy_label(strategy: Any) -> str:
    if strategy is None:
        return "(none)"
    return strategy if isinstance(strategy, str) else json.dumps(strategy, sort_keys=True)


def dataset_summary(dataset: DatasetReader) -> dict[str, Any]:
    """Per episode: steps, duration, its rate, the rate at which each stream brought new samples (a
    repeated sample means that stream was slower than the policy rate), stages and outcome."""
    episodes = []
    for meta in dataset.episodes():
        episode = dataset.load(meta.index)
        stamps = np.asarray(episode.arrays[TIMESTAMP])
        duration = (int(stamps[-1]) - int(stamps[0])) / 1e9 + 1.0 / meta.rate_hz
        stream_rates = {}
        for name, values in episode.arrays.items():
            if name.startswith(CAPTURE_PREFIX):
                captured = np.asarray(values)
                stream_rates[name[len(CAPTURE_PREFIX):]] = round(len(np.unique(captured[captured >= 0])) / duration, 2)
        episodes.append({
            "index": meta.index, "task": meta.task, "steps": meta.num_steps, "duration_s": round(duration, 3),
            "rate_hz": meta.rate_hz, "stream_rates_hz": stream_rates, "strategy": meta.strategy,
            "success": meta.success, "stages": [e.stage for e in meta.events if e.kind == "stage"],
        })
    known = [e["success"] for e in episodes if e["success"] is not None]
    first = dataset.episode_meta(episodes[0]["index"]).arrays if episodes else {}
    return {
        "path": str(dataset.root), "robot": dataset.meta.robot.name, "robot_spec_hash": dataset.meta.robot.spec_hash,
        "schema_version": dataset.meta.schema_version, "episodes": len(episodes),
        "steps": sum(e["steps"] for e in episodes), "duration_s": round(sum(e["duration_s"] for e in episodes), 3),
        "tasks": dict(Counter(e["task"] for e in episodes)),
        "strategies": dict(Counter(strategy_label(e["strategy"]) for e in episodes)),
        "success_rate": round(sum(known) / len(known), 4) if known else None,
        "success_known": len(known), "partial_episodes": dataset.partial_episodes(),
        "arrays": {name: {"dtype": info.dtype, "shape": info.shape[1:]} for name, info in sorted(first.items())},
        "episode_list": episodes,
    }
