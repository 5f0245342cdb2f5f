# Loco-manipulation on one machine, in simulation: the free-standing robot in the whiteboard-wiping
# scene, its legs driven by the locomotion service running the shipped walking policy
# (locomotion_service/policies/walk; without params.policy it runs the stand controller), its upper
# body by the whole-body controller. The joystick walks it (press a stick to toggle walking). The
# simulator's kinematic base (sim params: kinematic_base: true) remains for data collection.
robot: sim0
timing: {mode: realtime, control_hz: 100}
hosts:
  local:
    zenoh:
      listen: [tcp/127.0.0.1:7447]
services:
  - name: sim
    kind: sim
    host: local
    rates: {loop: 100, physics: 500, state: 100, camera: 20}
    params: {task: wiping, seed: 0}
  - name: locomotion
    kind: locomotion
    host: local
    rates: {loop: 100}
    params: {policy: walk}
  - name: wbc
    kind: wbc
    host: local
    params: {source: teleop, variant: free}
  - name: state_monitor
    kind: stream_monitor
    host: local
    params: {topic: state}
