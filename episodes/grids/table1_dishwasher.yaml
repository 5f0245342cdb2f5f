# Table I: the dishwasher task, Choice Policy against BC and Diffusion Policy on the paper's inputs (head
# and both wrist cameras, joint positions and velocity), 30 held-out seeds each. Choice and BC had the
# same data and schedule (BENCHMARKS.md, "Table I"): 15 epochs on data/fixedcam, resumed to 20 on data/fixedcam_plus
# (125 episodes, 113 of them for training), with policy_service/configs/dishwasher.yaml:
#   chorus train --policy choice|bc --data data/fixedcam --out runs/fixedcam/<policy> \
#       --config policy_service/configs/dishwasher.yaml
#   chorus train --resume --epochs 15 --data data/fixedcam --out runs/fixedcam/<policy>
#   cp -r runs/fixedcam/<policy> runs/fixedcam_plus/<policy>
#   chorus train --resume --epochs 20 --data data/fixedcam_plus --out runs/fixedcam_plus/<policy>
# Diffusion Policy, same config and data, trained from the start on data/fixedcam_plus for 16 epochs
# (10,496 steps, against the others' 9,520; BENCHMARKS.md, seventh round): 8 epochs of a schedule
# planned for 20, then resumed with the rest of the schedule planned to end at epoch 16:
#   chorus train --policy diffusion --data data/fixedcam_plus --out runs/fixedcam_plus/diffusion \
#       --config policy_service/configs/dishwasher.yaml --epochs 20
#   (stopped after epoch 8) chorus train --resume --epochs 16 --data data/fixedcam_plus --out runs/fixedcam_plus/diffusion
# Run from the repository root: chorus eval episodes/grids/table1_dishwasher.yaml --workers 2
task: dishwasher
episodes: 30
seed: 5000
max_episode_s: 80
execute_steps: 12
policies:
  choice: runs/fixedcam_plus/choice
  bc: runs/fixedcam_plus/bc
  diffusion: runs/fixedcam_plus/diffusion
conditions: [in_distribution]
