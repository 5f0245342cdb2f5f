# Everything on one machine, in simulation: the default of `chorus up` and `make demo`.
# Until the simulator and controllers join it, a signal generator stands in for the robot's state
# stream and a monitor watches it.
robot: sim0
hosts:
  local:
    description: this machine
    zenoh:
      listen: [tcp/127.0.0.1:7447]
services:
  - name: signal
    kind: signal_generator
    host: local
    rates: {loop: 100}
    params: {amplitude: 0.1, frequency_hz: 0.5}
  - name: state_monitor
    kind: stream_monitor
    host: local
    rates: {loop: 10}
    params: {topic: state, stale_after_s: 0.2}
