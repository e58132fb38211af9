"""MLflow tracking: where runs go, and how a rerun is kept apart from the run it replaces.

Where: `MLFLOW_TRACKING_URI` if set, else a SQLite store at the repository root. Never the
`./mlruns` file store (recent MLflow refuses it) and never a relative path: DVC runs queued
experiments in temporary copies of the repository, and their runs must still land in the one
store the user browses with `make ui`.

Reruns: a new run with the same name (in the same DVC experiment) marks the older ones
`superseded=true` (nothing is deleted, and the UI filter `tags.superseded != 'true'` shows only
the current runs).

Unreachable store: the stage fails *before* training with one line (`TrackingError`), so no
compute is spent on results that could not be recorded; DVC metrics are only written by a run
that was also tracked.

The UI: experiments carry `mlflow.experimentKind = custom_model_development`, so MLflow 3 opens
them on the runs table and metric charts of model training (not on its GenAI trace pages), and a
run is recorded after training with the training's own start and end times (its Duration).
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

from elastic_context.errors import TrackingError


def repo_root(start: Path | None = None) -> Path:
    """The nearest directory at or above `start` (default: cwd) that holds dvc.yaml or .git."""
    here = (start or Path.cwd()).resolve()
    for candidate in (here, *here.parents):
        if (candidate / "dvc.yaml").is_file() or (candidate / ".git").exists():
            return candidate
    return here


def main_repo_root(start: Path | None = None) -> Path:
    """The user's repository, also from inside the temporary copy that `dvc exp run --queue` or
    `--temp` runs in (<repo>/.dvc/tmp/exps/<tmp>/): the copy's own store would be deleted with it."""
    root = repo_root(start)
    parts = root.parts
    for i in range(len(parts) - 3):
        if parts[i:i + 3] == (".dvc", "tmp", "exps"):
            return Path(*parts[:i])
    return root


def default_tracking_uri(root: Path | None = None) -> str:
    return f"sqlite:///{(root or main_repo_root()) / 'mlflow.db'}"


def tracking_uri() -> str:
    return os.environ.get("MLFLOW_TRACKING_URI") or default_tracking_uri()


def git_commit(root: Path | None = None) -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=root or repo_root(), capture_output=True,
                              text=True, check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


RECORDED_PACKAGES = ("torch", "pytorch-lightning", "torch-geometric", "pybullet", "mlflow", "dvc")


def package_versions() -> dict[str, str]:
    """`version.<package>` tags: the versions that produced a run (requirements.lock pins them all)."""
    from importlib import metadata

    versions = {}
    for package in RECORDED_PACKAGES:
        try:
            versions[f"version.{package}"] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[f"version.{package}"] = "not installed"
    return versions


def provenance_tags() -> dict[str, str]:
    """Tags that trace a run to its code, package versions and DVC experiment."""
    tags = {"git_commit": git_commit(), **package_versions()}
    for variable, tag in (("DVC_EXP_NAME", "dvc_exp_name"), ("DVC_EXP_BASELINE_REV", "dvc_exp_baseline_rev")):
        if os.environ.get(variable):
            tags[tag] = os.environ[variable]
    return tags


# The MLflow experiment of each training stage: one name per stage, read by the stages, the CLI
# (`elastic-context runs`) and the benchmarks.
STAGE_EXPERIMENTS = {"train_sim": "sim-force-forecasting", "train_real": "real-force-forecasting"}

EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
EXPERIMENT_KIND = "custom_model_development"  # MLflow 3's UI: the model-training view, not GenAI traces


def now_ms() -> int:
    return int(time.time() * 1000)


def open_experiment(name: str, uri: str | None = None):
    """(MlflowClient, experiment id), or TrackingError naming the URI when the store is unusable."""
    from mlflow.tracking import MlflowClient

    uri = uri or tracking_uri()
    artifacts = None  # a tracking server stores artifacts where it is configured to (a shared server's own)
    if uri.startswith("sqlite:///"):
        store_dir = Path(uri.removeprefix("sqlite:///")).parent
        store_dir.mkdir(parents=True, exist_ok=True)
        # An absolute artifact root beside the store: MLflow's default (./mlruns) is relative to the cwd.
        artifacts = (store_dir / "mlartifacts" / name).resolve().as_uri()
    try:
        client = MlflowClient(tracking_uri=uri)
        experiment = client.get_experiment_by_name(name)
        experiment_id = (experiment.experiment_id if experiment
                         else client.create_experiment(name, artifact_location=artifacts))
        if experiment is None or experiment.tags.get(EXPERIMENT_KIND_TAG) != EXPERIMENT_KIND:
            client.set_experiment_tag(experiment_id, EXPERIMENT_KIND_TAG, EXPERIMENT_KIND)
    except Exception as error:  # MLflow raises many types (REST, SQLAlchemy, OSError)
        raise TrackingError(f"MLflow tracking store {uri} is unreachable: {str(error).splitlines()[0][:200]}") from None
    return client, experiment_id


def start_run(client, experiment_id: str, run_name: str, tags: dict[str, str], start_time_ms: int | None = None):
    """A new run; older runs with the same name *and the same DVC experiment* (or none: plain
    `dvc repro`) get `superseded=true`. Runs of other DVC experiments are other results, not
    replaced ones, even when queued experiments run side by side."""
    same_name = client.search_runs(
        [experiment_id], filter_string=f"tags.`mlflow.runName` = '{run_name}'", max_results=1000)
    previous = [r for r in same_name if r.data.tags.get("dvc_exp_name") == tags.get("dvc_exp_name")]
    run = client.create_run(experiment_id, run_name=run_name, tags={**tags, "superseded": "false"},
                            start_time=start_time_ms)
    for old in previous:
        client.set_tag(old.info.run_id, "superseded", "true")
        client.set_tag(old.info.run_id, "superseded_by", run.info.run_id)
    return run


def dataset_inputs(datasets: dict[str, str]) -> list:
    """MLflow dataset inputs for DVC-tracked data (path → dvc.lock's md5 of that output): named by
    their path, the md5 as the digest (the data version a run read, the UI's Datasets column)."""
    from mlflow.entities import Dataset, DatasetInput, InputTag

    return [DatasetInput(Dataset(name=path, digest=digest, source_type="dvc",
                                 source=json.dumps({"path": path, "lock": "dvc.lock"})),
                         tags=[InputTag("mlflow.data.context", "training")]) for path, digest in datasets.items()]


def record_run(client, experiment_id: str, run_name: str, tags: dict[str, str], params: dict, metrics: list,
               artifacts: list[Path], texts: dict[str, str], started_ms: int, ended_ms: int | None = None,
               datasets: dict[str, str] | None = None) -> str:
    """One finished training run: provenance and `tags`, `params` (stringified), `metrics` (MLflow
    Metric entities), the DVC-tracked `datasets` it read (path → md5; `dataset_inputs`), artifact files
    and in-memory text files (name → content), timed from `started_ms` (when training began) to
    `ended_ms` (when it ended; now if None). Returns the run id."""
    from mlflow.entities import Param

    run = start_run(client, experiment_id, run_name, {**provenance_tags(), **tags}, start_time_ms=started_ms)
    run_id = run.info.run_id
    client.log_batch(run_id, params=[Param(key, str(value)) for key, value in params.items()])
    if datasets:
        client.log_inputs(run_id, datasets=dataset_inputs(datasets))
    log_metrics(client, run_id, metrics)
    with tempfile.TemporaryDirectory() as scratch:
        for name, content in texts.items():
            (Path(scratch) / name).write_text(content, encoding="utf-8")
            client.log_artifact(run_id, str(Path(scratch) / name))
    for artifact in artifacts:
        client.log_artifact(run_id, str(artifact))
    client.set_terminated(run_id, "FINISHED", end_time=ended_ms if ended_ms is not None else now_ms())
    return run_id


def run_metrics(history: list[dict[str, float]], finals: dict[str, float], epoch_end_ms: list[int],
                finished_ms: int) -> list:
    """MLflow Metric entities: each epoch's row of `history` at its epoch as step, stamped with
    when that epoch ended (`epoch_end_ms`), then `finals`, stamped `finished_ms`."""
    from mlflow.entities import Metric

    return ([Metric(name, value, stamp, epoch) for epoch, (row, stamp) in enumerate(zip(history, epoch_end_ms, strict=True))
             for name, value in row.items()]
            + [Metric(name, value, finished_ms, 0) for name, value in finals.items()])


def log_metrics(client, run_id: str, metrics: list) -> None:
    """Log MLflow Metric entities in batches (MLflow caps one log_batch at 1000 metrics)."""
    for start in range(0, len(metrics), 1000):
        client.log_batch(run_id, metrics=metrics[start:start + 1000])


def dvc_out_hash(path: str, lock_file: Path | None = None) -> str:
    """The md5 that dvc.lock records for output `path` (the dataset version), or 'unknown'."""
    import yaml

    lock_file = lock_file or repo_root() / "dvc.lock"
    try:
        # libyaml's loader where PyYAML has it: dvc.lock runs to thousands of lines, read once per run
        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
        stages = yaml.load(lock_file.read_text(), Loader=loader).get("stages", {})
    except (OSError, AttributeError, yaml.YAMLError):
        return "unknown"
    for stage in stages.values():
        for out in stage.get("outs", []):
            if out.get("path") == path:
                return str(out.get("md5", "unknown"))
    return "unknown"
