"""Stage log_models: every trained run's weights as its one MLflow LoggedModel, and one summary run
per variant (registry/).

For each run a training stage recorded (results/mlflow_runs/<stage>/<run>.json), the run's .pt
becomes a pyfunc model from code in its MLflow run (`registry.logged_models`), with an input example
drawn from one of the run's test textiles; results/logged_models/<stage>/<run>.json records which
run (experiment, name) got a model of which weights (path, md5): no MLflow id, so the same weights
give the same record; the output is DVC-cached rather than in git, so a fresh clone, whose MLflow
store is new, logs its models again. A run whose READY model already holds these weights is kept,
so a rerun logs only what changed. Then each variant's runs get their summary run
(`registry.summaries`). Nothing is registered: `elastic-context promote` does that, deliberately.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

# first: in a stage's own process it holds the cyclic collector until the imports below are done (stages/entry.py)
from elastic_context.stages.entry import add_path_options, stage_main

from tqdm import tqdm

from elastic_context.tracking import mlflow_runs
from elastic_context.errors import TrackingError
from elastic_context.io import write_text_atomic
from elastic_context.registry import forecasts, summaries
from elastic_context.registry.logged_models import FAMILIES, Family, current_model, log_run_model, md5_of


def records_of(family: Family) -> list[Path]:
    return sorted(Path(family.records_dir).rglob("*.json"))


class Examples:
    """Each run's input example and the model's answer to it, from its first test textile."""

    def __init__(self, families: dict[str, Family]):
        self.families = families
        self.real = None
        self.sim: dict[float, object] = {}

    def real_of(self, weights: Path):
        from elastic_context.data.real_dataset import read_dataset
        from elastic_context.training.real import load_model

        if self.real is None:
            self.real = {t.sample_id: t for t in read_dataset(Path(self.families["train_real"].dataset))[0]}
        forecaster, payload = load_model(weights)
        example = forecasts.real_example(self.real[payload["test_textiles"][0]], forecaster.n_ec)
        return example, forecasts.real_forces(forecaster, example)

    def sim_of(self, weights: Path):
        from elastic_context.data.sim_graphs import load_textile
        from elastic_context.training.sim import load_model

        module, payload = load_model(weights)
        k = float(payload["test_ks"][0])
        if k not in self.sim:
            self.sim[k] = load_textile(Path(self.families["train_sim"].dataset) / f"k{k:g}.h5")
        example = forecasts.sim_example(self.sim[k], str(payload["variant"]))
        return example, forecasts.sim_forces(module, str(payload["variant"]), example)


def log_family(client, family: Family, out_dir: Path, examples: Examples) -> tuple[int, int, dict[Path, str]]:
    """(logged, kept, each record's MLflow run id) over the family's runs; records of runs no longer
    listed are removed."""
    records = records_of(family)
    listed = {out_dir / r.relative_to(family.records_dir) for r in records}
    for stale in (p for p in out_dir.rglob("*.json") if p not in listed) if out_dir.is_dir() else []:
        stale.unlink()
    digest = mlflow_runs.dvc_out_hash(family.dataset)
    logged = kept = 0
    run_ids = {}
    for record in tqdm(records, desc=f"log_models {family.stage}", unit="run", disable=None):
        entry = json.loads(record.read_text(encoding="utf-8"))
        weights = family.weights_of(record)
        run = mlflow_runs.find_run(client, entry)
        if run is None:
            raise TrackingError(f"{record}: the tracking store {mlflow_runs.tracking_uri()} holds no run "
                                f"{entry['run_name']} of inputs key {entry['inputs_key']}; retrain it: "
                                f"dvc repro --force {family.stage}")
        run_ids[record] = run.info.run_id
        md5 = md5_of(weights)
        model = current_model(client, run, md5)
        if model is None:
            example, output = (examples.real_of if family.stage == "train_real" else examples.sim_of)(weights)
            model = log_run_model(client, family, run, weights, str(weights), digest, example, output)
            logged += 1
        else:
            kept += 1
        write_text_atomic(out_dir / record.relative_to(family.records_dir), json.dumps(
            {"experiment": entry["experiment"], "run_name": entry["run_name"], "weights": str(weights),
             "weights_md5": md5}, indent=2) + "\n")
    return logged, kept, run_ids


def groups_of(family: Family, run_ids: dict[Path, str]) -> tuple[str, list[summaries.Group]]:
    """(experiment, the variants' groups) from the runs' records (their MLflow ids: `run_ids`) and
    per-textile results."""
    grouped: dict[tuple, list] = {}
    experiment = None
    for record in records_of(family):
        entry = json.loads(record.read_text(encoding="utf-8"))
        experiment = entry["experiment"]
        detail = json.loads((Path(family.results_dir) / record.relative_to(family.records_dir)).read_text(encoding="utf-8"))
        if family.stage == "train_real":
            key = (detail["split"], detail["model"], int(detail["n_ec"]))
            scores = detail["per_textile"]
        else:
            key = (detail["variant"],)
            scores = {textile: value["force_mse"] for textile, value in detail["per_textile"].items()}
        grouped.setdefault(key, []).append((run_ids[record], scores))
    groups = []
    for key, runs in sorted(grouped.items()):
        if family.stage == "train_real":
            name, tags = f"{key[0]}-{key[1]}-nec{key[2]}", {"split": key[0], "model": key[1], "n_ec": str(key[2])}
        else:
            name, tags = key[0], {"variant": key[0]}
        groups.append(summaries.Group(name, tags, tuple(runs)))
    return experiment, groups


def run(out_dir: Path, families: dict[str, Family]) -> dict[str, tuple[int, int, int]]:
    """{stage: (models logged, kept, summary runs)}."""
    done = {}
    examples = Examples(families)
    for stage, family in families.items():
        if not records_of(family):
            done[stage] = (0, 0, 0)
            continue
        client, experiment_id = mlflow_runs.open_experiment(mlflow_runs.STAGE_EXPERIMENTS[stage])
        logged, kept, run_ids = log_family(client, family, out_dir / stage, examples)
        _, groups = groups_of(family, run_ids)
        provenance = mlflow_runs.provenance_tags()
        for group in groups:
            summaries.log_summary(client, experiment_id, group, provenance)
        done[stage] = (logged, kept, len(groups))
    return done


def quiet_mlflow() -> None:
    """No per-model chatter: MLflow's INFO lines (read when mlflow is first imported, which is
    after this) and its artifact progress bars."""
    import os

    os.environ.setdefault("MLFLOW_LOGGING_LEVEL", "WARNING")
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")


def main(argv: list[str] | None = None) -> int:
    quiet_mlflow()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    paths = {"out_dir": "results/logged_models"}
    for stage, family in FAMILIES.items():
        side = stage.removeprefix("train_")
        paths.update({f"{side}_records": family.records_dir, f"{side}_models": family.weights_dir,
                      f"{side}_results": family.results_dir, f"{side}_data": family.dataset})
    add_path_options(parser, **paths)

    def work(args) -> str:
        families = {stage: replace(family, records_dir=str(getattr(args, f"{side}_records")),
                                   weights_dir=str(getattr(args, f"{side}_models")),
                                   results_dir=str(getattr(args, f"{side}_results")),
                                   dataset=str(getattr(args, f"{side}_data")))
                    for stage, family in FAMILIES.items() for side in [stage.removeprefix("train_")]}
        done = run(args.out_dir, families)
        return "log_models: " + "; ".join(f"{stage} {logged} model(s) logged, {kept} kept, {groups} summary run(s)"
                                          for stage, (logged, kept, groups) in done.items())

    return stage_main("log_models", parser, argv, work)


if __name__ == "__main__":
    sys.exit(main())
