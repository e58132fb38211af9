"""Trained runs as MLflow models on the team's server, over HTTPS (`make team-server`'s own command
line: basic-auth, SQLite or PostgreSQL store, served artifacts): logged models, summary runs, `promote`, loading
by alias as a reader with pickle refused, and who may move an alias."""

from __future__ import annotations

import base64
import hashlib
import http.client
import json
import warnings
import secrets
import ssl
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import yaml

from elastic_context.team import mlflow_server
from elastic_context.tracking import mlflow_runs
from elastic_context.cli import main as cli_main
from elastic_context.registry.forecasts import real_example
from elastic_context.stages import log_models
from elastic_context.stages import train_real as real_stage
import servers
from test_train_real import tiny_project  # noqa: F401  (the fixture)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", params=servers.STORES)
def team_server(request, tmp_path_factory, postgres):
    """The team's server on SQLite (the default) and on PostgreSQL (a team's store): every test here runs on both."""
    with servers.team_server_on(request.param, tmp_path_factory.mktemp("team"), postgres) as server:
        yield server


def request_status(url: str, user: tuple[str, str], context: ssl.SSLContext | None) -> int:
    token = base64.b64encode(f"{user[0]}:{user[1]}".encode()).decode()
    request = urllib.request.Request(f"{url}/api/2.0/mlflow/experiments/search?max_results=5",
                                     headers={"Authorization": f"Basic {token}"})
    try:
        with urllib.request.urlopen(request, timeout=10, context=context) as response:
            return response.status
    except urllib.error.HTTPError as error:
        return error.code


def test_the_team_server_speaks_https_to_clients_that_trust_the_projects_ca_only(team_server):
    url, admin_password, ca, log = team_server
    trusting = ssl.create_default_context(cafile=ca)
    assert request_status(url, ("admin", admin_password), trusting) == 200
    assert request_status(url, ("admin", admin_password + "x"), trusting) == 401
    with pytest.raises(urllib.error.URLError) as refused:  # the system's CAs never signed it
        request_status(url, ("admin", admin_password), ssl.create_default_context())
    assert isinstance(refused.value.reason, ssl.SSLCertVerificationError)
    plain = http.client.HTTPConnection("127.0.0.1", int(url.rsplit(":", 1)[1]), timeout=10)
    with pytest.raises((http.client.HTTPException, ConnectionError)):  # plain HTTP to the TLS port gets no answer
        plain.request("GET", "/health")
        plain.getresponse()
    assert admin_password not in log.read_text()


def test_plain_http_is_refused_off_the_loopback_unless_behind_a_named_proxy_flag(tmp_path):
    from elastic_context.errors import ConfigError

    with pytest.raises(ConfigError, match="127.0.0.1 only"):
        mlflow_server.team_server_command("mlflow", tmp_path, "0.0.0.0", 5000, plain_http="local")
    command, _ = mlflow_server.team_server_command("mlflow", tmp_path, "0.0.0.0", 5000, plain_http="proxy")
    opts = command[command.index("--uvicorn-opts") + 1]
    assert "--ssl" not in opts and f"--timeout-graceful-shutdown {mlflow_server.SHUTDOWN_GRACE_S}" in opts
    command, _ = mlflow_server.team_server_command("mlflow", tmp_path, "0.0.0.0", 5000)
    opts = command[command.index("--uvicorn-opts") + 1]
    assert "--ssl-certfile" in opts and "--ssl-keyfile" in opts and (tmp_path / "tls/ca.pem").is_file()
    assert f"--timeout-graceful-shutdown {mlflow_server.SHUTDOWN_GRACE_S}" in opts


def as_user(monkeypatch, url: str, ca: Path, name: str, password: str) -> None:
    monkeypatch.setenv("MLFLOW_TRACKING_URI", url)
    monkeypatch.setenv("MLFLOW_TRACKING_SERVER_CERT_PATH", str(ca))
    monkeypatch.setenv("MLFLOW_TRACKING_USERNAME", name)
    monkeypatch.setenv("MLFLOW_TRACKING_PASSWORD", password)


def md5(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


def assert_one_ready_model_per_run(client, root: Path, records: Path, models: Path, metrics: Path) -> None:
    """Every recorded run: exactly one READY LoggedModel, its weights the run's .pt byte for byte,
    its linked metrics the run's metrics/ values."""
    import mlflow
    from mlflow.entities import LoggedModelStatus

    for record in sorted(records.rglob("*.json")):
        run = mlflow_runs.find_run(client, json.loads(record.read_text()))
        (found,) = client.search_logged_models([run.info.experiment_id], filter_string=f"source_run_id = '{run.info.run_id}'")
        model = client.get_logged_model(found.model_id)
        assert model.status == LoggedModelStatus.READY
        weights = models / record.relative_to(records).with_suffix(".pt")
        copy = Path(mlflow.artifacts.download_artifacts(f"models:/{model.model_id}", dst_path=str(root / "copies" / model.model_id)))
        assert model.tags["weights_md5"] == md5(weights) == md5(next(copy.rglob(weights.name)))
        linked = {m.key: m.value for m in model.metrics}
        expected = json.loads((metrics / record.relative_to(records)).read_text())
        assert expected and expected == {k: linked[f"test/{k}"] for k in expected}
        assert {(m.dataset_name, m.dataset_digest) for m in model.metrics} == {(model.tags["dataset"], model.tags["dataset_digest"])}
        assert {run.data.tags[k] for k in ("seed",)} == {model.tags["seed"]}


def test_runs_become_logged_models_a_reader_loads_by_alias_and_only_an_editor_moves_it(
        tiny_project, team_server, monkeypatch, capsys, tmp_path):  # noqa: F811
    import mlflow
    from mlflow.exceptions import MlflowException
    from mlflow.tracking import MlflowClient

    root, _ = tiny_project
    url, admin_password, ca, log = team_server
    passwords = {name: secrets.token_urlsafe(12) for name in ("alice", "bob", "carol")}
    as_user(monkeypatch, url, ca, "admin", admin_password)
    for name, role in (("alice", "edit"), ("bob", "read"), ("carol", "read")):
        mlflow_server.add_member(url, name, passwords[name], role)

    # alice trains two real folds and logs their models
    as_user(monkeypatch, url, ca, "alice", passwords["alice"])
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["train_real"].update(splits=["stitch"], models=["mlp"], n_ec=[1], seeds=[0, 1], stretch_seeds=[0], workers=1)
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    real_stage.run(root / "params.yaml", root / "dataset.h5", real_stage.Layout(root / "metrics", root / "models",
                                                                                 root / "results", root / "runs"))
    paths = ["--out-dir", "logged", "--real-records", "runs", "--real-models", "models", "--real-results", "results",
             "--real-data", "dataset.h5", "--sim-records", "no-sim-runs"]  # the EC-GNN's: tests/test_pipeline.py
    assert log_models.main(paths) == 0
    assert "train_real 2 model(s) logged" in capsys.readouterr().out
    assert log_models.main(paths) == 0 and "0 model(s) logged, 2 kept" in capsys.readouterr().out  # nothing twice

    client = MlflowClient()
    assert_one_ready_model_per_run(client, tmp_path, root / "runs", root / "models", root / "metrics")
    summary = client.search_runs([client.get_experiment_by_name(real_stage.EXPERIMENT).experiment_id],
                                 filter_string="tags.summary = 'true'")
    assert [r.info.run_name for r in summary] == ["summary-stitch-mlp-nec1"]
    per_textile = [json.loads((root / "results/stitch/mlp/1" / f"{s}.json").read_text())["per_textile"] for s in (0, 1)]
    tested = {t: v for fold in per_textile for t, v in fold.items()}
    assert summary[0].data.metrics["test/textiles"] == len(tested) == 8  # 2 folds: every textile once
    assert summary[0].data.metrics["test/force_mse"] == pytest.approx(np.mean(list(tested.values())), rel=1e-12)
    assert summary[0].data.metrics["test/force_mse_ci_low"] <= summary[0].data.metrics["test/force_mse"] \
        <= summary[0].data.metrics["test/force_mse_ci_high"]

    # promote: the rule's choice (real: the first fold), then another fold moves the alias, the old version stays
    name = "elastic-context-real-stitch-mlp-nec1"
    assert cli_main(["promote", "real", "mlp", "--n-ec", "1"]) == 0
    printed = capsys.readouterr().out
    assert "first fold" in printed and "stitch-mlp-nec1-seed0" in printed and f"models:/{name}@champion" in printed
    assert client.get_model_version_by_alias(name, "champion").version == "1"
    assert cli_main(["promote", "real", "mlp", "--n-ec", "1", "--seed", "1"]) == 0
    capsys.readouterr()
    assert client.get_model_version_by_alias(name, "champion").version == "2"
    assert {v.version for v in client.search_model_versions(f"name = '{name}'")} == {"1", "2"}
    # bad input: one line naming what exists, exit 2
    assert cli_main(["promote", "real", "mlp", "--n-ec", "4"]) == 2
    assert "those with runs: stitch mlp n_EC 1" in capsys.readouterr().err
    assert cli_main(["promote", "real", "mlp", "--n-ec", "1", "--split", "nosuch"]) == 2
    capsys.readouterr()
    mlflow_server.grant_model(url, "bob", name, "READ")

    # bob (READ on the models) loads both by alias with pickle refused: the project's own forecasts, exactly
    as_user(monkeypatch, url, ca, "bob", passwords["bob"])
    monkeypatch.setenv("MLFLOW_ALLOW_PICKLE_DESERIALIZATION", "false")
    from elastic_context.data.real_dataset import read_dataset
    from elastic_context.data import real_samples as rs
    from elastic_context.training.real import load_model as load_real

    forecaster, payload = load_real(root / "models/stitch/mlp/1/1.pt")
    textile = {t.sample_id: t for t in read_dataset(root / "dataset.h5")[0]}[payload["test_textiles"][-1]]
    context, targets, _ = rs.test_pairs(textile)
    own = forecaster.predict(textile, context, targets[0].step_strain)
    request = real_example(textile, 1, points=len(targets[0].step_strain))
    request["strain"] = targets[0].step_strain
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # every warning recorded, MLflow's UserWarnings included
        loaded = mlflow.pyfunc.load_model(f"models:/{name}@champion")
        answer = loaded.predict(request)
    assert [str(w.message) for w in caught if issubclass(w.category, UserWarning)] == []  # loading says nothing
    assert np.array_equal(answer["force_n"].to_numpy(), own)

    with pytest.raises(MlflowException, match="PERMISSION_DENIED|403|Permission denied"):
        MlflowClient().set_registered_model_alias(name, "champion", "1")  # READ may not move it
    body = tmp_path / "request.json"
    body.write_text(json.dumps({"dataframe_split": request.to_dict(orient="split", index=False)}))
    assert cli_main(["predict", f"models:/{name}@champion", "--input", str(body)]) == 0
    assert [row["force_n"] for row in json.loads(capsys.readouterr().out)["predictions"]] == own.tolist()
    assert cli_main(["predict", f"models:/{name}@nosuch", "--input", str(body)]) == 2
    assert "its aliases: champion (version 2)" in capsys.readouterr().err

    as_user(monkeypatch, url, ca, "carol", passwords["carol"])  # a member with no permission on the model
    with pytest.raises(MlflowException, match="PERMISSION_DENIED|403|Permission denied"):
        mlflow.pyfunc.load_model(f"models:/{name}@champion")

    secrets_used = [*passwords.values(), admin_password]
    assert not any(secret in log.read_text() for secret in secrets_used)
