# The default simulated stack (deploy/sim.yaml) with the scripted operator driving at 20 Hz: what
# `chorus bench watchdog` runs beside busy processes to count false trips of the controller's 200 ms
# command watchdog. The benchmark listens on a free port of its own (the endpoint below is replaced) and
# sets the priorities per run; the services' own `priority` (none here: each kind's) is what it compares
# with every service at normal priority.
robot: sim0
timing: {mode: realtime, control_hz: 100}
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
    params: {source: teleop, variant: shelf, device_frame: robot}
  - name: operator
    kind: scripted_teleop
    host: local
    params: {task: dishwasher}
