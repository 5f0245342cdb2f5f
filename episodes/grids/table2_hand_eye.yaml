# Table II: with and without hand-eye coordination. The second Choice Policy learns from demonstrations
# whose head never moves (chorus collect ... --no-hand-eye --out data/fixedcam_no_hand_eye), trained as
# the first: chorus train --policy choice --data data/fixedcam_no_hand_eye --out runs/fixedcam_no_hand_eye/choice
#     --config policy_service/configs/dishwasher.yaml
task: dishwasher
episodes: 30
seed: 5000
max_episode_s: 80
execute_steps: 12
policies:
  hand_eye: runs/fixedcam/choice
  no_hand_eye: runs/fixedcam_no_hand_eye/choice
conditions: [in_distribution]
