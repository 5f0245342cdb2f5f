# Table I: the dishwasher task, Choice Policy against BC on the paper's inputs (head and both wrist
# cameras, joint positions and velocity), 30 held-out seeds each. Both runs had the same data and the
# same schedule (BENCHMARKS.md, "Table I"): 15 epochs on data/fixedcam, resumed to 20 on data/fixedcam_plus
# (125 episodes, 113 of them for training), with policy_service/configs/dishwasher.yaml:
#   chorus train --policy choice|bc --data data/fixedcam --out runs/fixedcam/<policy> \
#       --config policy_service/configs/dishwasher.yaml
#   chorus train --resume --epochs 15 --data data/fixedcam --out runs/fixedcam/<policy>
#   cp -r runs/fixedcam/<policy> runs/fixedcam_plus/<policy>
#   chorus train --resume --epochs 20 --data data/fixedcam_plus --out runs/fixedcam_plus/<policy>
# Diffusion Policy is not in it: on 2 CPU cores an epoch of it costs several of the others', and at the
# budget it had (runs/dw100v/diffusion) it stayed untrained (BENCHMARKS.md).
# Run from the repository root: chorus eval episodes/grids/table1_dishwasher.yaml --workers 2
task: dishwasher
episodes: 30
seed: 5000
max_episode_s: 80
execute_steps: 12
policies:
  choice: runs/fixedcam_plus/choice
  bc: runs/fixedcam_plus/bc
conditions: [in_distribution]
