# The default simulated stack (deploy/sim.yaml) with the scripted operator driving and a recorder:
# what `chorus bench restart` kills, one service at a time, to time how soon each is live again.
# The benchmark listens on a free port of its own (the endpoint below is replaced) and chooses the
# standby per run; any manifest of one host may be given instead (deploy/sim_policy.yaml for a policy).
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
  - name: wbc
    kind: wbc
    host: local
    rates: {loop: 100}
    params: {source: teleop, variant: shelf, device_frame: robot}
  - name: operator
    kind: scripted_teleop
    host: local
    params: {task: dishwasher}
  - name: recorder
    kind: recorder
    host: local
    rates: {loop: 10}
    params: {output: ".chorus/bench/restart-{time}.mcap", topics: [state, "cmd/**", teleop/command, task/events]}
