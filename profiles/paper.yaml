# The published scale (paper §IV): 100 simulated textiles (k = 20..119), 80/20 split (5 folds: seeds
# 0, 1, 2 test three different fifths), all five variants, 3 seeds. Values not listed here come from
# params.yaml (the default profile), except train_real's 8 seeds (two repetitions of the stitch folds; the default runs one)
# and the dressing task's speed.
# Run it as an experiment:
#   make exp PROFILE=paper          (or: dvc exp run $(elastic-context profile paper))
# A killed run resumes where it stopped: finished textiles and finished (variant, seed) runs are kept.
# Epochs: the paper trains 2000; here one epoch over 72 training textiles is ~75 optimiser steps, and
# a 50-epoch run took about 1 min on 2 cores (2026-12-15), so 2000 epochs x 15 runs would be ~10 h. The weights kept are those of the best
# validation rollout (train_sim.selection).
simulate:
  k_step: 1
  task_speed: 0.1  # as its committed records (studies/table1_paper) were simulated; the default's 0.3 m/s is for its 25-min budget
train_sim:
  variants: [baseline, oracle, ec1, ec2, ec5]
  seeds: [0, 1, 2]
  epochs: 50
  val_textiles: 8
train_real:
  seeds: [0, 1, 2, 3, 4, 5, 6, 7]  # two repetitions of the stitch split's 4 folds
report:
  profile: paper
