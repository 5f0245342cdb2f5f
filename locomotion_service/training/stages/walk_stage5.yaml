# Stage 5, after the first three (resume with --config; see BENCHMARKS.md, Further
# stages): the stage-4 policy stands still and walks forward, but in the full
# simulator it falls in most turns on the spot and side steps, the motions an operator makes in front
# of a task. Half the walking commands are now one axis alone.
env:
  single_axis_probability: 0.5
