"""A trained run's weights as its one MLflow LoggedModel (MLflow 3: the experiment's Models tab).

Each model is a pyfunc *model from code* (`real_model.py`, `sim_model.py`): its artifact `weights`
is the run's DVC-tracked .pt, byte for byte (tag `weights_md5` is its md5, as DVC's manifest
records it), loaded by the project's own loader with `weights_only=True`. It carries a signature
and an input example (`forecasts`), the run's tags (split, model or variant, n_EC, seed, git
commit), the DVC path of its weights, and the run's final metrics (the `test/…` ones) linked to it,
each with the dataset it was measured on: the DVC path of the data and dvc.lock's md5 of it.

A run has exactly one READY model: logging again (new weights, or a model that failed half-way)
deletes the run's other models.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

MODEL_TAGS = ("split", "model", "variant", "n_ec", "seed", "git_commit")
FINAL_PREFIX = "test/"  # the run's final metrics, logged when it ended: the ones linked to its model
REQUIREMENTS = ("torch", "pytorch-lightning", "torch-geometric", "mlflow", "numpy", "pandas", "scipy", "h5py")


@dataclass(frozen=True)
class Family:
    """Where one training stage keeps what its logged models are made of."""

    stage: str  # train_real, train_sim
    code: Path  # the model-from-code file
    weights_dir: str  # the DVC output of the weights: <run>.pt
    records_dir: str  # the runs' records (training/records.py): <run>.json, naming the MLflow run
    results_dir: str  # the runs' results: <run>.json, with their per-textile test scores
    dataset: str  # the DVC path of the data the runs were trained and tested on

    def weights_of(self, record: Path) -> Path:
        return Path(self.weights_dir) / record.relative_to(self.records_dir).with_suffix(".pt")


HERE = Path(__file__).parent
FAMILIES = {
    "train_real": Family("train_real", HERE / "real_model.py", "data/models/real", "results/mlflow_runs/train_real",
                         "results/train_real", "data/real/dataset.h5"),
    "train_sim": Family("train_sim", HERE / "sim_model.py", "data/models/sim", "results/mlflow_runs/train_sim",
                        "results/train_sim", "data/sim/episodes"),
}


def md5_of(path: Path) -> str:
    digest = hashlib.md5()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def requirements() -> list[str]:
    """The pinned packages the model loads with (requirements.lock's versions, as installed); the
    project itself (`elastic-context`) must be installed where the model is loaded or served."""
    pinned = []
    for package in REQUIREMENTS:
        try:
            pinned.append(f"{package}=={metadata.version(package)}")
        except metadata.PackageNotFoundError:
            continue
    return pinned


def final_metrics(run) -> dict[str, float]:
    return {key: value for key, value in run.data.metrics.items() if key.startswith(FINAL_PREFIX)}


def log_run_model(client, family: Family, run, weights: Path, weights_path: str, dataset_digest: str,
                  example: Any, output: Any) -> Any:
    """Log `weights` (its DVC path `weights_path`) as run `run`'s LoggedModel, READY, linked to the
    run as its output and to its final metrics; the run's other models are deleted. `example` is
    an input and `output` the model's answer to it (the signature is read from both)."""
    import mlflow
    from mlflow.entities import LoggedModelOutput, LoggedModelStatus, Metric
    from mlflow.models import Model, infer_signature

    run_id = run.info.run_id
    tags = {key: run.data.tags[key] for key in MODEL_TAGS if key in run.data.tags}
    if "n_ec" not in tags and "n_ec" in run.data.params:  # train_sim's runs hold it as a param (0: no EC)
        tags["n_ec"] = run.data.params["n_ec"]
    tags.update(stage=family.stage, weights=weights_path, weights_md5=md5_of(weights), dataset=family.dataset,
                dataset_digest=dataset_digest)
    model = client.create_logged_model(run.info.experiment_id, name=run.info.run_name, source_run_id=run_id,
                                       tags=tags, model_type=family.stage)
    try:
        with tempfile.TemporaryDirectory() as scratch:
            local = Path(scratch) / "model"
            mlflow.pyfunc.save_model(
                path=str(local), python_model=str(family.code), artifacts={"weights": str(weights)},
                signature=infer_signature(example, output), input_example=example, pip_requirements=requirements(),
                mlflow_model=Model(artifact_path=model.artifact_location, model_uuid=model.model_id, run_id=run_id,
                                   model_id=model.model_id))
            client.log_model_artifacts(model.model_id, str(local))
        client.finalize_logged_model(model.model_id, LoggedModelStatus.READY)
    except BaseException:
        client.finalize_logged_model(model.model_id, LoggedModelStatus.FAILED)
        raise
    client.log_outputs(run_id, [LoggedModelOutput(model.model_id, step=0)])
    # the same rows the run logged when it ended (so the run's history gains none), now with the model
    client.log_batch(run_id, metrics=[Metric(key, value, run.info.end_time, 0, model_id=model.model_id,
                                             dataset_name=family.dataset, dataset_digest=dataset_digest, run_id=run_id)
                                      for key, value in sorted(final_metrics(run).items())])
    for other in models_of(client, run):
        if other.model_id != model.model_id:
            client.delete_logged_model(other.model_id)
    return client.get_logged_model(model.model_id)


def models_of(client, run) -> list:
    """The logged models whose source is run `run`."""
    return list(client.search_logged_models([run.info.experiment_id],
                                            filter_string=f"source_run_id = '{run.info.run_id}'", max_results=100))


def current_model(client, run, weights_md5: str):
    """The run's one READY model of these weights, or None (none, several, or other weights)."""
    from mlflow.entities import LoggedModelStatus

    models = models_of(client, run)
    if len(models) == 1 and models[0].status == LoggedModelStatus.READY and models[0].tags.get("weights_md5") == weights_md5:
        return models[0]
    return None
