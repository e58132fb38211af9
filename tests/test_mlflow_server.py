"""Team tracking: a training stage against a real `mlflow server` on 127.0.0.1 (SQLite backend,
artifacts served by the server), as a lab shares one server (docs/cluster.md)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from elastic_context.stages import train_real as stage
from servers import free_port, start, stop, wait_until_healthy
from test_train_real import run_stage, tiny_project  # noqa: F401  (the fixture)

MLFLOW = Path(sys.executable).parent / "mlflow"

pytestmark = pytest.mark.slow


@pytest.fixture()
def mlflow_server(tmp_path):
    port = free_port()
    server_dir = tmp_path / "server"
    server_dir.mkdir()
    log = tmp_path / "mlflow-server.log"
    process = start(
        [str(MLFLOW), "server", "--host", "127.0.0.1", "--port", str(port), "--workers", "1",
         "--backend-store-uri", f"sqlite:///{server_dir / 'mlflow.db'}",
         "--artifacts-destination", str(server_dir / "artifacts"), "--serve-artifacts"], log, cwd=server_dir)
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
    (run,) = client.search_runs([experiment.experiment_id])
    assert run.info.run_name == "stitch-ec_curve-nec1-seed0" and run.info.status == "FINISHED"
    assert run.data.metrics["test/force_mse"] == pytest.approx(payload["force_mse"])
    downloaded = Path(client.download_artifacts(run.info.run_id, "per_textile.csv", str(tmp_path)))
    assert downloaded.read_text().splitlines()[0].startswith("textile,force_mse_n2")
    stored = list((server_dir / "artifacts").rglob("per_textile.csv"))
    assert len(stored) == 1 and stored[0].read_bytes() == downloaded.read_bytes()  # held by the server
    assert not (root / "mlartifacts").exists() and not (server_dir / "mlruns").exists()
