"""Stage train_real (DVC matrix split × model × n_ec × seed): train one real-world force model, track it, write metrics.

Writes metrics/train_real/<split>/<model>/<n_ec>/<seed>.json (the declared scalars),
results/train_real/<split>/<model>/<n_ec>/<seed>.json (per test textile, splits, within and beyond
the training range), data/models/real/<split>/<model>/<n_ec>/<seed>.pt, and one MLflow run
`<split>-<model>-nec<n>-seed<s>` in experiment `real-force-forecasting`, live while it trains,
whose id results/mlflow_runs/train_real/<split>/<model>/<n_ec>/<seed>.json records.
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

from elastic_context import tracking
from elastic_context.config import REAL_MODELS, REAL_SPLITS, load_params
from elastic_context.data.real_dataset import read_dataset
from elastic_context.errors import ElasticContextError
from elastic_context.io import remove_stale_temporaries
from elastic_context.plots.forecast import plot_real_forecasts
from elastic_context.reports.runs import real_detail, real_per_textile_csv, real_scalars, write_run
from elastic_context.stages.entry import stage_main
from elastic_context.training.matrix_runs import Matrix, outcome_for
from elastic_context.training.progress import announce
from elastic_context.training.real import RealRunResult, save_model, train_and_evaluate

EXPERIMENT = tracking.STAGE_EXPERIMENTS["train_real"]
DATASET = "data/real/dataset.h5"
MATRIX_AXES = {"split": "splits", "model": "models", "n_ec": "n_ec", "seed": "seeds"}  # dvc.yaml's matrix order


SCORED = {"model": "force", "reference": "reference", "pchip_reference": "pchip_reference", "floor": "floor"}


def run_summary(result: RealRunResult) -> tuple[dict[str, float], dict[str, str], dict[str, str]]:
    """What a run logs once trained (`tracking.RunSpec.summary`): its test scores, within and beyond
    the training range, its test textiles and the arithmetic it ran on."""
    finals = {"test/force_mse": result.force_mse, "test/floor_mse": result.floor_mse}
    if result.reference_mse is not None:
        finals["test/reference_mse"] = result.reference_mse
        finals["test/pchip_reference_mse"] = result.pchip_reference_mse
    for name, label in SCORED.items():
        for side in ("within", "beyond"):
            value = result.range_scores.get(name, {}).get(f"{side}_mse")
            if value is not None:
                finals[f"test/{label}_mse_{side}"] = value
    finals["test/beyond_frames"] = result.range_scores["model"]["beyond_frames"]
    finals["train/u_max"] = result.train_range[1]
    return finals, {"test_textiles": ";".join(result.test_textiles)}, dict(result.numerics)


def run_name(split: str, model: str, n_ec: int, seed: int) -> str:
    return f"{split}-{model}-nec{n_ec}-seed{seed}"


def run_spec(item: dict, cfg, sigma_max: float, target: tracking.RunTarget) -> tracking.RunSpec:
    """The MLflow run of one matrix item, created where it trains."""
    tags = {"split": item["split"], "model": item["model"], "n_ec": str(item["n_ec"]), "seed": str(item["seed"])}
    params = {**item, "hidden": list(cfg.hidden), "epochs": cfg.epochs, "lr": cfg.lr, "batch_size": cfg.batch_size,
              "test_per_stitch": cfg.test_per_stitch, "accelerator": cfg.accelerator, "sigma_max": sigma_max,
              "stretch_test_textiles": cfg.stretch_test_textiles, "ec_curve_tail": cfg.ec_curve_tail,
              "ec_curve_beyond": cfg.ec_curve_beyond, "ec_curve_fade_width": cfg.ec_curve_fade_width}
    return target.spec(run_name(**item), tags, params, run_summary)


def run(params_path: Path, split: str, model: str, n_ec: int, seed: int, dataset: Path, metrics_dir: Path,
        model_dir: Path, results_dir: Path, runs_dir: Path | None = None) -> dict:
    # the runs' MLflow records: results/mlflow_runs/<stage>/... beside results/<stage>/...
    runs_dir = runs_dir or results_dir.parent / "mlflow_runs" / results_dir.name
    params = load_params(params_path)
    cfg = params.train_real
    if model not in REAL_MODELS:
        raise ElasticContextError(f"--model {model}: allowed {', '.join(REAL_MODELS)}")
    if split not in REAL_SPLITS:
        raise ElasticContextError(f"--split {split}: allowed {', '.join(REAL_SPLITS)}")
    if not 0 <= n_ec <= params.real.n_ec_max:
        raise ElasticContextError(f"--n-ec {n_ec}: allowed 0..{params.real.n_ec_max} (real.n_ec_max)")
    client, experiment_id = tracking.open_experiment(EXPERIMENT)  # fail before training if unreachable
    run_dir = Path(split) / model / str(n_ec)
    remove_stale_temporaries(metrics_dir / run_dir, model_dir / run_dir, results_dir / run_dir, runs_dir / run_dir)
    # a progress line only: no output reads the lists
    announce("train_real", (split, model, n_ec, seed), cfg.splits, cfg.models, cfg.n_ec, cfg.seeds)
    textiles, meta = read_dataset(dataset)
    matrix = Matrix.of("train_real", cfg, MATRIX_AXES, dataset)
    target = tracking.RunTarget.of(experiment_id, {DATASET: tracking.dvc_out_hash(DATASET)})
    task = partial(train_and_evaluate, sigma_max=float(meta["sigma_max"]), cfg=cfg)
    outcome = outcome_for(matrix, {"split": split, "model": model, "n_ec": n_ec, "seed": seed}, task, textiles,
                          threads=cfg.threads, workers=cfg.workers,
                          spec_for=partial(run_spec, cfg=cfg, sigma_max=meta["sigma_max"], target=target))
    result = outcome.result

    figure = model_dir / run_dir / f"{seed}_forecast.png"
    plot_real_forecasts(figure, result)
    tracking.log_artifacts(client, outcome.run_id, [figure], {"per_textile.csv": real_per_textile_csv(result)})
    payload = real_detail(result)
    save_model(model_dir / run_dir / f"{seed}.pt", result, cfg)
    write_run(metrics_dir / run_dir / f"{seed}.json", real_scalars(payload), results_dir / run_dir / f"{seed}.json",
              payload, runs_dir / run_dir / f"{seed}.json",
              {"run_id": outcome.run_id, "experiment": EXPERIMENT, "run_name": run_name(split, model, n_ec, seed)})
    return payload


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=REAL_SPLITS, required=True)
    parser.add_argument("--model", choices=REAL_MODELS, required=True)
    parser.add_argument("--n-ec", type=int, required=True)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--dataset", type=Path, default=Path(DATASET))
    parser.add_argument("--metrics-dir", type=Path, default=Path("metrics/train_real"))
    parser.add_argument("--model-dir", type=Path, default=Path("data/models/real"))
    parser.add_argument("--results-dir", type=Path, default=Path("results/train_real"))
    parser.add_argument("--runs-dir", type=Path, default=Path("results/mlflow_runs/train_real"))

    def work(args) -> str:
        payload = run(args.params, args.split, args.model, args.n_ec, args.seed, args.dataset, args.metrics_dir, args.model_dir,
                      args.results_dir, args.runs_dir)
        reference = "—" if payload["reference_mse"] is None else f"{payload['reference_mse']:.2f}"
        pchip = "—" if payload["pchip_reference_mse"] is None else f"{payload['pchip_reference_mse']:.2f}"
        beyond = payload["range_scores"]["model"]
        extent = ("no test frame beyond the training range" if beyond["beyond_mse"] is None else
                  f"{beyond['beyond_frames']} test frames beyond the training range, MSE there {beyond['beyond_mse']:.2f}")
        return (f"train_real {args.split} {args.model} n_ec={args.n_ec} seed={args.seed}: force MSE "
                f"{payload['force_mse']:.2f} N² (EC references: linear {reference}, monotone cubic {pchip}; floor "
                f"{payload['floor_mse']:.2f}); {extent}")

    return stage_main("train_real", parser, argv, work)


if __name__ == "__main__":
    sys.exit(main())
