# Stage 2 of the shipped run (resume with --config): the policy stands by now but does not step.
# A wider, heavier joint-reference kernel and a heavier contact-schedule term reward partial stepping,
# where the narrow one only paid near the reference.
reward:
  gait: 1.2
  gait_sigma: 0.5
  feet_phase: 0.8
