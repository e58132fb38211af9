# The published scale (paper §IV): 100 simulated textiles (k = 20..119), 2000 GNN epochs, 3 seeds.
# Values not listed here come from params.yaml (the default profile); train_real is already at paper
# scale there (n_EC 0..5, 6 seeds, 1000 epochs). Run it as an experiment:
#   make exp PROFILE=paper          (or: dvc exp run $(elastic-context profile paper))
# Measured cost on the 2-core CI machine: simulate about 1 h (docs/benchmarks.md); train_sim 15 runs.
simulate:
  k_step: 1
train_sim:
  epochs: 2000
  seeds: [0, 1, 2]
