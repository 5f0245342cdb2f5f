"""A stop signal that arrives while the main thread waits on the stop event itself: the handler must not
take the event's lock (the main thread may hold it), or the service never stops."""

import signal

import pytest

from robots import default_spec
from services.bus import BusConfig
from services.service import Service, ServiceContext


@pytest.mark.timeout(30)
def test_a_stop_signal_inside_the_stop_events_own_wait_stops_the_service():
    service = Service(ServiceContext(name="quiet", kind="quiet", host="local", robot="sim0", spec=default_spec(),
                                     bus_config=BusConfig(mode="client", connect=[], listen=[])))
    before = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        service._stop_on_signals()
        with service.stop_event._cond:  # as Event.wait holds it between two checks of its flag
            signal.getsignal(signal.SIGTERM)(signal.SIGTERM, None)  # where it deadlocked before
        assert service.stop_event.wait(timeout=10)
    finally:
        for signum, handler in before.items():
            signal.signal(signum, handler)
