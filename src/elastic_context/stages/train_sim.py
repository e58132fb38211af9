"""Stage train_sim: train the EC-GNN of every (variant, seed) run the params list, roll each out,
track it, write its files; runs whose inputs are unchanged are kept (training/stage_runs.py).

Per run: metrics/train_sim/<variant>/<seed>.json (the declared scalars), results/train_sim/<variant>/
<seed>.json (per test textile, splits), results/train_sim_forecasts/<variant>/<seed>.csv (the
rollouts), data/models/sim/<variant>/<seed>.pt (weights of the best validation epoch, normalisers
included) with its forecast figure, and one MLflow run `<variant>-seed<s>` in experiment
`sim-force-forecasting`, live while it trains, whose id and inputs key
results/mlflow_runs/train_sim/<variant>/<seed>.json records.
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
from elastic_context.config import load_params, variant_n_ec
from elastic_context.data.sim_graphs import load_textiles
from elastic_context.io import write_text_atomic
from elastic_context.plots.forecast import plot_sim_forecasts
from elastic_context.training.records import sim_detail, sim_forecast_csv, sim_per_textile_csv, sim_scalars, write_run
from elastic_context.training import stage_runs
from elastic_context.training.sim import SimRunResult, save_model, train_and_evaluate

EXPERIMENT = mlflow_runs.STAGE_EXPERIMENTS["train_sim"]
EPISODES = "data/sim/episodes"
AXES = {"variant": "train_sim.variants", "seed": "train_sim.seeds"}


def run_summary(result: SimRunResult) -> tuple[dict[str, float], dict[str, str], dict[str, str]]:
    """What a run logs once trained (`mlflow_runs.RunSpec.summary`): its test scores, its splits, the
    epoch it kept and the arithmetic it ran on."""
    finals = {f"test/{name}": value for name, value in result.aggregate().items()}
    params = {"test_ks": ";".join(f"{k:g}" for k in result.test_ks), "val_ks": ";".join(f"{k:g}" for k in result.val_ks),
              "best_epoch": result.best_epoch}
    return {**finals, "test/one_step_force_mse": result.one_step_force_mse}, params, dict(result.numerics)


def run_name(variant: str, seed: int) -> str:
    return f"{variant}-seed{seed}"


def run_spec(item: dict, cfg, target: mlflow_runs.RunTarget) -> mlflow_runs.RunSpec:
    """The MLflow run of one item, created where it trains."""
    n_ec = variant_n_ec(item["variant"])
    params = {**{k: getattr(cfg, k) for k in ("epochs", "lr", "batch_size", "hidden", "message_steps", "folds",
                                              "val_textiles", "position_weight", "force_weight", "position_noise_m",
                                              "selection", "val_rollout_every", "threads", "accelerator")},
              "variant": item["variant"], "n_ec": n_ec if n_ec is not None else 0, "seed": item["seed"],
              "dataset_dvc_md5": target.datasets[EPISODES]}
    return target.spec(run_name(**item), {"variant": item["variant"], "seed": str(item["seed"])},
                       params, run_summary)


class Layout:
    """Where each run's files go, under the stage's five output folders."""

    def __init__(self, metrics_dir: Path, model_dir: Path, results_dir: Path, forecasts_dir: Path, runs_dir: Path):
        self.metrics_dir, self.model_dir, self.results_dir = metrics_dir, model_dir, results_dir
        self.forecasts_dir, self.runs_dir = forecasts_dir, runs_dir

    def folders(self) -> list[Path]:
        return [self.metrics_dir, self.model_dir, self.results_dir, self.forecasts_dir, self.runs_dir]

    def record(self, item: dict) -> Path:
        return self.runs_dir / item["variant"] / f"{item['seed']}.json"

    def files(self, item: dict) -> list[Path]:
        """Every file of the run, its record last."""
        variant, seed = item["variant"], item["seed"]
        return [self.model_dir / variant / f"{seed}.pt", self.model_dir / variant / f"{seed}_forecast.png",
                self.forecasts_dir / variant / f"{seed}.csv", self.results_dir / variant / f"{seed}.json",
                self.metrics_dir / variant / f"{seed}.json", self.record(item)]


def write_outputs(item: dict, outcome: stage_runs.Outcome, layout: Layout, cfg, a_max_m: float, client, key: str) -> None:
    result = outcome.result
    checkpoint, figure, forecasts, detail, metrics, record = layout.files(item)
    plot_sim_forecasts(figure, result, a_max_m)
    save_model(checkpoint, result, cfg)
    mlflow_runs.log_artifacts(client, outcome.run_id, [figure, checkpoint], {"per_textile.csv": sim_per_textile_csv(result)})
    payload = sim_detail(result)
    write_text_atomic(forecasts, sim_forecast_csv(result, a_max_m))
    write_run(metrics, sim_scalars(payload), detail, payload, record,
              client, outcome.run_id, EXPERIMENT, run_name(**item), key)
    tqdm.write(f"train_sim {item['variant']} seed={item['seed']}: rollout force MSE {payload['force_mse_mean']:.3f} ± "
               f"{payload['force_mse_std']:.3f} N², graph MSE {payload['graph_mse_mean']:.2e} m²", file=sys.stderr)


def run(params_path: Path, episodes: Path, layout: Layout) -> dict:
    """Train the stale runs; {"trained": [...items], "kept": count}."""
    params = load_params(params_path)
    cfg = params.train_sim
    client, experiment_id = mlflow_runs.open_experiment(EXPERIMENT)  # fail before training if unreachable
    runs, todo = stage_runs.prepare("train_sim", params, AXES, episodes, layout)
    if todo:
        textiles = load_textiles(episodes)
        target = mlflow_runs.RunTarget.of(experiment_id, {EPISODES: mlflow_runs.dvc_out_hash(EPISODES)})  # parses dvc.lock once
        finish = lambda item, outcome: write_outputs(item, outcome, layout, cfg, params.simulate.a_max_m,  # noqa: E731
                                                     client, runs.key(item))
        stage_runs.train("train_sim", todo, partial(train_and_evaluate, cfg=cfg), textiles, cfg.threads, cfg.workers,
                         finish, spec_for=partial(run_spec, cfg=cfg, target=target))
    return {"trained": todo, "kept": len(runs.items) - len(todo)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_path_options(parser, params="params.yaml", episodes=EPISODES, metrics_dir="metrics/train_sim",
                     model_dir="data/models/sim", results_dir="results/train_sim",
                     forecasts_dir="results/train_sim_forecasts", runs_dir="results/mlflow_runs/train_sim")

    def work(args) -> str:
        layout = Layout(args.metrics_dir, args.model_dir, args.results_dir, args.forecasts_dir, args.runs_dir)
        done = run(args.params, args.episodes, layout)
        return (f"train_sim: {len(done['trained'])} run(s) trained, {done['kept']} kept → {args.metrics_dir}/, "
                f"{args.results_dir}/, {args.model_dir}/")

    return stage_main("train_sim", parser, argv, work)


if __name__ == "__main__":
    sys.exit(main())
