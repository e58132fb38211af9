"""The operations commands, for running the project as a team: `team-server` (the shared MLflow
server, HTTPS), `team-user`, `team-grant`, `team-auth-config` (its users and their permissions),
`cluster-certs` (the Dask cluster's TLS), `ui-urls` and `runs` (from a `dvc exp show` row to its
MLflow runs), and `glance` (the run's answers, as `make repro` ends)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from elastic_context.errors import ConfigError, DataError


def training_view_url(base_url: str, experiment_id: str) -> str:
    """An experiment's page in MLflow 3's model-training view: its runs with their metric charts.
    The UI's own default is the GenAI view (traces), kept per browser; the query selects the other."""
    return f"{base_url.rstrip('/')}/#/experiments/{experiment_id}/runs?workflowType=machine_learning&compareRunsMode=CHART"


def _project_experiments(store: str | None):
    """(MLflow client, [(name, experiment)] of the training stages' experiments that exist, the store's URI)."""
    from mlflow.tracking import MlflowClient

    from elastic_context.tracking.mlflow_runs import STAGE_EXPERIMENTS, tracking_uri

    uri = store or tracking_uri()
    client = MlflowClient(tracking_uri=uri)
    found = [(name, client.get_experiment_by_name(name)) for name in STAGE_EXPERIMENTS.values()]
    return client, [(name, experiment) for name, experiment in found if experiment is not None], uri


MEMBER_PASSWORD_ENV = "ELASTIC_CONTEXT_MEMBER_PASSWORD"


def _cmd_team_user(args: argparse.Namespace) -> int:
    """A team member on the shared MLflow server (mlflow_server.add_member), as the admin whose
    credentials MLFLOW_TRACKING_USERNAME / _PASSWORD hold; the new password comes from an
    environment variable, never from the command line (shell history, process lists)."""
    import os

    from elastic_context.team import mlflow_server

    password = os.environ.get(args.password_env)
    if not password:
        raise ConfigError(f"{args.password_env}: not set; export the new member's password in it (never on the "
                          "command line)")
    print(json.dumps(mlflow_server.add_member(_server_uri(args.tracking_uri), args.name, password, args.role), indent=2))
    return 0


def _server_uri(given: str | None) -> str:
    from elastic_context.tracking import mlflow_runs

    uri = given or mlflow_runs.tracking_uri()
    if not uri.startswith(("http://", "https://")):
        raise ConfigError(f"--tracking-uri {uri}: not a server; users live on `mlflow server --app-name basic-auth` "
                          "(make team-server)")
    return uri


def _cmd_team_grant(args: argparse.Namespace) -> int:
    from elastic_context.team import mlflow_server

    print(json.dumps(mlflow_server.grant_model(_server_uri(args.tracking_uri), args.name, args.model, args.permission),
                     indent=2))
    return 0


def _cmd_team_server(args: argparse.Namespace) -> int:
    """Replace this process by the team's `mlflow server` (mlflow_server.team_server_command)."""
    import os
    import shutil
    import sys

    from elastic_context.team import mlflow_server

    mlflow = shutil.which("mlflow", path=str(Path(sys.executable).parent)) or "mlflow"
    ttl = mlflow_server.AUTH_CACHE_TTL_S if args.auth_cache_ttl is None else args.auth_cache_ttl
    command, env = mlflow_server.team_server_command(mlflow, Path(args.directory), args.host, args.port, args.tls_dir,
                                                    args.cert_host, args.plain_http, args.workers, args.database, ttl)
    scheme = "http" if args.plain_http else "https"
    print(f"team-server: {scheme}://{args.host}:{args.port}"
          + ("" if args.plain_http else f"; clients trust {Path(args.tls_dir or Path(args.directory) / 'tls') / 'ca.pem'} "
                                        "(MLFLOW_TRACKING_SERVER_CERT_PATH)"), file=sys.stderr, flush=True)
    os.execvpe(command[0], command, {**os.environ, **env})


def _cmd_cluster_certs(args: argparse.Namespace) -> int:
    from elastic_context.cluster import dask_tls

    for path in dask_tls.write_certificates(Path(args.directory), args.host).values():
        print(path)
    return 0


def _cmd_team_auth_config(args: argparse.Namespace) -> int:
    from elastic_context.team import mlflow_server

    print(mlflow_server.write_auth_config(Path(args.directory)))
    return 0


def _cmd_ui_urls(args: argparse.Namespace) -> int:
    _, experiments, _ = _project_experiments(args.store)
    for name, experiment in experiments:
        print(f"{name}: {training_view_url(args.base_url, experiment.experiment_id)}")
    return 0


def _cmd_runs(args: argparse.Namespace) -> int:
    """The current MLflow runs of one DVC experiment (a `dvc exp show` row), one line each."""
    client, experiments, uri = _project_experiments(args.store)
    found = 0
    for name, experiment in experiments:
        runs = client.search_runs([experiment.experiment_id], filter_string="tags.superseded = 'false'",
                                  max_results=50_000, order_by=["attributes.run_name ASC"])
        for run in runs:
            if run.data.tags.get("dvc_exp_name", "") != (args.exp or ""):
                continue
            found += 1
            url = f"{args.base_url.rstrip('/')}/#/experiments/{experiment.experiment_id}/runs/{run.info.run_id}"
            print(f"{name}\t{run.info.run_name}\t{run.info.status}\t{url}")
    if not found:
        which = f"dvc_exp_name = {args.exp!r}" if args.exp else "no dvc_exp_name (the workspace's `dvc repro`)"
        raise DataError(f"no current MLflow run with {which} in {uri}")
    return 0


def _cmd_glance(args: argparse.Namespace) -> int:
    from elastic_context.reports import glance

    path = Path(args.reports) / "glance.json"
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        text = glance.terminal(record)
    except OSError as error:
        raise DataError(f"{path}: {error.strerror}; run the pipeline first (make repro)") from None
    except (ValueError, KeyError, TypeError) as error:
        raise DataError(f"{path}: not the report stage's glance ({type(error).__name__}: {error})") from None
    print(text, end="")
    return 0


def add_commands(commands) -> None:
    glance_command = commands.add_parser("glance", help="the results at a glance of the pipeline's last run: each "
                                                        "claim's numbers and word, a line each")
    glance_command.add_argument("--reports", default="reports", help="the report stage's folder (default: reports)")
    glance_command.set_defaults(handler=_cmd_glance)

    member = commands.add_parser("team-user", help="add a team member to the shared MLflow server (basic-auth), as its "
                                                   "admin (MLFLOW_TRACKING_USERNAME/_PASSWORD)")
    member.add_argument("name", help="the member's user name")
    member.add_argument("--role", choices=("edit", "read"), required=True,
                        help="edit: may log runs into the project's experiments; read: may only read them")
    member.add_argument("--tracking-uri", help="the server (default MLFLOW_TRACKING_URI)")
    member.add_argument("--password-env", default=MEMBER_PASSWORD_ENV,
                        help=f"the environment variable holding the new member's password (default {MEMBER_PASSWORD_ENV})")
    member.set_defaults(handler=_cmd_team_user)
    grant = commands.add_parser("team-grant", help="a member's permission on a registered model, as an admin or "
                                                   "the model's manager (READ: load it; EDIT: also move its aliases)")
    grant.add_argument("name", help="the member's user name")
    grant.add_argument("--model", required=True, help="the registered model's name")
    grant.add_argument("--permission", choices=("READ", "EDIT", "MANAGE"), default="READ")
    grant.add_argument("--tracking-uri", help="the server (default MLFLOW_TRACKING_URI)")
    grant.set_defaults(handler=_cmd_team_grant)
    server = commands.add_parser("team-server", help="run the team's MLflow server (basic-auth, HTTPS): `make "
                                                     "team-server` (docs/cluster.md)")
    server.add_argument("directory", help="its state: runs, artifacts, users (outside git)")
    server.add_argument("--host", default="0.0.0.0")
    server.add_argument("--port", type=int, default=5000)
    server.add_argument("--workers", type=int, help="uvicorn workers (MLflow's default: 4)")
    server.add_argument("--database", help="the runs' and users' store: postgresql://user:password@host/db for a team "
                                           "(default: SQLite files in DIR); or set TEAM_DB for make team-server")
    server.add_argument("--auth-cache-ttl", type=int, default=None,
                        help="seconds a worker trusts a checked password (default "
                             "mlflow_server.AUTH_CACHE_TTL_S; 0 checks every request)")
    server.add_argument("--tls-dir", type=Path, help="its CA and certificate (default DIR/tls; a cluster-certs folder "
                                                     "lends its CA; written where missing)")
    server.add_argument("--cert-host", action="append", help="a name or IP the server is reached at, for a new "
                                                             "certificate (repeatable)")
    server.add_argument("--plain-http", choices=("local", "proxy"),
                        help="serve plain HTTP: local (127.0.0.1 only) or proxy (behind a TLS-terminating proxy)")
    server.set_defaults(handler=_cmd_team_server)
    auth_config = commands.add_parser("team-auth-config", help="write the basic-auth config of the shared MLflow "
                                                               "server into DIR (outside git)")
    auth_config.add_argument("directory")
    auth_config.set_defaults(handler=_cmd_team_auth_config)
    certs = commands.add_parser("cluster-certs", help="write a CA and the Dask scheduler's, workers' and client's "
                                                      "TLS certificates into DIR (outside git; docs/cluster.md)")
    certs.add_argument("directory")
    certs.add_argument("--host", action="append", help="a name or IP the scheduler and workers are reached at "
                                                       "(repeatable; default: 127.0.0.1, localhost, this machine)")
    certs.set_defaults(handler=_cmd_cluster_certs)

    ui_urls = commands.add_parser("ui-urls", help="the project's experiments in the MLflow UI's model-training view")
    ui_urls.add_argument("--base-url", default="http://127.0.0.1:5000", help="where the UI is served")
    ui_urls.add_argument("--store", help="tracking URI (default: MLFLOW_TRACKING_URI or the repository's mlflow.db)")
    ui_urls.set_defaults(handler=_cmd_ui_urls)

    runs = commands.add_parser("runs", help="the MLflow runs of one DVC experiment (a `dvc exp show` row)")
    which = runs.add_mutually_exclusive_group(required=True)
    which.add_argument("--exp", help="the experiment's name, as `dvc exp show` lists it")
    which.add_argument("--workspace", action="store_true", help="the runs of the workspace's own `dvc repro`")
    runs.add_argument("--store", help="tracking URI (default: MLFLOW_TRACKING_URI or the repository's mlflow.db)")
    runs.add_argument("--base-url", default="http://127.0.0.1:5000", help="where the MLflow UI is served")
    runs.set_defaults(handler=_cmd_runs)
