# The dishwasher operator's per-episode draws pinned to the middle of their ranges (chorus collect
# --strategy-file): the demonstrations the dishwasher policies learn from. Which hand slides then follows
# from the plate's place alone (the right hand wherever it reaches far enough), so every choice the
# operator makes can be seen in the scene; drawn per episode, the press depth, the overhang, the handover's
# place and the rest are latent variables a policy can only average (BENCHMARKS.md).
slide_hand: right
pinch_reach_y: -0.045
overhang: 0.08
press_pitch: 0.325
press_depth: 0.006
press_grip: 0.55
drag_speed: 0.055
finger_clearance: 0.018
pinch_depth: 0.025
pinch_roll: 0.4
handover_x: 0.36
handover_y: -0.075
handover_z: -0.05
handover_left_yaw: 0.7
handover_right_yaw: 0.425
rack_slot: 2
speed: 0.2
