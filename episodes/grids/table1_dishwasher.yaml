# Table I: the dishwasher task, Choice Policy against BC on the paper's inputs (head and both wrist
# cameras, joint positions and velocity), 30 held-out seeds each. Both runs had the same data and the
# same schedule (BENCHMARKS.md, "Table I"): 15 epochs on data/fixedcam, resumed to 20 on data/fixedcam_plus
# and to 24 on data/fixedcam_more (309 episodes), with policy_service/configs/dishwasher.yaml, e.g.
#   chorus train --policy bc --data data/fixedcam --out runs/fixedcam/bc --config policy_service/configs/dishwasher.yaml
#   chorus train --resume --epochs 15 --data data/fixedcam --out runs/fixedcam/bc
#   cp -r runs/fixedcam/bc runs/fixedcam_plus/bc
#   chorus train --resume --epochs 20 --data data/fixedcam_plus --out runs/fixedcam_plus/bc
#   cp -r runs/fixedcam_plus/bc runs/fixedcam_more/bc
#   chorus train --resume --epochs 24 --data data/fixedcam_more --out runs/fixedcam_more/bc
# Diffusion Policy is not in it: on 2 CPU cores an epoch of it on 309 episodes costs far more than the
# others' and at the budget it had (runs/dw100v/diffusion) it stayed untrained (BENCHMARKS.md).
# Run from the repository root: chorus eval episodes/grids/table1_dishwasher.yaml --workers 2
task: dishwasher
episodes: 30
seed: 5000
max_episode_s: 80
execute_steps: 12
policies:
  choice: runs/fixedcam_more/choice
  bc: runs/fixedcam_more/bc
conditions: [in_distribution]
