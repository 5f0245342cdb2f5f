# Table I: the dishwasher task, Choice Policy against BC and Diffusion Policy on the paper's inputs (head
# and both wrist cameras, joint positions and velocity), 30 held-out seeds each. The runs come from
# (BENCHMARKS.md, "Dishwasher policies"):
#   chorus train --policy choice|bc|diffusion --data data/fixedcam --out runs/fixedcam/<policy> \
#       --config policy_service/configs/dishwasher.yaml
# Run from the repository root: chorus eval episodes/grids/table1_dishwasher.yaml --workers 2
task: dishwasher
episodes: 30
seed: 5000
max_episode_s: 80
execute_steps: 12
policies:
  choice: runs/fixedcam/choice
  bc: runs/fixedcam/bc
  diffusion: runs/fixedcam/diffusion
conditions: [in_distribution]
