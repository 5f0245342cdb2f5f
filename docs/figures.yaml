# The figures of docs/images drawn from the evaluation reports in docs/results (nothing is played again):
#   chorus figures docs/figures.yaml
# Paths are relative to this folder; BENCHMARKS.md gives the command behind each report.
figures:
  - kind: stages
    out: table1_dishwasher.png
    title: "Table I in simulation: Choice Policy, BC and Diffusion Policy at matched training (30 held-out seeds)"
    rows:
      Choice Policy: results/dishwasher/choice_corrections.json
      BC: results/dishwasher/bc_corrections.json
      Diffusion Policy: results/dishwasher/diffusion_matched.json
  - kind: stages
    out: shipped_choice_policy.png
    title: "The camera Choice Policy by round, 60 held-out seeds each (80 s, 12 executed steps)"
    rows:
      previous shipped (epoch 24, 278 demos): [results/dishwasher/choice_more_demos.json,
                                               results/dishwasher/choice_more_demos_seeds6000.json]
      shipped (epoch 31, 369 demos, annealed): [results/dishwasher/choice_right_edge_annealed.json,
                                                results/dishwasher/choice_right_edge_annealed_seeds6000.json]
      privileged oracle (149 clean demos): [results/dishwasher/oracle_more_clean_execute12.json,
                                            results/dishwasher/oracle_more_clean_execute12_seeds6000.json]
  - kind: choices
    out: shipped_choice_policy_choices.png
    label: shipped Choice Policy
    report: results/dishwasher/choice_right_edge_annealed.json
