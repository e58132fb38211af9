"""Stage train_sim (DVC matrix variant × seed): train the EC-GNN, roll it out, track it, write metrics.

Writes metrics/train_sim/<variant>/<seed>.json (the declared scalars), results/train_sim/<variant>/
<seed>.json (per test textile, splits) and <seed>_forecast.csv (the rollouts),
data/models/sim/<variant>/<seed>.pt (weights of the
best validation epoch, normalisers included) and one MLflow run `<variant>-seed<s>` in experiment
`sim-force-forecasting`, live while it trains, whose id results/mlflow_runs/train_sim/<variant>/
<seed>.json records.
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

from elastic_context import tracking
from elastic_context.config import load_params, variant_n_ec
from elastic_context.data.sim_graphs import load_textiles
from elastic_context.errors import ConfigError
from elastic_context.io import remove_stale_temporaries, write_text_atomic
from elastic_context.plots.forecast import plot_sim_forecasts
from elastic_context.reports.runs import sim_detail, sim_forecast_csv, sim_per_textile_csv, sim_scalars, write_run
from elastic_context.stages.entry import stage_main
from elastic_context.training.matrix_runs import Matrix, outcome_for
from elastic_context.training.progress import announce
from elastic_context.training.sim import SimRunResult, save_model, train_and_evaluate

EXPERIMENT = tracking.STAGE_EXPERIMENTS["train_sim"]
EPISODES = "data/sim/episodes"


def run_summary(result: SimRunResult) -> tuple[dict[str, float], dict[str, str], dict[str, str]]:
    """What a run logs once trained (`tracking.RunSpec.summary`): its test scores, its splits, the
    epoch it kept and the arithmetic it ran on."""
    finals = {f"test/{name}": value for name, value in result.aggregate().items()}
    params = {"test_ks": ";".join(f"{k:g}" for k in result.test_ks), "val_ks": ";".join(f"{k:g}" for k in result.val_ks),
              "best_epoch": result.best_epoch}
    return {**finals, "test/one_step_force_mse": result.one_step_force_mse}, params, dict(result.numerics)


def run_name(variant: str, seed: int) -> str:
    return f"{variant}-seed{seed}"


def run_spec(item: dict, cfg, target: tracking.RunTarget) -> tracking.RunSpec:
    """The MLflow run of one matrix item, created where it trains."""
    n_ec = variant_n_ec(item["variant"])
    params = {**{k: getattr(cfg, k) for k in ("epochs", "lr", "batch_size", "hidden", "message_steps", "folds",
                                              "val_textiles", "position_weight", "force_weight", "position_noise_m",
                                              "selection", "val_rollout_every", "threads", "accelerator")},
              "variant": item["variant"], "n_ec": n_ec if n_ec is not None else 0, "seed": item["seed"],
              "dataset_dvc_md5": target.datasets[EPISODES]}
    return target.spec(run_name(**item), {"variant": item["variant"], "seed": str(item["seed"])},
                       params, run_summary)


def run(params_path: Path, variant: str, seed: int, episodes: Path, metrics_dir: Path, model_dir: Path,
        results_dir: Path, runs_dir: Path | None = None) -> dict:
    # the runs' MLflow records: results/mlflow_runs/<stage>/... beside results/<stage>/...
    runs_dir = runs_dir or results_dir.parent / "mlflow_runs" / results_dir.name
    params = load_params(params_path)
    cfg = params.train_sim
    try:
        variant_n_ec(variant)
    except ConfigError as error:
        raise ConfigError(f"--variant: {error}") from None
    client, experiment_id = tracking.open_experiment(EXPERIMENT)  # fail before training if unreachable
    remove_stale_temporaries(metrics_dir / variant, model_dir / variant, results_dir / variant, runs_dir / variant)
    announce("train_sim", (variant, seed), cfg.variants, cfg.seeds)  # a progress line only: no output reads the lists
    textiles = load_textiles(episodes)
    matrix = Matrix.of("train_sim", cfg, {"variant": "variants", "seed": "seeds"}, episodes)
    target = tracking.RunTarget.of(experiment_id, {EPISODES: tracking.dvc_out_hash(EPISODES)})  # parses dvc.lock once
    outcome = outcome_for(matrix, {"variant": variant, "seed": seed}, partial(train_and_evaluate, cfg=cfg), textiles,
                          cfg.threads, cfg.workers, spec_for=partial(run_spec, cfg=cfg, target=target))
    result = outcome.result

    out = model_dir / variant
    checkpoint, figure = out / f"{seed}.pt", out / f"{seed}_forecast.png"
    plot_sim_forecasts(figure, result, params.simulate.a_max_m)
    save_model(checkpoint, result, cfg)
    tracking.log_artifacts(client, outcome.run_id, [figure, checkpoint], {"per_textile.csv": sim_per_textile_csv(result)})
    payload = sim_detail(result)
    write_text_atomic(results_dir / variant / f"{seed}_forecast.csv", sim_forecast_csv(result, params.simulate.a_max_m))
    write_run(metrics_dir / variant / f"{seed}.json", sim_scalars(payload), results_dir / variant / f"{seed}.json", payload,
              runs_dir / variant / f"{seed}.json",
              {"run_id": outcome.run_id, "experiment": EXPERIMENT, "run_name": run_name(variant, seed)})
    return payload


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", required=True)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--episodes", type=Path, default=Path(EPISODES))
    parser.add_argument("--metrics-dir", type=Path, default=Path("metrics/train_sim"))
    parser.add_argument("--model-dir", type=Path, default=Path("data/models/sim"))
    parser.add_argument("--results-dir", type=Path, default=Path("results/train_sim"))
    parser.add_argument("--runs-dir", type=Path, default=Path("results/mlflow_runs/train_sim"))

    def work(args) -> str:
        payload = run(args.params, args.variant, args.seed, args.episodes, args.metrics_dir, args.model_dir,
                      args.results_dir, args.runs_dir)
        return (f"train_sim {args.variant} seed={args.seed}: rollout force MSE {payload['force_mse_mean']:.3f} ± "
                f"{payload['force_mse_std']:.3f} N², graph MSE {payload['graph_mse_mean']:.2e} m²")

    return stage_main("train_sim", parser, argv, work)


if __name__ == "__main__":
    sys.exit(main())
