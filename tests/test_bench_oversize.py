"""``chorus bench oversize``: huge messages into a running simulator's input, every one refused and
counted, the state stream measured against the same simulator undisturbed."""

import json

import pytest

from tests.conftest import chorus

pytestmark = pytest.mark.integration


def test_huge_messages_are_refused_unread_and_the_state_stream_goes_on(tmp_path):
    result = chorus("bench", "oversize", "--size-mb", "5", "--count", "2", "--quiet", "1", "--work-dir",
                    str(tmp_path), "--json", timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["rejected"] == {"too_large": 2}
    undisturbed, arriving, after = report["phases"]
    assert undisturbed["states"] > 50 and after["states"] > 50  # 100 Hz, before and after
    assert arriving["states"] > 0 and all(p["gap_max_ms"] > 0 for p in report["phases"])
