"""``chorus bench trace``: the shipped policy's real-time stack, started on a free port, traced hop by hop."""

import json

import pytest

from deploy import DEPLOY_DIR
from tests.conftest import chorus

pytestmark = pytest.mark.integration


def test_bench_trace_times_the_policy_stack_from_capture_to_applied_targets(tmp_path):
    result = chorus("bench", "trace", "--warmup", "1", "--duration", "4", "--work-dir", str(tmp_path), "--json",
                    timeout=400)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["states"] > 0 and report["traces"] > 0  # the policy's targets reached the simulated robot
    rows = {row["kind"]: row for row in report["rows"]}
    assert set(rows) == {"hop", "end_to_end", "age"}
    end_to_end = rows["end_to_end"]
    assert end_to_end["count"] > 0 and 0 < end_to_end["p50_ms"] <= end_to_end["p99_ms"] <= end_to_end["max_ms"]
    assert (tmp_path / "trace.yaml").is_file() and (tmp_path / "logs" / "policy_v1.log").is_file()


def test_bench_trace_refuses_a_manifest_of_two_hosts_naming_it(tmp_path):
    refused = chorus("bench", "trace", str(DEPLOY_DIR / "two_hosts.yaml"), "--work-dir", str(tmp_path))
    assert refused.returncode == 2 and "two_hosts.yaml" in refused.stderr and "exactly one host" in refused.stderr
