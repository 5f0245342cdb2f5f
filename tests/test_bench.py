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
    assert all(r["decode_validate_us"] > 0 for r in report["codec"])
