"""`elastic-context runs`: from a `dvc exp show` row (a DVC experiment's name) to its MLflow runs."""

import pytest

from elastic_context.tracking import mlflow_runs
from elastic_context.cli import main


def record(client, experiment_id: str, name: str, dvc_exp: str | None) -> str:
    tags = {"dvc_exp_name": dvc_exp} if dvc_exp else {}
    run_id = mlflow_runs.start_run(client, experiment_id, name, tags).info.run_id
    client.set_terminated(run_id, "FINISHED")
    return run_id


def test_runs_lists_the_current_runs_of_one_dvc_experiment_with_their_ui_links(mlflow_store, capsys, monkeypatch):
    monkeypatch.delenv("DVC_EXP_NAME", raising=False)
    uri = mlflow_store
    client, sim = mlflow_runs.open_experiment(mlflow_runs.STAGE_EXPERIMENTS["train_sim"], uri)
    _, real = mlflow_runs.open_experiment(mlflow_runs.STAGE_EXPERIMENTS["train_real"], uri)
    record(client, sim, "ec1-seed0", "epochs2")
    replaced = record(client, sim, "ec1-seed1", "epochs2")
    current = record(client, sim, "ec1-seed1", "epochs2")  # a rerun: the first one is superseded
    record(client, real, "stitch-mlp-nec1-seed0", "epochs2")
    record(client, sim, "ec1-seed0", "epochs4")
    record(client, sim, "ec1-seed0", None)  # the workspace's own dvc repro

    assert main(["runs", "--exp", "epochs2", "--store", uri]) == 0
    lines = [line.split("\t") for line in capsys.readouterr().out.splitlines()]
    assert [(e, name, status) for e, name, status, _ in lines] == [
        ("sim-force-forecasting", "ec1-seed0", "FINISHED"), ("sim-force-forecasting", "ec1-seed1", "FINISHED"),
        ("real-force-forecasting", "stitch-mlp-nec1-seed0", "FINISHED")]
    assert lines[1][3].endswith(f"/#/experiments/{sim}/runs/{current}") and replaced not in lines[1][3]
    assert lines[0][3].startswith("http://127.0.0.1:5000/#/experiments/")

    assert main(["runs", "--workspace", "--store", uri]) == 0
    assert [line.split("\t")[1] for line in capsys.readouterr().out.splitlines()] == ["ec1-seed0"]


def test_an_experiment_with_no_runs_is_one_line_and_exit_2(mlflow_store, capsys):
    uri = mlflow_store
    mlflow_runs.open_experiment(mlflow_runs.STAGE_EXPERIMENTS["train_sim"], uri)  # a store that exists, with no such run
    capsys.readouterr()
    assert main(["runs", "--exp", "nope", "--store", uri]) == 2
    assert capsys.readouterr().err == f"error: no current MLflow run with dvc_exp_name = 'nope' in {uri}\n"
    with pytest.raises(SystemExit):
        main(["runs", "--store", uri])  # one of --exp / --workspace is required
