# Everything on one machine, in simulation: the default of `chorus up` and `make demo`.
# The simulator runs the dishwasher scene in real time; a monitor watches its state stream.
robot: sim0
timing: {mode: realtime, control_hz: 100}
# A warm standby behind each service: a killed one is live again in about a second instead of the
# seconds its imports take, for one more process each (about 250 MiB resident for these three, 120 MiB
# of it not shared with other processes; `chorus up --no-standby` goes without).
standby: true
hosts:
  local:
    description: this machine
    zenoh:
      listen: [tcp/127.0.0.1:7447]
services:
  - name: sim
    kind: sim
    host: local
    rates: {loop: 100, physics: 500, state: 100, camera: 20}
    params: {task: dishwasher, seed: 0}
  - name: state_monitor
    kind: stream_monitor
    host: local
    rates: {loop: 10}
    params: {topic: state, stale_after_s: 0.2}
  - name: wbc
    kind: wbc
    host: local
    rates: {loop: 100}
    # Until a teleop device or a policy is active the controller holds the robot where it is.
    params: {source: teleop, variant: shelf}
