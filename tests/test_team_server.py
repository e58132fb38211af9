"""The team server as a team uses it, on a real PostgreSQL server (Debian's, on 127.0.0.1): the
credential cache and its staleness window, members logging while the server restarts, a member
killed mid-run, and `make team-server`'s install and one-line errors."""

from __future__ import annotations

import base64
import os
import signal
import ssl
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from elastic_context.team import mlflow_server
from elastic_context.errors import ConfigError
from servers import TeamServer

ROOT = Path(__file__).resolve().parents[1]
TTL_S = 2  # the tests' credential cache: short, so that its window can be waited out

pytestmark = pytest.mark.slow


@pytest.fixture
def database(postgres):
    """A new database of the run's PostgreSQL cluster per test: each team server creates its own admin in it."""
    return postgres.new_database()


def status(server: TeamServer, user: tuple[str, str]) -> int:
    token = base64.b64encode(f"{user[0]}:{user[1]}".encode()).decode()
    request = urllib.request.Request(f"{server.url}/api/2.0/mlflow/experiments/search?max_results=5",
                                     headers={"Authorization": f"Basic {token}"})
    try:
        with urllib.request.urlopen(request, timeout=10, context=ssl.create_default_context(cafile=server.ca)) as answer:
            return answer.status
    except urllib.error.HTTPError as error:
        return error.code


def admin_client(server: TeamServer, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_SERVER_CERT_PATH", str(server.ca))
    monkeypatch.setenv("MLFLOW_TRACKING_USERNAME", "admin")
    monkeypatch.setenv("MLFLOW_TRACKING_PASSWORD", server.admin_password)
    from mlflow.server import get_app_client
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=server.url), get_app_client("basic-auth", tracking_uri=server.url)


def test_a_cached_password_never_lets_a_wrong_one_in_and_a_deleted_member_is_out_once_the_ttl_has_passed(
        database, tmp_path, monkeypatch):
    server = TeamServer(tmp_path, database, auth_cache_ttl_s=TTL_S, workers=2)  # two workers: two caches
    server.start()
    try:
        _client, auth = admin_client(server, monkeypatch)
        auth.create_user("dana", "dana-password-1")
        assert [status(server, ("dana", "dana-password-1")) for _ in range(6)] == [200] * 6  # cached on both workers
        assert [status(server, ("dana", "dana-password-2")) for _ in range(6)] == [401] * 6  # a wrong one: never
        assert status(server, ("dana", "")) == 401 and status(server, ("nobody", "dana-password-1")) == 401
        auth.delete_user("dana")
        time.sleep(TTL_S + 0.5)  # the other worker's entry has expired: the staleness window is the TTL
        assert [status(server, ("dana", "dana-password-1")) for _ in range(6)] == [401] * 6
        assert status(server, ("admin", server.admin_password)) == 200
    finally:
        server.stop()


MEMBER = """
import json, os, sys, time
from mlflow.tracking import MlflowClient
client = MlflowClient()
run = client.create_run(sys.argv[1], run_name=sys.argv[2])
print(run.info.run_id, flush=True)
for step in range(int(sys.argv[3])):
    client.log_metric(run.info.run_id, "loss", 1.0 / (step + 1), step=step)
    time.sleep(0.05)
client.set_terminated(run.info.run_id)
"""


def test_members_logging_through_a_restart_lose_no_point_and_a_killed_member_harms_no_other(
        database, tmp_path, monkeypatch):
    server = TeamServer(tmp_path, database, workers=1)
    server.start()
    try:
        client, auth = admin_client(server, monkeypatch)
        experiment_id = client.create_experiment("restart")
        env = {**os.environ, "MLFLOW_TRACKING_URI": server.url, "MLFLOW_TRACKING_SERVER_CERT_PATH": str(server.ca),
               "MLFLOW_HTTP_REQUEST_TIMEOUT": "20"}
        members, steps = [], 120
        for index in range(5):
            name, password = f"member{index}", f"password-{index}-{os.urandom(4).hex()}"
            auth.create_user(name, password)
            auth.grant_user_permission(name, "experiment", experiment_id, "EDIT")
            members.append(subprocess.Popen(
                [sys.executable, "-c", MEMBER, experiment_id, name, str(steps)], stdout=subprocess.PIPE, text=True,
                stderr=subprocess.PIPE, env={**env, "MLFLOW_TRACKING_USERNAME": name, "MLFLOW_TRACKING_PASSWORD": password}))
        run_ids = [process.stdout.readline().strip() for process in members]
        assert all(run_ids), [process.stderr.read()[-2000:] for process in members]
        time.sleep(2)  # every member is logging
        members[4].send_signal(signal.SIGKILL)  # one member dies mid-run
        server.restart()  # the others log through a restart of the server
        outcomes = [process.wait(timeout=300) for process in members[:4]]
        assert outcomes == [0] * 4, [process.stderr.read()[-2000:] for process in members[:4]]
        for run_id in run_ids[:4]:
            run = client.get_run(run_id)
            assert run.info.status == "FINISHED"  # none is left RUNNING
            assert sorted({m.step for m in client.get_metric_history(run_id, "loss")}) == list(range(steps))
        assert members[4].wait(timeout=10) == -signal.SIGKILL
        assert server.starts == 2
    finally:
        server.stop()


def test_a_database_the_server_cannot_use_is_one_line_naming_it_without_its_password(tmp_path):
    with pytest.raises(ConfigError, match="not a database URI") as refused:
        mlflow_server.team_server_command("mlflow", tmp_path, "127.0.0.1", 5000, database_uri="mysql://u:secret@db/x")
    assert "secret" not in str(refused.value)
    command, _ = mlflow_server.team_server_command("mlflow", tmp_path, "127.0.0.1", 5000,
                                                  database_uri="postgresql://u:pw@db.example/mlflow")
    assert command[command.index("--backend-store-uri") + 1] == "postgresql://u:pw@db.example/mlflow"
    assert "database_uri = postgresql://u:pw@db.example/mlflow" in (tmp_path / "basic_auth.ini").read_text()


def test_the_sqlite_store_keeps_a_write_ahead_log_and_mlflow_starts_no_job_runners(tmp_path):
    import sqlite3

    command, env = mlflow_server.team_server_command("mlflow", tmp_path, "127.0.0.1", 5000, plain_http="local")
    for name in ("mlflow.db", "users.db"):  # the mode the file keeps, read by a new connection
        assert sqlite3.connect(tmp_path / name).execute("PRAGMA journal_mode").fetchone() == ("wal",)
    assert env["MLFLOW_SERVER_ENABLE_JOB_EXECUTION"] == "false"
    elsewhere = tmp_path / "elsewhere" / "runs.db"
    elsewhere.parent.mkdir()
    mlflow_server.team_server_command("mlflow", tmp_path, "127.0.0.1", 5000, plain_http="local",
                                     database_uri=f"sqlite:///{elsewhere}")
    assert sqlite3.connect(elsewhere).execute("PRAGMA journal_mode").fetchone() == ("wal",)


def test_make_team_server_installs_the_team_extra_and_keeps_its_one_line_errors(tmp_path):
    plan = subprocess.run(["make", "-n", "-B", "team-server", "TEAM_DB=postgresql://u:pw@db/x"], cwd=ROOT,
                          capture_output=True, text=True, env={**os.environ, "MLFLOW_FLASK_SERVER_SECRET_KEY": "x"})
    assert "tools/uv_install.py --quiet -c requirements.lock -e '.[team]'" in plan.stdout  # what it runs, it installs
    assert '--database "postgresql://u:pw@db/x"' in plan.stdout
    env = {k: v for k, v in os.environ.items() if k not in ("MLFLOW_FLASK_SERVER_SECRET_KEY", "MLFLOW_AUTH_ADMIN_PASSWORD")}
    done = subprocess.run(["make", "-s", "team-server", f"TEAM_DIR={tmp_path}"], cwd=ROOT, capture_output=True, text=True,
                          env=env, timeout=600)
    # its own line, beside make's and whatever uv said while it installed the extra; no traceback
    own = [line for line in done.stderr.splitlines() if line.startswith("team-server:")]
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert len(own) == 1 and own[0].startswith("team-server: MLFLOW_FLASK_SERVER_SECRET_KEY is not set")
    done = subprocess.run(["make", "-s", "team-server", f"TEAM_DIR={tmp_path}"], cwd=ROOT, capture_output=True, text=True,
                          env={**env, "MLFLOW_FLASK_SERVER_SECRET_KEY": "x"}, timeout=600)
    own = [line for line in done.stderr.splitlines() if line.startswith("team-server:")]
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert len(own) == 1 and own[0].startswith("team-server: MLFLOW_AUTH_ADMIN_PASSWORD is not set")
    assert any((ROOT / ".venv").glob(".installed-team-*"))  # the extra was installed before the checks
