"""Team tracking: a training stage against a real `mlflow server` on 127.0.0.1 (SQLite backend,
artifacts served by the server), as a lab shares one server (docs/cluster.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
import yaml
from mlflow.tracking import MlflowClient

from elastic_context.stages import train_real as stage
from servers import free_port, start, stop, wait_until_healthy, without_job_runners
from test_train_real import run_stage, tiny_project  # noqa: F401  (the fixture)

MLFLOW = Path(sys.executable).parent / "mlflow"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def mlflow_server(tmp_path_factory):
    """An `mlflow server` shared by this module's tests; each finds its own run by its name."""
    root = tmp_path_factory.mktemp("mlflow-server")
    port = free_port()
    server_dir = root / "server"
    server_dir.mkdir()
    log = root / "mlflow-server.log"
    process = start(
        [str(MLFLOW), "server", "--host", "127.0.0.1", "--port", str(port), "--workers", "1",
         "--backend-store-uri", f"sqlite:///{server_dir / 'mlflow.db'}",
         "--artifacts-destination", str(server_dir / "artifacts"), "--serve-artifacts"], log, cwd=server_dir,
        env=without_job_runners())
    url = f"http://127.0.0.1:{port}"
    wait_until_healthy(f"{url}/health", process, log)
    yield url, server_dir
    stop(process)


def test_runs_and_artifacts_go_to_a_shared_tracking_server(tiny_project, mlflow_server, monkeypatch, tmp_path):  # noqa: F811
    root, _sqlite = tiny_project
    url, server_dir = mlflow_server
    monkeypatch.setenv("MLFLOW_TRACKING_URI", url)
    payload = run_stage(root, "ec_curve", 1, 0)

    client = MlflowClient(tracking_uri=url)
    experiment = client.get_experiment_by_name(stage.EXPERIMENT)
    assert experiment.artifact_location.startswith("mlflow-artifacts:")  # the server's store, not this machine's
    (run,) = client.search_runs([experiment.experiment_id], filter_string="tags.mlflow.runName = 'stitch-ec_curve-nec1-seed0'")
    assert run.info.run_name == "stitch-ec_curve-nec1-seed0" and run.info.status == "FINISHED"
    assert run.data.metrics["test/force_mse"] == pytest.approx(payload["force_mse"])
    downloaded = Path(client.download_artifacts(run.info.run_id, "per_textile.csv", str(tmp_path)))
    assert downloaded.read_text().splitlines()[0].startswith("textile,force_mse_n2")
    stored = list((server_dir / "artifacts").rglob(f"{run.info.run_id}/**/per_textile.csv"))
    assert len(stored) == 1 and stored[0].read_bytes() == downloaded.read_bytes()  # held by the server
    assert not (root / "mlartifacts").exists() and not (server_dir / "mlruns").exists()



def rest(url: str, path: str, body: dict | None = None) -> dict:
    request = urllib.request.Request(f"{url}/api/2.0/mlflow/{path}", data=None if body is None else json.dumps(body).encode(),
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.loads(response.read())


def experiment_id_of(url: str, name: str) -> str | None:
    try:
        return rest(url, f"experiments/get-by-name?experiment_name={name}")["experiment"]["experiment_id"]
    except urllib.error.HTTPError as error:
        if error.code == 404:  # not yet created by the stage
            return None
        raise


def epochs_logged_while_running(url: str, experiment_id: str) -> list[int]:
    """For each RUNNING run, how many train/loss epochs the server holds for it now."""
    runs = rest(url, "runs/search", {"experiment_ids": [experiment_id], "filter": "attributes.status = 'RUNNING'"})
    return [len(rest(url, f"metrics/get-history?run_id={run['info']['run_id']}&metric_key=train/loss").get("metrics", []))
            for run in runs.get("runs", [])]


def one_run_stage_command(root: Path, epochs: int) -> list[str]:
    """The train_real stage's command as DVC runs it, in the tiny project with its params cut to one
    run (stitch, mlp, n_EC 1, seed 0) of `epochs` epochs."""
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["train_real"].update(epochs=epochs, splits=["stitch"], models=["mlp"], n_ec=[1], seeds=[0], stretch_seeds=[0])
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    return [sys.executable, "-m", "elastic_context.stages.train_real", "--dataset", "dataset.h5", "--metrics-dir",
            "metrics", "--model-dir", "models", "--results-dir", "results", "--runs-dir", "runs"]


def test_while_a_run_trains_the_server_lists_it_running_with_its_epochs_so_far(tiny_project, mlflow_server):  # noqa: F811
    root, _sqlite = tiny_project
    url, _ = mlflow_server
    epochs = 1500  # a run of seconds on a fast machine: longer than one live flush (LiveRun.FLUSH_SECONDS) and a poll
    command = one_run_stage_command(root, epochs)
    env = {**os.environ, "MLFLOW_TRACKING_URI": url, "PYTHONPATH": str(Path(stage.__file__).parents[2])}
    process = subprocess.Popen(command, cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen = []
    try:
        deadline = time.monotonic() + 300
        while process.poll() is None and time.monotonic() < deadline:
            experiment_id = experiment_id_of(url, stage.EXPERIMENT)
            if experiment_id is not None:
                seen += epochs_logged_while_running(url, experiment_id)
            time.sleep(0.3)
    finally:
        output = process.communicate(timeout=300)[0]
    assert process.returncode == 0, output[-3000:]
    assert any(0 < n < epochs for n in seen), seen  # RUNNING, with some epochs and not yet all

    (run,) = rest(url, "runs/search", {"experiment_ids": [experiment_id_of(url, stage.EXPERIMENT)],
                                       "filter": "tags.mlflow.runName = 'stitch-mlp-nec1-seed0'"})["runs"]
    assert run["info"]["status"] == "FINISHED"
    history = rest(url, f"metrics/get-history?run_id={run['info']['run_id']}&metric_key=train/loss")["metrics"]
    assert sorted(int(m["step"]) for m in history) == list(range(epochs))
    stamps = [int(m["timestamp"]) for m in sorted(history, key=lambda m: int(m["step"]))]
    assert stamps == sorted(stamps)  # each epoch stamped when it ended, within the run's span
    assert int(run["info"]["start_time"]) <= stamps[0] <= stamps[-1] <= int(run["info"]["end_time"])
