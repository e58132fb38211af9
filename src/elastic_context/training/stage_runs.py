"""The runs of one training stage: which of them are stale, and training those in local processes or
on a Dask cluster.

One DVC stage trains every run of a model family (train_sim: variant × seed; train_real: split ×
model × n_ec × seed) and writes each run's files under the family's directories, which DVC keeps
between runs (`persist: true`). DVC decides whether the stage runs at all (its declared deps and
params changed); each run's *inputs key* decides which of its runs train. The key digests what a run
reads, as dvc.yaml declares it for the stage: the run's item, the value of every declared params key
except the lists the runs are the product of, the stage's declared modules (its import closure:
tests/test_dvc_pipeline.py) and the data the run reads. A run's record (results/mlflow_runs/<stage>/
<run>.json, written after every other file of the run) holds the key it was trained with, so a run
is up to date where its record holds the current key and its files exist. An edit therefore
retrains exactly the runs that read what changed, and a stage killed midway keeps the runs it
finished: the next `dvc repro` trains the rest.

Where the stale runs train (`compute.executor`): without a cluster, one after another in the
stage's own process where one run is stale or `workers` is 1, else in `workers` local processes;
with a cluster (`compute.SCHEDULER_ENV`), on the Dask workers, one run per worker thread. Each run is tracked where it trains: given a `mlflow_runs.RunSpec`,
the training process opens the run's MLflow record when training starts and logs its epochs as they
end (`mlflow_runs.LiveRun`). The stage writes each run's files as its result arrives. A run is
deterministic at a fixed thread count, pinned per run (`threads`), so its files are bit-identical
wherever it trained.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import sys
import time
from dataclasses import dataclass
from itertools import product
from pathlib import Path
from typing import Any, Callable

import torch
import yaml
from tqdm import tqdm

from elastic_context.cluster import compute
from elastic_context.tracking import mlflow_runs
from elastic_context.io import remove_stale_temporaries

REPO = Path(__file__).resolve().parents[3]  # dvc.yaml and the stages' declared modules (src/…)


@dataclass(frozen=True)
class Derived:
    """Per-run settings derived from params keys (`StageRuns.of`): `of(item)` → {setting: value}."""

    params: tuple[str, ...]
    of: Callable[[dict[str, Any]], dict[str, Any]]


@dataclass(frozen=True)
class Selection:
    """Which items of the axes' product run (`StageRuns.of`), from params keys: `keeps(item)`."""

    params: tuple[str, ...]
    keeps: Callable[[dict[str, Any]], bool]


@dataclass(frozen=True)
class StageRuns:
    """The runs of one stage as the params define them: their items (axis → value, in the order of
    `axes`) and the inputs every run reads besides its item."""

    stage: str
    items: tuple[dict[str, Any], ...]
    inputs: str  # a digest: declared params values, declared modules, data

    @classmethod
    def of(cls, stage: str, params, axes: dict[str, str], data: Path, dvc_yaml: Path = REPO / "dvc.yaml",
           derived: Derived | None = None, keep: Selection | None = None) -> "StageRuns":
        """The runs of `stage` over `axes` (item key → params key listing its values, e.g.
        `seed` → `train_sim.seeds`); every run reads `data` (a file or a directory). `derived` adds
        settings that differ per run to each item, read from params keys it names; those keys then
        enter each run's key only through its item, so an edit of them retrains only the runs whose
        derived setting changes. `keep`, where given, drops the items of the product its function
        rejects; the params keys it names are, like the axes, read only through which items exist."""
        declared = yaml.safe_load(dvc_yaml.read_text(encoding="utf-8"))["stages"][stage]
        settings = params.model_dump(mode="json")
        lists = {name: dotted(settings, name) for name in axes.values()}
        items = tuple(item for item in (dict(zip(axes, values)) for values in product(*lists.values()))
                      if keep is None or keep.keeps(item))
        skipped = set(lists) | (set(keep.params) if keep is not None else set())
        if derived is not None:
            items = tuple({**item, **derived.of(item)} for item in items)
            skipped |= set(derived.params)
        read = {name: dotted(settings, name) for name in declared.get("params", []) if name not in skipped}
        modules = sorted(dep for dep in declared["deps"] if dep.startswith("src/"))
        text = json.dumps({"params": read, "modules": {m: files_digest(dvc_yaml.parent / m) for m in modules},
                           "data": files_digest(data)}, sort_keys=True)
        return cls(stage, items, hashlib.sha256(text.encode()).hexdigest())

    def key(self, item: dict[str, Any]) -> str:
        text = json.dumps({"stage": self.stage, "item": item, "inputs": self.inputs}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:24]

    def stale(self, files_of: Callable[[dict[str, Any]], list[Path]], record_of: Callable[[dict[str, Any]], Path]
              ) -> list[dict[str, Any]]:
        """The items whose record lacks the current key or any of whose files (`files_of`) is missing."""
        return [item for item in self.items
                if recorded_key(record_of(item)) != self.key(item) or not all(p.is_file() for p in files_of(item))]


def dotted(tree: dict, name: str) -> Any:
    """`tree["a"]["b"]` for the params key `a.b` (a whole section for `a`)."""
    for part in name.split("."):
        tree = tree[part]
    return tree


def recorded_key(record: Path) -> str | None:
    try:
        return json.loads(record.read_text(encoding="utf-8")).get(mlflow_runs.INPUTS_KEY_TAG)
    except (OSError, ValueError, AttributeError):
        return None


def files_digest(path: Path) -> str:
    """A digest of a file's bytes, or of every file under a directory (names included)."""
    digest = hashlib.sha256()
    for file in sorted(p for p in ([path] if path.is_file() else path.rglob("*")) if p.is_file()):
        digest.update(file.relative_to(path).as_posix().encode() if file != path else b"")
        digest.update(file.read_bytes())
    return digest.hexdigest()[:24]


def remove_unlisted(directory: Path, kept: set[Path]) -> list[Path]:
    """Delete every file under `directory` that is not in `kept` (the files of the params' runs:
    a run the params no longer list leaves the stage's outputs, as a DVC output is replaced whole),
    then the folders left empty; the files removed."""
    removed = [p for p in directory.rglob("*") if p.is_file() and p not in kept] if directory.is_dir() else []
    for path in removed:
        path.unlink()
    for folder in sorted((p for p in directory.rglob("*") if p.is_dir()), key=lambda p: -len(p.parts)) \
            if directory.is_dir() else []:
        if not any(folder.iterdir()):
            folder.rmdir()
    return removed


def prepare(stage: str, params, axes: dict[str, str], data: Path, layout, derived: Derived | None = None,
            keep: Selection | None = None) -> tuple[StageRuns, list[dict[str, Any]]]:
    """The stage's runs and the stale ones among them, once the temporaries of a killed writer and the
    files of runs the params no longer list are gone from its output folders. `layout` gives the
    folders (`folders()`), a run's files (`files(item)`) and its record (`record(item)`); `derived`
    and `keep` as in `StageRuns.of`."""
    remove_stale_temporaries(*layout.folders())
    runs = StageRuns.of(stage, params, axes, data, derived=derived, keep=keep)
    listed = {path for item in runs.items for path in layout.files(item)}
    for folder in layout.folders():
        remove_unlisted(folder, listed)
    todo = runs.stale(layout.files, layout.record)
    print(f"{stage}: {len(todo)} of {len(runs.items)} run(s) to train, the others' inputs unchanged",
          file=sys.stderr, flush=True)
    return runs, todo


@dataclass
class Outcome:
    """A run's result, when its training started and ended (epoch ms), where it ran and its MLflow
    run (None where it was not tracked)."""

    result: Any
    started_ms: int
    ended_ms: int
    ran_on: str
    run_id: str | None = None


def run_pinned(threads: int, task: Callable, data: Any, item: dict[str, Any],
               spec: mlflow_runs.RunSpec | None = None) -> Outcome:
    """`task(data, **item)` at `threads` torch threads (a module-level function: workers import it);
    with a `spec`, as the live MLflow run it describes (`task` then also gets `on_epoch`)."""
    torch.set_num_threads(threads)
    live = None if spec is None else mlflow_runs.LiveRun.begin(spec)
    started_ms = mlflow_runs.now_ms()
    try:
        result = task(data, **item) if live is None else task(data, **item, on_epoch=live.log_epoch)
    except BaseException as error:
        if live is not None:
            live.fail(error)
        raise
    ended_ms, ran_on = math.ceil(time.time() * 1000), compute.where_this_runs()
    if live is not None:
        metrics, params, tags = spec.summary(result)
        live.finish(metrics, params, {**tags, "ran_on": ran_on}, ended_ms)
    return Outcome(result, started_ms, ended_ms, ran_on, None if live is None else live.run_id)


def run_on_worker(threads: int, task: Callable, data: Any, item: dict[str, Any],
                  spec: mlflow_runs.RunSpec | None = None) -> Outcome:
    """`run_pinned` with the result as `torch.save` bytes: torch keeps tensors that share one
    storage (the EC-GNN's flat parameters) sharing it, which Dask's own tensor serialisation does
    not, and a checkpoint written from the result would then differ in its bytes."""
    outcome = run_pinned(threads, task, data, item, spec)
    buffer = io.BytesIO()
    torch.save(outcome.result, buffer)
    outcome.result = buffer.getvalue()
    return outcome


def from_worker(outcome: Outcome) -> Outcome:
    """An outcome of `run_on_worker` with its result loaded back (our own workers' bytes)."""
    outcome.result = torch.load(io.BytesIO(outcome.result), weights_only=False)
    return outcome


def train(stage: str, todo: list[dict[str, Any]], task: Callable, data: Any, threads: int, workers: int,
          finish: Callable[[dict[str, Any], Outcome], None],
          spec_for: Callable[[dict[str, Any]], mlflow_runs.RunSpec] | None = None) -> None:
    """Train every item of `todo` as `task(data, **item)`, tracked as `spec_for(item)` where that is
    given, and call `finish(item, outcome)` as each ends (module docstring: where). In a pool, a run
    that fails leaves the others to finish and write their files; then the first failure is raised."""
    spec = (lambda run: None) if spec_for is None else spec_for
    if not todo:
        return
    if compute.scheduler_address() is None and (len(todo) == 1 or workers == 1):
        tqdm.write(f"{stage}: {len(todo)} run(s) in this process", file=sys.stderr)
        for run in tqdm(todo, desc=f"{stage} runs", unit="run", disable=len(todo) == 1 or None):
            finish(run, run_pinned(threads, task, data, run, spec(run)))
        return
    failures: list[tuple[dict[str, Any], BaseException]] = []
    with compute.executor(min(workers, len(todo)), imports=(__name__, compute.module_of(task))) as pool:
        tqdm.write(f"{stage}: {len(todo)} run(s) on {pool.where}", file=sys.stderr)
        shared = pool.scatter(data)
        futures = {pool.submit(run_on_worker, threads, task, shared, run, spec(run)): run for run in todo}
        for future in tqdm(pool.as_completed(futures), total=len(futures), desc=f"{stage} runs", unit="run"):
            run = futures[future]
            try:
                outcome = from_worker(future.result())
            except Exception as error:  # noqa: BLE001 — the others still finish; raised below
                tqdm.write(f"{stage}: run {', '.join(map(str, run.values()))} failed: {error}", file=sys.stderr)
                failures.append((run, error))
                continue
            finish(run, outcome)
    if failures:
        raise failures[0][1]
