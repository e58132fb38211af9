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

Live runs (`LiveRun`): a run is created by the process that trains it, when training starts
(RUNNING, with its params, tags and datasets), and logs its epochs' metrics as they are computed,
each stamped with when its epoch ended: the newest epoch at most once a second while training (so
that logging stays off the training loop), every epoch by the end. It ends FINISHED with its final
metrics, or FAILED with the error (KILLED on an interrupt). A run whose process was killed
outright cannot end itself: the next run of the same name marks it KILLED, where its process is
provably gone (same host, pid no longer alive).

The UI: experiments carry `mlflow.experimentKind = custom_model_development`, the kind that MLflow
3 UIs without the sidebar's GenAI / Model training switch open on the runs table of model training;
MLflow 3.18 picks the view by that switch alone (docs/experiments.md).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from elastic_context.tracking import machine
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


def git_commit_date(root: Path | None = None) -> str:
    """HEAD's commit date (YYYY-MM-DD): a date that names the code, not the clock, so that a report
    made again from the same commit and inputs has the same bytes."""
    try:
        return subprocess.run(["git", "show", "-s", "--format=%cs", "HEAD"], cwd=root or repo_root(),
                              capture_output=True, text=True, check=True, timeout=10).stdout.strip()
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
    tags = {"git_commit": git_commit(), "cpu": machine.cpu_name(), "cpu_instruction_set": machine.instruction_set(),
            **package_versions()}
    for variable, tag in (("DVC_EXP_NAME", "dvc_exp_name"), ("DVC_EXP_BASELINE_REV", "dvc_exp_baseline_rev")):
        if os.environ.get(variable):
            tags[tag] = os.environ[variable]
    return tags


# The MLflow experiment of each training stage: one name per stage, read by the stages, the CLI
# (`elastic-context runs`) and the benchmarks.
STAGE_EXPERIMENTS = {"train_sim": "sim-force-forecasting", "train_real": "real-force-forecasting"}

EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
EXPERIMENT_KIND = "custom_model_development"  # the model-training kind, not GenAI


def now_ms() -> int:
    return int(time.time() * 1000)


def open_experiment(name: str, uri: str | None = None):
    """(MlflowClient, experiment id), or TrackingError naming the URI when the store is unusable."""
    from mlflow.tracking import MlflowClient

    uri = uri or tracking_uri()
    artifacts = None  # a tracking server stores artifacts where it is configured to (a shared server's own)
    lock = contextlib.nullcontext()
    if uri.startswith("sqlite:///"):
        store = Path(uri.removeprefix("sqlite:///"))
        store.parent.mkdir(parents=True, exist_ok=True)
        # An absolute artifact root beside the store: MLflow's default (./mlruns) is relative to the cwd.
        artifacts = (store.parent / "mlartifacts" / name).resolve().as_uri()
        lock = store_lock(store)
    try:
        with lock:
            client = MlflowClient(tracking_uri=uri)
            experiment = client.get_experiment_by_name(name)
            experiment_id = (experiment.experiment_id if experiment
                             else client.create_experiment(name, artifact_location=artifacts))
            if experiment is None or experiment.tags.get(EXPERIMENT_KIND_TAG) != EXPERIMENT_KIND:
                client.set_experiment_tag(experiment_id, EXPERIMENT_KIND_TAG, EXPERIMENT_KIND)
    except Exception as error:  # MLflow raises many types (REST, SQLAlchemy, OSError)
        raise TrackingError(f"MLflow tracking store {uri} is unreachable: {str(error).splitlines()[0][:200]}") from None
    return client, experiment_id


@contextlib.contextmanager
def store_lock(store: Path):
    """An exclusive lock (flock on `<store>.lock`) for creating and migrating a SQLite store and its
    experiments: MLflow does both on first use without a lock, and processes that start together on a
    new store (queued experiments, a stage's worker processes) otherwise fail with "table … already exists"."""
    import fcntl

    with open(store.with_name(store.name + ".lock"), "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def process_alive(tags: dict[str, str]) -> bool:
    """Whether the process a RUNNING run's `host`/`pid` tags name could still be running: False only
    where that is certain (this host, and no such pid)."""
    if tags.get("host") != socket.gethostname() or not tags.get("pid", "").isdigit():
        return True
    try:
        os.kill(int(tags["pid"]), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def start_run(client, experiment_id: str, run_name: str, tags: dict[str, str]):
    """A new RUNNING run, tagged with the host and pid that run it; older runs with the same name *and
    the same DVC experiment* (or none: plain `dvc repro`) get `superseded=true`, and those still
    RUNNING whose process is gone are marked KILLED. Runs of other DVC experiments are other
    results, not replaced ones, even when queued experiments run side by side."""
    same_name = client.search_runs(
        [experiment_id], filter_string=f"tags.`mlflow.runName` = '{run_name}'", max_results=1000)
    previous = [r for r in same_name if r.data.tags.get("dvc_exp_name") == tags.get("dvc_exp_name")]
    run = client.create_run(experiment_id, run_name=run_name, start_time=now_ms(),
                            tags={**tags, "superseded": "false", "host": socket.gethostname(), "pid": str(os.getpid())})
    for old in previous:
        if old.info.status == "RUNNING" and not process_alive(old.data.tags):
            client.set_terminated(old.info.run_id, "KILLED")
        client.set_tag(old.info.run_id, "superseded", "true")
        client.set_tag(old.info.run_id, "superseded_by", run.info.run_id)
    return run


INPUTS_KEY_TAG = "inputs_key"  # the tag a training run carries: the key of the inputs it was trained with


def find_run(client, record: dict, this_experiment_only: bool = False):
    """The MLflow run a training run's record names (results/mlflow_runs/: its experiment, run name and
    inputs key, no id, so that the same inputs give the same record): the newest run of that name
    tagged with that key in this DVC experiment (`DVC_EXP_NAME`; none under a plain `dvc repro`),
    else, unless `this_experiment_only`, the newest of any. None where the store holds no such run."""
    experiment = client.get_experiment_by_name(record["experiment"])
    if experiment is None:
        return None
    found = client.search_runs(
        [experiment.experiment_id], max_results=1000, order_by=["attributes.start_time DESC"],
        filter_string=f"tags.`mlflow.runName` = '{record['run_name']}' and tags.{INPUTS_KEY_TAG} = '{record['inputs_key']}'")
    mine = [run for run in found if run.data.tags.get("dvc_exp_name") == os.environ.get("DVC_EXP_NAME")]
    return (mine or ([] if this_experiment_only else found) or [None])[0]


def dataset_inputs(datasets: dict[str, str]) -> list:
    """MLflow dataset inputs for DVC-tracked data (path → dvc.lock's md5 of that output): named by
    their path, the md5 as the digest (the data version a run read, the UI's Datasets column)."""
    from mlflow.entities import Dataset, DatasetInput, InputTag

    return [DatasetInput(Dataset(name=path, digest=digest, source_type="dvc",
                                 source=json.dumps({"path": path, "lock": "dvc.lock"})),
                         tags=[InputTag("mlflow.data.context", "training")]) for path, digest in datasets.items()]


def log_datasets(client, run_id: str, datasets: dict[str, str]) -> None:
    """The run's dataset inputs. MLflow looks a dataset up and inserts it if missing without a lock,
    so runs that start together on a new store (a stage's runs on Dask workers, queued experiments)
    race to insert the same one and all but one fail on the unique key; the losers' second try
    finds the winner's row and only links it."""
    inputs = dataset_inputs(datasets)
    try:
        client.log_inputs(run_id, datasets=inputs)
    except Exception:  # SQLAlchemy's IntegrityError on a SQLite store, a REST error from a server
        client.log_inputs(run_id, datasets=inputs)


@dataclass(frozen=True)
class RunSpec:
    """A run for the process that trains it to create: where (`uri`, `experiment_id`), its name, tags,
    params and the DVC data it reads (path → md5; `dataset_inputs`), and `summary`, which turns the
    training's result into what is logged when it has ended: (final metrics, params, tags). Plain
    data and a module-level function, so that it travels to worker processes."""

    uri: str
    experiment_id: str
    name: str
    tags: dict[str, str]
    params: dict[str, Any]
    datasets: dict[str, str]
    summary: Callable[[Any], tuple[dict[str, float], dict[str, Any], dict[str, str]]]


@dataclass(frozen=True)
class RunTarget:
    """Where a stage's runs go, and what they all share: the store, the experiment, the provenance
    tags and the DVC data they read (path → md5)."""

    uri: str
    experiment_id: str
    tags: dict[str, str]
    datasets: dict[str, str]

    @classmethod
    def of(cls, experiment_id: str, datasets: dict[str, str]) -> "RunTarget":
        return cls(tracking_uri(), experiment_id, provenance_tags(), datasets)

    def spec(self, name: str, tags: dict[str, str], params: dict[str, Any], summary: Callable) -> RunSpec:
        return RunSpec(self.uri, self.experiment_id, name, {**self.tags, **tags}, params, self.datasets, summary)


class LiveRun:
    """An MLflow run that is RUNNING while its training runs (module docstring).

    While training, at most once every `FLUSH_SECONDS` the store gets the newest epoch's metrics:
    the UI's live view of the run, at a cost that does not grow with the epoch rate (MLflow's
    SQLite store spends ≈ 0.3 ms per metric row, and a train_real epoch takes ≈ 2 ms). The other
    epochs follow when the run ends, so its history is complete then; a run killed mid-training
    keeps the epochs written so far."""

    FLUSH_SECONDS = 1.0

    def __init__(self, client, run_id: str, clock: Callable[[], float] = time.monotonic):
        self.client, self.run_id, self.clock = client, run_id, clock
        self.deferred: list[list] = []  # epochs not yet written, one list of Metric entities each
        self.last_flush = clock()

    @classmethod
    def begin(cls, spec: RunSpec) -> "LiveRun":
        """Create the run (RUNNING) with its provenance, tags, params and datasets; TrackingError
        naming the store where it cannot be written."""
        from mlflow.entities import Param
        from mlflow.tracking import MlflowClient

        try:
            client = MlflowClient(tracking_uri=spec.uri)
            run = start_run(client, spec.experiment_id, spec.name, spec.tags)
            client.log_batch(run.info.run_id, params=[Param(key, str(value)) for key, value in spec.params.items()])
            if spec.datasets:
                log_datasets(client, run.info.run_id, spec.datasets)
        except Exception as error:  # MLflow raises many types (REST, SQLAlchemy, OSError)
            raise TrackingError(f"MLflow tracking store {spec.uri}: cannot start run {spec.name}: "
                                f"{str(error).splitlines()[0][:200]}") from None
        return cls(client, run.info.run_id)

    def log_epoch(self, epoch: int, metrics: dict[str, float], ended_ms: int) -> None:
        """One epoch's metrics (step = epoch), stamped with when it ended: written now if a flush is
        due (the newest epoch only), else kept for later."""
        from mlflow.entities import Metric

        rows = [Metric(name, value, ended_ms, epoch) for name, value in metrics.items()]
        if self.clock() - self.last_flush >= self.FLUSH_SECONDS:
            log_metrics(self.client, self.run_id, rows)
            self.last_flush = self.clock()
        else:
            self.deferred.append(rows)

    def flush(self) -> None:
        """Every epoch logged so far is in the store."""
        log_metrics(self.client, self.run_id, [row for rows in self.deferred for row in rows])
        self.deferred, self.last_flush = [], self.clock()

    def finish(self, metrics: dict[str, float], params: dict[str, Any], tags: dict[str, str], ended_ms: int) -> None:
        """The epochs still pending, the final `metrics` (stamped `ended_ms`), `params` and `tags`
        known only after training; then FINISHED at `ended_ms`."""
        from mlflow.entities import Metric, Param, RunTag

        self.flush()
        self.client.log_batch(self.run_id, metrics=[Metric(name, value, ended_ms, 0) for name, value in metrics.items()],
                              params=[Param(key, str(value)) for key, value in params.items()],
                              tags=[RunTag(key, value) for key, value in tags.items()])
        self.client.set_terminated(self.run_id, "FINISHED", end_time=ended_ms)

    def fail(self, error: BaseException) -> None:
        """FAILED with the error's first line as tag `error` (KILLED for an interrupt), after the
        epochs it did log. Best effort: the training's own error is what the caller raises."""
        status = "KILLED" if isinstance(error, KeyboardInterrupt) else "FAILED"
        try:
            self.flush()
            self.client.set_tag(self.run_id, "error", f"{type(error).__name__}: {str(error).splitlines()[0][:480]}"
                                if str(error) else type(error).__name__)
            self.client.set_terminated(self.run_id, status)
        except Exception:  # noqa: BLE001 — the store may be what failed
            pass


def log_artifacts(client, run_id: str, artifacts: list[Path], texts: dict[str, str]) -> None:
    """Artifact files and in-memory text files (name → content) into run `run_id`."""
    with tempfile.TemporaryDirectory() as scratch:
        for name, content in texts.items():
            (Path(scratch) / name).write_text(content, encoding="utf-8")
            client.log_artifact(run_id, str(Path(scratch) / name))
    for artifact in artifacts:
        client.log_artifact(run_id, str(artifact))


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
