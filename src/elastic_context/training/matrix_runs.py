"""The runs of a DVC matrix stage, trained ahead together: in local processes or on a Dask cluster.

DVC starts a matrix stage's items one after another, each in a process of its own, and each such
process costs more to start (Python, torch, Lightning, MLflow, DVC's bookkeeping) than a run of
this project takes to train. So the first item DVC starts asks DVC which other items of the same
matrix are stale (`dvc status`: the same answer `dvc repro` acts on, so up-to-date items are never
retrained), trains its own run and theirs at once, and keeps the others' results in the run cache.
The items DVC starts next find their result there, write their outputs and log their MLflow runs
without training. DVC keeps its per-item caching, locks and `dvc exp show`.

Where the runs train (`compute.executor`): without a cluster (`compute.SCHEDULER_ENV` unset), in
the stage's `workers` local processes, several runs at a time; with one, on the Dask workers, one
run per worker thread. An item with no stale sibling (DVC asked for one run, or the stage runs
outside DVC) trains in its own process, with no pool to start.

Each run is tracked where it trains: given a `tracking.RunSpec` per item, the training process
opens the run's MLflow record when training starts and logs its epochs as they end
(`tracking.LiveRun`); the outcome carries the run's id, and its item adds the files it writes.

The run cache (`RUN_CACHE/<stage>/<key>.pt`, untracked) holds a result until its item takes it. Its
key digests everything the run reads: the stage, the item, the params and data it reads, and the
package's code. So a result is only ever handed to the run it was computed for, and results of an
interrupted `dvc repro` wait for the next one. A run is deterministic at a fixed thread count,
which is pinned per run (`threads`), so a result is bit-identical wherever it was computed.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from functools import cached_property
from itertools import product
from pathlib import Path
from typing import Any, Callable

import torch
from tqdm import tqdm

from elastic_context import compute, tracking
from elastic_context.io import remove_stale_temporaries, save_torch_atomic

RUN_CACHE = Path(".elastic-context/runs")
NOT_READ_BY_A_RUN = {"workers"}  # how many runs train at once: no run's result depends on it


@dataclass(frozen=True)
class Matrix:
    """One DVC matrix stage as the params define it: its name, its items (axis → value, in the
    order of dvc.yaml's `matrix`), the settings every run reads besides its item (JSON-able) and
    the file or directory of data they read (digested only when a key is needed: on a cluster)."""

    stage: str
    items: tuple[dict[str, Any], ...]
    inputs: dict[str, Any]
    data: Path | None = None

    @classmethod
    def of(cls, stage: str, config, axes: dict[str, str], data: Path) -> "Matrix":
        """The matrix of `stage` over `axes` (item key → the config field listing its values), in
        dvc.yaml's order; its runs read the rest of `config` and the file or directory `data`."""
        items = tuple(dict(zip(axes, values)) for values in product(*(getattr(config, field) for field in axes.values())))
        settings = {name: value for name, value in config.model_dump().items()
                    if name not in axes.values() and name not in NOT_READ_BY_A_RUN}
        return cls(stage, items, {"config": settings}, data)

    def dvc_name(self, item: dict[str, Any]) -> str:
        """DVC's name of the item's stage, e.g. `train_sim@ec1-0`."""
        return f"{self.stage}@{'-'.join(str(value) for value in item.values())}"

    @cached_property
    def _data_digest(self) -> str | None:
        return None if self.data is None else files_digest(self.data)

    def key(self, item: dict[str, Any]) -> str:
        text = json.dumps({"stage": self.stage, "item": item, "inputs": self.inputs, "data": self._data_digest,
                           "code": compute.code_digest()}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:24]


@dataclass
class Outcome:
    """A run's result, when its training started and ended (epoch ms), where it ran and its MLflow
    run (None where it was not tracked)."""

    result: Any
    started_ms: int
    ended_ms: int
    ran_on: str
    run_id: str | None = None


def files_digest(path: Path) -> str:
    """A digest of a file's bytes, or of every file under a directory (names included)."""
    digest = hashlib.sha256()
    for file in sorted(p for p in ([path] if path.is_file() else path.rglob("*")) if p.is_file()):
        digest.update(file.relative_to(path).as_posix().encode() if file != path else b"")
        digest.update(file.read_bytes())
    return digest.hexdigest()[:24]


def run_pinned(threads: int, task: Callable, data: Any, item: dict[str, Any],
               spec: tracking.RunSpec | None = None) -> Outcome:
    """`task(data, **item)` at `threads` torch threads (a module-level function: workers import it);
    with a `spec`, as the live MLflow run it describes (`task` then also gets `on_epoch`)."""
    torch.set_num_threads(threads)
    live = None if spec is None else tracking.LiveRun.begin(spec)
    started_ms = tracking.now_ms()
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
                  spec: tracking.RunSpec | None = None) -> Outcome:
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


def stale_items(matrix: Matrix, current: dict[str, Any]) -> list[dict[str, Any]]:
    """The items of `matrix` besides `current` that DVC would rerun now. Empty where DVC cannot
    tell (not a DVC repo, a stage started by hand with items dvc.yaml does not have)."""
    names = {matrix.dvc_name(item): item for item in matrix.items if item != current}
    beside = Path(sys.executable).parent / "dvc"  # this environment's DVC, which need not be on PATH
    dvc = str(beside) if beside.exists() else shutil.which("dvc")
    if not names or dvc is None:
        return []
    completed = subprocess.run([dvc, "status", "--json", *names], capture_output=True, text=True)
    try:
        stale = json.loads(completed.stdout) if completed.returncode == 0 else {}
    except json.JSONDecodeError:
        stale = {}
    return [item for name, item in names.items() if name in stale]


class RunCache:
    """Finished results waiting for their item, one file per key."""

    def __init__(self, directory: Path):
        self.directory = directory

    def path(self, key: str) -> Path:
        return self.directory / f"{key}.pt"

    def put(self, key: str, outcome: Outcome) -> None:
        save_torch_atomic(self.path(key), outcome)

    def take(self, key: str) -> Outcome | None:
        """The result for `key`, removed from the cache (its item writes it out now), or None."""
        path = self.path(key)
        if not path.exists():
            return None
        outcome = torch.load(path, weights_only=False)  # written by this project's own runs only
        path.unlink()
        return outcome

    def keep_only(self, keys: set[str]) -> None:
        """Drop results no item of the current params can take (from earlier params or code)."""
        remove_stale_temporaries(self.directory)
        for path in self.directory.glob("*.pt"):
            if path.stem not in keys:
                path.unlink(missing_ok=True)


def outcome_for(matrix: Matrix, item: dict[str, Any], task: Callable, data: Any, threads: int, workers: int,
                cache_root: Path = RUN_CACHE, spec_for: Callable[[dict[str, Any]], tracking.RunSpec] | None = None
                ) -> Outcome:
    """The outcome of `item`'s run, `task(data, **item)`: taken from the run cache, or trained now
    with the matrix's other stale runs in `workers` local processes or on the cluster (module
    docstring); each tracked as `spec_for(its item)` where that is given."""
    spec = (lambda run: None) if spec_for is None else spec_for
    cache = RunCache(cache_root / matrix.stage)
    waiting = cache.take(matrix.key(item))
    if waiting is not None:
        tqdm.write(f"{matrix.stage}: {matrix.dvc_name(item)} trained ahead with the matrix, on {waiting.ran_on}")
        return waiting
    cache.keep_only({matrix.key(other) for other in matrix.items})
    todo = [item] + [other for other in stale_items(matrix, item) if not cache.path(matrix.key(other)).exists()]
    if len(todo) == 1 and compute.scheduler_address() is None:
        return run_pinned(threads, task, data, item, spec(item))
    mine: Outcome | None = None
    failure: BaseException | None = None
    with compute.executor(min(workers, len(todo))) as pool:
        tqdm.write(f"{matrix.stage}: {len(todo)} run(s) on {pool.where}")
        shared = pool.scatter(data)
        futures = {pool.submit(run_on_worker, threads, task, shared, run, spec(run)): run for run in todo}
        for future in tqdm(pool.as_completed(futures), total=len(futures), desc=f"{matrix.stage} runs", unit="run"):
            run = futures[future]
            try:
                outcome = future.result()
            except Exception as error:  # noqa: BLE001 — another item's failure is its own stage's to report
                if run == item:
                    failure = error
                else:
                    tqdm.write(f"{matrix.stage}: {matrix.dvc_name(run)} failed while trained ahead ({error}); "
                               "DVC reruns it as its own stage")
                continue
            outcome = from_worker(outcome)
            if run == item:
                mine = outcome
            else:
                cache.put(matrix.key(run), outcome)
    if failure is not None:
        raise failure
    return mine
