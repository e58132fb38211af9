"""Stage train_real: train every (split, model, n_ec, seed) real-world force model the params list,
track each, write its files; runs whose inputs are unchanged are kept (training/stage_runs.py).

Per run: metrics/train_real/<split>/<model>/<n_ec>/<seed>.json (the declared scalars),
results/train_real/<split>/<model>/<n_ec>/<seed>.json (per test textile, splits, within and beyond
the training range), data/models/real/<split>/<model>/<n_ec>/<seed>.pt with its forecast figure,
and one MLflow run `<split>-<model>-nec<n>-seed<s>` in experiment `real-force-forecasting`, live
while it trains, whose id and inputs key results/mlflow_runs/train_real/<split>/<model>/<n_ec>/
<seed>.json records.
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

# first: in a stage's own process it holds the cyclic collector until the imports below are done (stages/entry.py)
from elastic_context.stages.entry import add_path_options, stage_main

from tqdm import tqdm

from elastic_context.tracking import mlflow_runs
from elastic_context.config import load_params
from elastic_context.data.real_dataset import read_dataset
from elastic_context.plots.forecast import plot_real_forecasts
from elastic_context.training.records import real_detail, real_per_textile_csv, real_scalars, write_run
from elastic_context.training import stage_runs
from elastic_context.training.real import RealRunResult, save_model, train_and_evaluate

EXPERIMENT = mlflow_runs.STAGE_EXPERIMENTS["train_real"]
DATASET = "data/real/dataset.h5"
AXES = {"split": "train_real.splits", "model": "train_real.models", "n_ec": "train_real.n_ec",
        "seed": "train_real.seeds"}
CALIBRATION = ("train_real.calibration_folds", "train_real.calibration_contexts", "train_real.calibrated_splits",
               "train_real.calibrated_n_ec")


def calibration_of(cfg) -> stage_runs.Derived:
    """Each run's inner folds (0: not calibrated) and calibration contexts, so that an edit of the
    calibration retrains only the calibrated runs, and one of which runs are calibrated only the
    runs it adds or removes."""
    def settings(item: dict) -> dict:
        folds = cfg.inner_folds(item["split"], item["n_ec"])
        return {"calibration_folds": folds, "calibration_contexts": cfg.calibration_contexts if folds else "first"}

    return stage_runs.Derived(CALIBRATION, settings)


SCORED = {"model": "force", "reference": "reference", "pchip_reference": "pchip_reference", "floor": "floor"}


def run_summary(result: RealRunResult) -> tuple[dict[str, float], dict[str, str], dict[str, str]]:
    """What a run logs once trained (`mlflow_runs.RunSpec.summary`): its test scores, within and beyond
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
    if result.calibration_folds:
        finals["calibration/pulls"] = len(result.calibration)
    return finals, {"test_textiles": ";".join(result.test_textiles)}, dict(result.numerics)


def run_name(split: str, model: str, n_ec: int, seed: int, **_settings) -> str:
    return f"{split}-{model}-nec{n_ec}-seed{seed}"


def run_spec(item: dict, cfg, sigma_max: float, target: mlflow_runs.RunTarget) -> mlflow_runs.RunSpec:
    """The MLflow run of one item, created where it trains."""
    tags = {"split": item["split"], "model": item["model"], "n_ec": str(item["n_ec"]), "seed": str(item["seed"])}
    params = {**item, "hidden": list(cfg.hidden), "epochs": cfg.epochs, "lr": cfg.lr, "batch_size": cfg.batch_size,
              "stitch_folds": cfg.stitch_folds, "accelerator": cfg.accelerator, "sigma_max": sigma_max,
              "stretch_test_textiles": cfg.stretch_test_textiles, "ec_curve_tail": cfg.ec_curve_tail,
              "ec_curve_beyond": cfg.ec_curve_beyond, "ec_curve_fade_width": cfg.ec_curve_fade_width}
    return target.spec(run_name(**item), tags, params, run_summary)


class Layout:
    """Where each run's files go, under the stage's four output folders."""

    def __init__(self, metrics_dir: Path, model_dir: Path, results_dir: Path, runs_dir: Path):
        self.metrics_dir, self.model_dir, self.results_dir, self.runs_dir = metrics_dir, model_dir, results_dir, runs_dir

    def folders(self) -> list[Path]:
        return [self.metrics_dir, self.model_dir, self.results_dir, self.runs_dir]

    @staticmethod
    def _run(item: dict) -> Path:
        return Path(item["split"]) / item["model"] / str(item["n_ec"])

    def record(self, item: dict) -> Path:
        return self.runs_dir / self._run(item) / f"{item['seed']}.json"

    def files(self, item: dict) -> list[Path]:
        """Every file of the run, its record last."""
        run, seed = self._run(item), item["seed"]
        return [self.model_dir / run / f"{seed}.pt", self.model_dir / run / f"{seed}_forecast.png",
                self.results_dir / run / f"{seed}.json", self.metrics_dir / run / f"{seed}.json", self.record(item)]


def summary_line(payload: dict) -> str:
    reference = "—" if payload["reference_mse"] is None else f"{payload['reference_mse']:.2f}"
    pchip = "—" if payload["pchip_reference_mse"] is None else f"{payload['pchip_reference_mse']:.2f}"
    beyond = payload["range_scores"]["model"]
    extent = ("no test frame beyond the training range" if beyond["beyond_mse"] is None else
              f"{beyond['beyond_frames']} test frames beyond the training range, MSE there {beyond['beyond_mse']:.2f}")
    return (f"train_real {payload['split']} {payload['model']} n_ec={payload['n_ec']} seed={payload['seed']}: force MSE "
            f"{payload['force_mse']:.2f} N² (EC references: linear {reference}, monotone cubic {pchip}; floor "
            f"{payload['floor_mse']:.2f}); {extent}")


def write_outputs(item: dict, outcome: stage_runs.Outcome, layout: Layout, cfg, client, key: str) -> None:
    result = outcome.result
    model, figure, detail, metrics, record = layout.files(item)
    plot_real_forecasts(figure, result)
    mlflow_runs.log_artifacts(client, outcome.run_id, [figure], {"per_textile.csv": real_per_textile_csv(result)})
    payload = real_detail(result)
    save_model(model, result, cfg)
    write_run(metrics, real_scalars(payload), detail, payload, record,
              client, outcome.run_id, EXPERIMENT, run_name(**item), key)
    tqdm.write(summary_line(payload), file=sys.stderr)


def run(params_path: Path, dataset: Path, layout: Layout) -> dict:
    """Train the stale runs; {"trained": [...items], "kept": count}."""
    params = load_params(params_path)
    cfg = params.train_real
    client, experiment_id = mlflow_runs.open_experiment(EXPERIMENT)  # fail before training if unreachable
    runs, todo = stage_runs.prepare("train_real", params, AXES, dataset, layout, derived=calibration_of(cfg),
                                    keep=stage_runs.Selection(("train_real.stretch_seeds",),
                                                              lambda item: item["seed"] in cfg.seeds_of(item["split"])))
    if todo:
        textiles, meta = read_dataset(dataset)
        target = mlflow_runs.RunTarget.of(experiment_id, {DATASET: mlflow_runs.dvc_out_hash(DATASET)})
        task = partial(train_and_evaluate, sigma_max=float(meta["sigma_max"]), cfg=cfg)
        finish = lambda item, outcome: write_outputs(item, outcome, layout, cfg, client, runs.key(item))  # noqa: E731
        stage_runs.train("train_real", todo, task, textiles, cfg.threads, cfg.workers, finish,
                         spec_for=partial(run_spec, cfg=cfg, sigma_max=meta["sigma_max"], target=target))
    return {"trained": todo, "kept": len(runs.items) - len(todo)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_path_options(parser, params="params.yaml", dataset=DATASET, metrics_dir="metrics/train_real",
                     model_dir="data/models/real", results_dir="results/train_real",
                     runs_dir="results/mlflow_runs/train_real")

    def work(args) -> str:
        done = run(args.params, args.dataset, Layout(args.metrics_dir, args.model_dir, args.results_dir, args.runs_dir))
        return (f"train_real: {len(done['trained'])} run(s) trained, {done['kept']} kept → {args.metrics_dir}/, "
                f"{args.results_dir}/, {args.model_dir}/")

    return stage_main("train_real", parser, argv, work)


if __name__ == "__main__":
    sys.exit(main())
