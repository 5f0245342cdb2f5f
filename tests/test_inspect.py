import numpy as np

from services.inspect import RateMeter, summarize
from tests.test_codec import one_of_each


def test_images_and_long_vectors_are_summarised_short_ones_listed():
    state, frame = one_of_each()[:2]
    s = summarize(state)
    assert s["position"]["array"] == "float64[44]" and set(s["position"]) == {"array", "min", "max", "mean"}
    assert s["imu"]["orientation"] == [1.0, 0.0, 0.0, 0.0]
    image = summarize(frame)["image"]
    assert image == {"array": "uint8[3,4,3]", "min": 0.0, "max": 35.0, "mean": 17.5}


def test_rate_meter_reports_rate_jitter_gaps_and_size():
    meter = RateMeter()
    for i, seq in enumerate([0, 1, 2, 5, 6]):  # 3 and 4 lost
        meter.add("k", arrival_ns=i * 10_000_000, size=100, producer="p", seq=seq)
    meter.add("k", arrival_ns=50_000_000, size=100, producer=None, seq=None)
    [row] = meter.report()
    assert row["count"] == 6 and row["sequence_gaps"] == 2 and row["undecodable"] == 1
    assert np.isclose(row["rate_hz"], 100.0) and np.isclose(row["period_std_ms"], 0.0)
    assert row["size_mean_bytes"] == 100


def test_a_restarted_producer_is_not_a_gap():
    meter = RateMeter()
    for i, seq in enumerate([10, 11, 0, 1]):
        meter.add("k", arrival_ns=i, size=1, producer="p", seq=seq)
    assert meter.report()[0]["sequence_gaps"] == 0
