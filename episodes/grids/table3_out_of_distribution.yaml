# Table III: out of distribution. A green plate (never seen in training), and a plate just outside the
# training range (1-5 cm further in, or 1-6 cm further out to a side); the same runs as Table I.
task: dishwasher
episodes: 30
seed: 5000
max_episode_s: 80
execute_steps: 12
policies:
  choice: runs/fixedcam_more/choice
  bc: runs/fixedcam_more/bc
conditions: [in_distribution, ood_colour, ood_position]
