"""The command watchdog of DESIGN §6: stale past the timeout, at once, and fresh again with the first
fresh input; each change reported once, each trip counted."""

from services.watchdog import Watchdog


def test_nothing_yet_is_stale_but_not_a_trip_and_the_first_input_starts_it():
    watchdog = Watchdog(0.2)
    assert watchdog.update(float("inf")) is None and watchdog.stale and watchdog.trips == 0
    assert watchdog.update(0.05) == "watchdog.recovered" and not watchdog.stale


def test_one_late_input_trips_at_once_and_one_fresh_input_recovers():
    watchdog = Watchdog(0.2)
    watchdog.update(0.0)
    # However long it has been fresh, an input past the timeout trips on that tick: no grace beyond 200 ms.
    assert [watchdog.update(age) for age in (0.05,) * 100 + (0.2,)] == [None] * 101  # 200 ms is still fresh
    assert watchdog.update(0.201) == "watchdog.tripped" and watchdog.stale and watchdog.trips == 1
    assert [watchdog.update(age) for age in (0.3, 5.0, float("inf"))] == [None, None, None]
    assert watchdog.trips == 1  # one outage, one trip
    # And the first fresh input follows again: no run of fresh ones is waited for, which would hold longer.
    assert watchdog.update(0.01) == "watchdog.recovered" and not watchdog.stale


def test_each_outage_is_a_trip_of_its_own():
    watchdog = Watchdog(0.2)
    events = [watchdog.update(age) for age in (0.0, 0.25, 0.0, 0.25, 0.3, 0.0, 0.21)]
    assert events == ["watchdog.recovered", "watchdog.tripped", "watchdog.recovered", "watchdog.tripped", None,
                      "watchdog.recovered", "watchdog.tripped"]
    assert watchdog.trips == 3
