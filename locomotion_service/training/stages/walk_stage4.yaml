# Stage 4, after the first three (resume with --config; see BENCHMARKS.md, Further
# stages): the stage-3 policy walks but does not stand still (about 1 m of drift
# in 10 s of a stand command, under the 0.25 (m/s)^2 kernel a 0.1 m/s drift costs 4 % of the tracking
# reward) and a manipulating robot must. A narrower tracking kernel makes drift and sloppy tracking
# cost, and stand commands come three times as often.
env:
  stand_probability: 0.3
reward:
  tracking_sigma: 0.1
