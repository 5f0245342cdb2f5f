# The dishwasher scene driven by a trained policy instead of the teleoperator. Train one first, from the
# repository root (the checkpoint path below is relative to where `chorus up` runs):
#   chorus train --policy choice --data data/dishwasher --out runs/choice
#   chorus up deploy/sim_policy.yaml
# A second version runs beside the first once it has a checkpoint (set enabled: true); switch with
#   chorus swap --to choice@v2      (and back: chorus swap --to choice@v1)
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
    params: {task: dishwasher, seed: 0, cameras: [head_rgb, head_depth]}
  - name: wbc
    kind: wbc
    host: local
    rates: {loop: 100}
    params: {source: "policy:choice@v1", variant: shelf, device_frame: webxr}
  - name: policy_v1
    kind: policy
    host: local
    version: v1
    rates: {loop: 20}
    params: {checkpoint: runs/choice, name: choice}
  - name: policy_v2
    kind: policy
    host: local
    version: v2
    enabled: false
    rates: {loop: 20}
    params: {checkpoint: runs/choice_v2, name: choice}
