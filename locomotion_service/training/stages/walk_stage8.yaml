# Stage 8, after stage 7: the waist a live joint, PD-held at its default as the simulator holds it
# (config.py, freeze_waist). On the simulator the torso twists on its waist servo and the stage-7
# policy, trained on a rigid one, shakes the pelvis in yaw (BENCHMARKS.md, Locomotion). The batch
# starts afresh: the checkpoint's environments belong to the other robot model.
env:
  freeze_waist: false
