# Table III: out of distribution. A green plate (never seen in training), and a plate just outside the
# training range (1-5 cm further in, or 1-6 cm further out to a side); the shipped policy's run
# (BENCHMARKS.md, fifth round). BC joins it once trained on the same data.
task: dishwasher
episodes: 30
seed: 5000
max_episode_s: 80
execute_steps: 12
policies:
  choice: runs/fixedcam_wide/choice
conditions: [in_distribution, ood_colour, ood_position]
