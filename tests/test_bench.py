"""`chorus bench bus` runs end to end (a quick run: the figures themselves belong in BENCHMARKS.md)."""

import json

import pytest

from tests.conftest import chorus

pytestmark = pytest.mark.integration


def test_bench_bus_measures_typed_and_raw_for_state_and_images():
    result = chorus("bench", "bus", "--quick", "--json", timeout=180)  # its router on a free port of its own
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert [r["case"] for r in report["cases"]] == ["state/raw", "state/typed", "image/raw", "image/typed"]
    for row in report["cases"]:
        assert row["latency_received"] > 0.9 * row["latency_sent"]
        assert row["burst_received"] > 0 and row["p50_us"] > 0 and row["p99_us"] >= row["p50_us"]
    assert report["cases"][0]["bytes"] == report["cases"][1]["bytes"]  # raw carries exactly the typed size
    assert {r["payload"] for r in report["ratios"]} == {"state", "image"}
    assert [r["payload"] for r in report["codec"]] == ["state", "image"]
    for row in report["codec"]:
        for pacing in ("paced", "hot"):
            costs = row[pacing]
            assert costs["typed_decode_us"] > 0 and costs["raw_us"] > 0
            assert costs["typed_us"] == costs["typed_encode_us"] + costs["typed_decode_us"]
    assert [r["payload"] for r in report["stages"]] == ["state", "image"]
    for row in report["stages"]:
        steps = ("header", "message", "encode", "unpack", "arrays", "fields", "spec")
        assert all(row[f"{step}_us"] >= 0 for step in steps) and row["raw_us"] > 0
        assert row["typed_us"] == pytest.approx(sum(row[f"{step}_us"] for step in steps))
