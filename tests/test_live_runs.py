"""Live MLflow runs (mlflow_runs.LiveRun through stage_runs.run_pinned): RUNNING from the start of
training with the epochs so far, FINISHED or FAILED at its end, KILLED by the next run of its name
when its process died; in a SQLite store under tmp_path."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from elastic_context.tracking import mlflow_runs
from elastic_context.training.stage_runs import run_pinned

EPOCHS = 4


def summary(result: dict) -> tuple[dict, dict, dict]:
    return {"test/force_mse": result["mse"]}, {"best_epoch": result["best"]}, {"numerics.path": "eager"}


@pytest.fixture()
def target(mlflow_store):
    uri = mlflow_store
    client, experiment_id = mlflow_runs.open_experiment("live", uri)
    return client, mlflow_runs.RunTarget(uri, experiment_id, {"git_commit": "abc"}, {"data/x": "md5x"})


def runs_named(client, target, name: str):
    return client.search_runs([target.experiment_id], filter_string=f"tags.`mlflow.runName` = '{name}'")


def test_a_run_is_running_with_its_epochs_so_far_and_ends_finished_with_its_finals(target, monkeypatch):
    client, run_target = target
    monkeypatch.setattr(mlflow_runs.LiveRun, "FLUSH_SECONDS", 0.0)  # every epoch written at once
    seen = []

    def training(data, seed, on_epoch):
        for epoch in range(EPOCHS):
            on_epoch(epoch, {"train/loss": 1.0 / (epoch + 1)}, 1_800_000_000_000 + epoch)
            (run,) = runs_named(client, run_target, "ec1-seed0")  # what the UI sees mid-training
            history = client.get_metric_history(run.info.run_id, "train/loss")
            seen.append((run.info.status, [m.step for m in history]))
        return {"mse": 0.25, "best": 2, "data": data}

    spec = run_target.spec("ec1-seed0", {"seed": "0"}, {"lr": 0.01}, summary)
    outcome = run_pinned(1, training, "d", {"seed": 0}, spec)

    assert seen == [("RUNNING", list(range(epoch + 1))) for epoch in range(EPOCHS)]
    run = client.get_run(outcome.run_id)
    assert run.info.status == "FINISHED" and run.info.end_time == outcome.ended_ms
    assert run.info.start_time <= outcome.started_ms
    history = client.get_metric_history(run.info.run_id, "train/loss")
    assert [(m.step, m.value, m.timestamp) for m in history] == [
        (epoch, 1.0 / (epoch + 1), 1_800_000_000_000 + epoch) for epoch in range(EPOCHS)]
    assert run.data.metrics["test/force_mse"] == 0.25
    assert run.data.params == {"lr": "0.01", "best_epoch": "2"}
    tags = run.data.tags
    assert tags["numerics.path"] == "eager" and tags["ran_on"] == outcome.ran_on and tags["git_commit"] == "abc"
    assert tags["pid"] == str(os.getpid()) and tags["superseded"] == "false"
    (dataset,) = [d.dataset for d in run.inputs.dataset_inputs]
    assert (dataset.name, dataset.digest) == ("data/x", "md5x")


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_while_training_the_newest_epoch_is_written_once_a_second_and_every_epoch_by_the_end(target, monkeypatch):
    client, run_target = target
    writes = []
    original = mlflow_runs.log_metrics
    monkeypatch.setattr(mlflow_runs, "log_metrics", lambda c, run_id, metrics: (writes.append([m.step for m in metrics]),
                                                                              original(c, run_id, metrics)))
    clock = Clock()
    run = mlflow_runs.start_run(client, run_target.experiment_id, "fast-epochs", {})
    live = mlflow_runs.LiveRun(client, run.info.run_id, clock)
    for epoch in range(10):  # epoch e ends at 0.3·(e + 1) s: flushes fall due at epoch 3 (1.2 s) and 7 (2.4 s)
        clock.now += 0.3
        live.log_epoch(epoch, {"train/loss": float(epoch)}, mlflow_runs.now_ms())
    assert writes == [[3], [7]]  # the newest epoch, not the ones between
    assert [m.step for m in client.get_metric_history(run.info.run_id, "train/loss")] == [3, 7]
    live.finish({"test/force_mse": 1.0}, {}, {}, mlflow_runs.now_ms())
    assert writes[2] == [0, 1, 2, 4, 5, 6, 8, 9]  # the rest in one write at the end
    history = client.get_metric_history(run.info.run_id, "train/loss")
    assert sorted(m.step for m in history) == list(range(10)) and client.get_run(run.info.run_id).info.status == "FINISHED"


def test_a_failing_training_ends_its_run_failed_with_the_error_and_the_epochs_it_logged(target):
    client, run_target = target

    def training(data, seed, on_epoch):
        on_epoch(0, {"train/loss": 2.0}, mlflow_runs.now_ms())
        on_epoch(1, {"train/loss": float("nan")}, mlflow_runs.now_ms())
        raise FloatingPointError("train/loss is nan at epoch 1")

    with pytest.raises(FloatingPointError):
        run_pinned(1, training, None, {"seed": 0}, run_target.spec("diverged", {}, {}, summary))
    (run,) = runs_named(client, run_target, "diverged")
    assert run.info.status == "FAILED"
    assert run.data.tags["error"] == "FloatingPointError: train/loss is nan at epoch 1"
    assert [m.step for m in client.get_metric_history(run.info.run_id, "train/loss")] == [0, 1]


KILLED_CHILD = textwrap.dedent("""
    import os, signal, sys
    from elastic_context.tracking import mlflow_runs
    uri, experiment_id, exp_name = sys.argv[1:4]
    spec = mlflow_runs.RunTarget(uri, experiment_id, {"dvc_exp_name": exp_name} if exp_name else {}, {}).spec(
        "ec1-seed0", {}, {}, None)
    live = mlflow_runs.LiveRun.begin(spec)
    live.log_epoch(0, {"train/loss": 1.0}, mlflow_runs.now_ms())
    live.flush()
    os.kill(os.getpid(), signal.SIGKILL)  # as `kill -9` of a dvc repro: nothing can end the run
""")


def killed_run(run_target, exp_name: str = "") -> None:
    completed = subprocess.run([sys.executable, "-c", KILLED_CHILD, run_target.uri, run_target.experiment_id, exp_name],
                               capture_output=True, text=True, timeout=120)
    assert completed.returncode == -signal.SIGKILL, completed.stderr


def test_a_run_whose_process_was_killed_is_marked_killed_by_the_next_run_of_its_name(target):
    client, run_target = target
    killed_run(run_target)
    killed_run(run_target, exp_name="queued-other")  # another DVC experiment's: not this run's to judge
    alive = mlflow_runs.start_run(client, run_target.experiment_id, "ec1-seed0", {})  # this process: alive
    statuses = {(r.data.tags.get("dvc_exp_name", ""), r.data.tags["pid"]): r.info.status
                for r in runs_named(client, run_target, "ec1-seed0")}
    assert sorted(statuses.values()) == ["KILLED", "RUNNING", "RUNNING"]
    assert statuses[("queued-other", next(p for e, p in statuses if e == "queued-other"))] == "RUNNING"

    newest = mlflow_runs.start_run(client, run_target.experiment_id, "ec1-seed0", {})
    assert client.get_run(alive.info.run_id).info.status == "RUNNING"  # its process (this one) still runs
    assert client.get_run(alive.info.run_id).data.tags["superseded_by"] == newest.info.run_id


OPEN_STORE = textwrap.dedent("""
    import sys
    from elastic_context.tracking import mlflow_runs
    print(mlflow_runs.open_experiment("sim-force-forecasting", sys.argv[1])[1])
""")


@pytest.mark.slow  # four processes importing MLflow: CI runs it, the inner loop does not
def test_processes_that_open_a_new_store_together_all_succeed(tmp_path):
    """What queued experiments and a stage's worker processes do on a fresh SQLite store: without the store
    lock, MLflow's migrations race and all but one fail ("table latest_metrics already exists")."""
    uri = f"sqlite:///{tmp_path / 'new' / 'mlflow.db'}"
    processes = [subprocess.Popen([sys.executable, "-c", OPEN_STORE, uri], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True) for _ in range(4)]
    outputs = [process.communicate(timeout=180) for process in processes]
    assert [process.returncode for process in processes] == [0] * 4, [err[-500:] for _, err in outputs]
    assert {out.strip() for out, _ in outputs} == {"1"}  # one experiment, created once


def test_a_run_that_loses_the_race_to_insert_its_dataset_links_the_one_another_run_inserted(target, monkeypatch):
    """Runs that start together on a new store both find their dataset missing and insert it; the
    second insert fails on MLflow's unique key (what the matrix's Dask workers hit)."""
    import sqlalchemy.exc
    from mlflow.tracking import MlflowClient

    client, run_target = target
    log_inputs = MlflowClient.log_inputs
    tries = []

    def losing_the_race_once(self, run_id, datasets=None, models=None):
        tries.append(run_id)
        if len(tries) == 1:  # the other run inserts the dataset between this run's lookup and insert
            other = mlflow_runs.start_run(client, run_target.experiment_id, "ec1-seed1", {})
            log_inputs(client, other.info.run_id, datasets=datasets)
            raise sqlalchemy.exc.IntegrityError("INSERT INTO datasets", {}, Exception(
                "UNIQUE constraint failed: datasets.experiment_id, datasets.name, datasets.digest"))
        return log_inputs(self, run_id, datasets=datasets, models=models)

    monkeypatch.setattr(MlflowClient, "log_inputs", losing_the_race_once)
    live = mlflow_runs.LiveRun.begin(run_target.spec("ec1-seed0", {"seed": "0"}, {"lr": 0.01}, summary))

    assert len(tries) == 2 and tries[0] == tries[1] == live.run_id
    linked = {name: [(d.dataset.name, d.dataset.digest) for d in client.get_run(run.info.run_id).inputs.dataset_inputs]
              for name in ("ec1-seed0", "ec1-seed1") for run in runs_named(client, run_target, name)}
    assert linked == {"ec1-seed0": [("data/x", "md5x")], "ec1-seed1": [("data/x", "md5x")]}
