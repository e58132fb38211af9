# simulate (PyBullet textiles) → train_sim (variant × seed runs); raw recordings → load_real → train_real (split × model ×
# n_ec × seed runs); both → pull (force-limited pulling on the forecasts) and sim_to_real (the real models trained on the
# simulated stretches) → report
# Every stage lists the modules it imports, the params keys it reads and its data. PYTHONPATH=src:
# a stage runs the code of its own workspace (a queued experiment's copy too), not the installed one.
# A training stage trains all its runs in one process (or pool, or Dask cluster) and keeps its output folders between
# runs (persist): it retrains only the runs whose inputs key changed (training/stage_runs.py), so an edit that DVC
# sees retrains exactly the runs that read it.
stages:
  simulate:
    cmd: PYTHONPATH=src python -m elastic_context.stages.simulate
    deps:
      - src/elastic_context/stages/simulate.py
      - src/elastic_context/stages/entry.py
      - src/elastic_context/cluster/certificates.py
      - src/elastic_context/cluster/dask_tls.py
      - src/elastic_context/cluster/compute.py
      - src/elastic_context/config.py
      - src/elastic_context/ec.py
      - src/elastic_context/errors.py
      - src/elastic_context/io.py
      - src/elastic_context/plots/figure.py
      - src/elastic_context/plots/sim.py
      - src/elastic_context/sim/dataset.py
      - src/elastic_context/sim/episode.py
      - src/elastic_context/sim/mesh.py
      - src/elastic_context/sim/records.py
      - src/elastic_context/sim/scene.py
      - src/elastic_context/sim/storage.py
    params:
      - simulate
    outs:
      # persist: finished textiles whose config hash matches are reused after an interruption
      - data/sim/episodes:
          persist: true
      - data/sim/stress_strain.png
    metrics:
      - data/sim/summary.json:
          cache: false

  load_real:
    cmd: PYTHONPATH=src python -m elastic_context.stages.load_real
    deps:
      - ${real.source_dir}
      - src/elastic_context/stages/load_real.py
      - src/elastic_context/stages/entry.py
      - src/elastic_context/config.py
      - src/elastic_context/data/real.py
      - src/elastic_context/data/real_dataset.py
      - src/elastic_context/data/real_records.py
      - src/elastic_context/ec.py
      - src/elastic_context/errors.py
      - src/elastic_context/io.py
      - src/elastic_context/plots/figure.py
      - src/elastic_context/plots/real.py
    params:
      - real
    outs:
      - data/real/dataset.h5
      - data/real/curves.png
    metrics:
      - data/real/summary.json:
          cache: false

  train_real:
    cmd: PYTHONPATH=src python -m elastic_context.stages.train_real
    deps:
      - data/real/dataset.h5
      - src/elastic_context/stages/train_real.py
      - src/elastic_context/stages/entry.py
      - src/elastic_context/cluster/certificates.py
      - src/elastic_context/cluster/dask_tls.py
      - src/elastic_context/cluster/compute.py
      - src/elastic_context/config.py
      - src/elastic_context/data/real_dataset.py
      - src/elastic_context/data/real_records.py
      - src/elastic_context/data/real_samples.py
      - src/elastic_context/ec.py
      - src/elastic_context/errors.py
      - src/elastic_context/io.py
      - src/elastic_context/models/csrc/fused.cpp
      - src/elastic_context/models/fused.py
      - src/elastic_context/models/mlp.py
      - src/elastic_context/models/real_module.py
      - src/elastic_context/plots/figure.py
      - src/elastic_context/plots/forecast.py
      - src/elastic_context/tracking/mlflow_runs.py
      - src/elastic_context/tracking/machine.py
      - src/elastic_context/training/batches.py
      - src/elastic_context/training/epoch_loop.py
      - src/elastic_context/training/progress.py
      - src/elastic_context/training/real.py
      - src/elastic_context/training/records.py
      - src/elastic_context/training/stage_runs.py
    params:
      - real.n_ec_max
      - train_real.splits
      - train_real.models
      - train_real.n_ec
      - train_real.seeds
      - train_real.stretch_seeds
      - train_real.hidden
      - train_real.epochs
      - train_real.lr
      - train_real.batch_size
      - train_real.stitch_folds
      - train_real.stretch_test_textiles
      - train_real.ec_curve_tail
      - train_real.ec_curve_beyond
      - train_real.ec_curve_fade_width
      - train_real.calibration_folds
      - train_real.calibration_contexts
      - train_real.calibrated_splits
      - train_real.calibrated_n_ec
      - train_real.threads
      - train_real.accelerator
    outs:
      - data/models/real:  # per run: <split>/<model>/<n_ec>/<seed>.pt and _forecast.png
          persist: true
      # per run, per test textile and the split: read by the report, kept out of `metrics:` (README)
      - results/train_real:
          cache: false
          persist: true
      # per run, the experiment, name and inputs key that name its MLflow run (no id: the same inputs, the same bytes)
      - results/mlflow_runs/train_real:
          cache: false
          persist: true
    metrics:
      - metrics/train_real:  # per run: <split>/<model>/<n_ec>/<seed>.json
          cache: false
          persist: true

  train_sim:
    cmd: PYTHONPATH=src python -m elastic_context.stages.train_sim
    deps:
      - data/sim/episodes
      - src/elastic_context/stages/train_sim.py
      - src/elastic_context/stages/entry.py
      - src/elastic_context/cluster/certificates.py
      - src/elastic_context/cluster/dask_tls.py
      - src/elastic_context/cluster/compute.py
      - src/elastic_context/config.py
      - src/elastic_context/data/sim_graphs.py
      - src/elastic_context/stats/describe.py
      - src/elastic_context/errors.py
      - src/elastic_context/io.py
      - src/elastic_context/models/csrc/fused.cpp
      - src/elastic_context/models/fused.py
      - src/elastic_context/models/gnn.py
      - src/elastic_context/models/graph_inputs.py
      - src/elastic_context/models/mlp.py
      - src/elastic_context/models/sim_module.py
      - src/elastic_context/plots/figure.py
      - src/elastic_context/plots/forecast.py
      - src/elastic_context/sim/mesh.py
      - src/elastic_context/sim/records.py
      - src/elastic_context/sim/storage.py
      - src/elastic_context/tracking/mlflow_runs.py
      - src/elastic_context/tracking/machine.py
      - src/elastic_context/training/batches.py
      - src/elastic_context/training/flat_parameters.py
      - src/elastic_context/training/progress.py
      - src/elastic_context/training/records.py
      - src/elastic_context/training/sim.py
      - src/elastic_context/training/stage_runs.py
    params:
      - simulate.a_max_m
      - train_sim.variants
      - train_sim.seeds
      - train_sim.epochs
      - train_sim.lr
      - train_sim.batch_size
      - train_sim.hidden
      - train_sim.message_steps
      - train_sim.folds
      - train_sim.val_textiles
      - train_sim.position_weight
      - train_sim.force_weight
      - train_sim.position_noise_m
      - train_sim.selection
      - train_sim.val_rollout_every
      - train_sim.threads
      - train_sim.accelerator
    outs:
      - data/models/sim:  # per run: <variant>/<seed>.pt and _forecast.png
          persist: true
      - results/train_sim:  # per run: <variant>/<seed>.json
          cache: false
          persist: true
      - results/mlflow_runs/train_sim:
          cache: false
          persist: true
    metrics:
      - metrics/train_sim:  # per run: <variant>/<seed>.json
          cache: false
          persist: true
    plots:
      - results/train_sim_forecasts:  # per run: <variant>/<seed>.csv
          cache: false
          persist: true
          x: displacement_m
          y: predicted_force_n
          title: Rollout force [N] vs gripper displacement [m] (test textiles one after another)

  # every trained run's weights as its MLflow LoggedModel, and one summary run per variant
  # (registry/; docs/experiments.md). Nothing is registered here: `elastic-context promote` does that.
  log_models:
    cmd: PYTHONPATH=src python -m elastic_context.stages.log_models
    deps:
      - data/models/real
      - data/models/sim
      - data/real/dataset.h5  # the input examples: one of each run's test textiles
      - data/sim/episodes
      - results/mlflow_runs  # each run's record: which MLflow run is its
      - results/train_real  # each run's per-textile test scores, for the summaries
      - results/train_sim
      - src/elastic_context/config.py
      - src/elastic_context/data/real_dataset.py
      - src/elastic_context/data/real_records.py
      - src/elastic_context/data/real_samples.py
      - src/elastic_context/data/sim_graphs.py
      - src/elastic_context/stats/describe.py
      - src/elastic_context/ec.py
      - src/elastic_context/errors.py
      - src/elastic_context/io.py
      - src/elastic_context/models/csrc/fused.cpp
      - src/elastic_context/models/fused.py
      - src/elastic_context/models/gnn.py
      - src/elastic_context/models/graph_inputs.py
      - src/elastic_context/models/mlp.py
      - src/elastic_context/models/real_module.py
      - src/elastic_context/models/sim_module.py
      - src/elastic_context/registry/forecasts.py
      - src/elastic_context/registry/logged_models.py
      - src/elastic_context/registry/real_model.py
      - src/elastic_context/registry/sim_model.py
      - src/elastic_context/registry/summaries.py
      - src/elastic_context/sim/mesh.py
      - src/elastic_context/sim/records.py
      - src/elastic_context/sim/storage.py
      - src/elastic_context/stages/entry.py
      - src/elastic_context/stages/log_models.py
      - src/elastic_context/tracking/mlflow_runs.py
      - src/elastic_context/tracking/machine.py
      - src/elastic_context/training/batches.py
      - src/elastic_context/training/epoch_loop.py
      - src/elastic_context/training/flat_parameters.py
      - src/elastic_context/training/progress.py
      - src/elastic_context/training/real.py
      - src/elastic_context/training/sim.py
      - src/elastic_context/stats/verdicts.py
    outs:
      # per run: <stage>/<run>.json, which weights (path, md5) its model holds. DVC-cached, not in git:
      # a fresh clone has a new MLflow store, and its missing output makes this stage log the models there
      - results/logged_models:
          persist: true

  pull:
    cmd: PYTHONPATH=src python -m elastic_context.stages.pull
    deps:
      - data/sim/episodes
      - data/models/sim
      - data/real/dataset.h5
      - data/models/real
      - results/train_real  # each real run's split (its training and test textiles)
      - results/mlflow_runs  # each training run's record: that MLflow run gets its share of the plans as metrics
      - src/elastic_context/stages/entry.py
      - src/elastic_context/stages/pull.py
      - src/elastic_context/config.py
      - src/elastic_context/data/real_dataset.py
      - src/elastic_context/data/real_records.py
      - src/elastic_context/data/real_samples.py
      - src/elastic_context/data/sim_graphs.py
      - src/elastic_context/stats/describe.py
      - src/elastic_context/ec.py
      - src/elastic_context/errors.py
      - src/elastic_context/evaluation/pulling.py
      - src/elastic_context/evaluation/rollouts.py
      - src/elastic_context/io.py
      - src/elastic_context/models/csrc/fused.cpp
      - src/elastic_context/models/fused.py
      - src/elastic_context/models/gnn.py
      - src/elastic_context/models/graph_inputs.py
      - src/elastic_context/models/mlp.py
      - src/elastic_context/models/real_module.py
      - src/elastic_context/models/sim_module.py
      - src/elastic_context/planning.py
      - src/elastic_context/plots/figure.py
      - src/elastic_context/plots/pulling.py
      - src/elastic_context/reports/pulling.py
      - src/elastic_context/reports/words.py
      - src/elastic_context/sim/mesh.py
      - src/elastic_context/sim/records.py
      - src/elastic_context/sim/storage.py
      - src/elastic_context/tracking/mlflow_runs.py
      - src/elastic_context/tracking/machine.py
      - src/elastic_context/training/batches.py
      - src/elastic_context/training/epoch_loop.py
      - src/elastic_context/training/flat_parameters.py
      - src/elastic_context/training/progress.py
      - src/elastic_context/training/real.py
      - src/elastic_context/training/records.py
      - src/elastic_context/training/sim.py
      - src/elastic_context/stats/verdicts.py
    params:
      - simulate.a_max_m
      - train_sim.variants
      - train_sim.seeds
      - train_sim.folds
      - train_sim.val_textiles
      - train_real.models
      - train_real.n_ec
      - train_real.seeds
      - train_real.calibration_folds
      - train_real.calibration_contexts
      - train_real.calibrated_splits
      - train_real.calibrated_n_ec
      - train_real.stretch_test_textiles
      - pull
      - verdicts
    outs:
      - reports/pull.md:
          cache: false
      - reports/pull_detail.json  # every pull and plan (a few MB): DVC-cached, not in git
      # the verdicts the results at a glance state (its sim and real pulling rows)
      - reports/pull_headline.json:
          cache: false
      - reports/figures/pull_violation_efficiency.png:
          cache: false
    metrics:
      - reports/pull.json:
          cache: false

  # the real-world force models trained on the simulated stretches, tested on the real textiles against the
  # real-trained runs, and the reverse (reports/sim_to_real.md): 60 runs of about 1 s
  sim_to_real:
    cmd: PYTHONPATH=src python -m elastic_context.stages.sim_to_real
    deps:
      - data/sim/episodes
      - data/real/dataset.h5
      - data/models/real
      - results/train_real  # the real-trained runs' per-textile errors
      - src/elastic_context/config.py
      - src/elastic_context/data/real_dataset.py
      - src/elastic_context/data/real_records.py
      - src/elastic_context/data/real_samples.py
      - src/elastic_context/data/sim_graphs.py
      - src/elastic_context/data/sim_stretch.py
      - src/elastic_context/stats/describe.py
      - src/elastic_context/ec.py
      - src/elastic_context/errors.py
      - src/elastic_context/io.py
      - src/elastic_context/tracking/machine.py
      - src/elastic_context/models/csrc/fused.cpp
      - src/elastic_context/models/fused.py
      - src/elastic_context/models/graph_inputs.py
      - src/elastic_context/models/mlp.py
      - src/elastic_context/models/real_module.py
      - src/elastic_context/plots/figure.py
      - src/elastic_context/plots/real_nec.py
      - src/elastic_context/plots/sim_to_real.py
      - src/elastic_context/reports/real.py
      - src/elastic_context/reports/sim_to_real.py
      - src/elastic_context/reports/words.py
      - src/elastic_context/sim/mesh.py
      - src/elastic_context/sim/records.py
      - src/elastic_context/sim/storage.py
      - src/elastic_context/stages/entry.py
      - src/elastic_context/stages/sim_to_real.py
      - src/elastic_context/tracking/mlflow_runs.py
      - src/elastic_context/training/batches.py
      - src/elastic_context/training/epoch_loop.py
      - src/elastic_context/training/progress.py
      - src/elastic_context/training/real.py
      - src/elastic_context/training/records.py
      - src/elastic_context/training/sim_to_real.py
      - src/elastic_context/stats/verdicts.py
    params:
      - real.sigma_max
      - real.n_ec_max
      - real.n_steps
      - simulate.sigma_max_pa
      - simulate.side_m
      - simulate.area_m2
      - train_sim.folds
      - train_real.models
      - train_real.n_ec
      - train_real.seeds
      - train_real.splits
      - train_real.hidden
      - train_real.epochs
      - train_real.lr
      - train_real.batch_size
      - train_real.ec_curve_tail
      - train_real.ec_curve_beyond
      - train_real.ec_curve_fade_width
      - train_real.threads
      - train_real.accelerator
      - verdicts
    outs:
      - results/sim_to_real.json:
          cache: false
      - reports/sim_to_real.md:
          cache: false
      - reports/sim_to_real.json:
          cache: false
      - reports/figures/sim_to_real_mse_vs_nec.png:
          cache: false

  report:
    cmd: PYTHONPATH=src python -m elastic_context.stages.report
    deps:
      - results/train_real
      - results/train_sim
      - results/train_sim_forecasts
      - reports/pull.md
      - reports/pull_headline.json
      - reports/figures/pull_violation_efficiency.png
      - reports/sim_to_real.md
      - reports/sim_to_real.json
      - reports/figures/sim_to_real_mse_vs_nec.png
      - data/sim/stress_strain.png
      - data/real/curves.png
      # the studies' findings the glance shows (stages/report.py's FINDINGS)
      - studies/sim_stiffening_table1/findings.json
      - studies/sim_stiffening_to_real/findings.json
      - src/elastic_context/stages/report.py
      - src/elastic_context/stages/entry.py
      - src/elastic_context/config.py
      - src/elastic_context/stats/describe.py
      - src/elastic_context/errors.py
      - src/elastic_context/io.py
      - src/elastic_context/plots/figure.py
      - src/elastic_context/plots/real_nec.py
      - src/elastic_context/plots/table1.py
      - src/elastic_context/reports/glance.py
      - src/elastic_context/reports/html.py
      - src/elastic_context/reports/real.py
      - src/elastic_context/reports/sim.py
      - src/elastic_context/stats/comparisons.py
      - src/elastic_context/reports/words.py
      - src/elastic_context/training/records.py
      - src/elastic_context/tracking/mlflow_runs.py
      - src/elastic_context/tracking/machine.py
      - src/elastic_context/stats/verdicts.py
    params:
      - report
      # which runs make up the tables (a metrics file of an earlier params set is not read)
      - simulate.n_actions
      - train_real.splits
      - train_real.models
      - train_real.n_ec
      - train_real.seeds
      - train_real.stretch_seeds
      - train_real.stitch_folds
      - train_sim.variants
      - train_sim.seeds
      - verdicts
    outs:
      - reports/index.html:
          cache: false
      # the results at a glance (README.md carries it: tools/readme_glance.py) and its rows' numbers and sources
      - reports/glance.md:
          cache: false
      - reports/glance.json:
          cache: false
      - reports/table1.md:
          cache: false
      - reports/table1_detail.json:
          cache: false
      - reports/figures/sim_forecasts.png:
          cache: false
      - reports/figures/sim_error_by_k.png:
          cache: false
      - reports/figures/table1_ratios.png:
          cache: false
      - reports/figures/fig3_sim_stress_strain.png:
          cache: false
      - reports/figures/fig6a_real_force_profiles.png:
          cache: false
      - reports/real_nec.md:
          cache: false
      - reports/real_nec_detail.json:
          cache: false
      - reports/figures/real_mse_vs_nec.png:
          cache: false
      - reports/figures/real_beyond_range.png:
          cache: false
    metrics:
      - reports/real_nec.json:
          cache: false
      - reports/table1.json:
          cache: false
    plots:
      - reports/real_nec_plot.csv:
          cache: false

# Plot definitions for `dvc plots show`: the n_EC curve of both real-world models beside the
# monotone-cubic reference (a stage-level plot takes one y column only).
plots:
  - real_mse_vs_nec:
      title: Force MSE [N²] vs n_EC on unseen real textiles
      x: n_ec
      y:
        reports/real_nec_plot.csv: [mlp_mse_mean, ec_curve_mse_mean, pchip_reference_mse_mean]
