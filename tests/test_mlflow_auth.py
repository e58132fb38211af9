"""The team's MLflow server with users: MLflow's basic-auth app on 127.0.0.1 (`make team-server`'s
command), members added by `elastic-context team-user`, a training stage logging as a member."""

from __future__ import annotations

import base64
import json
import os
import secrets
import ssl
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import pytest
import yaml

from elastic_context.team import mlflow_server
from elastic_context.tracking import mlflow_runs
from elastic_context.cli import main as cli_main
from elastic_context.stages import train_real as stage
from queue_wait import wait_until_done
from servers import MLFLOW_CLIENT_ENV, STORES, team_server_on
from test_mlflow_server import one_run_stage_command
from test_train_real import tiny_project  # noqa: F401  (the fixture)

MLFLOW = Path(sys.executable).parent / "mlflow"
CREDENTIALS = MLFLOW_CLIENT_ENV

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", params=STORES)
def auth_server(request, tmp_path_factory, postgres):
    """(url, admin password, the CA's certificate) of the team's server as `make team-server` starts
    it (HTTPS), on SQLite and on PostgreSQL, shared by this module's tests (each adds members of its own names)."""
    with team_server_on(request.param, tmp_path_factory.mktemp("team"), postgres) as (url, admin_password, ca, _log):
        yield url, admin_password, ca


def status_of(url: str, path: str, user: tuple[str, str] | None, body: dict | None = None, ca: Path | None = None) -> int:
    headers = {"Content-Type": "application/json"}
    if user is not None:
        headers["Authorization"] = "Basic " + base64.b64encode(f"{user[0]}:{user[1]}".encode()).decode()
    request = urllib.request.Request(f"{url}/api/2.0/mlflow/{path}", headers=headers,
                                     data=None if body is None else json.dumps(body).encode())
    try:
        with urllib.request.urlopen(request, timeout=10, context=ssl.create_default_context(cafile=ca)) as response:
            return response.status
    except urllib.error.HTTPError as error:
        return error.code


def as_user(monkeypatch, url: str, name: str, password: str, ca: Path) -> None:
    monkeypatch.setenv("MLFLOW_TRACKING_URI", url)
    monkeypatch.setenv("MLFLOW_TRACKING_SERVER_CERT_PATH", str(ca))
    monkeypatch.setenv("MLFLOW_TRACKING_USERNAME", name)
    monkeypatch.setenv("MLFLOW_TRACKING_PASSWORD", password)


def test_the_auth_config_holds_no_password_and_caches_checked_ones_for_its_ttl(tmp_path):
    text = mlflow_server.write_auth_config(tmp_path).read_text()
    assert "default_permission = NO_PERMISSIONS" in text and f"sqlite:///{tmp_path.resolve() / 'users.db'}" in text
    assert "password" not in text
    assert f"auth_cache_ttl_seconds = {mlflow_server.AUTH_CACHE_TTL_S}" in text and "auth_cache_max_size = 1000" in text
    shared = mlflow_server.write_auth_config(tmp_path, "postgresql://team@db.example/mlflow", 0).read_text()
    assert "database_uri = postgresql://team@db.example/mlflow" in shared and "auth_cache_ttl_seconds = 0" in shared


def test_a_request_without_a_members_credentials_is_refused(auth_server):
    url, admin_password, ca = auth_server
    search = "experiments/search?max_results=10"
    assert status_of(url, search, None, ca=ca) == 401
    assert status_of(url, search, ("admin", admin_password + "x"), ca=ca) == 401
    assert status_of(url, search, ("nobody", admin_password), ca=ca) == 401
    assert status_of(url, search, ("admin", admin_password), ca=ca) == 200


def test_a_member_logs_the_stages_runs_live_and_a_reader_cannot_create_one(tiny_project, auth_server,  # noqa: F811
                                                                             monkeypatch, capsys):
    root, _sqlite = tiny_project
    url, admin_password, ca = auth_server
    passwords = {"alice": secrets.token_urlsafe(12), "bob": secrets.token_urlsafe(12)}
    as_user(monkeypatch, url, "admin", admin_password, ca)
    added = {}
    for name, role in (("alice", "edit"), ("bob", "read")):
        monkeypatch.setenv("ELASTIC_CONTEXT_MEMBER_PASSWORD", passwords[name])
        assert cli_main(["team-user", name, "--role", role]) == 0
        added[name] = json.loads(capsys.readouterr().out)
        assert added[name]["username"] == name and passwords[name] not in json.dumps(added[name])
    assert added["alice"]["edit_on"] == added["bob"]["read_on"] == ["real-force-forecasting", "sim-force-forecasting"]

    from mlflow.tracking import MlflowClient
    experiment_id = MlflowClient(tracking_uri=url).get_experiment_by_name(stage.EXPERIMENT).experiment_id
    create = {"experiment_id": experiment_id, "run_name": "by-hand"}
    assert status_of(url, "runs/create", ("bob", passwords["bob"]), create, ca) == 403  # READ: may not write
    assert status_of(url, "runs/search", ("bob", passwords["bob"]), {"experiment_ids": [experiment_id]}, ca) == 200

    monkeypatch.delenv("ELASTIC_CONTEXT_MEMBER_PASSWORD")
    assert cli_main(["team-user", "carol", "--role", "edit"]) == 2  # no password given: one line, nothing created
    assert "ELASTIC_CONTEXT_MEMBER_PASSWORD: not set" in capsys.readouterr().err

    epochs = 60
    command = one_run_stage_command(root, epochs)
    env = {k: v for k, v in os.environ.items() if k not in CREDENTIALS}
    env.update(MLFLOW_TRACKING_URI=url, MLFLOW_TRACKING_SERVER_CERT_PATH=str(ca), MLFLOW_TRACKING_USERNAME="alice", MLFLOW_TRACKING_PASSWORD=passwords["alice"],
               PYTHONPATH=str(Path(stage.__file__).parents[2]))
    done = subprocess.run(command, cwd=root, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]

    client = MlflowClient(tracking_uri=url)  # as the admin
    (run,) = client.search_runs([experiment_id], filter_string="tags.`mlflow.runName` = 'stitch-mlp-nec1-seed0'")
    assert run.info.status == "FINISHED"
    assert len(client.get_metric_history(run.info.run_id, "train/loss")) == epochs  # logged epoch by epoch
    record = json.loads((root / "runs/stitch/mlp/1/0.json").read_text())
    assert mlflow_runs.find_run(client, record).info.run_id == run.info.run_id  # the record names this run

    # no password anywhere: the workspace's files, the stage's output, the run's params, tags and artifacts
    secrets_used = [*passwords.values(), admin_password]
    texts = [p.read_bytes() for p in root.rglob("*") if p.is_file()]
    texts += [(done.stdout + done.stderr).encode(), json.dumps({**run.data.params, **run.data.tags}).encode()]
    downloaded = Path(client.download_artifacts(run.info.run_id, "", str(root.parent / "artifacts-copy")))
    texts += [p.read_bytes() for p in downloaded.rglob("*") if p.is_file()]
    for secret in secrets_used:
        assert not any(secret.encode() in text for text in texts), "a password was written down"


def git_dvc(root: Path, env: dict, *command: str) -> str:
    done = subprocess.run(command, cwd=root, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"{' '.join(command)}:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    return done.stdout + done.stderr


def test_a_queued_experiment_logs_as_a_member_and_no_password_is_written_down(tiny_project, auth_server,  # noqa: F811
                                                                               monkeypatch):
    """The README's path through DVC's queue (`dvc exp run --queue`, `dvc queue start`), the member's
    credentials in the environment only: dvc.lock, the queue's logs, git and the run hold no password."""
    root, _sqlite = tiny_project
    url, admin_password, ca = auth_server
    password = secrets.token_urlsafe(12)
    as_user(monkeypatch, url, "admin", admin_password, ca)
    mlflow_server.add_member(url, "dana", password, "edit")

    command = one_run_stage_command(root, epochs=5)
    command[:1] = ["PYTHONPATH=" + str(Path(stage.__file__).parents[2]), "python"]  # as dvc.yaml spells it
    stage_spec = {"cmd": " ".join(command), "deps": ["dataset.h5"], "params": ["train_real"],
                  "outs": [{p: {"persist": True}} for p in ("models", "results", "runs")],
                  "metrics": [{"metrics": {"cache": False}}]}
    (root / "dvc.yaml").write_text(yaml.safe_dump({"stages": {"train_real": stage_spec}}))
    (root / ".gitignore").write_text("mlflow.db\nartifacts-copy/\n")
    env = {k: v for k, v in os.environ.items() if k not in CREDENTIALS}
    env.update(PATH=f"{MLFLOW.parent}{os.pathsep}{env.get('PATH', '')}", MLFLOW_TRACKING_URI=url,
               MLFLOW_TRACKING_SERVER_CERT_PATH=str(ca),
               MLFLOW_TRACKING_USERNAME="dana", MLFLOW_TRACKING_PASSWORD=password, GIT_AUTHOR_NAME="t",
               GIT_AUTHOR_EMAIL="t@example.com", GIT_COMMITTER_NAME="t", GIT_COMMITTER_EMAIL="t@example.com")
    env.pop("DVC_EXP_NAME", None)
    git_dvc(root, env, "git", "init", "-q", "-b", "main")
    git_dvc(root, env, "dvc", "init", "-q")
    git_dvc(root, env, "git", "add", "-A")
    git_dvc(root, env, "git", "commit", "-q", "-m", "one train_real run")

    git_dvc(root, env, "dvc", "exp", "run", "--queue", "-n", "member-run", "-S", "train_real.epochs=6")
    logs = git_dvc(root, env, "dvc", "queue", "start", "-j", "1")
    states = wait_until_done(root, timeout_s=300)
    status = git_dvc(root, env, "dvc", "queue", "status")
    logs += git_dvc(root, env, "dvc", "queue", "logs", "member-run")
    assert "Success" in status, status + logs[-3000:]
    assert states == ["Success"], states  # what the wait read is what the command says
    git_dvc(root, env, "dvc", "exp", "apply", "member-run")  # the experiment's dvc.lock and outputs, here
    assert "train_real" in (root / "dvc.lock").read_text()

    from mlflow.tracking import MlflowClient
    client = MlflowClient(tracking_uri=url)  # as the admin
    experiment_id = client.get_experiment_by_name(stage.EXPERIMENT).experiment_id
    (run,) = client.search_runs([experiment_id], filter_string="tags.dvc_exp_name = 'member-run'")
    assert run.info.status == "FINISHED" and run.data.params["epochs"] == "6"

    history = git_dvc(root, env, "git", "log", "--all", "-p", "--no-color")
    assert "refs/exps" in git_dvc(root, env, "git", "for-each-ref")  # the experiment's commit is in git
    texts = [p.read_bytes() for p in root.rglob("*") if p.is_file()]  # dvc.lock, .dvc/tmp's queue logs
    texts += [logs.encode(), history.encode(), json.dumps({**run.data.params, **run.data.tags}).encode()]
    assert any(b"member-run" in text for text in texts[:-3])  # the queue's own files are among them
    for secret in (password, admin_password):
        assert not any(secret.encode() in text for text in texts), "a password was written down"
