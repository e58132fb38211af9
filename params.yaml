# The default profile: sized for a fresh clone's `make repro` of at most 25 min (install included) on a 2-core CPU.
# Other profiles (profiles/paper.yaml, profiles/tiny.yaml) override a few values: make exp PROFILE=paper
# Parsed and validated in one place: src/elastic_context/config.py.

real:
  source_dir: data/raw/stitch-by-stitch  # the *.h5 recordings; a DVC import (data/raw/stitch-by-stitch.dvc, docs/data.md)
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
  # corruption guards (none fires on the 16 public files; docs/reliability.md)
  tracking_glitch_mm: 2.0         # a clamp length this far from its rolling median is a tracking glitch
  max_length_jump_fraction: 0.1   # of l0, between consecutive kept frames (public files: at most 1.8 %)
  min_length_fraction: 0.9        # of l0: a stretch never brings the clamps closer than this
  max_force_jump_fraction: 0.4    # of the trial's peak force, between consecutive frames (public files: at most 20 %)
  collapse_fraction: 0.5          # a fall before the peak by more than this share of what was reached ...
  collapse_min_drop_n: 8.0        # ... and by more than this [N] rejects the trial (public holds: at most 5.8 N)
  max_after_peak_fraction: 0.25   # of the frames: a peak earlier than this before the end rejects the trial

train_real:
  models: [mlp, ec_curve]     # mlp: the paper's 2×8 MLP on [strain, log EC]; ec_curve: the EC points' monotone cubic + a learned correction (docs/data.md)
  n_ec: [0, 1, 2, 3, 4, 5]
  seeds: [0, 1, 2, 3]         # the stitch split's 4 folds: every textile tested once (4..7 is a second repetition)
  stretch_seeds: [0, 1]       # the stretch split's: its 4 test textiles are fixed, so its seeds only change initial weights
  hidden: [8, 8]
  epochs: 1000
  lr: 0.01
  batch_size: 8192            # >= the ~5.9k training samples: one full batch per epoch (converges like 1024, 3× faster)
  stitch_folds: 4             # stitch split: stratified K-fold over textiles; seed s tests fold s mod 4 of repetition s // 4
  splits: [stitch, stretch]   # stitch: K-fold over textiles, one textile per stitch pattern a fold; stretch: the stretchiest held out (docs/data.md)
  stretch_test_textiles: 4    # the stretch split's unseen textiles: those whose test trials reach the largest u = ε/ε(σ_max)
  ec_curve_tail: curvature    # ec_curve's base past the last EC point: tangent (the monotone cubic's end tangent) or curvature (chosen with ec_curve_beyond: studies/real_extrapolation/real_extrapolation_worst_case.md)
  ec_curve_beyond: base       # ec_curve's correction past its training range: free, hold (its value at the edge), fade (to zero) or base (none: the forecast is its no-learning base there; chosen for its worst case: studies/real_extrapolation/real_extrapolation_worst_case.md)
  ec_curve_fade_width: 0.1    # in u, the width over which `fade` takes the correction to zero
  # calibration pulls for force-limited pulling (docs/pulling.md): an inner cross-validation over each
  # calibrated run's training textiles, stratified by stitch (3 folds: each stitch keeps 3 training textiles)
  calibration_folds: 3
  calibration_contexts: every  # a held-out textile's pulls: every ordered pair of its trials, or its first trial as context only (chosen on seeds 6-11: studies/real_calibration_folds/real_calibration_folds.md)
  calibrated_splits: [stitch]
  calibrated_n_ec: [1, 5]     # the n_EC values the pull stage's real table shows
  threads: 1                  # torch threads per run: for an 8-unit MLP thread start-up costs more than it saves
  workers: 2                  # local processes that train the stale runs together; no result depends on it
  accelerator: cpu            # or cuda (eager PyTorch on the GPU; benchmarks/README.md: what a GPU buys at this size)

simulate:
  # Default profile: 20 textiles k = 20, 25, ..., 115 (5 folds of 4 unseen textiles). The paper profile has 100 (k_step: 1).
  k_start: 20
  k_stop: 119
  k_step: 5
  workers: 2                  # processes; PyBullet is single-threaded, so at most one per core
  sigma_max_pa: 6000.0        # the paper's 3e4 Pa (5.4 N) is beyond a stable stretch for k = 20
  n_ec: [1, 2, 5]
  cloth_mass_kg: 0.1
  bending: 0.1                # paper
  damping: 1.5                # paper
  stretch_dt: 0.004166666666666667   # 1/240 s: no contact in the stretch
  task_dt: 0.0010416666666666667     # 1/960 s: cloth–sphere contact under tension, k up to 119
  task_stable_k: 119.0        # a stiffer textile's task step gets ceil(k / 119) physics substeps (studies/sim_stiffening_stable)
  # textiles that stiffen (a crimped cloth: sim/mesh.py); 0 and null: today's flat cloth at the scene's damping
  crimp_max: 0.0              # textile i's crimp: crimp_max x the i-th Halton point (base 2)
  damping_min: null           # its spring damping: log-uniform from `damping` down to this (Halton base 3)
  stretch_speed: 0.1          # m/s per gripper
  task_speed: 0.3             # m/s: the 25-min default (studies/sim_levers, "The default's task speed"); the paper profile keeps 0.1
  a_max_m: 0.12               # paper
  n_actions: 33               # paper
  # the scene (docs/data.md says why each value)
  n_vertices: 25              # cloth mesh: 25 x 25 vertices
  side_m: 0.18                # cloth side l0 (paper)
  friction: 0.5
  collision_margin_m: 0.003
  face_contact: 1             # PyBullet's useFaceContact
  gripper_mass_kg: 0.2
  kp: 400.0                   # N/m, the grippers' PD gain (critically damped)
  grasp_count: 5              # vertices of each grasped edge held by a gripper
  sphere_radius_m: 0.05
  cloth_height_m: 0.08        # cloth plane above the sphere centre
  max_node_speed: 20.0        # m/s: stability guard
  max_force: 200.0            # N: stability guard
  max_penetration_m: 0.01     # into the sphere: stability guard
  # the episode
  area_m2: 0.00018            # cross-section A0 (paper)
  stretch_settle_s: 0.5       # the hanging cloth must be at rest before the tare
  task_settle_s: 0.25
  max_stretch_strain: 1.5     # a stretch that has not reached sigma_max_pa by then fails
  n_coarse: 12                # graph resolution: 12 x 12 nodes
  contact_rise_n: 0.05        # force rise over its running minimum that marks first contact
  max_approach_m: 0.15        # descent without contact that fails the textile
  smooth_window: 21           # Savitzky-Golay window of the forces (paper)
  smooth_polyorder: 3

train_sim:
  variants: [baseline, oracle, ec1]  # Table I's question; ec2 and ec5 run in the paper profile (30-min budget)
  seeds: [0, 1, 2, 3, 4]      # one repetition of 5-fold cross-validation: every textile is tested once; 5..9 is another
  epochs: 40                  # paper: 2000; the 30-min budget; the kept epoch is chosen by validation rollout (studies/sim_design)
  lr: 0.0003                  # paper
  batch_size: 32              # paper
  hidden: 16                  # paper
  message_steps: 8            # paper
  folds: 5                    # cross-validation over textiles, stratified over k; seed s tests fold s mod 5 (paper: 80/20)
  val_textiles: 3             # model selection on 3 textiles spread over k, not on one
  position_weight: 1.0
  force_weight: 1.0
  position_noise_m: 0.0       # training noise on input positions [m] (GNS, MeshGraphNets)
  selection: rollout          # keep the epoch with the lowest validation rollout force MSE (what Table I scores)
  val_rollout_every: 5        # a validation rollout every 5 epochs and at the last: a third of a run's time when every epoch
  threads: 2                  # fixed (not all cores): the numbers depend on the thread count
  workers: 1                  # local processes that train the stale runs together (each uses `threads` cores)
  accelerator: cpu            # or cuda (eager PyTorch on the GPU; the fused kernels are CPU code)

pull:
  alphas: [0.05, 0.1]         # target violation rates of the calibrated margins (conformal; docs/pulling.md)
  limit_percentiles: [25.0, 50.0, 75.0]  # force limits: percentiles of each seed's training textiles' force at the pull's end
  sim_limits_n: [2.0, 4.0]    # and fixed limits [N] for the simulated textiles
  real_n_ec_shown: [1, 5]     # n_EC values of the real-textile table
  target_violation_rate: 0.05 # the bar the report's sentences hold the calibrated plans to ...
  target_efficiency: 0.9      # ... at this median efficiency a*/a_opt
  real_target_violation_rate: 0.05  # the real plans' bar; a rate "exceeds" it only when a test says so (verdicts) ...
  real_target_efficiency: 0.85      # ... at this median efficiency

verdicts:
  # How every conclusion in reports/, the README and docs/ is tested (docs/statistics.md); fixed on
  # 2026-12-20 before the numbers of the K-fold real protocol were read.
  alpha: 0.05                 # every test's level (two-sided for better/worse), Holm-corrected over a comparison's n_EC values
  margin_ratio: 1.25          # "equivalent" (TOST) and "no worse" (non-inferiority): an error ratio within this factor

report:
  profile: default            # the profile's name in the results' provenance line (profiles/*.yaml set their own)
