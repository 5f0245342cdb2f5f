# The dishwasher scene driven by a trained policy instead of the teleoperator: v1 is the shipped Choice
# Policy (policy_service/policies/dishwasher_choice; paths are relative to where `chorus up` runs, the
# repository root). The simulator renders the cameras it reads (head and both wrists) at 64x64, the size
# of its training data.
#   chorus up deploy/sim_policy.yaml
# A second version runs beside the first once you have trained one (set enabled: true), e.g.
#   chorus train --policy choice --data data/dishwasher --out runs/choice_v2
# and switch with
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
    params: {task: dishwasher, seed: 0, cameras: [head_rgb, left_wrist_rgb, right_wrist_rgb], camera_resolution: [64, 64]}
  - name: wbc
    kind: wbc
    host: local
    rates: {loop: 100}
    params: {source: "policy:choice@v1", variant: shelf}
  - name: policy_v1
    kind: policy
    host: local
    version: v1
    rates: {loop: 20}
    params: {checkpoint: policy_service/policies/dishwasher_choice, name: choice}
  - name: policy_v2
    kind: policy
    host: local
    version: v2
    enabled: false
    rates: {loop: 20}
    params: {checkpoint: runs/choice_v2, name: choice}
