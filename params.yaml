# The default profile: the whole `make repro` fits in about 20 minutes on a 2-core CPU.
# Parsed and validated in one place: src/elastic_context/config.py.

real:
  source_dir: ../shared/data/stitch-by-stitch  # directory of stitch-by-stitch *.h5 recordings
  sigma_max: 180.0            # N/m; every usable trial reaches it
  n_ec_max: 5
  n_steps: 33
  clamp_mm: 35.5
  outlier_window: 15
  outlier_threshold_n: 1.0
  preload_threshold_n: 0.1
  exclude_conditioning: true
  exclude_preloaded: true
  min_frames: 50

train_real:
  n_ec: [0, 1, 2, 3, 4, 5]
  seeds: [0, 1, 2, 3, 4, 5]
  hidden: [8, 8]
  epochs: 1000
  lr: 0.01
  batch_size: 8192            # >= the ~5.9k training samples: one full batch per epoch (converges like 1024, 3× faster)
  test_per_stitch: 1
