# A smoke-scale profile for the whole-pipeline integration test (tests/test_pipeline.py): 4 simulated
# textiles on a coarser cloth (13 × 13 vertices, 6 × 6 graph nodes: a textile simulates in ≈ 10 s
# instead of ≈ 70 s) with a shorter dressing task (4 folds: one test and one validation textile per run),
# 2 GNN variants × 2 seeds (the fewest pairs a ratio's interval needs) and both real models × 2 n_EC
# values × 1 seed on the stitch splits, few epochs.
# Numbers from it only show that every stage runs; they mean nothing about the paper's claims.
simulate:
  k_start: 20
  k_stop: 119
  k_step: 33
  n_ec: [1]
  a_max_m: 0.04
  n_actions: 11
  n_vertices: 13
  n_coarse: 6
train_sim:
  variants: [baseline, ec1]
  seeds: [0, 1]
  epochs: 3
  folds: 4
  val_textiles: 1
train_real:
  splits: [stitch]  # the stretch split runs in tests/test_train_real.py
  n_ec: [0, 1]
  seeds: [0]
  stretch_seeds: [0]
  epochs: 100
  workers: 1  # its 4 runs take under a second each: a pool's start costs more than it saves
report:
  profile: tiny
